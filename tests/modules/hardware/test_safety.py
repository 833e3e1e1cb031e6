"""The safety layer, each protection shown by injecting its fault (DESIGN 3.8)."""

from __future__ import annotations

import numpy as np
import pytest

from pneutrunk.modules.errors import InvalidInputError
from pneutrunk.modules.hardware.adapter import (
    AdapterState,
    CommunicationError,
    ModuleAdapter,
    ModuleReading,
)
from pneutrunk.modules.hardware.safety import (
    FaultCode,
    FaultResetError,
    NonFiniteReadingError,
    SafeState,
    SafetyConfig,
    SafetyLayer,
)
from pneutrunk.modules.hardware.sim import SimFaultInjection, SimulatedChain
from pneutrunk.modules.physics.multibody import ChainModel
from pneutrunk.modules.profile.parameters import PNEUTRUNK

DT = 0.005


class ScriptedAdapter(ModuleAdapter):
    """Hardware stand-in whose clock, readings and link the test controls."""

    def __init__(self) -> None:
        super().__init__("scripted")
        self.t = 0.0
        self.tilts_rad = np.zeros(2)
        self.pressures_bar = np.zeros(3)
        self.follow = True  # readback follows the setpoint
        self.link_lost = False
        self.setpoint = np.full(3, -1.0)
        self.writes = 0

    def now_s(self) -> float:
        return self.t

    @property
    def pressure_limit_bar(self) -> float:
        return 5.0

    def on_error(self, reason: str) -> None:
        self.setpoint = np.zeros(3)

    def on_read(self) -> ModuleReading:
        if self.link_lost:
            raise CommunicationError(self.name, "timeout")
        if self.follow:
            self.pressures_bar = self.setpoint.copy()
        return ModuleReading(self.t, self.tilts_rad.copy(), self.pressures_bar.copy())

    def on_write(self, pressures_bar: np.ndarray) -> None:
        if self.link_lost:
            raise CommunicationError(self.name, "timeout")
        self.setpoint = pressures_bar.copy()
        self.writes += 1

    def tick(self, noise_deg: float = 0.1) -> None:
        """Advance time one control period; the tilt reading flickers like a real sensor."""
        self.t += DT
        self.tilts_rad = self.tilts_rad + np.radians(noise_deg) * (-1) ** round(self.t / DT)


def make(safe_state: SafeState = SafeState.VENT, **cfg: object):
    hw = ScriptedAdapter()
    hw.pressures_bar = np.array([1.0, 2.0, 3.0])
    hw.follow = False
    layer = SafetyLayer(hw, SafetyConfig(safe_state=safe_state, **cfg))
    layer.configure()
    layer.activate()
    hw.follow = True
    return hw, layer


def run(hw: ScriptedAdapter, layer: SafetyLayer, command, cycles: int,
        noise_deg: float = 0.1) -> None:
    for _ in range(cycles):
        hw.tick(noise_deg)
        layer.read()
        if command is not None:
            layer.write(np.asarray(command, dtype=float))


@pytest.mark.parametrize(("state", "expected"), [(SafeState.VENT, [0.0, 0.0, 0.0]),
                                                 (SafeState.HOLD, [1.0, 2.0, 3.0])])
def test_safe_command_before_first_valid_one(state: SafeState, expected: list) -> None:
    hw, layer = make(state)
    np.testing.assert_allclose(hw.setpoint, expected)
    assert not layer.commanding
    run(hw, layer, None, 100)  # no command yet: no watchdog, safe command stays
    assert layer.fault is None
    np.testing.assert_allclose(hw.setpoint, expected)


@pytest.mark.parametrize("bad", [[np.nan, 1.0, 1.0], [1.0, np.inf, 1.0], [1.0, 1.0, -np.inf]])
def test_non_finite_commands_rejected_previous_stays(bad: list) -> None:
    hw, layer = make()
    run(hw, layer, [1.0, 1.0, 1.0], 10)
    before = hw.setpoint.copy()
    hw.tick()
    applied = layer.write(np.array(bad))
    np.testing.assert_array_equal(applied, before)
    np.testing.assert_array_equal(hw.setpoint, before)
    assert layer.counters.rejected_nonfinite == 1


