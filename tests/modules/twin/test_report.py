"""The twin reproduces the paper's module (Table 1, Fig. 5, hysteresis): issue 2's targets."""

import pytest

from pneutrunk.modules.profile.parameters import PNEUTRUNK
from pneutrunk.modules.twin.module_twin import ModuleTwin
from pneutrunk.modules.twin.report import PAPER_TILT_EXTREMES_DEG, measure_twin


@pytest.fixture(scope="module")
def report():
    # A 0.5 bar grid keeps this fast; the extremes sit on the grid's faces either way.
    return measure_twin(PNEUTRUNK, grid_step_bar=0.5)


@pytest.mark.parametrize("key", ["x_min", "x_max", "y_min", "y_max"])
def test_tilt_extremes_within_1p5_deg_of_table_1(report, key):
    assert getattr(report.tilt_extremes_deg, key) == pytest.approx(
        PAPER_TILT_EXTREMES_DEG[key], abs=1.5)


def test_extremes_are_asymmetric_in_x_like_the_paper(report):
    ext = report.tilt_extremes_deg
    assert -ext.x_min > ext.x_max + 4.0


def test_step_rise_and_no_overshoot(report):
    assert 0.3 <= report.step_rise_s <= 0.5
    assert report.step_overshoot_pct < 1.0


def test_passive_return_is_slow(report):
    assert report.return_residual_8s_mm > 1.0


def test_hysteresis_width(report):
    assert 3.0 <= report.hysteresis_width_mm <= 5.0


def test_twin_sensors_are_noisy_but_unbiased():
    twin = ModuleTwin(PNEUTRUNK, seed=5)
    twin.settle_at((3.0, 1.0, 1.0))
    readings = [twin.measure_tilts_deg() for _ in range(400)]
    mean = sum(readings) / len(readings)
    assert abs(mean[0] - twin.tilts_deg[0]) < 0.02
    assert any(abs(r[0] - readings[0][0]) > 0 for r in readings)
