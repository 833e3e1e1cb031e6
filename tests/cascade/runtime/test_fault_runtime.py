"""Faults injected into a running chain: the policy, the controllers, the end of the run, the log.

The injector wraps each module's ``sim`` adapter and corrupts what the twin answers (NaN
readbacks or tilts, a lost link, a slow answer), so the whole run loop (safety layers,
chain policy, FFvI, run log, CLI) sees the fault as it would from a PLC. The same faults
over the real protocols are A2's tests (``tests/modules/hardware/test_opcua.py``, ...).
"""

from __future__ import annotations

import math
import time

import numpy as np
import pytest

from pneutrunk.cascade.config import ChainConfig
from pneutrunk.cascade.runtime.fault_policy import ChainFaultError
from pneutrunk.cascade.runtime.run_log import read_run_log
from pneutrunk.cascade.runtime.runtime import Chain
from pneutrunk.modules.hardware.adapter import (
    AdapterState,
    CommunicationError,
    ModuleAdapter,
    ModuleReading,
)
from pneutrunk.modules.hardware.sim import SimModuleAdapter, SimulatedChain

PERIOD_S = 0.01
FAULT_AT_S = 0.6


class FaultInjector(ModuleAdapter):
    """One module of the twin whose answers go bad from ``after_s`` on (twin time).

    Attributes:
        nan_pressure_bellows: Bellows (0-based) whose readback becomes NaN.
        nan_tilt_axis: Tilt axis (0 x, 1 y) whose reading becomes NaN.
        link_lost: Reads and writes raise :class:`CommunicationError`.
        after_s: When the injected fault starts [s] (``inf``: never).
    """

    def __init__(self, inner: SimModuleAdapter) -> None:
        super().__init__(inner.name)
        self.inner = inner
        self.nan_pressure_bellows: int | None = None
        self.nan_tilt_axis: int | None = None
        self.link_lost = False
        self.after_s = math.inf
        self.errors: list[str] = []

    @property
    def active_fault(self) -> bool:
        return self.now_s() >= self.after_s - 1e-9

    def now_s(self) -> float:
        return self.inner.now_s()

    @property
    def pressure_limit_bar(self) -> float:
        return self.inner.pressure_limit_bar

    def on_error(self, reason: str) -> None:
        self.errors.append(reason)
        self.inner.on_error(reason)     # the twin's own exhaust

    def on_read(self) -> ModuleReading:
        if self.link_lost and self.active_fault:
            raise CommunicationError(self.name, "injected: link lost")
        r = self.inner.sim.read_module(self.inner.index)
        if not self.active_fault:
            return r
        tilts, pressures = r.tilts_rad.copy(), r.pressures_bar.copy()
        if self.nan_pressure_bellows is not None:
            pressures[self.nan_pressure_bellows] = np.nan
        if self.nan_tilt_axis is not None:
            tilts[self.nan_tilt_axis] = np.nan
        return ModuleReading(r.time_s, tilts, pressures)

    def on_write(self, pressures_bar: np.ndarray) -> None:
        if self.link_lost and self.active_fault:
            raise CommunicationError(self.name, "injected: link lost")
        self.inner.sim.write_module(self.inner.index, pressures_bar)


def injected_chain(n: int, policy: str = "hold_all", log_path=None, **config) -> Chain:
    chain = Chain(ChainConfig(name=f"f{n}", module_count=n, fault_policy=policy, **config),
                  log_path=log_path)
    for m in chain.modules:
        m.adapter = FaultInjector(m.adapter)
    return chain


def run_into_fault(chain: Chain, seconds: float = 2.0) -> ChainFaultError:
    with pytest.raises(ChainFaultError) as caught:
        chain.run(seconds)
    return caught.value


# -- each audit finding -------------------------------------------------------------------------
@pytest.mark.parametrize("bellows", [0, 1, 2])
def test_nan_readback_on_any_bellows_ends_the_run_within_one_cycle(bellows: int) -> None:
    chain = injected_chain(3)
    chain.modules[1].adapter.nan_pressure_bellows = bellows
    chain.modules[1].adapter.after_s = FAULT_AT_S
    with chain:
        error = run_into_fault(chain)
        assert error.fault.time_s == pytest.approx(FAULT_AT_S, abs=1e-6)  # the same cycle
        assert [(f.module, f.code) for f in error.fault.origin] == [("m2", "non_finite_reading")]
        assert all(m.faulted for m in chain.modules)
        assert np.isfinite(chain.readback_bar).all() and np.isfinite(chain.command_bar).all()