def test_persistent_nan_trips_the_watchdog() -> None:
    hw, layer = make(watchdog_timeout_s=0.05)
    run(hw, layer, [1.0, 1.0, 1.0], 20)
    run(hw, layer, [np.nan, 1.0, 1.0], 20)
    assert layer.fault is not None and layer.fault.code is FaultCode.WATCHDOG
    np.testing.assert_allclose(hw.setpoint, 0.0)  # vented


def test_clamps_to_range_and_counts_every_clamp() -> None:
    hw, layer = make(slew_limit_bar_per_s=1e6)
    run(hw, layer, [-1.0, 2.0, 9.0], 1)
    np.testing.assert_allclose(hw.setpoint, [0.0, 2.0, 5.0])
    run(hw, layer, [-0.5, -0.1, 5.01], 3)
    assert layer.counters.clamped_low == 1 + 6
    assert layer.counters.clamped_high == 1 + 3
    assert np.all((hw.setpoint >= 0.0) & (hw.setpoint <= 5.0))


def test_slew_limit() -> None:
    hw, layer = make(slew_limit_bar_per_s=20.0)  # 0.1 bar per 5 ms cycle
    run(hw, layer, [5.0, 0.0, 0.0], 1)
    np.testing.assert_allclose(hw.setpoint, [0.1, 0.0, 0.0], atol=1e-9)
    assert layer.counters.slew_limited == 1
    seen = []
    for _ in range(60):
        hw.tick()
        layer.read()
        seen.append(layer.write(np.array([5.0, 0.0, 0.0]))[0])
    assert np.max(np.diff(seen)) <= 0.1 + 1e-9
    assert seen[-1] == pytest.approx(5.0)


@pytest.mark.parametrize(("state", "expected"), [(SafeState.VENT, [0.0, 0.0, 0.0]),
                                                 (SafeState.HOLD, [2.0, 3.0, 4.0])])
def test_watchdog_on_missing_commands_applies_safe_state(state: SafeState,
                                                         expected: list) -> None:
    hw, layer = make(state, watchdog_timeout_s=0.1, slew_limit_bar_per_s=1e6)
    run(hw, layer, [2.0, 3.0, 4.0], 10)
    run(hw, layer, None, 19)  # 95 ms of silence: still fine
    assert layer.fault is None
    run(hw, layer, None, 3)
    assert layer.fault is not None and layer.fault.code is FaultCode.WATCHDOG
    np.testing.assert_allclose(hw.setpoint, expected)


def test_watchdog_on_lost_link() -> None:
    hw, layer = make(watchdog_timeout_s=0.05)
    run(hw, layer, [1.0, 1.0, 1.0], 10)
    hw.link_lost = True
    hw.tick()
    reading = layer.read()
    assert not reading.fresh and layer.fault is None  # one missed answer is tolerated
    run(hw, layer, [1.0, 1.0, 1.0], 12)
    assert layer.fault is not None and layer.fault.code is FaultCode.WATCHDOG
    assert layer.counters.communication_errors > 0


def test_sensor_out_of_band() -> None:
    hw, layer = make(tilt_band_deg=((-30.0, 25.0), (-30.0, 30.0)))
    run(hw, layer, [1.0, 1.0, 1.0], 5)
    hw.tilts_rad = np.radians([26.0, 0.0])
    run(hw, layer, [1.0, 1.0, 1.0], 1, noise_deg=0.0)
    assert layer.fault.code is FaultCode.SENSOR_OUT_OF_BAND
    assert "tilt x" in layer.fault.message


def test_sensor_jump() -> None:
    hw, layer = make()
    run(hw, layer, [1.0, 1.0, 1.0], 5)
    hw.tilts_rad = hw.tilts_rad + np.radians([0.0, 4.0])  # 4 deg in one 5 ms sample
    run(hw, layer, [1.0, 1.0, 1.0], 1, noise_deg=0.0)
    assert layer.fault.code is FaultCode.SENSOR_JUMP


