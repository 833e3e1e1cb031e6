"""FFvI controller logic: output range, anti-windup, reset, stiffness changes, validation."""

from __future__ import annotations

import math

import numpy as np
import pytest

from pneutrunk.modules.calibration.feedforward import load_default_model
from pneutrunk.modules.control import FFvIConfig, FFvIController
from pneutrunk.modules.control.base import FeedForward
from pneutrunk.modules.control.gain_schedule import ConstantGain, LinearGain
from pneutrunk.modules.errors import InvalidInputError
from pneutrunk.modules.experiments.closed_loop import ClosedLoop
from pneutrunk.modules.profile.parameters import PNEUTRUNK
from pneutrunk.modules.twin.module_twin import ModuleTwin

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
    saturate(short, 2.0)
    saturate(long, 30.0)
    ref = (2.0, -3.0)
    for _ in range(50):
        a = short.update(ref, ref, DT)
        b = long.update(ref, ref, DT)
    # Equal up to the expected-response filter's memory of 2 s vs 30 s (e^-11 of the
    # saturated step with tau 0.18 s, ~1e-4 bar); windup would differ by bars.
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
    ctrl = make(gain_error="reference")
    for measured in ((0.0, 0.0), (9.5, -9.0), (7.0, -8.0), (20.0, 20.0)):
        out = ctrl.update((8.0, -10.0), measured, DT)
        assert 75.0 <= out.gain <= 350.0
        assert out.gain == pytest.approx(LinearGain()(out.total_error_deg))
    # Default: the schedule sees the error the integrator sees (against the expected
    # response, which starts at the first measurement and follows the reference's lag).
    ctrl = make()
    tau = ctrl.config.response_time_s
    expected = np.zeros(2)
    for k, measured in enumerate(((0.0, 0.0), (9.5, -9.0), (7.0, -8.0), (20.0, 20.0))):
        expected = np.asarray(measured) if k == 0 else expected
        expected = expected + (1.0 - math.exp(-DT / tau)) * (np.array([8.0, -10.0]) - expected)
        out = ctrl.update((8.0, -10.0), measured, DT)
        assert 75.0 <= out.gain <= 350.0
        assert out.gain == pytest.approx(LinearGain()(float(np.hypot(*(expected - measured)))))
    constant = make(gain_schedule=ConstantGain(350.0))
    assert constant.update((8.0, -10.0), (0.0, 0.0), DT).gain == 350.0


def test_stiffness_step_keeps_the_tilt_reference(make, model):
    ctrl = make()
    ref = (4.0, -3.0)
    ctrl.update(ref, ref, DT)
    level = model.validity.p_agr_range_bar[1] - 0.5  # a new level inside the calibration
    ctrl.set_stiffness(level)
    out = ctrl.update(ref, ref, DT)
    assert out.stiffness_bar == pytest.approx(level)
    np.testing.assert_allclose(out.feedforward_bar, model.pressures_bar(*ref, level))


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
                                    {"gain_error": "filtered"},
                                    {"response_time_s": 0.0}, {"gain_schedule": 3.0}])
def test_invalid_config_rejected(config):
    with pytest.raises(InvalidInputError):
        FFvIConfig(**config)


@pytest.mark.parametrize("form", ["incremental", "product"])
def test_saturation_common_mode_is_kept_until_a_stiffness_request(make, form):
    # Common-mode bookkeeping, in the configuration this scenario was written for (the
    # previous defaults: expected response 0.1 s, gain from the raw error). The measurement
    # is faked equal to the reference (no plant): with the current defaults the unwinding
    # after the saturation goes through the opposite limits, and the product form
    # rescales the stored integral by 350/75 with no plant to answer (see
    # test_product_form_gain_rise_stays_in_range), so little common mode is left to test.
    ctrl = make(integral_form=form, response_time_s=0.1, gain_error="reference")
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


def test_product_form_gain_rise_stays_in_range(make):
    # After a saturation at low gain the product form's integral is rescaled when the gain
    # rises; back-calculation keeps every command in range and stores nothing beyond it.
    ctrl = make()
    saturate(ctrl, 2.0)
    for _ in range(300):
        out = ctrl.update((2.0, -1.0), (2.0, -1.0), DT)
        assert np.all(out.pressures_bar >= 0.0) and np.all(out.pressures_bar <= 5.0)
    assert out.gain == 350.0
    np.testing.assert_allclose(out.gain * ctrl.integral_m_s, out.correction_bar, atol=1e-9)