def test_nan_tilt_reading_is_a_fault_not_an_exception_of_the_controller() -> None:
    """The audit: a NaN tilt was passed to FFvI, which raised, and the whole run aborted."""
    chain = injected_chain(3)
    chain.modules[2].adapter.nan_tilt_axis = 1
    chain.modules[2].adapter.after_s = FAULT_AT_S
    with chain:
        error = run_into_fault(chain)
        assert error.fault.origin[0].module == "m3" and "tilt" in error.fault.origin[0].message
        assert np.isfinite(chain.measured_tilts_rad).all()


def _held_and_vented(policy: str, n: int, faulted: int) -> tuple[list[int], list[int]]:
    everyone = list(range(n))
    if policy == "hold_all":
        return everyone, []
    if policy == "vent_all":
        return [], everyone
    return [k for k in everyone if k != faulted], [faulted]


@pytest.mark.parametrize("n", [3, 7])
@pytest.mark.parametrize("policy", ["hold_all", "vent_all", "vent_faulted"])
def test_the_policy_reaches_every_module_within_one_cycle(policy: str, n: int,
                                                          tmp_path) -> None:
    """The audit: a fault on one module vented it while the others kept commanding."""
    faulted = n // 2
    log = tmp_path / "run.jsonl"
    chain = injected_chain(n, policy, log_path=log)
    chain.modules[faulted].adapter.nan_pressure_bellows = 0
    chain.modules[faulted].adapter.after_s = FAULT_AT_S
    with chain:
        run_into_fault(chain)
        written = chain.sim.outputs.written_bar.copy()
        adapters = [m.adapter for m in chain.modules]
        states = [a.state for a in adapters]
        chain.sim.advance(1.5)   # the twin goes on: what it was left with acts
        pressures = chain.sim.dynamics.pressure_bar.copy()
    run = read_run_log(log)
    before = run.command_bar[-2]    # the last cycle before the fault
    held, vented = _held_and_vented(policy, n, faulted)
    for k in held:
        np.testing.assert_allclose(written[k], before[k], atol=1e-4)
        np.testing.assert_allclose(run.command_bar[-1][k], before[k], atol=1e-4)
        assert states[k] is AdapterState.ACTIVE
        assert np.all(np.abs(pressures[k] - before[k]) < 0.3)
    for k in vented:
        np.testing.assert_allclose(written[k], 0.0)
        assert states[k] is AdapterState.FAULT and adapters[k].errors  # error() was called
        assert np.all(pressures[k] < 0.3)
    assert before.min() > 0.5      # the chain was pressurised: holding and venting differ


def test_a_lost_link_trips_the_watchdog_and_the_others_hold() -> None:
    chain = injected_chain(3)
    chain.modules[0].adapter.link_lost = True
    chain.modules[0].adapter.after_s = FAULT_AT_S
    with chain:
        error = run_into_fault(chain)
        timeout = chain.modules[0].config.watchdog_timeout_s
        assert error.fault.origin[0].code == "watchdog"
        last_answer_s = FAULT_AT_S - PERIOD_S
        assert last_answer_s + timeout - 1e-9 <= error.fault.time_s <= \
            last_answer_s + timeout + PERIOD_S + 1e-9
        assert chain.modules[1].fault.code.value == "chain_policy"
        assert chain.modules[2].adapter.state is AdapterState.ACTIVE   # held, not vented


def test_controllers_are_reset_on_a_fault_and_do_not_integrate() -> None:
    """The audit: the FFvI of a vented, faulted module kept integrating."""
    chain = injected_chain(3, "vent_all")
    chain.modules[1].adapter.nan_pressure_bellows = 2
    chain.modules[1].adapter.after_s = FAULT_AT_S
    with chain:
        chain.reference_tilts_rad[:] = np.radians(3.0)   # an error for the integrators
        run_into_fault(chain)
        for ctrl in chain.controllers:
            np.testing.assert_array_equal(ctrl.integral_m_s, 0.0)
        with pytest.raises(ChainFaultError):   # a faulted chain does not step on
            chain.step()
        for ctrl in chain.controllers:
            np.testing.assert_array_equal(ctrl.integral_m_s, 0.0)