def test_stuck_sensor_only_when_pressure_should_move_it() -> None:
    hw, layer = make(stuck_time_s=0.5, stuck_pressure_change_bar=0.8,
                     slew_limit_bar_per_s=1e6)
    run(hw, layer, [2.0, 2.0, 2.0], 20)  # the module settles
    run(hw, layer, [2.0, 2.0, 2.0], 200, noise_deg=0.0)  # constant reading, no drive
    run(hw, layer, [4.0, 4.0, 4.0], 200, noise_deg=0.0)  # stiffness change: no tilt drive
    assert layer.fault is None
    run(hw, layer, [4.0, 2.5, 2.5], 200, noise_deg=0.0)  # differential drive, frozen reading
    assert layer.fault.code is FaultCode.SENSOR_STUCK


def test_pressure_tracking_fault() -> None:
    hw, layer = make(tracking_tolerance_bar=0.5, tracking_time_s=0.5,
                     slew_limit_bar_per_s=1e6)
    run(hw, layer, [3.0, 3.0, 3.0], 20)
    hw.follow = False  # a regulator stops following (supply lost)
    hw.pressures_bar = np.array([3.0, 1.0, 3.0])
    run(hw, layer, [3.0, 3.0, 3.0], 90)
    assert layer.fault is None  # 0.45 s: within the allowed time
    run(hw, layer, [3.0, 3.0, 3.0], 20)
    assert layer.fault.code is FaultCode.PRESSURE_TRACKING


def test_fault_latches_until_explicit_reset() -> None:
    hw, layer = make(watchdog_timeout_s=0.05, slew_limit_bar_per_s=1e6)
    run(hw, layer, [1.0, 1.0, 1.0], 5)
    run(hw, layer, None, 20)
    assert layer.faulted
    run(hw, layer, [2.0, 2.0, 2.0], 50)  # commands after the fault are ignored
    np.testing.assert_allclose(hw.setpoint, 0.0)
    assert layer.counters.rejected_in_fault == 50
    layer.reset_fault()
    assert not layer.faulted and not layer.commanding
    run(hw, layer, [2.0, 2.0, 2.0], 5)
    np.testing.assert_allclose(hw.setpoint, 2.0)
    assert layer.counters.faults == 1


def test_limit_above_adapter_range_refused() -> None:
    with pytest.raises(InvalidInputError):
        SafetyLayer(ScriptedAdapter(), SafetyConfig(pressure_limit_bar=6.0))


@pytest.mark.parametrize(("field", "value"), [("watchdog_timeout_s", 0.0),
                                              ("slew_limit_bar_per_s", np.nan),
                                              ("tilt_band_deg", ((1.0, -1.0), (-1.0, 1.0)))])
def test_config_validation(field: str, value: object) -> None:
    with pytest.raises(InvalidInputError):
        SafetyConfig(**{field: value})


# -- against the twin ------------------------------------------------------------------------
@pytest.fixture
def twin():
    sim = SimulatedChain(ChainModel([PNEUTRUNK]), seed=3)
    layer = SafetyLayer(sim.adapters()[0], SafetyConfig.for_profile(PNEUTRUNK))
    layer.configure()
    layer.activate()
    return sim, layer


def _drive(sim: SimulatedChain, layer: SafetyLayer, command, seconds: float) -> None:
    for _ in range(round(seconds / DT)):
        layer.read()
        layer.write(np.asarray(command, dtype=float))
        sim.advance(DT)


def test_twin_healthy_run_has_no_fault(twin) -> None:
    sim, layer = twin
    _drive(sim, layer, [4.0, 1.0, 1.0], 1.5)
    _drive(sim, layer, [1.0, 3.0, 1.0], 1.5)
    assert layer.fault is None


@pytest.mark.parametrize(("injection", "code"), [
    (SimFaultInjection(freeze_tilts=True), FaultCode.SENSOR_STUCK),
    (SimFaultInjection(tilt_bias_deg=(0.0, 6.0)), FaultCode.SENSOR_JUMP),
    (SimFaultInjection(link_lost=True), FaultCode.WATCHDOG),
    (SimFaultInjection(supply_limit_bar=1.5), FaultCode.PRESSURE_TRACKING),
])
def test_twin_injected_faults_detected_and_vented(twin, injection, code) -> None:
    sim, layer = twin
    _drive(sim, layer, [1.0, 3.0, 1.0], 1.0)
    sim.inject(0, injection)
    _drive(sim, layer, [4.0, 1.0, 1.0], 2.5)
    assert layer.fault is not None and layer.fault.code is code
    if not injection.link_lost:
        sim.advance(3.0)
        assert np.all(sim.dynamics.pressure_bar[0] < 0.3)  # vented


