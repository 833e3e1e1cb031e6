"""Sweep runs inside a cloud: where a set point repeats, whether the runs agree, which is kept."""

from __future__ import annotations

import numpy as np
import pytest

from pneutrunk.modules.calibration.pointcloud import PointCloud, load_point_cloud
from pneutrunk.modules.calibration.runs import (
    neighbour_noise_deg,
    select_consistent_runs,
    split_runs,
)
from pneutrunk.modules.errors import InvalidInputError
from tests.modules.conftest import LAB_COLUMNS


def grid_pressures(levels: int, step_bar: float = 0.3) -> np.ndarray:
    """Every triple of ``levels`` pressures per bellows, P1 fastest (the lab's order)."""
    g = np.arange(levels) * step_bar
    p3, p2, p1 = (a.ravel() for a in np.meshgrid(g, g, g, indexing="ij"))
    return np.c_[p1, p2, p3]


def linear_tilts(pressures: np.ndarray, offset_deg: float = 0.0) -> np.ndarray:
    """A smooth tilt map [deg] of the pressures [bar], shifted by an offset."""
    p1, p2, p3 = pressures.T
    return np.c_[6.0 * (p2 + p3 - 2 * p1) / 2 + offset_deg, 5.2 * (p3 - p2)]


def two_sweeps(second_offset_deg: float, noise_deg: float = 0.0, seed: int = 0) -> PointCloud:
    """A 4^3 sweep of 0-0.9 bar, then a 6^3 sweep of 0-1.5 bar whose map is offset."""
    rng = np.random.default_rng(seed)
    first, second = grid_pressures(4), grid_pressures(6)
    tilts = np.r_[linear_tilts(first), linear_tilts(second, second_offset_deg)]
    tilts = tilts + rng.normal(0.0, noise_deg, tilts.shape)
    return PointCloud.from_arrays(tilts, np.r_[first, second], "two sweeps")


def test_a_repeated_set_point_starts_a_new_run():
    cloud = two_sweeps(0.0)
    run = split_runs(cloud)
    assert np.array_equal(np.bincount(run), [64, 216])
    assert np.all(run[:64] == 0) and np.all(run[64:] == 1)


def test_runs_that_disagree_keep_the_later_one_and_name_the_dropped_rows():
    selection = select_consistent_runs(two_sweeps(4.0, noise_deg=0.3))
    assert selection.kept == (2,) and selection.dropped == (1,)
    assert selection.cloud.size == 216 and selection.cloud.rows[0] == 65
    (comparison,) = selection.comparisons
    assert comparison.shared_points == 64 and not comparison.agree
    assert comparison.mean_difference_deg[0] == pytest.approx(4.0, abs=0.2)
    (line,) = selection.messages()
    assert line.startswith("rows 1-64 (run 1 of 2, 64 points) dropped: 64 of their set points")
    assert "rows 65-280" in line and "limit 1 deg" in line


def test_runs_that_agree_are_all_kept():
    cloud = two_sweeps(0.0, noise_deg=0.3)
    selection = select_consistent_runs(cloud)
    assert selection.dropped == () and selection.cloud is cloud
    assert selection.comparisons[0].agree and selection.messages() == []


def test_the_agreement_limit_decides():
    cloud = two_sweeps(1.5)
    assert select_consistent_runs(cloud, agreement_deg=1.0).dropped == (1,)
    assert select_consistent_runs(cloud, agreement_deg=2.0).dropped == ()
    with pytest.raises(InvalidInputError, match="agreement_deg"):
        select_consistent_runs(cloud, agreement_deg=0.0)


@pytest.mark.parametrize("sigma_deg", [0.2, 0.8])
def test_neighbour_noise_recovers_the_noise_of_a_smooth_map(sigma_deg):
    pressures = grid_pressures(8)
    tilts = linear_tilts(pressures) + np.random.default_rng(1).normal(0, sigma_deg, (512, 2))
    noise = neighbour_noise_deg(PointCloud.from_arrays(tilts, pressures))
    assert noise == pytest.approx((sigma_deg, sigma_deg), rel=0.1)


def test_no_three_points_on_a_line_gives_no_noise_estimate():
    pressures = np.array([[0.0, 0.0, 0.0], [0.3, 0.0, 0.0], [0.0, 0.3, 0.0]])
    assert neighbour_noise_deg(PointCloud.from_arrays(np.zeros((3, 2)), pressures)) is None


@pytest.mark.parametrize("name, dropped_rows", [("data1", (1, 1331)), ("data2", (1, 1331)),
                                                ("data3", None)])
def test_lab_files(data_dir, name, dropped_rows):
    """data1 and data2 start with a 0-3 bar sweep that the rest of the file contradicts."""
    selection = select_consistent_runs(load_point_cloud(data_dir / f"{name}.xlsx", LAB_COLUMNS))
    if dropped_rows is None:
        assert selection.dropped == ()
        return
    (number,) = selection.dropped
    run = selection.runs[number - 1]
    assert (run.first_row, run.last_row) == dropped_rows
    worst = [c for c in selection.comparisons if c.earlier == number]
    assert worst[0].shared_points == 732 and min(worst[0].rms_difference_deg) > 3.0
    # Within each run, neighbouring points agree to about the 1-deg quantisation.
    assert all(max(r.noise_deg) < 0.5 for r in selection.runs if r.noise_deg is not None)
    assert selection.cloud.size == 4914 - 1331