@pytest.mark.parametrize("n", [3, 7])
def test_reset_after_a_long_vent_ramps_from_the_measured_state(n: int, tmp_path) -> None:
    """The audit: after 3 s vented, the reset sent 0 -> (4.19, 1.70, 3.11) bar at once."""
    log = tmp_path / "run.jsonl"
    chain = injected_chain(n, "vent_all", log_path=log)
    injector = chain.modules[1].adapter
    injector.nan_pressure_bellows = 1
    injector.after_s = FAULT_AT_S
    with chain:
        pattern = [[4.0, -3.0], [-2.0, 3.5], [3.0, 2.0]]
        chain.reference_tilts_rad[:] = np.radians([pattern[k % 3] for k in range(n)]) * 3 / n
        run_into_fault(chain)
        chain.sim.advance(3.0)            # 3 s vented
        chain.time_s += 3.0
        injector.after_s = math.inf       # the sensor is repaired
        measured = chain.sim.dynamics.pressure_bar.copy()   # ~0 bar: vented
        for ctrl in chain.controllers:   # what a vented FFvI would have integrated
            assert np.all(ctrl.integral_m_s == 0.0)
        chain.reset_faults()
        assert not any(m.faulted for m in chain.modules)
        chain.run(1.0)
    run = read_run_log(log)
    after = run.command_bar[run.time_s > FAULT_AT_S + 1.0]
    step_bar = chain.modules[0].config.slew_limit_bar_per_s * PERIOD_S
    assert np.max(np.abs(after[0] - measured)) <= step_bar + 0.05     # + readback noise
    assert np.max(np.abs(np.diff(after, axis=0))) <= step_bar + 1e-6
    assert after[-1].max() > 1.0                                      # it did ramp up


def test_reset_faults_is_refused_while_a_reading_is_not_finite() -> None:
    chain = injected_chain(2)
    chain.modules[0].adapter.nan_tilt_axis = 0
    chain.modules[0].adapter.after_s = FAULT_AT_S
    with chain:
        run_into_fault(chain)
        with pytest.raises(Exception, match="stays latched"):
            chain.reset_faults()
        assert chain.fault is not None
        with pytest.raises(ChainFaultError):
            chain.step()


# -- the end of the run and its log -------------------------------------------------------------
@pytest.mark.parametrize("n", [3, 7])
def test_the_log_after_a_fault_has_every_cycle_up_to_it(n: int, tmp_path) -> None:
    log = tmp_path / "run.jsonl"
    chain = injected_chain(n, log_path=log)
    chain.modules[n - 1].adapter.nan_tilt_axis = 0
    chain.modules[n - 1].adapter.after_s = FAULT_AT_S
    with pytest.raises(ChainFaultError) as caught, chain:
        chain.run(2.0)
    run = read_run_log(log)
    cycles = round(FAULT_AT_S / PERIOD_S) + 1     # 0, 0.01, ..., FAULT_AT_S
    np.testing.assert_allclose(run.time_s, np.arange(cycles) * PERIOD_S, atol=1e-6)
    assert run.end is not None and run.end["reason"] == f"fault: {caught.value}"
    assert run.end["reason"].count("\n") == 0
    (fault,) = run.faults
    assert fault["module"] == f"m{n}" and fault["code"] == "non_finite_reading"
    assert fault["policy"] == "hold_all" and fault["t_s"] == pytest.approx(FAULT_AT_S)
    assert run.events[-1]["type"] == "end"


# -- the overrun fault (hardware adapters: the loop on the wall clock) ----------------------------
class SlowWallClockTwin(ModuleAdapter):
    """A hardware stand-in on the wall clock whose answer takes ``delay_s`` (a slow link);
    ``slow`` is a per-read schedule of booleans (cycled) saying which reads are slow. The twin
    behind it moves one control period per read, so a fast cycle stays cheap."""

    def __init__(self, sim: SimulatedChain, index: int, slow: list[bool],
                 delay_s: float, period_s: float) -> None:
        super().__init__(f"hw{index + 1}")
        self.sim, self.index, self.period_s = sim, index, period_s
        self.slow, self.delay_s, self.reads = slow, delay_s, 0
        self.t0 = time.monotonic()

    def now_s(self) -> float:
        return time.monotonic() - self.t0

    @property
    def pressure_limit_bar(self) -> float:
        return self.sim.chain.profiles[self.index].regulator.working_max_bar

    def on_error(self, reason: str) -> None:
        self.sim.outputs.force(np.zeros(3), row=self.index)

    def on_read(self) -> ModuleReading:
        if self.slow[self.reads % len(self.slow)]:
            time.sleep(self.delay_s)
        self.reads += 1
        self.sim.advance(self.period_s)
        return self.sim.read_module(self.index)

    def on_write(self, pressures_bar: np.ndarray) -> None:
        self.sim.write_module(self.index, pressures_bar)