# -- the audit of issue 14: each finding injected, each fix shown -----------------------------
def _nan_at(values: list, index: int) -> np.ndarray:
    out = np.asarray(values, dtype=float).copy()
    out[index] = np.nan
    return out


@pytest.mark.parametrize("state", [SafeState.VENT, SafeState.HOLD])
@pytest.mark.parametrize("bellows", [0, 1, 2])
def test_non_finite_pressure_readback_trips_at_once_and_reads_stay_finite(
        state: SafeState, bellows: int) -> None:
    """A NaN readback on any bellows latches its own fault in the cycle it arrives.

    (Python's ``max`` skips a NaN that is not its first argument: bellows 2 and 3 were
    never seen, bellows 1 only after the tracking time, and HOLD then applied the NaN.)
    """
    hw, layer = make(state, slew_limit_bar_per_s=1e6)
    run(hw, layer, [2.0, 3.0, 4.0], 10)
    last = layer.read()
    hw.follow = False
    hw.pressures_bar = _nan_at([2.0, 3.0, 4.0], bellows)
    hw.tick()
    reading = layer.read()  # must not raise
    assert layer.fault is not None and layer.fault.code is FaultCode.NON_FINITE_READING
    assert "pressure" in layer.fault.message
    assert not reading.fresh
    assert np.isfinite(reading.pressures_bar).all() and np.isfinite(reading.tilts_rad).all()
    np.testing.assert_array_equal(reading.pressures_bar, last.pressures_bar)
    run(hw, layer, [2.0, 3.0, 4.0], 20)  # reads and commands go on, nothing escapes
    expected = [0.0, 0.0, 0.0] if state is SafeState.VENT else [2.0, 3.0, 4.0]
    np.testing.assert_allclose(hw.setpoint, expected)
    assert layer.counters.non_finite_readings >= 1


@pytest.mark.parametrize("axis", [0, 1])
@pytest.mark.parametrize("bad", [np.nan, np.inf])
def test_non_finite_tilt_reading_is_a_fault_and_the_last_finite_one_is_returned(
        axis: int, bad: float) -> None:
    hw, layer = make(SafeState.HOLD)
    run(hw, layer, [1.0, 1.0, 1.0], 10)
    last = layer.read()
    hw.tilts_rad = hw.tilts_rad.copy()
    hw.tilts_rad[axis] = bad
    reading = layer.read()
    assert layer.fault.code is FaultCode.NON_FINITE_READING and "tilt" in layer.fault.message
    assert not reading.fresh
    np.testing.assert_array_equal(reading.tilts_rad, last.tilts_rad)


def test_hold_keeps_the_last_applied_command_not_the_readback() -> None:
    hw, layer = make(SafeState.HOLD, slew_limit_bar_per_s=1e6)
    run(hw, layer, [2.0, 3.0, 4.0], 10)
    hw.follow = False  # the regulators lag: the readback is not the command
    hw.pressures_bar = np.array([1.5, 3.2, 3.4])
    hw.tilts_rad = hw.tilts_rad + np.radians([0.0, 5.0])  # a jump trips the layer
    run(hw, layer, [2.0, 3.0, 4.0], 1, noise_deg=0.0)
    assert layer.fault.code is FaultCode.SENSOR_JUMP
    np.testing.assert_allclose(hw.setpoint, [2.0, 3.0, 4.0])
    writes = hw.writes
    run(hw, layer, None, 30)  # HOLD keeps sending the held command (the PLC's watchdog)
    np.testing.assert_allclose(hw.setpoint, [2.0, 3.0, 4.0])
    assert hw.writes >= writes + 30


