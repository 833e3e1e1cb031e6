"""FFvI controller logic: output range, anti-windup, reset, stiffness changes, validation."""

from __future__ import annotations

import numpy as np
import pytest

from modules.closed_loop import ClosedLoop
from modules.controllers import FFvIConfig, FFvIController
from modules.controllers.base import FeedForward
from modules.controllers.gain_schedule import ConstantGain, LinearGain
from modules.errors import InvalidInputError
from modules.feedforward import load_default_model
from modules.profile import PNEUTRUNK
from modules.twin import ModuleTwin

DT = 0.01


@pytest.fixture(scope="module")
def model():
    return load_default_model("pneutrunk")


@pytest.fixture
def make(model):
    def factory(**config) -> FFvIController:
        stiffness = config.pop("stiffness_bar", 9.0)
        return FFvIController(model, PNEUTRUNK, stiffness, FFvIConfig(**config))
    return factory


def saturate(ctrl: FFvIController, seconds: float) -> list:
    """Ask for far more tilt than the module has while it stays at zero."""
    return [ctrl.update((40.0, -40.0), (0.0, 0.0), DT) for _ in range(int(seconds / DT))]


@pytest.mark.parametrize("form", ["incremental", "product"])
def test_anti_windup_keeps_every_command_in_range(make, form):
    ctrl = make(integral_form=form)
    outputs = saturate(ctrl, 30.0)
    pressures = np.array([o.pressures_bar for o in outputs])
    assert np.all(pressures >= 0.0) and np.all(pressures <= PNEUTRUNK.pressure_max_bar)
    assert np.any([o.saturated.any() for o in outputs])
    # Nothing is stored beyond what was applied.
    last = outputs[-1]
    assert np.all(np.abs(last.correction_bar) <= PNEUTRUNK.pressure_max_bar + 1e-9
                  + np.abs(last.feedforward_bar))


@pytest.mark.parametrize("form", ["incremental", "product"])
def test_no_windup_long_saturation_recovers_like_short(make, form):
    short, long = make(integral_form=form), make(integral_form=form)
    saturate(short, 1.0)
    saturate(long, 30.0)
    ref = (2.0, -3.0)
    for _ in range(50):
        a = short.update(ref, ref, DT)
        b = long.update(ref, ref, DT)
    # Equal up to the expected-response filter's memory of 1 s vs 30 s (e^-10 of the
    # saturated step, ~1e-4 bar); windup would differ by bars.
    np.testing.assert_allclose(a.pressures_bar, b.pressures_bar, atol=1e-3)


def test_reset_clears_state(make):
    ctrl, fresh = make(), make()
    for _ in range(200):
        ctrl.update((5.0, 2.0), (3.0, 1.0), DT)
    assert np.any(ctrl.integral_m_s != 0.0)
    ctrl.set_stiffness(12.0, ramp_s=5.0)
    ctrl.update((5.0, 2.0), (3.0, 1.0), DT)
    ctrl.reset()
    assert np.all(ctrl.integral_m_s == 0.0)
    assert ctrl.stiffness_bar == pytest.approx(12.0)  # ramp finished at its target
    fresh.set_stiffness(12.0)
    a, b = ctrl.update((1.0, 1.0), (0.5, 0.8), DT), fresh.update((1.0, 1.0), (0.5, 0.8), DT)
    np.testing.assert_allclose(a.pressures_bar, b.pressures_bar)


def test_feedforward_only_is_the_clamped_model(model):
    ctrl = FFvIController.feedforward_only(model, PNEUTRUNK, 9.0)
    for _ in range(100):
        out = ctrl.update((6.0, -4.0), (0.0, 0.0), DT)
    expected = np.clip(model.pressures_bar(6.0, -4.0, 9.0), 0.0, 5.0)
    np.testing.assert_allclose(out.pressures_bar, expected)
    assert out.gain == 0.0 and np.all(out.integral_m_s == 0.0)


def test_positive_length_error_raises_that_bellows_pressure(make):
    ctrl = make(response_time_s=None, zero_sum=False)
    ff = ctrl.update((0.0, 0.0), (0.0, 0.0), DT).pressures_bar
    for _ in range(100):
        out = ctrl.update((0.0, 0.0), (0.0, -2.0), DT)
    grew = out.length_error_m > 0
    assert np.any(grew)
    assert np.all((out.pressures_bar > ff)[grew])
    assert np.all((out.pressures_bar < ff)[~grew])


def test_zero_sum_leaves_the_aggregate_pressure(make):
    ctrl = make()
    first = ctrl.update((3.0, 2.0), (3.0, 2.0), DT)
    for _ in range(30):
        out = ctrl.update((3.0, 2.0), (2.0, 1.0), DT)
    assert not out.saturated.any()
    assert out.pressures_bar.sum() == pytest.approx(first.pressures_bar.sum(), abs=1e-9)


def test_gain_follows_the_schedule_and_stays_in_bounds(make):
    ctrl = make()
    for measured in ((0.0, 0.0), (9.5, -9.0), (7.0, -8.0), (20.0, 20.0)):
        out = ctrl.update((8.0, -10.0), measured, DT)
        assert 75.0 <= out.gain <= 350.0
        assert out.gain == pytest.approx(LinearGain()(out.total_error_deg))
    constant = make(gain_schedule=ConstantGain(350.0))
    assert constant.update((8.0, -10.0), (0.0, 0.0), DT).gain == 350.0


