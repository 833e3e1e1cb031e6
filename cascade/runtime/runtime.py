"""The cascade run loop: resolver at the task rate, one FFvI per module at the control rate.

:class:`Chain` is built from a :class:`~pneutrunk.cascade.config.ChainConfig` and owns everything a
run needs (DESIGN 4.4): the Pinocchio model, the OSQP resolver, one FFvI controller per module,
and each module's adapter behind its :class:`~pneutrunk.modules.hardware.safety.SafetyLayer`. For
the ``sim`` adapter the modules are views onto one shared chain twin whose physics runs at its
own rate between control cycles.

A goal (:mod:`pneutrunk.cascade.goals`) is reached along a smooth task-space path: at every task
tick the resolver solves the path's current pose, warm-started from the current references, and
hands each module its tilt and ``P_agr`` targets; at every control tick each module reads
its sensors, runs its FFvI and writes its three pressures through its safety layer. The run
log records every control cycle; timing statistics cover the cycle's computation (resolver,
controllers, adapter reads and writes), not the twin's physics.

Example::

    from pneutrunk.cascade.runtime.runtime import Chain
    from pneutrunk.cascade.config import default_config
    from pneutrunk.cascade.goals import PositionGoal

    with Chain(default_config()) as chain:
        chain.home()
        outcome = chain.move_to(PositionGoal((0.03, 0.02, 0.6)))
        print(outcome.status, outcome.position_err_mm)
"""

from __future__ import annotations

import dataclasses
import math
import time
from collections.abc import Sequence
from dataclasses import dataclass
from pathlib import Path

import numpy as np
import pinocchio as pin

from pneutrunk.cascade.config import ChainConfig
from pneutrunk.cascade.errors import CascadeError
from pneutrunk.cascade.goals import AxisGoal, Goal, PoseGoal, PositionGoal
from pneutrunk.cascade.model import build_chain
from pneutrunk.cascade.runtime.load_compensation import (
    CompensatedFeedForward,
    LoadCompensation,
    integral_gain_scale,
    stability_stiffness_bar,
)
from pneutrunk.cascade.runtime.run_log import RunLogWriter
from pneutrunk.modules.control.ffvi import FFvIConfig, FFvIController
from pneutrunk.modules.control.gain_schedule import LinearGain
from pneutrunk.modules.hardware.adapter import ModuleAdapter
from pneutrunk.modules.hardware.safety import SafetyConfig, SafetyLayer
from pneutrunk.modules.hardware.sim import SimulatedChain

RATE_FILTER_S = 0.05
POSITION_TOLERANCE_MM = 2.0
ORIENTATION_TOLERANCE_DEG = 1.0


class ChainRuntimeError(CascadeError):
    """The run loop cannot continue (a module faulted, an adapter is unknown)."""


@dataclass(frozen=True)
class TimingStats:
    """Computation time of the control cycles (physics excluded).

    Attributes:
        cycles: Control cycles timed.
        period_ms: Control period [ms].
        median_ms: Median cycle time [ms].
        p99_ms: 99th percentile [ms].
        max_ms: Longest cycle [ms].
        overruns: Cycles whose computation took longer than the period.
        task_cycles: Cycles that included a resolver update.
    """

    cycles: int
    period_ms: float
    median_ms: float
    p99_ms: float
    max_ms: float
    overruns: int
    task_cycles: int


@dataclass(frozen=True)
class GoalOutcome:
    """What a goal led to, after settling.

    Attributes:
        goal: The goal.
        status: ``reached``, ``clamped`` or ``unreachable`` from the resolver; ``missed``
            when the resolver met it (``reached`` or ``clamped``) but the closed loop ended
            outside the tolerance (2 mm, 1 deg) or did not settle.
        resolver_status: The resolver's own status of the goal.
        position_err_mm: Tip position error to the goal, measured on the chain [mm].
        orientation_err_deg: Orientation (or pointing-axis) error [deg]; ``None`` for a
            position-only goal.
        stiffness_bar: ``P_agr`` target of each module [bar].
        measured_p_agr_bar: Sum of each module's pressure readbacks at the end [bar].
        settled: Whether every module's tilt settled within the time allowed.
        duration_s: Time from the command to the end of settling [s].
        pressure_range_bar: ``(min, max)`` of every bellows pressure during the move [bar].
        faults: Faults latched by the safety layers during the move.
    """

    goal: Goal
    status: str
    resolver_status: str
    position_err_mm: float
    orientation_err_deg: float | None
    stiffness_bar: tuple[float, ...]
    measured_p_agr_bar: tuple[float, ...]
    settled: bool
    duration_s: float
    pressure_range_bar: tuple[float, float]
    faults: tuple[str, ...]