def test_reset_after_a_long_vent_ramps_from_the_measured_state() -> None:
    """The audit: 3 s vented, then ``reset_fault()`` sent 0 -> (4.19, 1.70, 3.11) bar at once."""
    hw, layer = make(SafeState.VENT, watchdog_timeout_s=0.05, slew_limit_bar_per_s=40.0,
                     control_period_s=DT)
    command = [4.19, 1.70, 3.11]
    run(hw, layer, command, 200)
    np.testing.assert_allclose(hw.setpoint, command)
    run(hw, layer, None, 20)  # the commands stop: watchdog, vented
    assert layer.fault.code is FaultCode.WATCHDOG
    run(hw, layer, None, round(3.0 / DT))  # 3 s vented
    np.testing.assert_allclose(hw.setpoint, 0.0)
    layer.reset_fault()
    step = 40.0 * DT
    seen = [np.zeros(3)]
    for _ in range(100):
        hw.tick()
        layer.read()
        seen.append(layer.write(np.array(command)))
    assert np.max(np.abs(np.diff(np.array(seen), axis=0))) <= step + 1e-9
    np.testing.assert_allclose(seen[-1], command)


def test_slew_step_is_at_most_one_control_period_after_lost_writes() -> None:
    hw, layer = make(watchdog_timeout_s=1.0, slew_limit_bar_per_s=40.0, control_period_s=DT)
    run(hw, layer, [1.0, 1.0, 1.0], 100)
    hw.link_lost = True
    run(hw, layer, [1.0, 1.0, 1.0], 40)  # 0.2 s of failed writes (within the watchdog)
    hw.link_lost = False
    hw.tick()
    layer.read()
    applied = layer.write(np.array([4.0, 1.0, 1.0]))
    assert layer.fault is None
    assert applied[0] == pytest.approx(1.0 + 40.0 * DT)


def test_first_command_ramps_from_the_measured_pressures() -> None:
    """A module found pressurised at activation (HOLD) is not driven from 0 bar."""
    hw, layer = make(SafeState.VENT, slew_limit_bar_per_s=40.0, control_period_s=DT)
    hw.follow = False
    hw.pressures_bar = np.array([3.0, 3.0, 3.0])  # still venting: the readback is high
    hw.tick()
    layer.read()
    applied = layer.write(np.array([3.0, 3.0, 3.0]))
    np.testing.assert_allclose(applied, 3.0)


@pytest.mark.parametrize("state", [SafeState.VENT, SafeState.HOLD])
def test_a_fault_calls_the_adapters_error_when_it_vents(state: SafeState) -> None:
    """``ModuleAdapter.error()`` had no caller: a venting fault hands the module to the hardware."""
    hw, layer = make(state, watchdog_timeout_s=0.05)
    run(hw, layer, [1.0, 1.0, 1.0], 10)
    run(hw, layer, None, 20)
    assert layer.fault.code is FaultCode.WATCHDOG
    if state is SafeState.VENT:
        assert hw.state is AdapterState.FAULT and "watchdog" in hw.fault_reason
        reading = layer.read()  # the adapter refuses reads in FAULT: the layer's last one
        assert not reading.fresh
    else:
        assert hw.state is AdapterState.ACTIVE  # HOLD keeps commanding the held pressures
    layer.reset_fault()
    assert hw.state is AdapterState.ACTIVE and layer.fault is None
    run(hw, layer, [1.0, 1.0, 1.0], 5)
    assert layer.commanding


def test_a_safe_command_that_cannot_be_sent_hands_over_to_the_hardware() -> None:
    hw, layer = make(SafeState.HOLD, watchdog_timeout_s=0.05)
    run(hw, layer, [1.0, 1.0, 1.0], 10)
    hw.link_lost = True
    run(hw, layer, [1.0, 1.0, 1.0], 15)
    assert layer.fault.code is FaultCode.WATCHDOG
    assert hw.state is AdapterState.FAULT   # the hold could not be written
    assert not layer.read().fresh


