"""Closed loop on the twin: resolver, per-module FFvI, safety layers, shared chain physics."""

from __future__ import annotations

import time

import numpy as np
import pytest

from pneutrunk.cascade.config import ChainConfig
from pneutrunk.cascade.goals import PoseGoal, PositionGoal
from pneutrunk.cascade.runtime.run_log import read_run_log
from pneutrunk.cascade.runtime.runtime import (
    POSITION_TOLERANCE_MM,
    SETTLE_SHRINK_FRACTION,
    Chain,
    ChainRuntimeError,
    RuntimeOptions,
    load_path_planner,
)
from pneutrunk.modules.hardware.adapter import ModuleAdapter, ModuleReading
from pneutrunk.modules.hardware.sim import SimulatedChain

PATTERN = ((4.0, -3.0), (-2.0, 3.5), (3.0, 2.0))


def reachable_goal(chain: Chain) -> PoseGoal:
    """The tool pose of a tilt set well inside every module's range (scaled for long chains)."""
    n = chain.module_count
    scale = min(1.0, 3.0 / n)
    tilts = np.radians([PATTERN[k % 3] for k in range(n)]) * scale
    return PoseGoal.from_se3(chain.built.model.tip_pose(tilts))


@pytest.mark.parametrize("n", [1, 3, 6])
def test_reachable_goal_reached_within_2mm_1deg_pressures_in_range(n: int, tmp_path) -> None:
    log = tmp_path / "run.jsonl"
    with Chain(ChainConfig(name=f"c{n}", module_count=n), log_path=log) as chain:
        assert chain.home()
        outcome = chain.move_to(reachable_goal(chain), timeout_s=20.0)
    assert outcome.resolver_status in ("reached", "clamped")
    assert outcome.settled
    assert outcome.position_err_mm <= 2.0
    assert outcome.orientation_err_deg <= 1.0
    assert outcome.status == outcome.resolver_status
    low, high = outcome.pressure_range_bar
    assert 0.0 <= low and high <= 5.0  # the twin's bellows pressures, every physics step
    run = read_run_log(log)
    assert run.end["reason"] == "completed"
    assert run.command_bar.min() >= 0.0 and run.command_bar.max() <= 5.0
    assert run.tilt_deg.shape[1] == n and len(run.time_s) > 100
    assert outcome.faults == ()


def test_stiffness_goal_changes_p_agr_and_keeps_pose() -> None:
    with Chain(ChainConfig(name="c3", module_count=3)) as chain:
        chain.home()
        goal = reachable_goal(chain)
        soft = chain.move_to(goal)
        # A stiffer level inside every module's calibrated P_agr range.
        level = min(r[1] for r in chain.built.p_agr_range_bar) - 0.5
        stiff = chain.move_to(PoseGoal.from_se3(chain.built.model.tip_pose(
            chain.reference_tilts_rad), stiffness_bar=(level,) * 3))
    assert level > 9.5
    assert soft.stiffness_bar == pytest.approx((9.0, 9.0, 9.0), abs=1e-3)
    assert stiff.stiffness_bar == pytest.approx((level,) * 3, abs=1e-3)
    assert np.allclose(stiff.measured_p_agr_bar, level, atol=0.2)
    assert stiff.position_err_mm <= 2.0 and stiff.status == "reached"


def test_unreachable_goal_is_flagged_and_pressures_stay_in_range() -> None:
    with Chain(ChainConfig(name="c3", module_count=3)) as chain:
        chain.home()
        outcome = chain.move_to(PositionGoal((0.4, 0.0, 0.2)), timeout_s=8.0)
    assert outcome.status == "unreachable"
    assert outcome.position_err_mm > 100.0
    assert 0.0 <= outcome.pressure_range_bar[0] and outcome.pressure_range_bar[1] <= 5.0


