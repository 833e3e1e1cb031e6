"""The chain's fault policy on bare safety layers (cascade/runtime/fault_policy.py)."""

from __future__ import annotations

import numpy as np
import pytest

from pneutrunk.cascade.runtime.fault_policy import (
    POLICIES,
    ChainFaultError,
    OverrunMonitor,
    apply_fault_policy,
    latch_overrun,
)
from pneutrunk.modules.hardware.adapter import AdapterState, ModuleAdapter, ModuleReading
from pneutrunk.modules.hardware.safety import FaultCode, SafeState, SafetyConfig, SafetyLayer

COMMANDS = ([1.0, 2.0, 3.0], [2.0, 2.5, 3.5], [3.0, 1.0, 1.5])


class Regulators(ModuleAdapter):
    """Three regulators that follow their setpoints; the test sets the clock."""

    def __init__(self, name: str) -> None:
        super().__init__(name)
        self.t = 0.0
        self.setpoint = np.zeros(3)

    def now_s(self) -> float:
        return self.t

    @property
    def pressure_limit_bar(self) -> float:
        return 5.0

    def on_error(self, reason: str) -> None:
        self.setpoint = np.zeros(3)

    def on_read(self) -> ModuleReading:
        return ModuleReading(self.t, np.zeros(2), self.setpoint.copy())

    def on_write(self, pressures_bar: np.ndarray) -> None:
        self.setpoint = pressures_bar.copy()


def commanded_layers(policy: str) -> list[SafetyLayer]:
    """Three layers each holding one of COMMANDS, with the policy's own-fault state."""
    layers = []
    for k, command in enumerate(COMMANDS):
        layer = SafetyLayer(Regulators(f"m{k + 1}"), SafetyConfig(
            slew_limit_bar_per_s=1e6, fault_state=POLICIES[policy].faulted))
        layer.configure()
        layer.activate()
        layer.adapter.t = 0.01
        layer.read()
        layer.write(np.array(command))
        layers.append(layer)
    return layers


def test_no_fault_no_policy() -> None:
    layers = commanded_layers("hold_all")
    assert apply_fault_policy(layers, "hold_all", 0.01) is None
    assert not any(m.faulted for m in layers)


@pytest.mark.parametrize(("policy", "expected"), [
    ("hold_all", COMMANDS),
    ("vent_all", ([0.0] * 3,) * 3),
    ("vent_faulted", (COMMANDS[0], [0.0] * 3, COMMANDS[2])),
])
def test_every_module_takes_the_policys_state(policy: str, expected: tuple) -> None:
    layers = commanded_layers(policy)
    layers[1].latch_fault(FaultCode.SENSOR_JUMP, "tilt jumped 5 deg")
    fault = apply_fault_policy(layers, policy, 1.23)
    assert fault is not None and fault.policy == policy and fault.time_s == 1.23
    assert [(f.module, f.code) for f in fault.origin] == [("m2", "sensor_jump")]
    for layer, setpoint in zip(layers, expected, strict=True):
        assert layer.faulted
        np.testing.assert_allclose(layer.adapter.setpoint, setpoint)
    assert [m.fault.code for m in layers] == [FaultCode.CHAIN_POLICY, FaultCode.SENSOR_JUMP,
                                              FaultCode.CHAIN_POLICY]
    vented = [m.adapter.state is AdapterState.FAULT for m in layers]
    assert vented == [np.allclose(e, 0.0) for e in expected]


def test_the_policy_overrides_a_faulted_layers_own_state() -> None:
    """A layer configured to vent on its own fault is held when the chain's policy holds."""
    layers = commanded_layers("hold_all")
    held = SafetyLayer(Regulators("m4"), SafetyConfig(slew_limit_bar_per_s=1e6,
                                                      fault_state=SafeState.HOLD))
    held.configure()
    held.activate()
    held.adapter.t = 0.01
    held.write(np.array([2.0, 2.0, 2.0]))
    apply_fault_policy([*layers, held], "vent_all", 0.5)   # none faulted: nothing happens
    held.latch_fault(FaultCode.WATCHDOG, "silent")
    np.testing.assert_allclose(held.adapter.setpoint, 2.0)
    apply_fault_policy([*layers, held], "vent_all", 0.5)
    np.testing.assert_allclose(held.adapter.setpoint, 0.0)


def test_the_reason_is_one_line_with_what_when_and_the_policy() -> None:
    layers = commanded_layers("vent_faulted")
    layers[0].latch_fault(FaultCode.NON_FINITE_READING, "non-finite tilt reading [nan, 0.0] deg")
    error = ChainFaultError(apply_fault_policy(layers, "vent_faulted", 2.5))
    line = str(error)
    assert "\n" not in line
    assert line.startswith("fault at t=2.500 s: m1: non_finite_reading: non-finite tilt")
    assert line.endswith("fault policy vent_faulted: the faulted module vents, the others hold "
                         "their last applied command")


@pytest.mark.parametrize("policy", sorted(POLICIES))
def test_an_overrun_is_every_modules_fault(policy: str) -> None:
    layers = commanded_layers(policy)
    fault = latch_overrun(layers, policy, 3.0, "10 consecutive overruns")
    assert [(f.module, f.code) for f in fault.origin] == [("loop", "overrun")]
    assert all(m.fault.code is FaultCode.OVERRUN for m in layers)
    vent = POLICIES[policy].faulted is SafeState.VENT
    for layer, command in zip(layers, COMMANDS, strict=True):
        np.testing.assert_allclose(layer.adapter.setpoint, 0.0 if vent else command)


def test_overrun_monitor_counts_consecutive_overruns_only() -> None:
    monitor = OverrunMonitor(3, 0.01)
    assert [monitor.observe(t) for t in (0.011, 0.02, 0.005, 0.012, 0.013)] == [None] * 5
    message = monitor.observe(0.0105)
    assert message == ("3 consecutive control cycles overran the 10.0 ms period "
                       "(longest 13.0 ms)")
    monitor.reset()
    assert monitor.consecutive == 0 and monitor.observe(0.02) is None
    with pytest.raises(ValueError):
        OverrunMonitor(0, 0.01)