def test_fault_state_overrides_the_safe_state_for_faults_only() -> None:
    hw, layer = make(SafeState.VENT, fault_state=SafeState.HOLD, watchdog_timeout_s=0.05,
                     slew_limit_bar_per_s=1e6)
    run(hw, layer, [2.0, 2.0, 2.0], 10)
    run(hw, layer, None, 20)
    assert layer.fault is not None
    np.testing.assert_allclose(hw.setpoint, 2.0)   # held
    layer.deactivate()
    np.testing.assert_allclose(hw.setpoint, 2.0)   # a faulted layer keeps its fault's state


def test_orderly_deactivation_applies_the_safe_state() -> None:
    hw, layer = make(SafeState.VENT, fault_state=SafeState.HOLD, slew_limit_bar_per_s=1e6)
    run(hw, layer, [2.0, 2.0, 2.0], 10)
    layer.deactivate()
    np.testing.assert_allclose(hw.setpoint, 0.0)
    assert hw.state is AdapterState.INACTIVE


@pytest.mark.parametrize("state", [SafeState.VENT, SafeState.HOLD])
def test_latch_fault_from_outside_applies_the_given_state(state: SafeState) -> None:
    """The chain's policy and the loop's overrun latch faults the layer cannot see itself."""
    hw, layer = make(SafeState.VENT, slew_limit_bar_per_s=1e6)
    run(hw, layer, [2.0, 3.0, 4.0], 10)
    layer.latch_fault(FaultCode.CHAIN_POLICY, "m2 faulted", state)
    assert layer.fault.code is FaultCode.CHAIN_POLICY and layer.fault.message == "m2 faulted"
    expected = 0.0 if state is SafeState.VENT else [2.0, 3.0, 4.0]
    np.testing.assert_allclose(hw.setpoint, expected)
    run(hw, layer, [1.0, 1.0, 1.0], 5)
    np.testing.assert_allclose(hw.setpoint, expected)


def test_reset_refused_while_the_reading_is_not_finite() -> None:
    hw, layer = make(SafeState.HOLD)
    run(hw, layer, [1.0, 1.0, 1.0], 10)
    hw.follow = False
    hw.pressures_bar = np.array([1.0, np.nan, 1.0])
    run(hw, layer, [1.0, 1.0, 1.0], 2)
    assert layer.faulted
    with pytest.raises(FaultResetError, match="non-finite"):
        layer.reset_fault()
    assert layer.faulted
    hw.pressures_bar = np.array([1.0, 1.0, 1.0])
    layer.reset_fault()
    assert not layer.faulted


def test_activation_refused_on_a_non_finite_reading() -> None:
    hw = ScriptedAdapter()
    hw.follow = False
    hw.pressures_bar = np.array([np.nan, 0.0, 0.0])
    layer = SafetyLayer(hw, SafetyConfig())
    layer.configure()
    with pytest.raises(NonFiniteReadingError, match="pressure"):
        layer.activate()
    assert hw.state is AdapterState.FAULT


@pytest.mark.parametrize("injection", [
    SimFaultInjection(link_lost=True), SimFaultInjection(tilt_bias_deg=(0.0, 6.0))])
def test_twin_vents_at_once_through_its_error_hook(twin, injection) -> None:
    sim, layer = twin
    _drive(sim, layer, [1.0, 3.0, 1.0], 1.0)
    sim.inject(0, injection)
    _drive(sim, layer, [1.0, 3.0, 1.0], 0.5)
    assert layer.adapter.state is AdapterState.FAULT
    np.testing.assert_allclose(sim.outputs.applied_bar[0], 0.0)  # the exhaust acts at once


def test_hold_never_applies_a_non_finite_readback() -> None:
    """The audit: in HOLD, a NaN readback on bellows 1 tripped the tracking fault after 1 s
    and the layer then sent that readback as the held command (``InvalidInputError``
    escaped ``read()``)."""
    hw, layer = make(SafeState.HOLD, slew_limit_bar_per_s=1e6, tracking_time_s=1.0)
    run(hw, layer, [2.0, 3.0, 4.0], 10)
    hw.follow = False
    hw.pressures_bar = np.array([np.nan, 3.0, 4.0])
    run(hw, layer, [2.0, 3.0, 4.0], round(1.5 / DT))  # longer than the tracking time
    assert layer.faulted
    np.testing.assert_allclose(hw.setpoint, [2.0, 3.0, 4.0])