def test_stiffness_step_keeps_the_tilt_reference(make, model):
    ctrl = make()
    ref = (4.0, -3.0)
    ctrl.update(ref, ref, DT)
    ctrl.set_stiffness(11.0)
    out = ctrl.update(ref, ref, DT)
    assert out.stiffness_bar == pytest.approx(11.0)
    np.testing.assert_allclose(out.feedforward_bar, model.pressures_bar(*ref, 11.0))


def test_stiffness_ramp_is_smooth_and_monotone(make):
    ctrl = make()
    ctrl.set_stiffness(12.0, ramp_s=2.0)
    values = [ctrl.update((0.0, 0.0), (0.0, 0.0), DT).stiffness_bar for _ in range(300)]
    assert np.all(np.diff(values) >= -1e-12)
    assert values[99] == pytest.approx(10.5, abs=0.05)  # minimum jerk: half-way at half time
    assert values[-1] == pytest.approx(12.0)
    assert max(np.diff(values)) < 0.03  # no jump


def test_stiffness_change_online_holds_the_tilt_on_the_twin(model):
    ctrl = FFvIController(model, PNEUTRUNK, 8.5)
    loop = ClosedLoop(ModuleTwin(PNEUTRUNK, seed=3), ctrl)
    ref = (5.0, -3.0)
    loop.run(3.0, lambda t: ref)
    ctrl.set_stiffness(10.5, ramp_s=2.0)
    record = loop.run(4.0, lambda t: ref)
    assert np.max(record.total_error_deg) < 1.0
    assert np.hypot(*(record.tilt_deg[-1] - ref)) < 0.1
    assert record.pressure_bar[-1].sum() == pytest.approx(10.5, abs=0.1)


def test_governor_limits_an_unreachable_stiffness(make):
    ctrl = make()
    ctrl.set_stiffness(15.0)
    out = ctrl.update((10.0, 5.0), (10.0, 5.0), DT)
    assert out.stiffness_bar < 15.0
    assert np.all(out.feedforward_bar >= 0.1 - 1e-9) and np.all(out.feedforward_bar <= 4.9 + 1e-9)
    unlimited = make(limit_stiffness=False)
    unlimited.set_stiffness(15.0)
    assert unlimited.update((10.0, 5.0), (10.0, 5.0), DT).stiffness_bar == 15.0


def test_feedforward_outside_calibration_spreads_the_difference(model):
    ff = FeedForward(model)
    lo = model.validity.p_agr_range_bar[0]
    ref = np.array([2.0, 1.0])
    np.testing.assert_allclose(ff(ref, lo - 0.6), model.pressures_bar(2.0, 1.0, lo) - 0.2)
    np.testing.assert_allclose(ff(ref, lo + 1.0), model.pressures_bar(2.0, 1.0, lo + 1.0))


@pytest.mark.parametrize("bad", [15.5, -1.0, float("nan")])
def test_invalid_stiffness_rejected(make, bad):
    with pytest.raises(InvalidInputError):
        make().set_stiffness(bad)


@pytest.mark.parametrize("ref, meas, dt", [((np.nan, 0.0), (0.0, 0.0), DT),
                                           ((0.0, 0.0), (0.0, np.inf), DT),
                                           ((0.0, 0.0, 0.0), (0.0, 0.0), DT),
                                           ((0.0, 0.0), (0.0, 0.0), 0.0)])
def test_invalid_inputs_rejected(make, ref, meas, dt):
    with pytest.raises(InvalidInputError):
        make().update(ref, meas, dt)


@pytest.mark.parametrize("config", [{"integral_form": "sum"}, {"ramp_shape": "square"},
                                    {"response_time_s": 0.0}, {"gain_schedule": 3.0}])
def test_invalid_config_rejected(config):
    with pytest.raises(InvalidInputError):
        FFvIConfig(**config)


@pytest.mark.parametrize("form", ["incremental", "product"])
def test_saturation_common_mode_is_kept_until_a_stiffness_request(make, form):
    ctrl = make(integral_form=form)
    saturate(ctrl, 2.0)
    ref = (2.0, -1.0)
    for _ in range(300):
        out = ctrl.update(ref, ref, DT)
    raised = out.pressures_bar.sum() - out.feedforward_bar.sum()
    assert abs(raised) > 0.05  # tilt first: what saturation raised stays
    ctrl.set_stiffness(9.0, ramp_s=1.0)
    sums = []
    for _ in range(150):
        out = ctrl.update(ref, ref, DT)
        sums.append(out.pressures_bar.sum() - out.feedforward_bar.sum())
    assert not out.saturated.any()
    assert sums[-1] == pytest.approx(0.0, abs=1e-6)
    assert np.max(np.abs(np.diff(sums))) < abs(raised) / 20  # removed along the ramp


@pytest.mark.parametrize("shape", ["minimum_jerk", "cosine", "linear"])
def test_ramp_shapes(shape):
    from modules.controllers.stiffness import StiffnessRamp, ramp_fraction

    tau = np.linspace(0.0, 1.0, 201)
    s = np.array([ramp_fraction(t, shape) for t in tau])
    assert s[0] == 0.0 and s[-1] == pytest.approx(1.0) and s[100] == pytest.approx(0.5)
    assert np.all(np.diff(s) >= 0.0)
    if shape != "linear":  # smooth shapes start and end at rest
        assert s[1] < 0.01 * tau[1] * 10 and 1.0 - s[-2] < 0.01 * tau[1] * 10
    ramp = StiffnessRamp(6.0, 9.0, 2.0, shape)
    assert ramp.value_bar(0.0) == 6.0 and ramp.value_bar(1.0) == pytest.approx(7.5)
    assert ramp.value_bar(5.0) == 9.0
    with pytest.raises(InvalidInputError):
        StiffnessRamp(6.0, 9.0, -1.0, shape)