def test_timing_statistics() -> None:
    with Chain(ChainConfig(name="c2", module_count=2)) as chain:
        chain.run(1.0)
        stats = chain.timing()
    assert stats.cycles == 100 and stats.period_ms == pytest.approx(10.0)
    assert 0.0 < stats.median_ms <= stats.p99_ms <= stats.max_ms
    assert stats.overruns == int(np.sum(np.asarray(chain._cycle_times_s) * 1e3 > 10.0))


def test_step_needs_start_and_close_vents() -> None:
    chain = Chain(ChainConfig(name="c1", module_count=1))
    with pytest.raises(ChainRuntimeError):
        chain.step()
    chain.start()
    chain.run(1.0)
    assert chain.sim.dynamics.setpoint_bar.sum() > 1.0
    chain.close()
    np.testing.assert_allclose(chain.sim.outputs.written_bar, 0.0)  # vented: the safe state
    with pytest.raises(ChainRuntimeError):
        chain.step()


def test_interrupt_keeps_the_log(tmp_path) -> None:
    log = tmp_path / "run.jsonl"
    with pytest.raises(KeyboardInterrupt), Chain(ChainConfig(name="c1", module_count=1),
                                                 log_path=log) as chain:
        chain.run(0.5)
        raise KeyboardInterrupt
    run = read_run_log(log)
    assert run.end["reason"] == "interrupted" and len(run.time_s) == 50


class WallClockTwin(ModuleAdapter):
    """A hardware stand-in: a twin that lives on the wall clock, not on the loop's steps."""

    def __init__(self, sim: SimulatedChain) -> None:
        super().__init__("hw1")
        self.sim = sim
        self.inner = sim.adapters()[0]
        self.t0 = time.monotonic()

    def now_s(self) -> float:
        return time.monotonic() - self.t0

    @property
    def pressure_limit_bar(self) -> float:
        return self.inner.pressure_limit_bar

    def on_configure(self) -> None:
        self.inner.configure()

    def on_activate(self) -> None:
        self.inner.activate()

    def on_error(self, reason: str) -> None:
        self.inner.error(reason)

    def on_read(self) -> ModuleReading:
        lag = self.now_s() - self.sim.time_s
        if lag > 0:
            self.sim.advance(lag)  # the physics ran while the loop waited
        return self.inner.read()

    def on_write(self, pressures_bar: np.ndarray) -> None:
        self.inner.write(pressures_bar)


def test_a_hardware_adapter_drops_in() -> None:
    config = ChainConfig(name="hw", module_count=1)
    sim = SimulatedChain(Chain(config).built.model, seed=4)
    hardware = WallClockTwin(sim)
    model = Chain(config).built.model
    goal_tilts_rad = np.radians([[3.0, -2.0]])

    def tilt_space_path(start, goal, duration_s):
        # Every sample is a pose the one module can take. (A 6-D SE3 path between two poses
        # of a 2-DOF chain leaves its reachable set, and each such sample costs the resolver
        # its full restart search, which on a slow machine outlasts the 0.1 s watchdog.)
        class Reference:
            def __init__(self) -> None:
                self.duration_s = duration_s

            def __call__(self, t_s: float) -> PoseGoal:
                s = min(max(t_s / duration_s, 0.0), 1.0)
                return PoseGoal.from_se3(model.tip_pose(s * goal_tilts_rad))

        return Reference()

    with Chain(config, adapters=[hardware],
               options=RuntimeOptions(path_planner=tilt_space_path)) as chain:
        assert chain.sim is None and chain.realtime
        t0 = time.monotonic()
        chain.run(0.6)
        elapsed = time.monotonic() - t0
        goal = PoseGoal.from_se3(model.tip_pose(goal_tilts_rad))
        outcome = chain.move_to(goal, timeout_s=6.0)
    assert elapsed >= 0.55  # paced to the wall clock
    assert outcome.faults == () and outcome.position_err_mm < 2.0


def test_adapter_count_must_match() -> None:
    with pytest.raises(ChainRuntimeError, match="2 adapters"):
        Chain(ChainConfig(name="hw", module_count=1), adapters=[object(), object()])


