"""The cascade run loop: resolver at the task rate, one FFvI per module at the control rate.

:class:`Chain` is built from a :class:`~pneutrunk.cascade.config.ChainConfig` and owns everything a
run needs (DESIGN 4.4): the Pinocchio model, the OSQP resolver, one FFvI controller per module,
and each module's adapter behind its :class:`~pneutrunk.modules.hardware.safety.SafetyLayer`. For
the ``sim`` adapter the modules are views onto one shared chain twin whose physics runs at its
own rate between control cycles.

I/O timing: the one model of every run loop (:mod:`~pneutrunk.modules.hardware.output_latch`):
the pressures a module writes in control cycle ``k`` reach its regulators at the start of cycle
``k + 1``, as the PLC's 10 ms task writes its outputs at the end of the cycle in which it read
the inputs. The ``sim`` adapter implements it; a hardware adapter gets it from the PLC.

A goal (:mod:`pneutrunk.cascade.goals`) is reached along a *task reference*, a callable
``reference(t_s) -> Goal`` with a ``duration_s`` (:class:`TaskReference`), that a *path planner*
(:class:`PathPlanner`) builds from the start pose, the goal and a duration. At every task tick
the resolver solves the reference's current goal, warm-started from the current references,
and hands each module its tilt and ``P_agr`` targets; at every control tick each module reads
its sensors, runs its FFvI and writes its three pressures through its safety layer. The run
log records every control cycle; timing statistics cover the cycle's computation (resolver,
controllers, adapter reads and writes), not the twin's physics.

Path planners live one level up, in ``pneutrunk.planners``, which may import this package but
not the reverse. So the default planner, the minimum-jerk SE3 path
(``pneutrunk.planners.path.MinimumJerkPath``), is named here, not imported: it is loaded by
name on first use, like an entry point (:data:`DEFAULT_PATH_PLANNER`,
:func:`load_path_planner`), and any other planner can be passed in
(``RuntimeOptions(path_planner=...)``).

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

import concurrent.futures
import dataclasses
import gc
import importlib.metadata
import math
import time
from collections.abc import Sequence
from dataclasses import dataclass, field
from pathlib import Path
from typing import Protocol

import numpy as np
import pinocchio as pin

from pneutrunk.cascade.config import ChainConfig
from pneutrunk.cascade.errors import CascadeError
from pneutrunk.cascade.goals import AxisGoal, Goal, PoseGoal, PositionGoal
from pneutrunk.cascade.model import build_chain
from pneutrunk.cascade.runtime.adapters import (
    HardwareAdapters,
    build_hardware_adapters,
    uses_twin,
)
from pneutrunk.cascade.runtime.fault_policy import (
    ChainFault,
    ChainFaultError,
    OverrunMonitor,
    apply_fault_policy,
    latch_overrun,
    policy_states,
)
from pneutrunk.cascade.runtime.load_compensation import (
    CompensatedFeedForward,
    LoadCompensation,
    NominalModules,
    check_can_stand,
    integral_gain_scale,
    stability_stiffness_bar,
)
from pneutrunk.cascade.runtime.reference_lead import (
    ReferenceLead,
    module_lags_s,
    reference_lead,
)
from pneutrunk.cascade.runtime.run_log import RunLogWriter
from pneutrunk.cascade.runtime.sway_rate import SwayRateFilter
from pneutrunk.cascade.runtime.task_resolver import TaskRequest, TaskResolver
from pneutrunk.modules.control.ffvi import FFvIConfig, FFvIController
from pneutrunk.modules.control.gain_schedule import LinearGain
from pneutrunk.modules.hardware.adapter import ModuleAdapter
from pneutrunk.modules.hardware.safety import SafetyConfig, SafetyLayer
from pneutrunk.modules.hardware.sim import SimulatedChain
from pneutrunk.modules.physics.multibody import ChainModel, Payload
from pneutrunk.modules.twin.plant import plant_profiles

#: Time constant of the tilt-rate estimate the sway damping uses [s]. The rate feedback acts
#: one cycle late (the I/O delay) and through the regulators' lag: 0.05 s added enough phase
#: to leave the 1-2 Hz sway of 5-7 module chains undamped; 0.03 s damps it (tuned on random
#: reachable goals, seed 11, not on the demo's).
RATE_FILTER_S = 0.03
POSITION_TOLERANCE_MM = 2.0
ORIENTATION_TOLERANCE_DEG = 1.0
#: Settling threshold as a tilt [deg]: the tip error may be this angle seen from the base
#: (0.39 mm for the 3-module chain, 0.8 mm for 6: a 6-module tip wanders ~1 mm at rest).
SETTLE_TILT_DEG = 0.05
#: A steady tip error beyond the goals' tolerance (:data:`POSITION_TOLERANCE_MM`) counts as
#: settled only if it shrank by less than this fraction of the settling threshold over the
#: hold [1]; while it still shrinks, the settle waits on (up to its timeout): a slow creep
#: towards the goal is not "steady". Half the threshold: the measured tip of a 6-7 module
#: chain wanders by about that much between two holds at rest (sensor noise), so a smaller
#: fraction would read noise as a creep.
SETTLE_SHRINK_FRACTION = 0.5
#: The planner :meth:`Chain.move_to` uses unless told otherwise, as an entry-point value
#: ``module:attribute`` (loaded by name: ``cascade`` must not import ``planners``).
DEFAULT_PATH_PLANNER = "pneutrunk.planners.path:MinimumJerkPath"
#: Peak of ``d2s/dtau2`` of the minimum-jerk profile (``pneutrunk.planners.path``), 10/sqrt(3).
MINIMUM_JERK_PEAK_ACCELERATION = 10.0 / math.sqrt(3.0)
#: A followed reference must start this close to the chain's reference tip position [mm].
FOLLOW_START_TOLERANCE_MM = 1.0
#: Goals commanded at most this many task periods apart form a stream (:meth:`Chain.command_pose`).
STREAM_GAP_TASK_PERIODS = 1.5
#: A stream is steady while its velocity changes by at most this fraction between goals [1];
#: a jump, a start from rest or a stop is not extrapolated.
STREAM_STEADY_CHANGE = 0.5


class ChainRuntimeError(CascadeError):
    """The run loop cannot continue (a module faulted, an adapter is unknown)."""


class TaskReference(Protocol):
    """What the run loop follows: a goal for every time of a motion.

    Attributes:
        duration_s: When the motion ends [s]; from then on the reference's goal holds.
    """

    duration_s: float

    def __call__(self, t_s: float) -> Goal:
        """The goal to resolve at ``t_s`` [s] after the motion started."""
        ...


class PathPlanner(Protocol):
    """Builds the task reference from the start pose to a goal in a given time."""

    def __call__(self, start: pin.SE3, goal: Goal, duration_s: float) -> TaskReference:
        """The reference from tool pose ``start`` to ``goal`` in ``duration_s`` [s]."""
        ...


def load_path_planner(spec: str) -> PathPlanner:
    """The planner named by an entry-point value ``package.module:attribute``.

    Raises:
        ChainRuntimeError: If it cannot be loaded.
    """
    entry = importlib.metadata.EntryPoint(name="path_planner", value=spec,
                                          group="pneutrunk.path_planners")
    try:
        return entry.load()
    except (ImportError, AttributeError) as exc:
        raise ChainRuntimeError(f"cannot load the path planner '{spec}': {exc}") from exc


@dataclass(frozen=True)
class RuntimeOptions:
    """How the run loop moves, compensates and draws (the defaults suit the twin).

    Attributes:
        path_planner: Builds the task reference of each goal: a :class:`PathPlanner`, or its
            entry-point value ``module:attribute`` (default :data:`DEFAULT_PATH_PLANNER`).
        tilt_speed_deg_s: Largest module tilt rate the task-space path asks for [deg/s].
        tilt_acceleration_deg_s2: Largest tilt acceleration of a commanded move [deg/s^2]:
            sets the shortest minimum-jerk move to a goal (peak acceleration
            ``10 / sqrt(3) * change / duration^2``). The default is the bellows' own limit: a
            full 20 deg swing in the 0.4 s rise time of a 0 -> 5 bar step (DESIGN 3.2).
        reference_lead_s: Resolve a motion's reference this much ahead of the chain time
            [s], on top of the one task period every tick looks ahead (the targets of a tick
            hold until the next one), and extrapolate a stream of goals as far. ``None``
            (default): the lag the modules' controllers and nominal profiles declare
            (:mod:`pneutrunk.cascade.runtime.reference_lead`); 0: none.
        stiffness_ramp_s: Duration of a stiffness change requested by a goal [s].
        load_compensation: Add the load feed-forward and the sway damping of
            :mod:`pneutrunk.cascade.runtime.load_compensation`.
        sway_damping_ratio: Damping ratio the sway damping aims at per module.
        plant_seed: Run the ``sim`` twin on a plant drawn with this seed from the profiles
            (:func:`pneutrunk.modules.twin.plant.plant_profiles`, each parameter within its
            documented spread); the controller side keeps the nominal profiles and the
            calibrated models (DESIGN 3.3a). ``None``: the twin is the nominal profiles.
        viewer_rate_hz: Viewer updates per second of chain time [Hz] (the viewer's own
            ``frame_rate_hz`` when it has one, so a recording plays back in real time).
        resolver_budget_fraction: Time budget of each resolver solve of the task loop, as
            a fraction of the task period (0.25: 5 ms at 50 Hz). The resolver runs in its
            own thread (:mod:`pneutrunk.cascade.runtime.task_resolver`); on the wall clock
            the loop waits for a result at most this long and holds the last targets
            otherwise.
    """

    path_planner: PathPlanner | str = field(default=DEFAULT_PATH_PLANNER)
    tilt_speed_deg_s: float = 15.0
    tilt_acceleration_deg_s2: float = 720.0
    reference_lead_s: float | None = None
    stiffness_ramp_s: float = 1.5
    load_compensation: bool = True
    sway_damping_ratio: float = 1.5
    plant_seed: int | None = None
    viewer_rate_hz: float = 25.0
    resolver_budget_fraction: float = 0.25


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
        resolver_late: Task ticks at which the previous solve had not finished (the
            modules ran on held targets).
        resolver_timed_out: Solves cut short by their time budget.
    """

    cycles: int
    period_ms: float
    median_ms: float
    p99_ms: float
    max_ms: float
    overruns: int
    task_cycles: int
    resolver_late: int = 0
    resolver_timed_out: int = 0