def hardware_chain(slow: list[bool], k: int) -> Chain:
    """One module on the wall clock at 50 Hz; a slow read takes 1.5 periods.

    (A loaded test machine has cycles of several ms: a 20 ms period keeps the fast cycles
    clearly inside it and the slow ones clearly outside.)
    """
    config = ChainConfig(name="hw", module_count=1, overrun_fault_cycles=k,
                         rates={"task_rate_hz": 25.0, "control_rate_hz": 50.0,
                                "physics_rate_hz": 1000.0})
    model = Chain(config).built.model
    sim = SimulatedChain(model, seed=5, control_period_s=0.02)
    return Chain(config, adapters=[SlowWallClockTwin(sim, 0, slow, 0.03, 0.02)])


def test_k_consecutive_overruns_latch_an_overrun_fault() -> None:
    k = 4
    chain = hardware_chain([False] * 10 + [True] * 1000, k)
    with chain:
        error = run_into_fault(chain, 3.0)
        assert error.fault.origin[0].module == "loop" and error.fault.origin[0].code == "overrun"
        assert f"{k} consecutive" in error.fault.origin[0].message
        assert chain.modules[0].fault.code.value == "overrun"
        assert chain.timing().overruns >= k


def test_overruns_fewer_than_k_in_a_row_are_only_counted() -> None:
    k = 4
    chain = hardware_chain([False] * 5 + ([True] * (k - 1) + [False] * 3) * 10, k)
    with chain:
        chain.run(1.2)
        assert chain.fault is None and chain.timing().overruns >= 5 * (k - 1)


def test_an_overrun_of_the_twin_is_not_a_fault() -> None:
    """With the ``sim`` adapter the twin waits for the loop: overruns are counted only."""
    chain = Chain(ChainConfig(name="s", module_count=1, overrun_fault_cycles=1))
    inner = chain.modules[0].adapter.on_read

    def slow_read() -> ModuleReading:
        time.sleep(0.012)
        return inner()

    chain.modules[0].adapter.on_read = slow_read
    with chain:
        chain.run(0.1)
        assert chain.fault is None and chain.timing().overruns >= 10


# -- the command line -----------------------------------------------------------------------------
def test_cascade_run_ends_on_a_fault_with_its_exit_code(monkeypatch, tmp_path, capsys) -> None:
    from pneutrunk.cascade.cli import main
    from pneutrunk.cascade.cli.cmd_run import EXIT_FAULT

    original = SimulatedChain.read_module

    def failing_tilt_sensor(self, k: int) -> ModuleReading:
        reading = original(self, k)
        if k == 1 and self.time_s >= 1.0 - 1e-9:
            return ModuleReading(reading.time_s, np.array([np.nan, 0.0]), reading.pressures_bar)
        return reading

    monkeypatch.setattr(SimulatedChain, "read_module", failing_tilt_sensor)
    log = tmp_path / "run.jsonl"
    code = main(["run", "default", "--pose", "0.02", "0.01", "0.475", "--log", str(log)])
    err = capsys.readouterr().err.strip().splitlines()
    assert code == EXIT_FAULT == 3
    assert len(err) == 1 and err[0].startswith("cascade run: fault at t=1.000 s: m2: ")
    assert "non_finite_reading" in err[0] and "hold_all" in err[0]
    run = read_run_log(log)
    assert run.end["reason"].startswith("fault: ") and len(run.faults) == 1
    assert run.time_s[-1] == pytest.approx(1.0)


def test_cascade_demo_json_reports_the_fault(monkeypatch, capsys) -> None:
    import json

    from pneutrunk.cascade.cli import main

    original = SimulatedChain.read_module

    def nan_readback(self, k: int) -> ModuleReading:
        reading = original(self, k)
        if k == 0 and self.time_s >= 0.5 - 1e-9:
            return ModuleReading(reading.time_s, reading.tilts_rad,
                                 np.array([1.0, np.nan, 1.0]))
        return reading

    monkeypatch.setattr(SimulatedChain, "read_module", nan_readback)
    code = main(["demo", "--no-viz", "--json"])
    out, err = capsys.readouterr()
    assert code == 3
    report = json.loads(out)
    assert report["status"] == "fault" and report["fault_policy"] == "hold_all"
    assert report["faults"] == [{"module": "m1", "code": "non_finite_reading",
                                 "message": report["faults"][0]["message"]}]
    assert "pressure readback" in report["faults"][0]["message"]
    assert err.strip().splitlines()[-1] == f"cascade demo: {report['reason']}"

