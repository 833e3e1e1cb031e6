"""The validity region: support polygons per level, interpolation, pulls, and the real clouds."""

from __future__ import annotations

import json

import numpy as np
import pytest

from pneutrunk.modules.calibration.feedforward import FeedForwardFileError, FeedForwardModel
from pneutrunk.modules.calibration.pointcloud import load_point_cloud
from pneutrunk.modules.calibration.regression import CalibrationSettings, ReferenceGrid, calibrate
from pneutrunk.modules.calibration.report import validity_figures
from pneutrunk.modules.calibration.runs import select_consistent_runs
from pneutrunk.modules.calibration.validity import (
    ChainRegions,
    TiltRegion,
    level_polygon,
    region_from_levels,
)

BOX = np.array([[-10.0, 10.0], [-10.0, 10.0]])


def square_cloud(half_deg, level):
    g = np.linspace(-half_deg, half_deg, 9)
    ax, ay = (a.ravel() for a in np.meshgrid(g, g))
    return np.c_[ax, ay], np.full(ax.size, level)


@pytest.fixture(scope="module")
def two_levels():
    t1, a1 = square_cloud(8.0, 6.0)
    t2, a2 = square_cloud(2.0, 12.0)
    tilts, agr = np.r_[t1, t2], np.r_[a1, a2]
    levels = [level_polygon(tilts, agr, lv, BOX, margin_deg=0.5) for lv in (6.0, 12.0)]
    return region_from_levels(levels, BOX, 0.5, 0.3)


def test_a_level_is_the_shrunk_hull(two_levels):
    r = two_levels
    assert r.contains(7.4, -7.4, 6.0) and not r.contains(7.6, 0.0, 6.0)
    assert r.contains(1.4, 1.4, 12.0) and not r.contains(1.6, 0.0, 12.0)
    np.testing.assert_allclose(r.centre_deg, 0.0, atol=1e-6)


def test_between_levels_the_polygons_interpolate(two_levels):
    # Halfway: the Minkowski mean of the 7.5 and 1.5 deg half-width squares, 4.5 deg.
    assert two_levels.contains(4.4, 4.4, 9.0) and not two_levels.contains(4.6, 0.0, 9.0)
    assert not two_levels.contains(0.0, 0.0, 12.1) and not two_levels.contains(0.0, 0.0, 5.9)


def test_pull_inside_moves_outside_points_onto_the_region_only(two_levels):
    t = np.array([[9.0, 0.0], [1.0, 1.0], [-30.0, 30.0]])
    p = np.array([6.0, 6.0, 12.0])
    pulled = two_levels.pull_inside(t, p)
    assert two_levels.contains(pulled[:, 0], pulled[:, 1], p).all()
    np.testing.assert_array_equal(pulled[1], t[1])
    np.testing.assert_allclose(pulled[0], [7.5, 0.0], atol=1e-6)     # radially, from 0
    chain = ChainRegions([two_levels, None])
    tilts = np.radians([[9.0, 0.0], [25.0, 0.0]])
    assert chain.excess_deg(tilts, np.array([6.0, 6.0]))[0] == pytest.approx(1.5)
    assert chain.excess_deg(tilts, np.array([6.0, 6.0]))[1] == -np.inf
    np.testing.assert_array_equal(chain.pull_inside(tilts, np.array([6.0, 6.0]))[1], tilts[1])



