"""The shipped PneuTrunk model is what `cascade sweep` + `cascade calibrate` produce.

Regenerating it exactly (full 0.05 deg grid) takes about 20 s of Algorithm 1; the test
re-runs the same sweep (deterministic, seed 0) and calibrates on a 0.25 deg grid (81 x 81
references per level, about 1.5 s). Measured: the coarse grid moves the model by at most
0.0085 bar over the validity box (0.2 deg: 0.007, 0.5 deg: 0.018), so the tolerance is
0.02 bar, a seventh of the 0.15 bar accuracy target; any change to the twin, the sweep or
the calibration that matters shows up far above it.
"""

from __future__ import annotations

import numpy as np
import pytest

from pneutrunk.modules.calibration.feedforward import load_default_model
from pneutrunk.modules.calibration.regression import CalibrationSettings, ReferenceGrid, calibrate
from pneutrunk.modules.calibration.sweep import sweep_twin
from pneutrunk.modules.profile.parameters import get_profile

TOLERANCE_BAR = 0.02


@pytest.fixture(scope="module")
def shipped():
    return load_default_model("pneutrunk")


@pytest.fixture(scope="module")
def regenerated(shipped):
    settings = shipped.provenance["settings"]
    assert settings["grid_deg"] == {"min_deg": -10.0, "max_deg": 10.0, "step_deg": 0.05}
    sweep = sweep_twin(get_profile("pneutrunk"), step_bar=0.2, seed=0)
    coarse = CalibrationSettings(levels_bar=tuple(settings["levels_bar"]),
                                 grid=ReferenceGrid(-10.0, 10.0, 0.25))
    return calibrate(sweep.cloud, coarse).model


def test_provenance_names_the_pipeline(shipped):
    prov = shipped.provenance
    assert prov["points"] == 17576 and prov["dropped_rows"] == 0
    assert "Algorithm 1" in prov["method"]
    assert len(prov["source_sha256"]) == 64
    assert "/" not in prov["source"]  # no machine path in the repository


def test_regenerated_validity_matches(shipped, regenerated):
    new, old = regenerated.validity, shipped.validity
    assert (new.p_agr_range_bar, new.tilt_x_range_deg, new.tilt_y_range_deg) == \
        (old.p_agr_range_bar, old.tilt_x_range_deg, old.tilt_y_range_deg)
    # The region is the cloud's hull (float arithmetic): the same to round-off [deg].
    assert old.region is not None and new.region is not None
    np.testing.assert_array_equal(new.region.levels_bar, old.region.levels_bar)
    np.testing.assert_allclose(new.region.support_deg, old.region.support_deg, rtol=0, atol=1e-9)
    np.testing.assert_allclose(new.region.centre_deg, old.region.centre_deg, rtol=0, atol=1e-6)
    # Honest validity: the region of each level is what the sweep reached (at 15 bar all
    # bellows are at 5 bar: zero tilt only), and the paper's 9 +- 1.5 band lies inside.
    lo, hi = shipped.validity.p_agr_range_bar
    assert 3.6 <= lo <= 7.5 and 10.5 <= hi < 15.0


def test_regenerated_pressures_match(shipped, regenerated):
    v = shipped.validity
    g = np.linspace(v.tilt_x_range_deg[0], v.tilt_x_range_deg[1], 21)
    ax, ay, pa = np.meshgrid(g, g, np.linspace(*v.p_agr_range_bar, 11), indexing="ij")
    diff = np.abs(regenerated.pressures_bar(ax, ay, pa) - shipped.pressures_bar(ax, ay, pa))
    assert diff.max() < TOLERANCE_BAR