@pytest.mark.parametrize("shape", ["minimum_jerk", "cosine", "linear"])
def test_ramp_shapes(shape):
    from pneutrunk.modules.control.stiffness import StiffnessRamp, ramp_fraction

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


# -- the compiled step against a straightforward NumPy formulation ---------------------------
class _NumpyReference:
    """FFvI written plainly with NumPy (the formulation before the compiled kernel).

    Shares the controller's feed-forward evaluator, governor, inverse kinematics and
    stiffness setpoint (tested on their own), and re-implements the rest: the expected
    response, the gain, the integration, the anti-windup and the saturation. ``raw`` keeps
    the unsaturated command, so flags can be compared away from round-off at a limit.
    """

    def __init__(self, ctrl: FFvIController) -> None:
        self.ctrl = ctrl
        self.integral = np.zeros(3)
        self.correction = np.zeros(3)
        self.expected = None
        self.common_to_drop = 0.0
        self.dropped = 1.0
        self.raw = np.zeros(3)

    def set_stiffness(self, value: float, ramp_s: float = 0.0) -> None:
        self.ctrl._stiffness.request(value, ramp_s, self.ctrl.config.ramp_shape)
        if self.ctrl.config.zero_sum:
            self.common_to_drop, self.dropped = float(self.correction.mean()), 0.0

    def reset(self) -> None:
        self.integral[:] = 0.0
        self.correction[:] = 0.0
        self.expected, self.common_to_drop, self.dropped = None, 0.0, 1.0
        self.ctrl._stiffness.reset()

    def update(self, ref, meas, dt) -> dict:
        c, cfg = self.ctrl, self.ctrl.config
        ref, meas = np.asarray(ref, float), np.asarray(meas, float)
        stiffness = c._stiffness.advance(dt)
        drop = 0.0
        if self.dropped < 1.0:
            progress = c._stiffness.progress
            drop = (progress - self.dropped) * self.common_to_drop
            self.dropped = progress
        if cfg.limit_stiffness:
            stiffness = c.governor(c.feedforward, ref, stiffness)
        ff = c.feedforward(ref, stiffness)
        e_tilt = ref - meas
        if cfg.response_time_s is not None:
            if self.expected is None:
                self.expected = meas.copy()
            self.expected += (1.0 - math.exp(-dt / cfg.response_time_s)) * (ref - self.expected)
            lengths = c.length_error.lengths_m(np.stack([ref, meas, self.expected]))
            e_int = lengths[2] - lengths[1]
        else:
            lengths = c.length_error.lengths_m(np.stack([ref, meas]))
            e_int = lengths[0] - lengths[1]
        e_t = math.hypot(e_tilt[0], e_tilt[1])
        e_gain = e_t
        if cfg.response_time_s is not None and cfg.gain_error == "integrated":
            e_gain = math.hypot(self.expected[0] - meas[0], self.expected[1] - meas[1])
        gain = float(cfg.gain_schedule(e_gain)) if cfg.integral_enabled else 0.0
        p_max = c.pressure_max_bar
        if drop != 0.0:
            if cfg.integral_form == "incremental":
                self.correction -= drop
            elif gain > 0:
                self.integral -= drop / gain
        if cfg.integral_enabled:
            step = e_int * dt
            if cfg.zero_sum:
                step = step - step.mean()
            previous = ff + self.correction
            step = np.where(((previous >= p_max) & (step > 0)) | ((previous <= 0) & (step < 0)),
                            0.0, step)
            self.integral += step
            if cfg.integral_form == "incremental":
                self.correction += gain * step
            else:
                self.correction = gain * self.integral
        self.raw = ff + self.correction
        pressures = np.clip(self.raw, 0.0, p_max)
        saturated = self.raw != pressures
        if cfg.integral_enabled and np.any(saturated):
            self.correction = pressures - ff
            if cfg.integral_form == "product" and gain > 0:
                self.integral = self.correction / gain
        return {"pressures_bar": pressures, "feedforward_bar": ff,
                "correction_bar": pressures - ff, "integral_m_s": self.integral.copy(),
                "gain": gain, "length_error_m": lengths[0] - lengths[1],
                "tilt_error_deg": e_tilt, "total_error_deg": e_t, "stiffness_bar": stiffness,
                "saturated": saturated}


