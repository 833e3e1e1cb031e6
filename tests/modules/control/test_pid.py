"""PID baseline: Table 4 gains, bias, derivative on measurement, anti-windup, reset."""

from __future__ import annotations

import numpy as np
import pytest

from pneutrunk.modules.control import PIDConfig, PIDController
from pneutrunk.modules.errors import InvalidInputError
from pneutrunk.modules.experiments.closed_loop import ClosedLoop
from pneutrunk.modules.kinematics import ModuleGeometry
from pneutrunk.modules.profile.parameters import PNEUTRUNK
from pneutrunk.modules.twin.module_twin import ModuleTwin

DT = 0.01


@pytest.fixture
def pid() -> PIDController:
    return PIDController(PNEUTRUNK, stiffness_bar=9.0)


def test_table_4_gains_by_default():
    cfg = PIDConfig()
    assert (cfg.kp_bar_per_m, cfg.ki_bar_per_m_s, cfg.kd_bar_s_per_m) == (40.0, 240.0, 5.0)


def test_zero_error_gives_the_bias(pid):
    out = pid.update((3.0, -2.0), (3.0, -2.0), DT)
    np.testing.assert_allclose(out.pressures_bar, [3.0, 3.0, 3.0])
    assert np.all(out.feedforward_bar == 0.0)


def test_reference_step_has_no_derivative_kick(pid):
    pid.update((0.0, 0.0), (0.0, 0.0), DT)
    out = pid.update((4.0, 0.0), (0.0, 0.0), DT)
    geometry = ModuleGeometry(PNEUTRUNK)
    e = geometry.bellows_lengths(np.radians(4.0), 0.0) - geometry.bellows_lengths(0.0, 0.0)
    expected = 3.0 + 40.0 * e + 240.0 * e * DT  # P + one integral step, no D
    np.testing.assert_allclose(out.pressures_bar, expected, atol=1e-12)


def test_measurement_step_derivative_decays_with_the_filter(pid):
    pid.update((0.0, 0.0), (0.0, 0.0), DT)
    cfg = pid.config
    kicks = []
    for _ in range(30):
        out = pid.update((0.0, 0.0), (1.0, 0.0), DT)
        proportional = cfg.kp_bar_per_m * out.length_error_m
        kicks.append(out.pressures_bar - 3.0 - proportional)
    first = np.abs(kicks[0]).max()
    assert first > 0.0
    # The derivative part decays towards zero (first-order filter), the integral grows slowly.
    assert np.abs(kicks[10]).max() < first


def test_anti_windup_keeps_commands_in_range_and_recovers(pid):
    short = PIDController(PNEUTRUNK, stiffness_bar=9.0)
    for ctrl, seconds in ((pid, 30.0), (short, 1.0)):
        outs = [ctrl.update((40.0, 40.0), (0.0, 0.0), DT) for _ in range(int(seconds / DT))]
        p = np.array([o.pressures_bar for o in outs])
        assert np.all(p >= 0.0) and np.all(p <= PNEUTRUNK.pressure_max_bar)
    for _ in range(20):
        a = pid.update((1.0, 1.0), (1.0, 1.0), DT)
        b = short.update((1.0, 1.0), (1.0, 1.0), DT)
    np.testing.assert_allclose(a.pressures_bar, b.pressures_bar, atol=1e-9)


def test_reset_clears_state(pid):
    for _ in range(100):
        pid.update((5.0, 5.0), (1.0, 0.0), DT)
    pid.reset()
    out = pid.update((2.0, 2.0), (2.0, 2.0), DT)
    np.testing.assert_allclose(out.pressures_bar, [3.0, 3.0, 3.0])
    assert np.all(out.integral_m_s == 0.0)


def test_stiffness_moves_the_bias(pid):
    pid.set_stiffness(12.0, ramp_s=1.0)
    values = [pid.update((0.0, 0.0), (0.0, 0.0), DT).pressures_bar.sum() for _ in range(120)]
    assert values[0] < 9.1 and values[-1] == pytest.approx(12.0)
    assert np.all(np.diff(values) >= -1e-12)


def test_holds_a_tilt_on_the_twin():
    loop = ClosedLoop(ModuleTwin(PNEUTRUNK, seed=5), PIDController(PNEUTRUNK, 9.0))
    record = loop.run(6.0, lambda t: (4.0, -3.0))
    assert np.hypot(*(record.tilt_deg[-1] - (4.0, -3.0))) < 0.2


def test_accepts_the_common_constructor_arguments():
    ctrl = PIDController(PNEUTRUNK, 9.0, ff_model=object())
    assert ctrl.stiffness_bar == 9.0


@pytest.mark.parametrize("config", [{"kp_bar_per_m": -1.0}, {"derivative_filter_s": 0.0},
                                    {"ki_bar_per_m_s": float("nan")}, {"ramp_shape": "x"}])
def test_invalid_config_rejected(config):
    with pytest.raises(InvalidInputError):
        PIDConfig(**config)


def test_invalid_inputs_rejected(pid):
    with pytest.raises(InvalidInputError):
        pid.update((0.0, np.nan), (0.0, 0.0), DT)
    with pytest.raises(InvalidInputError):
        pid.update((0.0, 0.0), (0.0, 0.0), -DT)