@dataclass(frozen=True)
class GoalOutcome:
    """What a goal led to, after settling.

    Attributes:
        goal: The goal.
        status: ``reached``, ``clamped`` or ``unreachable`` from the resolver; ``missed``
            when the resolver met it (``reached`` or ``clamped``) but the closed loop ended
            outside the tolerance (2 mm, 1 deg) over the settle window, or a module
            faulted during the move.
        resolver_status: The resolver's own status of the goal.
        position_err_mm: Tip position error to the goal, measured on the chain [mm].
        orientation_err_deg: Orientation (or pointing-axis) error [deg]; ``None`` for a
            position-only goal.
        stiffness_bar: ``P_agr`` target of each module [bar].
        measured_p_agr_bar: Sum of each module's pressure readbacks at the end [bar].
        commanded_pressures_bar: Per module, the three bellows pressures last commanded
            (after the safety layer's clamps) [bar], bellows 1, 2, 3.
        measured_pressures_bar: Per module, the three bellows pressure readbacks at the
            end [bar].
        settled: Whether the tip settled (:meth:`Chain.settle`) within the time allowed.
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
    commanded_pressures_bar: tuple[tuple[float, float, float], ...]
    measured_pressures_bar: tuple[tuple[float, float, float], ...]
    settled: bool
    duration_s: float
    pressure_range_bar: tuple[float, float]
    faults: tuple[str, ...]


@dataclass(frozen=True)
class FollowOutcome:
    """How the chain followed a timed reference (:meth:`Chain.follow`).

    Attributes:
        status: ``followed``, or ``missed`` when the closed loop ended outside the
            tolerance (2 mm, 1 deg) of the reference's last goal or did not settle.
        duration_s: Duration of the reference [s].
        tracking_rms_mm: RMS over every control cycle of the reference's duration of the
            distance between the tip (from the twin's true tilts, or the measured ones on
            hardware) and the reference's position at that time [mm].
        tracking_max_mm: Largest of those distances [mm].
        orientation_max_deg: Largest orientation (pointing) error to the reference [deg]
            (``None``: position goals).
        final_position_err_mm: Tip error to the last goal after settling [mm].
        settled: Whether the chain settled after the reference ended.
        peak_tip_speed_mm_s: Highest tip speed of the chain over the reference [mm/s]
            (finite differences over ``RATE_FILTER_S``).
        pressure_range_bar: ``(min, max)`` of every bellows pressure [bar].
        faults: Faults latched by the safety layers meanwhile.
        time_s: ``(K,)`` time of every control cycle from the reference's start [s].
        tip_position_m: ``(K, 3)`` the chain's tip position then [m].
        reference_position_m: ``(K, 3)`` the reference's position then [m].
    """

    status: str
    duration_s: float
    tracking_rms_mm: float
    tracking_max_mm: float
    orientation_max_deg: float | None
    final_position_err_mm: float
    settled: bool
    peak_tip_speed_mm_s: float
    pressure_range_bar: tuple[float, float]
    faults: tuple[str, ...]
    time_s: np.ndarray = field(repr=False, default_factory=lambda: np.zeros(0))
    tip_position_m: np.ndarray = field(repr=False, default_factory=lambda: np.zeros((0, 3)))
    reference_position_m: np.ndarray = field(repr=False,
                                             default_factory=lambda: np.zeros((0, 3)))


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
        adapters: One hardware adapter per module, base to tip (e.g. an OPC UA client);
            ``None`` builds the ``sim`` adapters of the config on one shared chain twin.
            With hardware adapters the loop runs on the wall clock.
        options: Path planner, tilt speed, stiffness ramp, load compensation, viewer rate
            (``None``: :class:`RuntimeOptions` defaults).
    """

    def __init__(self, config: ChainConfig, *, seed: int | None = 0,
                 log_path: str | Path | None = None, viewer: object | None = None,
                 realtime: bool = False, safety: Sequence[SafetyConfig] | None = None,
                 adapters: Sequence[ModuleAdapter] | None = None,
                 options: RuntimeOptions | None = None) -> None:
        from pneutrunk.cascade.resolver.solver import Resolver

        options = options if options is not None else RuntimeOptions()
        self.options = options
        self.path_planner: PathPlanner = (load_path_planner(options.path_planner)
                                          if isinstance(options.path_planner, str)
                                          else options.path_planner)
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
        # A chain its base modules cannot carry within their models is refused at load.
        check_can_stand(self.built.model, [c.feedforward for c in self.controllers],
                        self.built.p_agr_range_bar[:, 1])
        self.warnings: tuple[str, ...] = ()
        start_stiffness = np.maximum(self.built.stiffness_bar, self.min_stiffness_bar)
        for ctrl, s in zip(self.controllers, start_stiffness, strict=True):
            ctrl.set_stiffness(float(s))
        # The controller side's own knowledge: nominal chain and calibrated models, never
        # the plant (DESIGN 3.3a).
        nominal = NominalModules.of(self.built.model, [c.feedforward for c in self.controllers])
        self.load_compensation = (LoadCompensation(nominal,
                                                   damping_ratio=options.sway_damping_ratio)
                                  if options.load_compensation else None)
        #: The sway damping's rates: a Kalman filter per joint on the declared sway model.
        self.sway_rate = (SwayRateFilter(1.0 / config.rates.control_rate_hz, np.radians(
            [np.hypot(p.sensor.noise_std_deg, p.sensor.quantisation_deg / np.sqrt(12.0))
             for p in self.built.profiles])) if self.load_compensation is not None else None)
        rates = config.rates
        self.control_period_s = 1.0 / rates.control_rate_hz
        self.task_every = max(1, int(round(rates.control_rate_hz / rates.task_rate_hz)))
        #: The PLC links the config names (``None``: the twin, or adapters passed in).
        self.hardware: HardwareAdapters | None = None
        if adapters is None and not uses_twin(config):
            self.hardware = build_hardware_adapters(config, self.built.profiles)
            adapters = self.hardware.adapters
        if adapters is None:
            self.sim: SimulatedChain | None = SimulatedChain(
                _plant_model(self.built.model, config, options.plant_seed),
                physics_dt_s=1.0 / rates.physics_rate_hz, seed=seed,
                control_period_s=self.control_period_s)
            adapters = self.sim.adapters()
        else:
            if len(adapters) != n:
                raise ChainRuntimeError(f"{len(adapters)} adapters given for {n} modules")
            self.sim = None
            realtime = True  # hardware runs on the wall clock
        safety = safety if safety is not None else [SafetyConfig.for_profile(p)
                                                    for p in self.built.profiles]
        # The chain's fault policy decides a faulted module's own safe state; the slew step
        # is over at most this loop's period.
        own_state = policy_states(config.fault_policy).faulted
        safety = [dataclasses.replace(s, fault_state=own_state,
                                      control_period_s=self.control_period_s) for s in safety]
        self.modules = [SafetyLayer(a, s) for a, s in zip(adapters, safety, strict=True)]
        #: The fault that stopped the chain (``None`` while it runs); see :meth:`reset_faults`.
        self.fault: ChainFault | None = None
        self._fault_logged = False
        self._overruns = OverrunMonitor(config.overrun_fault_cycles, self.control_period_s)
        self.viewer = viewer
        self.realtime = realtime
        viewer_rate_hz = float(getattr(viewer, "frame_rate_hz", options.viewer_rate_hz))
        self.viewer_every = max(1, int(round(rates.control_rate_hz / viewer_rate_hz)))
        self.stiffness_ramp_s = float(options.stiffness_ramp_s)
        self.tilt_speed_deg_s = float(options.tilt_speed_deg_s)
        self.tilt_acceleration_deg_s2 = float(options.tilt_acceleration_deg_s2)
        #: How far ahead of the chain time a task tick evaluates the reference [s]: the
        #: targets of a tick hold until the next, so they are the reference's at that tick.
        #: The lead and the modules' lags it comes from (``RuntimeOptions.reference_lead_s``).
        self.reference_lead: ReferenceLead = (
            self._declared_lead(start_stiffness) if options.reference_lead_s is None
            else ReferenceLead(np.zeros(n), float(options.reference_lead_s)))
        self.reference_ahead_s = (self.task_every * self.control_period_s
                                  + self.reference_lead.lead_s)
        #: The last goal commanded, to tell a stream of goals (:meth:`command_pose`).
        self._last_command: _Command | None = None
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
        #: The task reference being followed and the chain time it started at [s].
        self._motion: tuple[TaskReference, float] | None = None
        self._cycle = 0
        self._cycle_times_s: list[float] = []
        self._task_cycles = 0
        self._wall_start: float | None = None
        self.resolver_budget_s = options.resolver_budget_fraction / rates.task_rate_hz
        #: The resolver's worker thread (from :meth:`start`).
        self.task_resolver: TaskResolver | None = None
        self._pressure_seen = [np.inf, -np.inf]
        self._started = False
        self._closed = False
        self.time_s = 0.0

    # -- lifecycle ------------------------------------------------------------------------------
    def start(self) -> None:
        """Configure and activate every module (each gets its safe command first)."""
        if self._started:
            return
        # The resolver's first solve pays one-off costs (Numba dispatch, OSQP set-up) of
        # up to ~0.1 s: pay them before any module is live, not inside a control cycle
        # where they would trip the watchdog.
        self.resolver.solve(PoseGoal.from_se3(self.tip_pose(self.reference_tilts_rad)),
                            initial_tilts_rad=self.reference_tilts_rad,
                            initial_stiffness_bar=self.stiffness_target_bar)
        if self.sim is None:
            # A full garbage collection scans every object built so far (Numba, Pinocchio,
            # asyncua: a 250-350 ms pause here, at the 70th cycle of the UDP demo, which
            # tripped the 0.1 s watchdog). Collect once now and freeze what exists, so the
            # collector only ever scans what the loop allocates (CPython's gc.freeze).
            gc.collect()
            gc.freeze()
        # Everything else first: once a module is active its watchdog runs (0.1 s on hardware).
        self.task_resolver = TaskResolver(
            self.resolver, self.resolver_budget_s,
            wait_s=self.resolver_budget_s if self.realtime else None)
        self._update_load_compensation()
        try:
            for m in self.modules:
                m.configure()
                m.activate()
        except BaseException as exc:
            self._started = True   # close() deactivates the modules already active
            self.close(f"error: {type(exc).__name__}: {exc}")
            raise
        self._started = True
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
            if self.hardware is not None:
                self.hardware.close()
            if self.task_resolver is not None:
                self.task_resolver.close()
            if self.log is not None:
                self.log.close(reason, timing=dataclasses.asdict(self.timing())
                               if self._started else None)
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
        elif isinstance(exc, ChainFaultError):
            self.close(f"fault: {exc}")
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

    @property
    def in_motion(self) -> bool:
        """Whether a task reference is being followed (its duration has not passed)."""
        return self._motion is not None

    def command_pose(self, goal: Goal, motion_time_s: float | None = None):
        """Start moving to ``goal`` along the path planner's task reference.

        The goal is resolved once from the current references to get its status and the
        path duration: the shortest minimum-jerk move of the largest tilt change within
        ``tilt_speed_deg_s`` and ``tilt_acceleration_deg_s2``, and at least one task period.
        The reference (by default the minimum-jerk SE3 path from the current reference
        pose) is resolved at the task rate while the loop runs. So streaming works: goals
        sent at the task rate whose tilt change the limits allow within one task period are
        each reached at the next tick (a planned path is followed with :meth:`follow`).

        A stream of goals (each within about one task period of the last, moving at a
        steady velocity) is extrapolated by the chain's lead (:attr:`reference_lead`): the
        path goes to the goal's position plus the lead times the stream's velocity, so the
        chain, which lags by that much, is where the goal is when it gets there. The
        orientation or pointing axis is not extrapolated.

        Args:
            goal: Position, pose or axis goal of the tool frame.
            motion_time_s: Duration of the path [s] (``None``: from the tilt speed).

        Returns:
            The resolver result of the goal itself.
        """
        goal = self._with_stable_stiffness(goal)
        result = self._solve_goal(goal)
        tilts, _ = _targets(result)
        if motion_time_s is None:
            largest = float(np.degrees(np.max(np.abs(tilts - self.reference_tilts_rad))))
            motion_time_s = max(self.task_every * self.control_period_s,
                                largest / self.tilt_speed_deg_s,
                                math.sqrt(MINIMUM_JERK_PEAK_ACCELERATION * largest
                                          / self.tilt_acceleration_deg_s2))
        start = self.built.model.tip_pose(self.reference_tilts_rad)
        target = self._extrapolated(goal)
        self._motion = (self.path_planner(start, target, float(motion_time_s)), self.time_s)
        self.last_result = result
        return result

    def _extrapolated(self, goal: Goal) -> Goal:
        """``goal`` moved ahead along a steady stream of goals by the lead (else itself)."""
        position = np.asarray(goal.position_m, dtype=float)
        previous = self._last_command
        velocity = None
        if previous is not None:
            dt = self.time_s - previous.time_s
            if 0.0 < dt <= STREAM_GAP_TASK_PERIODS * self.task_every * self.control_period_s:
                velocity = (position - previous.position_m) / dt
        self._last_command = _Command(self.time_s, position, velocity)
        lead = self.reference_lead.lead_s
        if velocity is None or previous.velocity_m_s is None or lead <= 0.0:
            return goal
        change = float(np.linalg.norm(velocity - previous.velocity_m_s))
        if change > STREAM_STEADY_CHANGE * float(np.linalg.norm(velocity)):
            return goal     # a jump, a start or a stop: not a steady stream
        return dataclasses.replace(goal, position_m=tuple((position + lead * velocity).tolist()))

    def _declared_lead(self, stiffness_bar: np.ndarray) -> ReferenceLead:
        """The lead the controllers and the nominal chain declare, at home (DESIGN 3.3a)."""
        n = self.module_count
        damping, stiffness = np.zeros(n), np.full(n, np.inf)
        if self.load_compensation is not None:
            home = np.zeros((n, 2))
            ff = np.array([c.feedforward.base_pressures_bar(np.zeros(2), float(s))
                           for c, s in zip(self.controllers, stiffness_bar, strict=True)])
            ff = ff + self.load_compensation.offsets_bar(home, ff)   # also sizes the damping
            stiffness, _ = self.load_compensation.tilt_stiffness(home, ff)
            damping = self.load_compensation.damping_nm_s_per_rad
        lags = module_lags_s(self.built.profiles,
                             [c.config.response_time_s for c in self.controllers], damping,
                             stiffness, self.control_period_s)
        return reference_lead(lags, self.task_every * self.control_period_s)

    def _solve_goal(self, goal: Goal):
        """The resolver's result of ``goal`` from the current references.

        On hardware the loop keeps cycling (holding the current references) while the goal
        is solved in another thread: a solve takes 5-70 ms here, several times that on a
        loaded machine, and a loop that stops for longer than the watchdog timeout (0.1 s)
        faults every module. The twin waits for the loop, so there it is solved in line, as
        it is while a motion is followed (the task loop's resolver is busy then).
        """
        def solve():
            return self.resolver.solve(goal, initial_tilts_rad=self.reference_tilts_rad.copy(),
                                       initial_stiffness_bar=self.stiffness_target_bar.copy())

        if self.sim is not None or not self._started or self._motion is not None or (
                self.task_resolver is not None and self.task_resolver.busy):
            return solve()
        with concurrent.futures.ThreadPoolExecutor(1, thread_name_prefix="goal") as pool:
            future = pool.submit(solve)
            while not future.done():
                self.step()
            return future.result()

    def _with_stable_stiffness(self, goal: Goal) -> Goal:
        """The goal with each module's ``P_agr`` request raised to its stability minimum."""
        wanted = (np.asarray(goal.stiffness_bar, dtype=float) if goal.stiffness_bar is not None
                  else np.asarray(self.built.stiffness_bar, dtype=float))
        raised = np.maximum(wanted, self.min_stiffness_bar)
        if goal.stiffness_bar is None and np.array_equal(raised, wanted):
            return goal
        return dataclasses.replace(goal, stiffness_bar=tuple(float(v) for v in raised))

    def _task_update(self) -> None:
        if self._motion is None:
            return
        reference, t0 = self._motion
        elapsed_s = self.time_s - t0 + self.reference_ahead_s
        # Chain time is a float sum of periods: the end may be met only to rounding.
        done = elapsed_s >= reference.duration_s - 1e-9
        finished = self.task_resolver.tick(TaskRequest(
            reference(elapsed_s), self.reference_tilts_rad, self.stiffness_target_bar, done))
        if finished is None:   # the resolver is still busy: the modules hold their targets
            self._task_cycles += 1
            return
        result = finished.result
        # A final goal cut short by the budget is solved again from where it got to.
        done = finished.request.final and _status(result) != "timed_out"
        tilts, stiffness = _targets(result)
        self.reference_tilts_rad = tilts
        for k, ctrl in enumerate(self.controllers):
            if abs(stiffness[k] - ctrl.stiffness_target_bar) > 1e-6:
                big = abs(stiffness[k] - ctrl.stiffness_target_bar) > 0.5
                ramp = self.stiffness_ramp_s if big else self.task_every * self.control_period_s
                ctrl.set_stiffness(float(stiffness[k]), ramp_s=ramp)
        self.stiffness_target_bar = stiffness
        self._update_load_compensation(refresh=done or self._task_cycles % 10 == 0)
        if done:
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
        if self.sway_rate is not None:
            lc = self.load_compensation
            k, c, inertia = (lc.sway_stiffness_nm_per_rad, lc.damping_nm_s_per_rad,
                             lc.inertia_kg_m2)
            self.sway_rate.set_model(np.sqrt(np.maximum(k, 0.0) / inertia),
                                     c / (2.0 * np.sqrt(np.maximum(k, 1e-9) * inertia)))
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
        if self.sway_rate is not None:
            self._rate_rad_s = self.sway_rate.update(self.measured_tilts_rad)
        else:
            alpha = dt / (RATE_FILTER_S + dt)
            self._rate_rad_s += alpha * ((self.measured_tilts_rad - previous) / dt
                                         - self._rate_rad_s)
        damping = (self.load_compensation.damping_offsets_bar(self._rate_rad_s)
                   if self.load_compensation is not None else np.zeros((self.module_count, 3)))
        measured_deg = np.degrees(self.measured_tilts_rad)   # every module in one call
        self._apply_fault_policy()
        for k, (m, ctrl) in enumerate(zip(self.modules, self.controllers, strict=True)):
            if self.fault is not None:   # every module holds or vents: no controller runs
                self.command_bar[k] = m.applied_bar
                continue
            out = ctrl.update(ref_deg[k], measured_deg[k], dt)
            self.command_bar[k] = m.write(out.pressures_bar + damping[k])
        self._apply_fault_policy()   # a write may trip a watchdog too
        elapsed = time.perf_counter() - t0
        self._cycle_times_s.append(elapsed)
        self._cycle += 1
        return elapsed

    def step(self, cycles: int = 1) -> None:
        """Run ``cycles`` control cycles, each followed by one control period of physics.

        A fault of any module (or ``overrun_fault_cycles`` consecutive overruns with
        hardware adapters) puts every module into the fault policy's safe state in the
        same cycle; that cycle is logged, then the run stops.

        Raises:
            ChainRuntimeError: If the chain was not started or is closed.
            ChainFaultError: On a fault, and on every call until :meth:`reset_faults`.
        """
        if not self._started or self._closed:
            raise ChainRuntimeError("start() the chain before stepping it (and not after close)")
        if self.fault is not None:
            raise ChainFaultError(self.fault)
        for _ in range(cycles):
            elapsed_s = self.cycle()
            if self.sim is None and self.fault is None:
                # The twin waits for the loop; hardware does not.
                overrun = self._overruns.observe(elapsed_s)
                if overrun is not None:
                    self._enter_fault(latch_overrun(self.modules, self.config.fault_policy,
                                                    self.time_s, overrun))
                    self.command_bar[:] = [m.applied_bar for m in self.modules]
            if self.log is not None:
                self.log.sample(self.time_s, self.reference_tilts_rad, self.measured_tilts_rad,
                                self.command_bar, self.readback_bar,
                                [c.stiffness_bar for c in self.controllers],
                                wall_s=time.perf_counter() - self._wall_start)
                if self.fault is not None and not self._fault_logged:
                    for f in self.fault.origin:
                        self.log.fault(self.fault.time_s, f.module, f.code, f.message,
                                       self.fault.policy)
                    self._fault_logged = True
            if self.sim is not None:
                self.sim.advance(self.control_period_s)
                p = self.sim.dynamics.pressure_bar
            else:
                p = self.readback_bar
            self.time_s += self.control_period_s
            self._pressure_seen = [min(self._pressure_seen[0], float(p.min())),
                                   max(self._pressure_seen[1], float(p.max()))]
            if self.fault is not None:
                raise ChainFaultError(self.fault)
            if self.viewer is not None and self._cycle % self.viewer_every == 0:
                self.viewer.update(self.true_tilts_rad(), p)
            if self.realtime and self._wall_start is not None:
                lag = self.time_s - (time.perf_counter() - self._wall_start)
                if lag > 0:
                    time.sleep(lag)

    def reset_faults(self) -> None:
        """Clear every module's fault and the chain's; the run may go on.

        Every controller starts again from zero integrals, and each module's next command
        ramps from its measured pressures (never a jump).

        Raises:
            CommunicationError: If a module does not answer (its fault stays latched).
            FaultResetError: If a module still reads non-finite values (likewise).
        """
        for m in self.modules:
            m.reset_fault()
        for ctrl in self.controllers:
            ctrl.reset()
        self.fault = None
        self._fault_logged = False
        self._overruns.reset()
        if self._wall_start is not None:
            # Pace from now: the time spent faulted is not to be caught up at full speed.
            self._wall_start = time.perf_counter() - self.time_s

    def _apply_fault_policy(self) -> None:
        """If a module faulted, every module takes the fault policy's safe state now."""
        if self.fault is None:
            fault = apply_fault_policy(self.modules, self.config.fault_policy, self.time_s)
            if fault is not None:
                self._enter_fault(fault)

    def _enter_fault(self, fault: ChainFault) -> None:
        self.fault = fault
        for ctrl in self.controllers:   # no integration while held or vented
            ctrl.reset()

    def run(self, duration_s: float) -> None:
        """Run for ``duration_s`` of chain time [s]."""
        self.step(int(round(duration_s / self.control_period_s)))

    def settle(self, timeout_s: float = 8.0, tolerance_mm: float | None = None,
               hold_s: float = 0.5, window_s: float = 0.2) -> bool:
        """Run until settled (or ``timeout_s`` passes); returns whether it settled.

        Judged on the tip, not on each module's tilt: the tool position computed from the
        measured tilts, averaged over ``window_s``, is compared with the tool position of
        the reference tilts. Settled: the path and every stiffness ramp are done and, for
        ``hold_s``, that tip error stayed below ``tolerance_mm`` or within ``tolerance_mm``
        of its value at the start of the hold (it has stopped changing: a module parked
        short of a limit it cannot reach, its bellows saturated, does not count as
        unsettled). A steady error beyond the goals' :data:`POSITION_TOLERANCE_MM` that
        still shrank over the hold (by more than :data:`SETTLE_SHRINK_FRACTION` of
        ``tolerance_mm``) is a creep, not settled: the hold starts again, up to
        ``timeout_s``. ``None``: the tip's distance from the base at zero tilt times
        :data:`SETTLE_TILT_DEG`.
        """
        return self._settle(timeout_s, tolerance_mm, hold_s, window_s).settled

    @property
    def settle_tolerance_mm(self) -> float:
        """The default settling threshold of the tip error [mm] (see :meth:`settle`)."""
        reach_m = float(np.linalg.norm(self.built.model.tip_pose(
            np.zeros((self.module_count, 2))).translation))
        return math.radians(SETTLE_TILT_DEG) * reach_m * 1e3

    @property
    def slowest_sway_period_s(self) -> float:
        """Period of the slowest module sway the load compensation declares [s] (0: none).

        ``2 pi sqrt(I / k)`` of each module's own inertia and the tilt stiffness its sway
        damping is sized on (DESIGN 3.3a: the nominal chain, never the plant).
        """
        lc = self.load_compensation
        if lc is None or not np.any(lc.sway_stiffness_nm_per_rad > 0.0):
            return 0.0
        k = lc.sway_stiffness_nm_per_rad
        return float(np.max(2.0 * np.pi * np.sqrt(lc.inertia_kg_m2[k > 0] / k[k > 0])))

    def _settle(self, timeout_s: float, tolerance_mm: float | None, hold_s: float,
                window_s: float) -> _Settling:
        if tolerance_mm is None:
            tolerance_mm = self.settle_tolerance_mm
        window = max(1, int(round(window_s / self.control_period_s)))
        hold = int(round(hold_s / self.control_period_s))
        model = self.built.model
        tips_mm: list[np.ndarray] = []
        true_tilts: list[np.ndarray] = []
        anchor_mm: np.ndarray | None = None
        calm = 0
        for _ in range(int(round(timeout_s / self.control_period_s))):
            self.step()
            tips_mm.append(model.tip_pose(self.measured_tilts_rad).translation * 1e3)
            true_tilts.append(self.true_tilts_rad())
            del tips_mm[:-window], true_tilts[:-window]
            ramping = any(abs(c.stiffness_bar - c.stiffness_target_bar) > 1e-6
                          for c in self.controllers)
            if self._motion is not None or ramping or len(tips_mm) < window:
                anchor_mm, calm = None, 0
                continue
            error_mm = np.mean(tips_mm, axis=0) - \
                model.tip_pose(self.reference_tilts_rad).translation * 1e3
            if anchor_mm is None:
                anchor_mm = error_mm
            size_mm = float(np.linalg.norm(error_mm))
            small = size_mm < tolerance_mm
            steady = float(np.linalg.norm(error_mm - anchor_mm)) <= tolerance_mm
            if not (small or steady):
                anchor_mm, calm = error_mm, 0
                continue
            calm += 1
            if calm < hold:
                continue
            shrinking = size_mm < float(np.linalg.norm(anchor_mm)) - \
                SETTLE_SHRINK_FRACTION * tolerance_mm
            if not (size_mm > POSITION_TOLERANCE_MM and shrinking):
                return _Settling(True, tuple(true_tilts))
            anchor_mm, calm = error_mm, 0   # steady but far and still shrinking: wait on
        return _Settling(False, tuple(true_tilts) or (self.true_tilts_rad(),))

    def home(self, timeout_s: float = 6.0) -> bool:
        """Hold the zero tilts at the configured stiffness until settled."""
        self.start()
        return self.settle(timeout_s)

    def follow(self, reference: TaskReference, label: str | None = None,
               settle_timeout_s: float = 8.0) -> FollowOutcome:
        """Follow a timed reference in closed loop and measure how the tip tracked it.

        The reference (e.g. the ``reference`` of a ``pneutrunk.planners`` plan, planned from
        :attr:`reference_tilts_rad`) is resolved at every task tick warm-started from the
        previous targets; after its duration the chain settles on its last goal.

        Args:
            reference: The timed reference (``reference(t_s) -> Goal``, ``duration_s``).
            label: Name in the run log.
            settle_timeout_s: Settling time allowed after the reference ends [s].

        Raises:
            ChainRuntimeError: If the reference does not start within
                :data:`FOLLOW_START_TOLERANCE_MM` of the chain's reference tip position.
        """
        self.start()
        offset_mm = reference(0.0).position_error_m(self.tip_pose(self.reference_tilts_rad)) * 1e3
        if offset_mm > FOLLOW_START_TOLERANCE_MM:
            raise ChainRuntimeError(
                f"the reference starts {offset_mm:.2f} mm from the chain's reference tip "
                f"position (at most {FOLLOW_START_TOLERANCE_MM} mm): plan it from "
                "chain.reference_tilts_rad")
        faults_before = [m.counters.faults for m in self.modules]
        self._pressure_seen = [np.inf, -np.inf]
        t0 = self.time_s
        if self.log is not None:
            self.log.event("path_start", t0, label=label, duration_s=reference.duration_s)
        self._motion = (reference, t0)
        errors_m, angles_rad, tips, targets, times = [], [], [], [], []
        while self.time_s - t0 < reference.duration_s - 1e-9:
            self.step()
            pose = self.tip_pose()
            goal = reference(self.time_s - t0)
            errors_m.append(goal.position_error_m(pose))
            angles_rad.append(goal.orientation_error_rad(pose))
            tips.append(pose.translation)
            targets.append(goal.position_m)
            times.append(self.time_s - t0)
        settled = self.settle(settle_timeout_s)
        last = reference(reference.duration_s)
        pose = self.tip_pose()
        final_mm = last.position_error_m(pose) * 1e3
        final_deg = last.orientation_error_rad(pose)
        errors = np.asarray(errors_m) * 1e3
        lag = max(1, int(round(RATE_FILTER_S / self.control_period_s)))
        tips_m = np.asarray(tips).reshape(-1, 3)
        speeds = (np.linalg.norm(tips_m[lag:] - tips_m[:-lag], axis=1)
                  / (lag * self.control_period_s) if len(tips_m) > lag else np.zeros(1))
        angles = [a for a in angles_rad if a is not None]
        faults = tuple(f"{m.name}: {m.fault.code.value}: {m.fault.message}"
                       for m, before in zip(self.modules, faults_before, strict=True)
                       if m.counters.faults > before and m.fault is not None)
        met = settled and final_mm <= POSITION_TOLERANCE_MM and (
            final_deg is None or math.degrees(final_deg) <= ORIENTATION_TOLERANCE_DEG)
        outcome = FollowOutcome(
            "followed" if met and not faults else "missed", float(reference.duration_s),
            float(np.sqrt(np.mean(errors ** 2))) if errors.size else 0.0,
            float(errors.max(initial=0.0)),
            math.degrees(max(angles)) if angles else None, float(final_mm), settled,
            float(speeds.max(initial=0.0)) * 1e3,
            (float(self._pressure_seen[0]), float(self._pressure_seen[1])), faults,
            np.asarray(times), tips_m, np.asarray(targets, dtype=float).reshape(-1, 3))
        if self.log is not None:
            self.log.event("path_end", self.time_s, label=label, status=outcome.status,
                           tracking_rms_mm=outcome.tracking_rms_mm,
                           tracking_max_mm=outcome.tracking_max_mm, settled=settled)
        return outcome

    def move_to(self, goal: Goal, timeout_s: float = 15.0,
                label: str | None = None) -> GoalOutcome:
        """Command ``goal``, run until settled, and measure the result on the chain."""
        self.start()
        t0 = self.time_s
        faults_before = [m.counters.faults for m in self.modules]
        self._pressure_seen = [np.inf, -np.inf]
        result = self.command_pose(goal)
        if self.viewer is not None:
            self.viewer.set_goal(_goal_pose(goal, self.tip_pose()), label=label)
        if self.log is not None:
            self.log.event("goal_start", self.time_s, label=label, goal=_goal_dict(goal),
                           status=_status(result))
        # Hold at least one period of the chain's slowest declared sway (about 1 s at the base
        # of 7 modules): a shorter hold took the peak of a decaying post-ramp sway as steady.
        settling = self._settle(timeout_s, None, hold_s=max(0.5, self.slowest_sway_period_s),
                                window_s=0.2)
        settled = settling.settled
        # The error is the worst of the settle window's last samples (true tilts), so a
        # swaying chain is not reported by one lucky instant.
        poses = [self.tip_pose(t) for t in settling.true_tilts_rad]
        pos_mm = max(goal.position_error_m(p) for p in poses) * 1e3
        oris = [goal.orientation_error_rad(p) for p in poses]
        ori_deg = None if oris[0] is None else math.degrees(max(oris))
        faults = tuple(f"{m.name}: {m.fault.code.value}: {m.fault.message}"
                       for m, before in zip(self.modules, faults_before, strict=True)
                       if m.counters.faults > before and m.fault is not None)
        resolver_status = _status(self.last_result)
        status = resolver_status
        # Within tolerance after the settle window is reached, settled or not (a slow
        # creep inside the tolerance is not a miss); a fault during the move is a miss.
        if resolver_status in ("reached", "clamped") and (faults or not (
                pos_mm <= POSITION_TOLERANCE_MM
                and (ori_deg is None or ori_deg <= ORIENTATION_TOLERANCE_DEG))):
            status = "missed"
        outcome = GoalOutcome(
            goal=goal, status=status, resolver_status=resolver_status,
            position_err_mm=float(pos_mm), orientation_err_deg=ori_deg,
            stiffness_bar=tuple(float(s) for s in self.stiffness_target_bar),
            measured_p_agr_bar=tuple(float(s) for s in self.readback_bar.sum(axis=1)),
            commanded_pressures_bar=_per_module(self.command_bar),
            measured_pressures_bar=_per_module(self.readback_bar),
            settled=settled, duration_s=self.time_s - t0,
            pressure_range_bar=(float(self._pressure_seen[0]), float(self._pressure_seen[1])),
            faults=faults)
        if self.log is not None:
            self.log.event("goal_end", self.time_s, label=label, status=status,
                           position_err_mm=outcome.position_err_mm,
                           orientation_err_deg=ori_deg, stiffness_bar=list(outcome.stiffness_bar),
                           settled=settled)
        if self.viewer is not None:  # the marker and label show how the goal ended
            self.viewer.set_goal(_goal_pose(goal, self.tip_pose()), label=label, status=status)
        return outcome

    # -- statistics -----------------------------------------------------------------------------
    def timing(self) -> TimingStats:
        """Statistics of the control cycles' computation time so far."""
        t = np.asarray(self._cycle_times_s) * 1e3
        period_ms = self.control_period_s * 1e3
        worker = self.task_resolver
        late, timed_out = (worker.late_ticks, worker.timed_out) if worker is not None else (0, 0)
        if t.size == 0:
            return TimingStats(0, period_ms, 0.0, 0.0, 0.0, 0, 0, late, timed_out)
        return TimingStats(int(t.size), period_ms, float(np.median(t)),
                           float(np.percentile(t, 99)), float(t.max()),
                           int(np.sum(t > period_ms)), self._task_cycles, late, timed_out)


