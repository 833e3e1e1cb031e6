"""Algorithm 1: the two typo fixes, tolerance growth, nearest vs mean, vectorised == loop."""

from __future__ import annotations

import numpy as np
import pytest

from pneutrunk.modules.calibration.algorithm1 import (
    Algorithm1Params,
    extract_pressures,
    extract_pressures_loop,
)
from pneutrunk.modules.calibration.pointcloud import PointCloud
from pneutrunk.modules.errors import InvalidInputError


def cloud_of(tilts, pressures):
    return PointCloud.from_arrays(np.asarray(tilts, float), np.asarray(pressures, float))


STRICT = Algorithm1Params(an_t_deg=0.5, aggr_t_bar=0.1, increment_angle_deg=0.1,
                          increment_pressure_bar=0.1, acceptable_tol_deg=0.05)


@pytest.mark.parametrize("impl", [extract_pressures, extract_pressures_loop])
def test_region_uses_both_tilts(impl):
    """Printed typo 1: a point matching alpha_x only must not enter the region."""
    cloud = cloud_of([[1.0, 8.0], [1.3, 2.1]], [[1, 1, 1], [2, 0.5, 0.5]])
    res = impl(cloud, [1.0], [2.0], 3.0, STRICT)
    np.testing.assert_allclose(res.pressures_bar[0], [2, 0.5, 0.5])
    assert res.growth_steps[0] == 0


@pytest.mark.parametrize("impl", [extract_pressures, extract_pressures_loop])
def test_nearest_uses_the_euclidean_distance(impl):
    """Printed typo 2: with a minus, (0.3, 0.3) would tie with (0, 0) and beat (0.1, 0.25)."""
    cloud = cloud_of([[0.3, 0.3], [0.1, 0.25]], [[1, 1, 1], [0.5, 1, 1.5]])
    res = impl(cloud, [0.0], [0.0], 3.0, Algorithm1Params(0.5, 0.1, 0.1, 0.1, 0.3))
    np.testing.assert_allclose(res.pressures_bar[0], [0.5, 1, 1.5])
    assert res.used_nearest[0]
    assert res.nearest_distance_deg[0] == pytest.approx(np.hypot(0.1, 0.25))


@pytest.mark.parametrize("impl", [extract_pressures, extract_pressures_loop])
def test_region_mean_beyond_acceptable_tol(impl):
    cloud = cloud_of([[0.2, 0.0], [-0.2, 0.0], [0.0, 0.4], [0.0, 3.0]],
                     [[1, 1, 1], [2, 1, 0], [1.5, 1.5, 0], [9, 9, 9]])
    res = impl(cloud, [0.0], [0.0], 3.0, STRICT)
    assert not res.used_nearest[0]
    np.testing.assert_allclose(res.pressures_bar[0], [1.5, 7 / 6, 1 / 3])


@pytest.mark.parametrize("impl", [extract_pressures, extract_pressures_loop])
def test_tolerances_grow_until_the_region_is_not_empty(impl):
    # The only point is 2 deg away and 1 bar off the requested aggregate pressure.
    cloud = cloud_of([[2.0, 0.0]], [[1.0, 1.0, 2.0]])
    res = impl(cloud, [0.0], [0.0], 3.0, STRICT)
    # anT reaches 2.0 deg after 15 steps (aggrT is 1.6 bar by then, enough).
    assert res.growth_steps[0] == 15
    np.testing.assert_allclose(res.pressures_bar[0], [1, 1, 2])


@pytest.mark.parametrize("impl", [extract_pressures, extract_pressures_loop])
def test_aggregate_tolerance_selects_the_stiffness(impl):
    cloud = cloud_of([[0.0, 0.0], [0.01, 0.0]], [[1, 1, 1], [3, 3, 3]])
    for p_agr, expected in ((3.0, 1.0), (9.0, 3.0)):
        res = impl(cloud, [0.0], [0.0], p_agr, STRICT)
        np.testing.assert_allclose(res.pressures_bar[0], expected)


def random_cloud(seed: int, quantum: float | None):
    rng = np.random.default_rng(seed)
    grid = np.arange(0, 5.01, 0.5)
    p = np.stack(np.meshgrid(grid, grid, grid, indexing="ij"), -1).reshape(-1, 3)
    tilts = np.c_[2.2 * (p[:, 1] + p[:, 2] - 2 * p[:, 0]), 3.8 * (p[:, 1] - p[:, 2])]
    tilts = tilts + rng.normal(0, 0.4, tilts.shape)
    if quantum:
        tilts = np.round(tilts / quantum) * quantum  # the lab's whole-degree readings: ties
    # Repeated triples with other tilts, like the real files' repeat runs.
    extra = rng.choice(p.shape[0], 200)
    return cloud_of(np.r_[tilts, tilts[extra] + rng.normal(0, 1, (200, 2))],
                    np.r_[p, p[extra]])


@pytest.mark.parametrize("quantum", [None, 1.0, 0.5])
@pytest.mark.parametrize("p_agr", [1.0, 7.5, 14.0, 15.0])
@pytest.mark.parametrize("params", [Algorithm1Params(), STRICT,
                                    Algorithm1Params(0.0, 0.0, 0.3, 0.2, 0.5)])
def test_vectorised_equals_loop(quantum, p_agr, params):
    cloud = random_cloud(7, quantum)
    rng = np.random.default_rng(1)
    rx = np.r_[rng.uniform(-12, 12, 60), np.arange(-3, 4)]
    ry = np.r_[rng.uniform(-12, 12, 60), np.zeros(7) + 0.5]
    fast = extract_pressures(cloud, rx, ry, p_agr, params)
    slow = extract_pressures_loop(cloud, rx, ry, p_agr, params)
    np.testing.assert_array_equal(fast.growth_steps, slow.growth_steps)
    np.testing.assert_array_equal(fast.used_nearest, slow.used_nearest)
    np.testing.assert_allclose(fast.pressures_bar, slow.pressures_bar, rtol=0, atol=1e-12)
    np.testing.assert_array_equal(fast.nearest_distance_deg, slow.nearest_distance_deg)


@pytest.mark.parametrize(
    ("kwargs", "field"),
    [({"increment_angle_deg": 0.0}, "increment_angle_deg"),
     ({"increment_pressure_bar": -1.0}, "increment_pressure_bar"),
     ({"an_t_deg": -0.1}, "an_t_deg"),
     ({"acceptable_tol_deg": float("nan")}, "acceptable_tol_deg")],
)
def test_bad_parameters(kwargs, field):
    with pytest.raises(InvalidInputError) as info:
        Algorithm1Params(**kwargs)
    assert info.value.field == field


def test_nan_references_are_rejected():
    cloud = cloud_of([[0.0, 0.0]], [[1, 1, 1]])
    with pytest.raises(InvalidInputError):
        extract_pressures(cloud, [np.nan], [0.0], 3.0)
