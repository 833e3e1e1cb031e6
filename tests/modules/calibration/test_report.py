"""Accuracy report: Table 3 figures, held-out split, round trip, ANFIS beside, the PNG plot."""

from __future__ import annotations

import json

import numpy as np
import pytest

from pneutrunk.modules.calibration.anfis import AnfisSettings
from pneutrunk.modules.calibration.pointcloud import PointCloud
from pneutrunk.modules.calibration.regression import CalibrationSettings, ReferenceGrid, calibrate
from pneutrunk.modules.calibration.report import (
    ReportSettings,
    TiltForwardModel,
    band_errors,
    build_report,
    split_cloud,
)
from tests.modules.conftest import known_pressures

GRID = ReferenceGrid(-10.0, 10.0, 1.0)


@pytest.fixture(scope="module")
def calibrated(exact_cloud, exact_levels):
    settings = CalibrationSettings(levels_bar=exact_levels, grid=GRID)
    return calibrate(exact_cloud, settings).model, settings


def test_split_is_a_partition(exact_cloud):
    train, test = split_cloud(exact_cloud, 0.25, seed=2)
    assert train.size + test.size == exact_cloud.size
    assert test.size == round(0.25 * exact_cloud.size)
    assert not set(train.rows) & set(test.rows)


def test_forward_model_recovers_a_polynomial():
    rng = np.random.default_rng(0)
    p = rng.uniform(0, 5, (400, 3))
    tilts = np.c_[p[:, 0] ** 2 - 2 * p[:, 1] * p[:, 2], p[:, 2] ** 3 - p[:, 0]]
    fwd = TiltForwardModel.fit(PointCloud.from_arrays(tilts, p), degree=3)
    np.testing.assert_allclose(fwd.tilts_deg(p), tilts, atol=1e-9)


def test_band_errors_of_an_exact_model_vanish(calibrated, exact_cloud):
    model, _ = calibrated
    err = band_errors(model, exact_cloud, 6.0)
    assert err.points > 1000
    assert max(err.max_abs_bar) < 1e-8


def test_band_errors_measure_a_known_offset(calibrated, exact_cloud):
    model, _ = calibrated
    shifted = PointCloud.from_arrays(exact_cloud.tilts_deg,
                                     exact_cloud.pressures_bar + [0.1, -0.05, -0.05])
    err = band_errors(model, shifted, 6.0)
    np.testing.assert_allclose(err.mean_bar, [-0.1, 0.05, 0.05], atol=1e-8)
    np.testing.assert_allclose(err.max_abs_bar, [0.1, 0.05, 0.05], atol=1e-8)


def test_full_report(calibrated, exact_cloud, tmp_path):
    model, settings = calibrated
    report = build_report(model, exact_cloud, settings,
                          ReportSettings(bands_bar=(6.0, 9.0), forward_degree=3),
                          anfis=AnfisSettings(n_mfs=3, epochs=1, band_centre_bar=6.0),
                          plot_dir=tmp_path)
    data = json.loads(json.dumps(report.to_dict()))  # JSON-serialisable
    assert data["source_sha256"] == exact_cloud.sha256
    band6 = report.band(6.0)
    assert band6.evaluated_range_bar == (4.5, 7.5)
    assert max(band6.ff.max_abs_bar) < 1e-8
    # The held-out model misses 20 % of the nodes; Algorithm 1 averages their neighbours.
    assert band6.ff_heldout.points > 100 and max(band6.ff_heldout.max_abs_bar) < 0.02
    # Near-exact pressures: the round trip is the forward model's own error plus a little.
    rt = band6.round_trip
    assert rt.points == band6.ff_heldout.points
    np.testing.assert_allclose(rt.rms_deg, rt.forward_rms_deg, atol=0.05)
    assert band6.anfis is not None and band6.anfis_with_stiffness is not None
    assert report.band(9.0).anfis is None  # ANFIS is trained for one band only
    png = tmp_path / "algorithm1_vs_model.png"
    assert report.plot == str(png) and png.read_bytes()[:4] == b"\x89PNG"


def test_exact_surfaces_are_smooth_along_the_sine(calibrated):
    """The model along the sine reference is the known surface (what the plot shows)."""
    model, _ = calibrated
    from pneutrunk.modules.calibration.report import sine_reference

    _, ax, ay = sine_reference(50, 8.0)
    np.testing.assert_allclose(model.pressures_bar(ax, ay, 7.2),
                               known_pressures(ax, ay, np.full(50, 7.2)), atol=1e-8)