class _OffsetFeedForward(FeedForward):
    """A runtime-style replacement evaluator (the chain runtime adds a load offset)."""

    def __init__(self, base: FeedForward) -> None:
        super().__init__(base.model)
        self.offset_bar = np.array([0.3, -0.2, 0.1])

    def __call__(self, reference_deg, stiffness_bar):
        return super().__call__(reference_deg, stiffness_bar) + self.offset_bar

    def pressures_at_levels(self, reference_deg, levels_bar):
        return super().pressures_at_levels(reference_deg, levels_bar) + self.offset_bar


def _recorded_inputs(n: int = 1200) -> tuple[np.ndarray, np.ndarray]:
    """A sine reference, a noisy lagging measurement, and a saturating stretch."""
    t = np.arange(n) * DT
    ref = np.c_[12 * np.sin(t), 12 * np.sin(t + 1.3)]
    ref[500:650] = (40.0, -40.0)
    ref[650:800] = (-15.0, 18.0)
    meas = np.r_[np.zeros((5, 2)), ref[:-5]]
    meas += np.random.default_rng(3).normal(0.0, 0.3, meas.shape)
    meas[500:650] = 0.0
    return ref, meas


@pytest.mark.parametrize("config", [
    {}, {"integral_form": "incremental"}, {"gain_error": "reference"},
    {"integral_form": "incremental", "gain_error": "reference"},
    {"response_time_s": None}, {"zero_sum": False},
    {"limit_stiffness": False}, {"integral_enabled": False},
    {"gain_schedule": ConstantGain(350.0)},
    {"integral_form": "incremental", "response_time_s": None, "zero_sum": False}],
    ids=lambda c: ",".join(f"{k}={v}" for k, v in c.items()) or "default")
@pytest.mark.parametrize("replaced_feedforward", [False, True], ids=["model", "replaced"])
def test_update_equals_the_numpy_reference(make, config, replaced_feedforward):
    ctrl = make(**config)
    if replaced_feedforward:
        ctrl.feedforward = _OffsetFeedForward(ctrl.feedforward)
    reference = _NumpyReference(make(**config))
    reference.ctrl.feedforward = ctrl.feedforward  # the same evaluator (and its cache)
    ref, meas = _recorded_inputs()
    # Stiffness steps and ramps, one past the calibration and one the governor must cut.
    events = {100: (12.0, 2.0), 300: (15.0, 0.0), 450: (3.0, 1.5), 700: (14.5, 0.5),
              900: (9.0, 0.0)}
    for k in range(len(ref)):
        if k in events:
            ctrl.set_stiffness(*events[k])
            reference.set_stiffness(*events[k])
        if k == 1000:
            ctrl.reset()
            reference.reset()
        dt = DT if k % 97 else 0.013  # an odd period now and then
        r, m = (ref[k], meas[k]) if k % 3 else (tuple(ref[k]), tuple(meas[k]))
        out, want = ctrl.update(r, m, dt), reference.update(r, m, dt)
        for name, value in want.items():
            if name == "saturated":
                # At a limit the back-calculated command sits within round-off of it.
                clear = np.minimum(np.abs(reference.raw), np.abs(reference.raw - 5.0)) > 1e-9
                assert np.array_equal(out.saturated[clear], value[clear]), k
            else:
                np.testing.assert_allclose(getattr(out, name), value, rtol=0.0, atol=1e-12,
                                           err_msg=f"{name} at step {k}")
        np.testing.assert_allclose(ctrl.integral_m_s, reference.integral, rtol=0, atol=1e-15)


def test_outputs_are_not_overwritten_by_the_next_step(make):
    # A harness queues a command for the next cycle (I/O delay): it must stay as it was.
    ctrl = make()
    first = ctrl.update((5.0, -3.0), (0.0, 0.0), DT)
    kept = first.pressures_bar.copy()
    ctrl.update((-5.0, 3.0), (1.0, 1.0), DT)
    np.testing.assert_array_equal(first.pressures_bar, kept)