@dataclass(frozen=True)
class _Command:
    """A goal :meth:`Chain.command_pose` got: when, where, and the stream's velocity then."""

    time_s: float
    position_m: np.ndarray
    velocity_m_s: np.ndarray | None


@dataclass(frozen=True)
class _Settling:
    """What :meth:`Chain._settle` saw: whether it settled, the last window's true tilts."""

    settled: bool
    true_tilts_rad: tuple[np.ndarray, ...]


def _per_module(pressures_bar: np.ndarray) -> tuple[tuple[float, float, float], ...]:
    return tuple((float(p[0]), float(p[1]), float(p[2])) for p in pressures_bar)


def _plant_model(nominal: ChainModel, config: ChainConfig, seed: int | None) -> ChainModel:
    """The chain the ``sim`` twin simulates: the nominal one, or a plant drawn from ``seed``."""
    if seed is None:
        return nominal
    payload = Payload(mass_kg=config.payload.mass_kg, offset_m=config.payload.offset_m)
    return ChainModel(plant_profiles(nominal.profiles, seed), tool_offset_m=config.tool_offset_m,
                      payload=payload)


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


__all__ = ["DEFAULT_PATH_PLANNER", "FOLLOW_START_TOLERANCE_MM", "Chain", "ChainRuntimeError",
           "FollowOutcome", "GoalOutcome", "PathPlanner", "PositionGoal",
           "RuntimeOptions", "TaskReference", "TimingStats", "load_path_planner"]
