"""Two-step calibration: exact recovery of known surfaces, validity, twin calibration cache."""

from __future__ import annotations

import numpy as np
import pytest

from pneutrunk.modules.calibration.algorithm1 import Algorithm1Params
from pneutrunk.modules.calibration.pointcloud import PointCloud
from pneutrunk.modules.calibration.regression import (
    CalibrationSettings,
    ReferenceGrid,
    calibrate,
    calibrate_twin_model,
    level_range,
)
from pneutrunk.modules.errors import InvalidInputError
from pneutrunk.modules.profile.parameters import PNEUTRUNK
from tests.modules.conftest import known_pressures

COARSE = ReferenceGrid(-10.0, 10.0, 1.0)  # on the cloud's nodes: Algorithm 1 is exact


def test_known_surfaces_are_recovered(exact_cloud, exact_levels):
    result = calibrate(exact_cloud, CalibrationSettings(levels_bar=exact_levels, grid=COARSE))
    model = result.model
    g = np.linspace(-10, 10, 9)
    ax, ay, pa = np.meshgrid(g, g, np.linspace(exact_levels[0], exact_levels[-1], 9),
                             indexing="ij")
    np.testing.assert_allclose(model.pressures_bar(ax, ay, pa), known_pressures(ax, ay, pa),
                               atol=1e-8)
    assert model.validity.p_agr_range_bar == (exact_levels[0], exact_levels[-1])
    assert model.validity.tilt_x_range_deg == (-10.0, 10.0)
    prov = model.provenance
    assert prov["source_sha256"] == exact_cloud.sha256
    assert prov["settings"]["grid_deg"]["step_deg"] == 1.0
    assert prov["settings"]["algorithm1"]["an_t_deg"] == Algorithm1Params().an_t_deg
    assert len(prov["level_fits"]) == len(exact_levels)


def test_noisy_cloud_is_recovered_closely(exact_cloud, exact_levels):
    rng = np.random.default_rng(0)
    noisy = PointCloud.from_arrays(exact_cloud.tilts_deg + rng.normal(0, 0.05, (exact_cloud.size,
                                                                                2)),
                                   exact_cloud.pressures_bar)
    model = calibrate(noisy, CalibrationSettings(levels_bar=exact_levels, grid=COARSE)).model
    g = np.linspace(-9, 9, 7)
    ax, ay, pa = np.meshgrid(g, g, np.array(exact_levels[1:-1]), indexing="ij")
    err = np.abs(model.pressures_bar(ax, ay, pa) - known_pressures(ax, ay, pa))
    # 0.05 deg of tilt noise times about 0.15 bar/deg of slope.
    assert err.max() < 0.03


def test_levels_above_the_cloud_are_left_out(exact_cloud, exact_levels):
    levels = exact_levels + (11.4, 12.0)
    result = calibrate(exact_cloud, CalibrationSettings(levels_bar=levels, grid=COARSE))
    assert result.dropped_levels_bar == (11.4, 12.0)
    assert result.model.validity.p_agr_range_bar[1] == exact_levels[-1]


def test_validity_is_the_measured_region_of_each_level(exact_cloud, exact_levels):
    """Thin the top levels to a patch of tilts: their region shrinks to the patch."""
    t = exact_cloud.tilts_deg
    agr = exact_cloud.aggregate_bar
    keep = (agr < 8.9) | (np.abs(t).max(axis=1) <= 3)
    result = calibrate(exact_cloud.subset(keep),
                       CalibrationSettings(levels_bar=exact_levels, grid=COARSE))
    v = result.model.validity
    assert v.p_agr_range_bar == (3.6, 10.2)
    # Hull of the patch (+-3 deg) shrunk by the 0.5 deg margin; the full box below 8.9 bar.
    assert v.contains([2.4, 0.0, 2.4], [2.4, -2.4, 0.0], 9.6).all()
    assert not v.contains([2.7, 0.0, 4.0], [0.0, -2.7, 4.0], 9.6).any()
    assert v.contains(9.4, -9.4, 7.8) and not v.contains(9.7, 0.0, 7.8)
    # Between a full level (8.4) and a patch level (9.0) the polygons interpolate.
    assert v.contains(5.5, 0.0, 8.7) and not v.contains(6.5, 0.0, 8.7)
    assert not v.contains(0.0, 0.0, 10.5)
    fits = {f.level_bar: f for f in result.levels}
    assert fits[9.0].region_nodes < fits[8.4].region_nodes


@pytest.mark.parametrize(
    ("kwargs", "field"),
    [({"levels_bar": (3.6, 4.2, 4.8)}, "levels_bar"),
     ({"levels_bar": tuple(range(10, 0, -1))}, "levels_bar"),
     ({"min_support_fraction": 0.0}, "min_support_fraction")],
)
def test_bad_settings(kwargs, field):
    with pytest.raises(InvalidInputError) as info:
        CalibrationSettings(**kwargs)
    assert info.value.field == field


def test_level_range():
    assert level_range(3.6, 15.0, 0.6)[-1] == 15.0
    assert len(level_range(3.6, 15.0, 0.6)) == 20
    assert len(level_range(0.0, 2.0, 0.3)) == 7


def test_calibrate_twin_model_uses_its_cache(tmp_path):
    settings = CalibrationSettings(grid=ReferenceGrid(-6.0, 6.0, 1.0),
                                   levels_bar=level_range(6.0, 13.5, 0.75))
    model = calibrate_twin_model(PNEUTRUNK, step_bar=0.25, cache_dir=tmp_path, settings=settings)
    files = list(tmp_path.glob("pneutrunk_ff_*.json"))
    assert len(files) == 1
    assert model.provenance["profile"] == "pneutrunk"
    assert model.provenance["sweep_step_bar"] == 0.25
    again = calibrate_twin_model(PNEUTRUNK, step_bar=0.25, cache_dir=tmp_path, settings=settings)
    np.testing.assert_array_equal(again.coefficients, model.coefficients)
    assert list(tmp_path.glob("pneutrunk_ff_*.json")) == files