def _min_jerk(s: float) -> float:
    s = min(max(s, 0.0), 1.0)
    return s * s * s * (10.0 - 15.0 * s + 6.0 * s * s)


def _slerp_axis(a: np.ndarray, b: np.ndarray, s: float) -> np.ndarray:
    cross = np.cross(a, b)
    n = float(np.linalg.norm(cross))
    angle = math.atan2(n, float(a @ b))
    if n < 1e-12:
        return b.copy()
    return pin.exp3(cross / n * angle * s) @ a


class Chain:
    """A running cascade: model, resolver, controllers, adapters, run log.

    Args:
        config: The chain configuration.
        seed: Seed of the twin's sensor noise.
        log_path: Write the run log there (``None``: no log).
        viewer: A :class:`~pneutrunk.cascade.viewer.ChainViewer` to update (``None``: no view).
        realtime: Pace the loop to the wall clock (for watching); otherwise as fast as
            the machine runs.
        safety: Safety configuration per module (``None``: from each module's profile).
        viewer_rate_hz: Viewer updates per second of chain time [Hz] (the viewer's own
            ``frame_rate_hz`` when it has one, so a recording plays back in real time).
        stiffness_ramp_s: Duration of a stiffness change requested by a goal [s].
        tilt_speed_deg_s: Largest module tilt rate the task-space path asks for [deg/s].
        load_compensation: Add the load feed-forward and the sway damping of
            :mod:`pneutrunk.cascade.runtime.load_compensation`.
        sway_damping_ratio: Damping ratio the sway damping aims at per module.
        adapters: One hardware adapter per module, base to tip (e.g. an OPC UA client);
            ``None`` builds the ``sim`` adapters of the config on one shared chain twin.
            With hardware adapters the loop runs on the wall clock.
    """

    def __init__(self, config: ChainConfig, *, seed: int | None = 0,
                 log_path: str | Path | None = None, viewer: object | None = None,
                 realtime: bool = False, safety: Sequence[SafetyConfig] | None = None,
                 viewer_rate_hz: float = 25.0, stiffness_ramp_s: float = 1.5,
                 tilt_speed_deg_s: float = 15.0, load_compensation: bool = True,
                 sway_damping_ratio: float = 1.5,
                 adapters: Sequence[ModuleAdapter] | None = None) -> None:
        from pneutrunk.cascade.resolver.solver import Resolver

        self.config = config
        self.built = build_chain(config)
        n = self.built.module_count
        self.module_count = n
        self.resolver = Resolver(self.built)
        self.gain_scale = integral_gain_scale(self.built.model)
        self.controllers = [_controller(ff, profile, float(s), float(f))
                            for ff, profile, s, f in zip(self.built.feedforward,
                                                         self.built.profiles,
                                                         self.built.stiffness_bar,
                                                         self.gain_scale, strict=True)]
        self.min_stiffness_bar = stability_stiffness_bar(
            self.built.model, [c.feedforward for c in self.controllers],
            np.zeros(n), self.built.p_agr_range_bar[:, 1])
        needed = stability_stiffness_bar(
            self.built.model, [c.feedforward for c in self.controllers], np.zeros(n),
            np.array([3.0 * p.pressure_max_bar for p in self.built.profiles]))
        self.warnings: tuple[str, ...] = tuple(
            f"module {k + 1} needs P_agr >= {needed[k]:.1f} bar to stand without feedback "
            f"(it carries the chain above), but its feed-forward model ends at "
            f"{self.built.p_agr_range_bar[k, 1]:.1f} bar: expect slow settling or sway"
            for k in range(n) if needed[k] > self.built.p_agr_range_bar[k, 1] + 1e-9)
        start_stiffness = np.maximum(self.built.stiffness_bar, self.min_stiffness_bar)
        for ctrl, s in zip(self.controllers, start_stiffness, strict=True):
            ctrl.set_stiffness(float(s))
        self.load_compensation = (LoadCompensation(self.built.model,
                                                   damping_ratio=sway_damping_ratio)
                                  if load_compensation else None)
        rates = config.rates
        self.control_period_s = 1.0 / rates.control_rate_hz
        self.task_every = max(1, int(round(rates.control_rate_hz / rates.task_rate_hz)))
        if adapters is None:
            unknown = {m.adapter for m in config.modules} - {"sim"}
            if unknown:
                raise ChainRuntimeError(f"unknown adapter(s) {sorted(unknown)}; available: "
                                        "sim (or pass adapters=)")
            self.sim: SimulatedChain | None = SimulatedChain(
                self.built.model, physics_dt_s=1.0 / rates.physics_rate_hz, seed=seed,
                control_period_s=self.control_period_s)
            adapters = self.sim.adapters()
        else:
            if len(adapters) != n:
                raise ChainRuntimeError(f"{len(adapters)} adapters given for {n} modules")
            self.sim = None
            realtime = True  # hardware runs on the wall clock
        safety = safety if safety is not None else [SafetyConfig.for_profile(p)
                                                    for p in self.built.profiles]
        self.modules = [SafetyLayer(a, s) for a, s in zip(adapters, safety, strict=True)]
        self.viewer = viewer
        self.realtime = realtime
        viewer_rate_hz = float(getattr(viewer, "frame_rate_hz", viewer_rate_hz))
        self.viewer_every = max(1, int(round(rates.control_rate_hz / viewer_rate_hz)))
        self.stiffness_ramp_s = float(stiffness_ramp_s)
        self.tilt_speed_deg_s = float(tilt_speed_deg_s)
        self.log = (RunLogWriter(log_path, n, {
            "config": config.name, "task_rate_hz": rates.task_rate_hz,
            "control_rate_hz": rates.control_rate_hz, "physics_rate_hz": rates.physics_rate_hz})
            if log_path is not None else None)
        self.reference_tilts_rad = np.zeros((n, 2))
        self.stiffness_target_bar = np.array(start_stiffness, dtype=float)
        self.measured_tilts_rad = np.zeros((n, 2))
        self._rate_rad_s = np.zeros((n, 2))
        self.readback_bar = np.zeros((n, 3))
        self.command_bar = np.zeros((n, 3))
        self.last_result = None
        self._motion: tuple | None = None
        self._cycle = 0
        self._cycle_times_s: list[float] = []
        self._task_cycles = 0
        self._wall_start: float | None = None
        self._pressure_seen = [np.inf, -np.inf]
        self._started = False
        self._closed = False
        self.time_s = 0.0

    # -- lifecycle ------------------------------------------------------------------------------
    def start(self) -> None:
        """Configure and activate every module (each gets its safe command first)."""
        if self._started:
            return
        for m in self.modules:
            m.configure()
            m.activate()
        self._started = True
        self._update_load_compensation()
        self._wall_start = time.perf_counter()

    def close(self, reason: str = "completed") -> None:
        """Vent or hold every module (its safe state), close the log and the viewer."""
        if self._closed:
            return
        self._closed = True
        try:
            if self._started:
                for m in self.modules:
                    m.deactivate()
        finally:
            if self.log is not None:
                self.log.close(reason)
            if self.viewer is not None:
                self.viewer.close()

    def __enter__(self) -> Chain:
        self.start()
        return self

    def __exit__(self, exc_type: type | None, exc: BaseException | None, tb: object) -> None:
        if exc_type is KeyboardInterrupt:
            self.close("interrupted")
        elif exc_type is SystemExit:
            self.close("terminated")
        elif exc_type is not None:
            self.close(f"error: {exc_type.__name__}: {exc}")
        else:
            self.close()

    # -- goals ----------------------------------------------------------------------------------
    def tip_pose(self, tilts_rad: np.ndarray | None = None) -> pin.SE3:
        """Tool pose ``T_world_tip`` (Pinocchio FK) at ``tilts_rad`` or the chain's tilts."""
        return self.built.model.tip_pose(self.true_tilts_rad() if tilts_rad is None
                                         else tilts_rad)

    def true_tilts_rad(self) -> np.ndarray:
        """The twin's tilts ``(N, 2)`` [rad] (the measured ones with hardware adapters)."""
        return self.sim.dynamics.tilts_rad.copy() if self.sim is not None else \
            self.measured_tilts_rad.copy()

    def command_pose(self, goal: Goal, motion_time_s: float | None = None):
        """Start moving to ``goal`` along a smooth task-space path.

        The goal is resolved once from the current references to get its status and the
        path duration (largest tilt change over ``tilt_speed_deg_s``, at least 0.5 s);
        the path itself is resolved at the task rate while the loop runs.

        Args:
            goal: Position, pose or axis goal of the tool frame.
            motion_time_s: Duration of the path [s] (``None``: from the tilt speed).

        Returns:
            The resolver result of the goal itself.
        """
        goal = self._with_stable_stiffness(goal)
        result = self.resolver.solve(goal, initial_tilts_rad=self.reference_tilts_rad,
                                     initial_stiffness_bar=self.stiffness_target_bar)
        tilts, _ = _targets(result)
        if motion_time_s is None:
            largest = float(np.degrees(np.max(np.abs(tilts - self.reference_tilts_rad))))
            motion_time_s = max(0.5, largest / self.tilt_speed_deg_s)
        start = self.built.model.tip_pose(self.reference_tilts_rad)
        self._motion = (goal, start, self.time_s, float(motion_time_s))
        self.last_result = result
        return result

    def _with_stable_stiffness(self, goal: Goal) -> Goal:
        """The goal with each module's ``P_agr`` request raised to its stability minimum."""
        wanted = (np.asarray(goal.stiffness_bar, dtype=float) if goal.stiffness_bar is not None
                  else np.asarray(self.built.stiffness_bar, dtype=float))
        raised = np.maximum(wanted, self.min_stiffness_bar)
        if goal.stiffness_bar is None and np.array_equal(raised, wanted):
            return goal
        return dataclasses.replace(goal, stiffness_bar=tuple(float(v) for v in raised))

    def _path_goal(self, goal: Goal, start: pin.SE3, s: float) -> Goal:
        p0, p1 = start.translation, np.asarray(goal.position_m)
        position = tuple(p0 + s * (p1 - p0))
        if isinstance(goal, PoseGoal):
            r0 = start.rotation
            rotation = r0 @ pin.exp3(s * pin.log3(r0.T @ goal.rotation))
            return dataclasses.replace(goal, position_m=position, rotation=rotation)
        if isinstance(goal, AxisGoal):
            a0 = start.rotation @ np.asarray(goal.tool_axis)
            axis = tuple(_slerp_axis(a0, np.asarray(goal.axis), s))
            return dataclasses.replace(goal, position_m=position, axis=axis)
        return dataclasses.replace(goal, position_m=position)

    def _task_update(self) -> None:
        if self._motion is None:
            return
        goal, start, t0, duration = self._motion
        s = _min_jerk((self.time_s - t0) / duration)
        target = goal if s >= 1.0 else self._path_goal(goal, start, s)
        result = self.resolver.solve(target, initial_tilts_rad=self.reference_tilts_rad,
                                     initial_stiffness_bar=self.stiffness_target_bar)
        tilts, stiffness = _targets(result)
        self.reference_tilts_rad = tilts
        for k, ctrl in enumerate(self.controllers):
            if abs(stiffness[k] - ctrl.stiffness_target_bar) > 1e-6:
                big = abs(stiffness[k] - ctrl.stiffness_target_bar) > 0.5
                ramp = self.stiffness_ramp_s if big else self.task_every * self.control_period_s
                ctrl.set_stiffness(float(stiffness[k]), ramp_s=ramp)
        self.stiffness_target_bar = stiffness
        self._update_load_compensation(refresh=s >= 1.0 or self._task_cycles % 10 == 0)
        if s >= 1.0:
            self.last_result = result
            self._motion = None
        self._task_cycles += 1

    def _update_load_compensation(self, refresh: bool = True) -> None:
        if self.load_compensation is None:
            return
        ref_deg = np.degrees(self.reference_tilts_rad)
        ff = np.array([ctrl.feedforward.base_pressures_bar(ref_deg[k],
                                                           self.stiffness_target_bar[k])
                       for k, ctrl in enumerate(self.controllers)])
        offsets = self.load_compensation.offsets_bar(self.reference_tilts_rad, ff, refresh)
        for k, ctrl in enumerate(self.controllers):
            ctrl.feedforward.offset_bar = offsets[k]

    # -- stepping -------------------------------------------------------------------------------
    def cycle(self) -> float:
        """One control cycle without the physics; returns its computation time [s].

        The resolver (on task ticks), then every module's read, FFvI update and write.
        """
        t0 = time.perf_counter()
        if self._cycle % self.task_every == 0:
            self._task_update()
        dt = self.control_period_s
        ref_deg = np.degrees(self.reference_tilts_rad)
        previous = self.measured_tilts_rad.copy()
        for k, m in enumerate(self.modules):
            reading = m.read()
            self.measured_tilts_rad[k] = reading.tilts_rad
            self.readback_bar[k] = reading.pressures_bar
        alpha = dt / (RATE_FILTER_S + dt)
        self._rate_rad_s += alpha * ((self.measured_tilts_rad - previous) / dt - self._rate_rad_s)
        damping = (self.load_compensation.damping_offsets_bar(self._rate_rad_s)
                   if self.load_compensation is not None else np.zeros((self.module_count, 3)))
        measured_deg = np.degrees(self.measured_tilts_rad)   # every module in one call
        for k, (m, ctrl) in enumerate(zip(self.modules, self.controllers, strict=True)):
            out = ctrl.update(ref_deg[k], measured_deg[k], dt)
            self.command_bar[k] = m.write(out.pressures_bar + damping[k])
        elapsed = time.perf_counter() - t0
        self._cycle_times_s.append(elapsed)
        self._cycle += 1
        return elapsed

    def step(self, cycles: int = 1) -> None:
        """Run ``cycles`` control cycles, each followed by one control period of physics.

        Raises:
            ChainRuntimeError: If the chain was not started or is closed.
        """
        if not self._started or self._closed:
            raise ChainRuntimeError("start() the chain before stepping it (and not after close)")
        for _ in range(cycles):
            self.cycle()
            if self.log is not None:
                self.log.sample(self.time_s, self.reference_tilts_rad, self.measured_tilts_rad,
                                self.command_bar, self.readback_bar,
                                [c.stiffness_bar for c in self.controllers])
            if self.sim is not None:
                self.sim.advance(self.control_period_s)
                p = self.sim.dynamics.pressure_bar
            else:
                p = self.readback_bar
            self.time_s += self.control_period_s
            self._pressure_seen = [min(self._pressure_seen[0], float(p.min())),
                                   max(self._pressure_seen[1], float(p.max()))]
            if self.viewer is not None and self._cycle % self.viewer_every == 0:
                self.viewer.update(self.true_tilts_rad(), p)
            if self.realtime and self._wall_start is not None:
                lag = self.time_s - (time.perf_counter() - self._wall_start)
                if lag > 0:
                    time.sleep(lag)

    def run(self, duration_s: float) -> None:
        """Run for ``duration_s`` of chain time [s]."""
        self.step(int(round(duration_s / self.control_period_s)))

    def settle(self, timeout_s: float = 8.0, tolerance_deg: float = 0.05,
               hold_s: float = 0.5, window_s: float = 0.2) -> bool:
        """Run until settled (or ``timeout_s`` passes); returns whether it settled.

        Settled: the path is done and every module's tilt error, averaged over ``window_s``,
        stayed below ``tolerance_deg`` for ``hold_s``.
        """
        window = max(1, int(round(window_s / self.control_period_s)))
        hold = int(round(hold_s / self.control_period_s))
        errors: list[np.ndarray] = []
        calm = 0
        for _ in range(int(round(timeout_s / self.control_period_s))):
            self.step()
            errors.append(np.degrees(self.reference_tilts_rad - self.measured_tilts_rad))
            del errors[:-window]
            if self._motion is None and len(errors) == window and \
                    np.max(np.abs(np.mean(errors, axis=0))) < tolerance_deg:
                calm += 1
                if calm >= hold:
                    return True
            else:
                calm = 0
        return False

    def home(self, timeout_s: float = 6.0) -> bool:
        """Hold the zero tilts at the configured stiffness until settled."""
        self.start()
        return self.settle(timeout_s)

    def move_to(self, goal: Goal, timeout_s: float = 15.0,
                label: str | None = None) -> GoalOutcome:
        """Command ``goal``, run until settled, and measure the result on the chain."""
        self.start()
        t0 = self.time_s
        faults_before = [m.counters.faults for m in self.modules]
        self._pressure_seen = [np.inf, -np.inf]
        result = self.command_pose(goal)
        if self.viewer is not None:
            self.viewer.set_goal(_goal_pose(goal, self.tip_pose()))
        if self.log is not None:
            self.log.event("goal_start", self.time_s, label=label, goal=_goal_dict(goal),
                           status=_status(result))
        settled = self.settle(timeout_s)
        pose = self.tip_pose()
        pos_mm = goal.position_error_m(pose) * 1e3
        ori = goal.orientation_error_rad(pose)
        ori_deg = None if ori is None else math.degrees(ori)
        resolver_status = _status(self.last_result)
        status = resolver_status
        if resolver_status in ("reached", "clamped") and not (
                settled and pos_mm <= POSITION_TOLERANCE_MM
                and (ori_deg is None or ori_deg <= ORIENTATION_TOLERANCE_DEG)):
            status = "missed"
        faults = tuple(f"{m.name}: {m.fault.code.value}: {m.fault.message}"
                       for m, before in zip(self.modules, faults_before, strict=True)
                       if m.counters.faults > before and m.fault is not None)
        outcome = GoalOutcome(
            goal=goal, status=status, resolver_status=resolver_status,
            position_err_mm=float(pos_mm), orientation_err_deg=ori_deg,
            stiffness_bar=tuple(float(s) for s in self.stiffness_target_bar),
            measured_p_agr_bar=tuple(float(s) for s in self.readback_bar.sum(axis=1)),
            settled=settled, duration_s=self.time_s - t0,
            pressure_range_bar=(float(self._pressure_seen[0]), float(self._pressure_seen[1])),
            faults=faults)
        if self.log is not None:
            self.log.event("goal_end", self.time_s, label=label, status=status,
                           position_err_mm=outcome.position_err_mm,
                           orientation_err_deg=ori_deg, stiffness_bar=list(outcome.stiffness_bar),
                           settled=settled)
        return outcome

    # -- statistics -----------------------------------------------------------------------------
    def timing(self) -> TimingStats:
        """Statistics of the control cycles' computation time so far."""
        t = np.asarray(self._cycle_times_s) * 1e3
        period_ms = self.control_period_s * 1e3
        if t.size == 0:
            return TimingStats(0, period_ms, 0.0, 0.0, 0.0, 0, 0)
        return TimingStats(int(t.size), period_ms, float(np.median(t)),
                           float(np.percentile(t, 99)), float(t.max()),
                           int(np.sum(t > period_ms)), self._task_cycles)