@pytest.mark.parametrize("seed", [0, 1, 2])
def test_the_chain_queries_agree_with_the_region_on_random_tilts(two_levels, seed):
    """The compiled chain queries against TiltRegion's NumPy ones, module by module."""
    rng = np.random.default_rng(seed)
    count = 200
    tilts_deg = rng.uniform(-14.0, 14.0, (count, 2))
    p_agr = rng.uniform(5.0, 13.0, count)              # inside and beyond the level range
    chain = ChainRegions([two_levels] * count)
    excess = chain.excess_deg(np.radians(tilts_deg), p_agr)
    clamped = np.clip(p_agr, 6.0, 12.0)
    reference = two_levels.excess_deg(tilts_deg[:, 0], tilts_deg[:, 1], clamped)
    outside = reference > 1e-9
    assert outside.any() and (~outside).any()
    np.testing.assert_allclose(excess[outside], reference[outside], atol=1e-9)
    assert np.all(excess[reference < -1e-9] <= 0.0)
    pulled_rad = chain.pull_inside(np.radians(tilts_deg), p_agr)
    pulled = np.degrees(pulled_rad)
    np.testing.assert_allclose(pulled, two_levels.pull_inside(tilts_deg, clamped), atol=1e-6)
    assert np.all(two_levels.excess_deg(pulled[:, 0], pulled[:, 1], clamped) <= 1e-9)
    np.testing.assert_array_equal(pulled_rad[~outside], np.radians(tilts_deg)[~outside])

def test_a_narrower_box_cuts_the_region(two_levels):
    cut = two_levels.within_box(np.array([[-3.0, 3.0], [-10.0, 10.0]]))
    assert cut.contains(2.9, 7.0, 6.0) and not cut.contains(3.1, 0.0, 6.0)


def test_region_round_trips_through_the_model_file(two_levels, tmp_path, exact_cloud,
                                                   exact_levels):
    model = calibrate(exact_cloud, CalibrationSettings(levels_bar=exact_levels,
                                                       grid=ReferenceGrid(-10, 10, 1.0))).model
    path = tmp_path / "m.json"
    model.save(path)
    data = json.loads(path.read_text())
    assert data["version"] == 2 and data["validity"]["region"]["kind"] == "support_polygons"
    again = FeedForwardModel.load(path)
    assert again.validity == model.validity
    # A version-1 file (box validity) is still read, and its validity is the box.
    del data["validity"]["region"]
    data["version"] = 1
    path.write_text(json.dumps(data))
    old = FeedForwardModel.load(path)
    assert old.validity.region is None and old.validity.contains(9.9, -9.9, 6.0)
    data["version"] = 3
    path.write_text(json.dumps(data))
    with pytest.raises(FeedForwardFileError, match="reads 1, 2"):
        FeedForwardModel.load(path)


def test_malformed_region_is_refused(tmp_path, two_levels):
    bad = two_levels.to_dict()
    bad["support_deg"] = bad["support_deg"][:1]
    with pytest.raises(ValueError, match="region"):
        TiltRegion.from_dict(bad)


LAB = "p1_bar,p2_bar,p3_bar,alpha_x_deg,alpha_y_deg,skip"


@pytest.mark.parametrize("name", ["data1", "data2", "data3"])
def test_real_clouds_own_points_are_inside_and_accurate(data_dir, name):
    """Issue 9 on the lab's clouds (a 0.25 deg grid here; the report uses the paper's 0.05).

    Calibrated as ``cascade calibrate`` does: on the runs that agree (data1 and data2 start with
    a 0-3 bar sweep that the rest of the file contradicts by 3.5-6 deg RMS, see
    :mod:`pneutrunk.modules.calibration.runs`). The validity and the pressures are judged on
    every row of the file; the round trip through a forward fit of the rows calibrated on.
    """
    every_row = load_point_cloud(data_dir / f"{name}.xlsx", LAB)
    cloud = select_consistent_runs(every_row).cloud
    model = calibrate(cloud, CalibrationSettings(grid=ReferenceGrid(-10, 10, 0.25))).model
    fig = validity_figures(model, cloud)
    fig_all = validity_figures(model, every_row)
    print(name, fig, fig_all)
    assert fig_all.points > 800
    assert fig_all.inside_fraction >= 0.97
    assert fig_all.mean_abs_error_bar <= 0.10
    for level in ("6", "9"):
        assert max(fig.round_trip[level]["rms_deg"]) <= 0.35, (level, fig.round_trip)