def test_refuses_a_chain_whose_base_module_cannot_be_made_stiff_enough() -> None:
    """A chain that cannot hold itself at home stops at load, naming the module and P_agr."""
    from pneutrunk.cascade.runtime.load_compensation import CannotStandError

    heavy = ChainConfig(name="heavy", module_count=6, payload={"mass_kg": 3.0})
    with pytest.raises(CannotStandError, match=r"module 1 .* needs P_agr >= \d+(\.\d)? bar"):
        Chain(heavy)
    assert Chain(ChainConfig(name="light", module_count=2)).warnings == ()


def test_move_to_follows_the_path_planner_it_is_given() -> None:
    """The runtime follows any task reference; the default one is planners' minimum-jerk path."""
    from pneutrunk.planners.path import MinimumJerkPath

    seen = []

    def planner(start, goal, duration_s):
        path = MinimumJerkPath(start, goal, duration_s)
        seen.append(path)
        return path

    with Chain(ChainConfig(name="c2", module_count=2),
               options=RuntimeOptions(path_planner=planner)) as chain:
        assert Chain(chain.config).path_planner is MinimumJerkPath   # the default, by name
        chain.home()
        outcome = chain.move_to(reachable_goal(chain))
        assert not chain.in_motion
    assert len(seen) == 1 and seen[0].goal.position_m == outcome.goal.position_m
    assert outcome.status in ("reached", "clamped")


def test_an_unknown_path_planner_is_reported() -> None:
    with pytest.raises(ChainRuntimeError, match="path planner"):
        load_path_planner("pneutrunk.planners.path:NoSuchPlanner")


def _scripted_tip_error(chain: Chain, error_m) -> None:  # noqa: ANN001 - error_m(t_s) -> m
    """Replace the chain's stepping by a tip that is ``error_m(t)`` off along x (no physics).

    The base module's measured tilt about y is offset so that the tool, ``L`` above its
    joint, is ``error_m`` from the reference tip: the settle sees the error scripted.
    """
    tilted = np.zeros((chain.module_count, 2))
    tilted[0, 1] = 1e-6
    model = chain.built.model
    reach_m = float(np.linalg.norm(model.tip_pose(tilted).translation
                                   - model.tip_pose(0.0 * tilted).translation)) / 1e-6

    def step(cycles: int = 1) -> None:
        for _ in range(cycles):
            chain.time_s += chain.control_period_s
            chain.measured_tilts_rad[:] = chain.reference_tilts_rad
            chain.measured_tilts_rad[0, 1] += error_m(chain.time_s) / reach_m

    chain.step = step


@pytest.mark.parametrize("creep", [True, False])
def test_a_steady_but_far_error_that_still_shrinks_is_waited_for(creep: bool) -> None:
    """A slow creep from 3x the goals' tolerance is no settled state; a parked error is."""
    with Chain(ChainConfig(name="c3", module_count=3)) as chain:
        chain.home()
        far_m = 3.0 * POSITION_TOLERANCE_MM * 1e-3
        shrink_mm = SETTLE_SHRINK_FRACTION * chain.settle_tolerance_mm
        t0 = chain.time_s
        # Creep: 6 mm, decaying over 10 s: 0.29 mm per 0.5 s hold, within the 3-module
        # chain's settling threshold (0.39 mm), so "steady" by it alone. Parked: 6 mm.
        _scripted_tip_error(chain, lambda t: far_m * (np.exp(-(t - t0) / 10.0) if creep else 1.0))
        settled = chain.settle(timeout_s=10.0)
        waited_s = chain.time_s - t0
    assert settled
    if creep:
        # Waited until a hold shrinks it by less than shrink_mm: 6 mm exp(-t/10) (1 - exp(-0.05))
        # < shrink_mm from t = 4.1 s on (the error still 4 mm: too slow a creep to wait for).
        expected_s = -10.0 * np.log(shrink_mm / (6.0 * (1.0 - np.exp(-0.05))))
        assert expected_s > 3.0
        assert expected_s <= waited_s <= expected_s + 1.2
    else:
        assert waited_s <= 1.0   # a module held short of a limit: one hold