def _controller(ff, profile, stiffness_bar: float, gain_scale: float) -> FFvIController:
    """The module's FFvI: the paper's schedule scaled by ``gain_scale``, load-compensated FF."""
    (e1, k1), (e2, k2) = LinearGain().anchors
    schedule = LinearGain(((e1, k1 * gain_scale), (e2, k2 * gain_scale)))
    ctrl = FFvIController(ff, profile, stiffness_bar=stiffness_bar,
                          config=FFvIConfig(gain_schedule=schedule))
    ctrl.feedforward = CompensatedFeedForward(ctrl.feedforward)
    return ctrl


def _targets(result) -> tuple[np.ndarray, np.ndarray]:
    """Per-module tilt targets ``(N, 2)`` [rad] and ``P_agr`` ``(N,)`` [bar] of a result."""
    return (np.array(result.tilts_rad, dtype=float).reshape(-1, 2),
            np.array(result.stiffness_bar, dtype=float).reshape(-1))


def _status(result) -> str:
    status = getattr(result, "status", "unknown")
    return str(getattr(status, "value", status))


def _goal_pose(goal: Goal, current: pin.SE3) -> pin.SE3:
    """A pose to draw the goal with (position goals keep the current orientation)."""
    if isinstance(goal, PoseGoal):
        return pin.SE3(np.asarray(goal.rotation), np.asarray(goal.position_m))
    if isinstance(goal, AxisGoal):
        z = np.asarray(goal.axis)
        helper = np.array([1.0, 0.0, 0.0]) if abs(z[0]) < 0.9 else np.array([0.0, 1.0, 0.0])
        x = np.cross(helper, z)
        x /= np.linalg.norm(x)
        return pin.SE3(np.c_[x, np.cross(z, x), z], np.asarray(goal.position_m))
    return pin.SE3(current.rotation, np.asarray(goal.position_m))


def _goal_dict(goal: Goal) -> dict:
    out: dict = {"type": type(goal).__name__, "position_m": list(goal.position_m)}
    if isinstance(goal, PoseGoal):
        out["rpy_deg"] = np.degrees(pin.rpy.matrixToRpy(np.asarray(goal.rotation))).tolist()
    if isinstance(goal, AxisGoal):
        out["axis"] = list(goal.axis)
    if goal.stiffness_bar is not None:
        out["stiffness_bar"] = list(goal.stiffness_bar)
    return out


__all__ = ["Chain", "ChainRuntimeError", "GoalOutcome", "PositionGoal", "TimingStats"]
