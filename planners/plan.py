"""Plan a path before the robot moves: limits through the Jacobian, timing, a resolved check.

:func:`plan` turns a :class:`~pneutrunk.planners.waypoints.PathSpec` into a timed reference
the runtime follows (``Chain.follow``), or refuses it:

1. **Segments** from the start pose (:func:`~pneutrunk.planners.waypoints.build_segments`).
2. **Timing** with ruckig (:func:`~pneutrunk.planners.timing.time_segments`) under the tip's
   limits, each module's ``P_agr`` rate limit over its ``|dP_k/ds|``, and on arcs
   ``sqrt(a_c r)`` with the centripetal share ``a_c`` of the acceleration limit.
3. **Feasibility.** The timed path is sampled every task period and at every waypoint's
   time; every sample is resolved warm-started from the previous one, as the runtime will.
   The first sample the resolver leaves farther than the path's tolerance (0.1 mm,
   0.1 deg by default) refuses the path
   (:class:`InfeasibleSample`: time, waypoint, status, residual).
4. **Limits per segment through the Jacobian**, at the resolved samples of that check
   (every :data:`JACOBIAN_SAMPLE_M` of tip travel on each segment, at least three per
   segment): the frame Jacobian (Pinocchio, ``LOCAL_WORLD_ALIGNED``, the resolver's own
   model) at the resolved tilts maps the task's rate per unit of path parameter (tip
   direction; the geodesic's angular rate for pose goals, its part across the axis for
   axis goals) to the least-norm tilt rate, ``dq/ds = J^+ dx/ds``; the segment's speed
   may not exceed ``tilt_rate / max |dq_k/ds|``. The tilt and ``P_agr`` rates between
   samples are checked against the limits too. A segment that exceeds either (faster
   than the Jacobian allows, or a rate above its limit) is slowed and the path timed and
   checked again, at most :data:`RETIMES` times, after which a rate still above its
   limit refuses the path. Taking the Jacobian at the check's own samples (not at
   samples resolved beforehand) spares a second series of resolves on every path whose
   tilt rates stay within the limit at the tip's speed, the common case.

Nothing here touches a robot: the resolver is a pure computation.
"""

from __future__ import annotations

import math
import time
from dataclasses import dataclass

import numpy as np
import pinocchio as pin

from pneutrunk.cascade.goals import Goal
from pneutrunk.cascade.resolver.solver import Resolver
from pneutrunk.planners.limits import MotionLimits
from pneutrunk.planners.segments import Arc, Segment
from pneutrunk.planners.timing import SegmentLimits, TimedPath, time_segments
from pneutrunk.planners.waypoints import PathSpec, Waypoint, build_segments, waypoint_goal

#: Tip travel between the samples of the Jacobian check [m].
JACOBIAN_SAMPLE_M = 0.005
#: Share of the acceleration limit a turn's centripetal acceleration may use [1]; the
#: tangential share is ``sqrt(1 - share^2)`` so both together stay within the limit.
CENTRIPETAL_SHARE = 0.6
#: Rates may exceed their limit by this fraction before the segment is slowed (the
#: resolver's own convergence tolerance shows in finite differences) [1].
RATE_TOLERANCE = 0.02
#: Times the planner slows a segment whose check exceeded a rate before refusing.
RETIMES = 3
#: Speed limit of the parameter of a segment that does not move the tip, when nothing
#: else limits it [1/s] (a dwell: its duration sets its time).
_STILL_SPEED = 1e3
_FEASIBLE = ("reached", "clamped")


def _followable(result, spec: PathSpec) -> bool:  # noqa: ANN001 - a ResolverResult
    """Met by the resolver, or left within the path's tolerances."""
    if result.status in _FEASIBLE:
        return True
    ori = result.orientation_error_deg
    return result.position_error_mm <= spec.tolerance_mm and (
        ori is None or ori <= spec.tolerance_deg)


@dataclass(frozen=True)
class InfeasibleSample:
    """The first sample of a path that cannot be followed.

    Attributes:
        time_s: Time of the sample on the timed path [s].
        waypoint_index: Index of the path item (0-based) the sample leads to.
        waypoint: How messages name it (``waypoint 3 (path.yaml:12)``).
        status: The resolver's status (``unreachable``), or ``rate`` for a tilt or
            ``P_agr`` rate the planner could not bring within its limit.
        position_residual_mm: Resolver's remaining tip position error there [mm].
        orientation_residual_deg: Remaining orientation error [deg] (``None``: position goal).
        detail: One line saying what is wrong.
    """

    time_s: float
    waypoint_index: int
    waypoint: str
    status: str
    position_residual_mm: float
    orientation_residual_deg: float | None
    detail: str


@dataclass(frozen=True)
class PlanSamples:
    """The resolved samples of the timed path (every task period, then the waypoints' times).

    Attributes:
        time_s: ``(K,)`` sample times [s], increasing.
        on_grid: ``(K,)`` True for the task-period samples.
        segment: ``(K,)`` segment index of each sample.
        tip_position_m: ``(K, 3)`` reference tip position [m].
        tilts_rad: ``(K, N, 2)`` resolved tilts [rad].
        stiffness_bar: ``(K, N)`` resolved ``P_agr`` [bar].
    """

    time_s: np.ndarray
    on_grid: np.ndarray
    segment: np.ndarray
    tip_position_m: np.ndarray
    tilts_rad: np.ndarray
    stiffness_bar: np.ndarray


@dataclass(frozen=True)
class PlanPeaks:
    """Highest rates of the resolved samples (task-period finite differences).

    Attributes:
        tip_speed_m_s: Highest tip speed of the timed reference [m/s].
        tilt_rate_rad_s: ``(N,)`` highest tilt rate of each module [rad/s].
        p_agr_rise_bar_s: ``(N,)`` highest ``P_agr`` rise rate [bar/s].
        p_agr_fall_bar_s: ``(N,)`` highest ``P_agr`` fall rate [bar/s] (positive).
    """

    tip_speed_m_s: float
    tilt_rate_rad_s: np.ndarray
    p_agr_rise_bar_s: np.ndarray
    p_agr_fall_bar_s: np.ndarray


@dataclass(frozen=True)
class Plan:
    """Outcome of :func:`plan`.

    Attributes:
        spec: The path planned, in world coordinates (:meth:`PathSpec.anchored`).
        approach: The goal to move to point to point before the path (``None``: the path
            starts where the chain is, also when the chain already is at the path's start
            within its tolerances: plan again after the approach to follow).
        start_tilts_rad: Tilts ``(N, 2)`` the path is timed from [rad]: the chain's, or
            the resolver's targets of the approach.
        timed: The timed path (also when refused, for its duration and peaks; ``None`` when
            the approach already is out of reach).
        limits: The limits it was planned under (``P_agr`` rates filled in).
        infeasible: The first sample that cannot be followed (``None``: feasible).
        samples: The resolved samples (up to the infeasible one).
        peaks: Highest rates of the samples.
        task_period_s: Period of the samples [s].
        retimes: How often a segment was slowed after the check.
        planning_time_s: Wall time of the planning and the check [s].
    """

    spec: PathSpec
    approach: Goal | None
    start_tilts_rad: np.ndarray
    timed: TimedPath | None
    limits: MotionLimits
    infeasible: InfeasibleSample | None
    samples: PlanSamples
    peaks: PlanPeaks
    task_period_s: float
    retimes: int
    planning_time_s: float

    @property
    def feasible(self) -> bool:
        """Whether the path may be followed."""
        return self.infeasible is None

    @property
    def duration_s(self) -> float:
        """Duration of the timed path [s] (0 when it was not timed)."""
        return self.timed.duration_s if self.timed is not None else 0.0

    @property
    def reference(self) -> TimedPath | None:
        """The timed reference to follow (``None`` when the path is refused)."""
        return self.timed if self.infeasible is None else None


class _Sequence:
    """Resolves goals one after the other, each warm-started from the previous targets."""

    def __init__(self, resolver: Resolver, spec: PathSpec, tilts_rad: np.ndarray,
                 stiffness_bar: np.ndarray) -> None:
        self.resolver = resolver
        self.spec = spec
        chain = resolver.chain
        self._model = chain.model
        self.data = chain.model.model.createData()   # for the Jacobians
        self._columns = chain.model.tilt_q_index.reshape(-1)
        self._frames: dict[str, int] = {}
        self.tilts_rad = np.array(tilts_rad, dtype=float)
        self.stiffness_bar = np.array(stiffness_bar, dtype=float)

    def jacobian(self, frame: str) -> np.ndarray:
        """``(6, 2N)`` world-aligned Jacobian of ``frame`` at the current targets (tilts)."""
        if frame not in self._frames:
            self._frames[frame] = self.resolver.chain.frame_id(frame)
        q = self._model.tilts_to_q(self.tilts_rad)
        jac = pin.computeFrameJacobian(self._model.model, self.data, q, self._frames[frame],
                                       pin.ReferenceFrame.LOCAL_WORLD_ALIGNED)
        # take: the same columns as fancy indexing, a third of its cost on a (6, 2N) array.
        return jac.take(self._columns, axis=1)

    def solve(self, goal: Goal):  # noqa: ANN201 - a ResolverResult
        """Resolve ``goal`` from the last followable targets; keep its targets if followable."""
        result = self.resolver.solve(goal, initial_tilts_rad=self.tilts_rad,
                                     initial_stiffness_bar=self.stiffness_bar)
        if _followable(result, self.spec):
            self.tilts_rad = np.asarray(result.tilts_rad, dtype=float)
            self.stiffness_bar = np.asarray(result.stiffness_bar, dtype=float)
        return result


def _tilt_rate_per_parameter(sequence: _Sequence, segment: Segment, s: float,
                             result) -> np.ndarray:  # noqa: ANN001 - a ResolverResult
    """``|dq_k/ds|`` of every module at the resolved sample ``result`` [rad/m or rad]."""
    jac = sequence.jacobian(segment.template.frame)     # at the result's targets
    rows = [jac[:3]]
    rates = [segment.curve.direction(s * segment.curve.length_m / segment.parameter_length)
             if segment.moves_tip else np.zeros(3)]
    omega = segment.angular_rate_per_parameter()
    if segment.template.kind == "pose":
        rows.append(jac[3:])
        rates.append(omega)
    elif segment.template.kind == "axis":
        z = np.asarray(result.tip_rotation) @ np.asarray(segment.template.tool_axis)
        across = np.eye(3) - np.outer(z, z)      # the roll about the axis is free
        rows.append(across @ jac[3:])
        rates.append(across @ omega)
    dq, *_ = np.linalg.lstsq(np.vstack(rows), np.concatenate(rates), rcond=1e-6)
    return np.linalg.norm(dq.reshape(-1, 2), axis=1)


def _segment_limits(segment: Segment, limits: MotionLimits,
                    tilt_per_parameter: np.ndarray) -> SegmentLimits:
    """Speed, acceleration and jerk limits of the segment's parameter (module docstring)."""
    moving = segment.moves_tip
    speed = limits.tip_speed_m_s if moving else _STILL_SPEED
    worst_tilt = float(np.max(tilt_per_parameter, initial=0.0))
    if worst_tilt > 0.0:
        speed = min(speed, limits.tilt_rate_rad_s / worst_tilt)
    change = (segment.end.stiffness_bar - segment.start.stiffness_bar) / segment.parameter_length
    if np.any(np.abs(change) > 0.0):
        allowed = limits.p_agr_rate_bar_s(change > 0.0)
        speed = min(speed, float(np.min(allowed / np.maximum(np.abs(change), 1e-12))))
    acceleration = limits.tip_acceleration_m_s2
    if isinstance(segment.curve, Arc):
        speed = min(speed, math.sqrt(CENTRIPETAL_SHARE * acceleration * segment.curve.radius_m))
        acceleration *= math.sqrt(1.0 - CENTRIPETAL_SHARE ** 2)
    if moving:
        return SegmentLimits(speed, acceleration, limits.tip_jerk_m_s3)
    # A still tip: reach the speed in the tip profile's own times (v/a, then a/j).
    ramp_s = limits.tip_speed_m_s / limits.tip_acceleration_m_s2
    jerk_s = limits.tip_acceleration_m_s2 / limits.tip_jerk_m_s3
    return SegmentLimits(speed, speed / ramp_s, speed / ramp_s / jerk_s)


def _at(spec: PathSpec, waypoint: Waypoint, pose: pin.SE3, stiffness_bar: np.ndarray) -> bool:
    """Whether ``pose`` is within the path's tolerances of ``waypoint`` (world coordinates)."""
    goal = waypoint_goal(waypoint, spec.frame, stiffness_bar)
    ori = goal.orientation_error_rad(pose)
    return goal.position_error_m(pose) * 1e3 <= spec.tolerance_mm and (
        ori is None or math.degrees(ori) <= spec.tolerance_deg)


def _refusal(spec: PathSpec, t_s: float, item: int,
             result) -> InfeasibleSample:  # noqa: ANN001 - a ResolverResult
    """The infeasible sample of ``result`` at ``t_s`` on the way to item ``item`` (-1: start)."""
    where = spec.describe_item(item) if item >= 0 else _describe_start(spec)
    ori = result.orientation_error_deg
    what = "the start" if item < 0 else f"the sample at t = {t_s:.2f} s on the way to {where}"
    return InfeasibleSample(
        t_s, item, where, str(result.status), result.position_error_mm, ori,
        f"{what} is {result.status}: residual {result.position_error_mm:.2f} mm"
        + ("" if ori is None else f", {ori:.2f} deg"))


def _describe_start(spec: PathSpec) -> str:
    line = spec.start.line if spec.start is not None else None
    return "start" + (f" ({spec.source or '<path>'}:{line})" if line is not None else "")


def _no_samples(n: int) -> PlanSamples:
    return PlanSamples(np.zeros(0), np.zeros(0, bool), np.zeros(0, int), np.zeros((0, 3)),
                       np.zeros((0, n, 2)), np.zeros((0, n)))


def _no_peaks(n: int) -> PlanPeaks:
    return PlanPeaks(0.0, np.zeros(n), np.zeros(n), np.zeros(n))


def _sample_times(timed: TimedPath, period_s: float) -> tuple[np.ndarray, np.ndarray]:
    grid = np.arange(int(math.floor(timed.duration_s / period_s + 1e-9)) + 1) * period_s
    if grid[-1] < timed.duration_s - 1e-9:
        grid = np.append(grid, grid[-1] + period_s)   # the first tick at or after the end
    ends = np.asarray(timed.start_times_s[1:] + (timed.duration_s,))
    extra = ends[np.min(np.abs(ends[:, None] - grid[None, :]), axis=1) > 1e-9]
    times = np.concatenate((grid, extra))
    on_grid = np.concatenate((np.ones(grid.size, bool), np.zeros(extra.size, bool)))
    order = np.argsort(times, kind="stable")
    return times[order], on_grid[order]


def _jacobian_spacing(segment: Segment) -> float:
    """Parameter spacing of the Jacobian samples on ``segment`` (at least three per segment)."""
    count = max(3, math.ceil(segment.curve.length_m / JACOBIAN_SAMPLE_M) + 1)
    return segment.parameter_length / (count - 1)


@dataclass(frozen=True)
class _Checked:
    """What one resolved pass over the timed path found.

    Attributes:
        samples: The resolved samples (up to the infeasible one).
        goals: The goals of the task-period samples.
        tip_speed_m_s: ``(K,)`` the reference's tip speed at each sample [m/s].
        peak_parameter_speed: ``(S,)`` highest ``ds/dt`` of each segment's samples.
        tilt_per_parameter: ``(S, N)`` highest ``|dq_k/ds|`` over each segment's Jacobian
            samples [rad/m, or rad for a still tip].
        infeasible: The first sample that cannot be followed (``None``: feasible).
    """

    samples: PlanSamples
    goals: tuple[Goal, ...]
    tip_speed_m_s: np.ndarray
    peak_parameter_speed: np.ndarray
    tilt_per_parameter: np.ndarray
    infeasible: InfeasibleSample | None


def _check(spec: PathSpec, timed: TimedPath, sequence: _Sequence,
           period_s: float) -> _Checked:
    """Resolve the samples in time order, the Jacobian at some; stop at the first unreachable."""
    times, on_grid = _sample_times(timed, period_s)
    segments = timed.segments
    n = sequence.tilts_rad.shape[0]
    spacing = [_jacobian_spacing(s) for s in segments]
    next_jacobian = np.zeros(len(segments))     # parameter of each segment's next sample
    peak_speed = np.zeros(len(segments))
    tilt_per_parameter = np.zeros((len(segments), n))
    tilts, stiffness, tips, segment_of, goals, speeds = [], [], [], [], [], []
    infeasible = None
    for t in times.tolist():
        index, s, ds_dt, _ = timed.locate(t)
        segment = segments[index]
        goal = segment.goal_at(s) if t < timed.duration_s else timed.final_goal
        result = sequence.solve(goal)
        if not _followable(result, spec):
            infeasible = _refusal(spec, t, segment.waypoint_index, result)
            break
        if s >= next_jacobian[index] - 1e-12:
            np.maximum(tilt_per_parameter[index],
                       _tilt_rate_per_parameter(sequence, segment, s, result),
                       out=tilt_per_parameter[index])
            next_jacobian[index] = s + spacing[index]
        peak_speed[index] = max(peak_speed[index], ds_dt)
        tilts.append(sequence.tilts_rad)        # the sequence replaces, never mutates, them
        stiffness.append(sequence.stiffness_bar)
        tips.append(goal.position_m)
        segment_of.append(index)
        goals.append(goal)
        speeds.append(ds_dt if segment.moves_tip else 0.0)
    k = len(tilts)
    samples = PlanSamples(times[:k], on_grid[:k], np.asarray(segment_of, dtype=int),
                          np.asarray(tips, dtype=float).reshape(k, 3),
                          np.asarray(tilts).reshape(k, n, 2), np.asarray(stiffness).reshape(k, n))
    grid_goals = tuple(g for g, g_on in zip(goals, on_grid[:k].tolist(), strict=True) if g_on)
    return _Checked(samples, grid_goals, np.asarray(speeds, dtype=float), peak_speed,
                    tilt_per_parameter, infeasible)


def _grid_rates(samples: PlanSamples,
                period_s: float) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """Rates between consecutive task-period samples.

    Returns:
        Tilt rate ``(K-1, N)`` [rad/s], ``P_agr`` rate ``(K-1, N)`` [bar/s] and the segment
        of each interval.
    """
    grid = samples.on_grid
    tilts, stiffness = samples.tilts_rad[grid], samples.stiffness_bar[grid]
    tilt_rate = np.linalg.norm(np.diff(tilts, axis=0), axis=2) / period_s
    p_rate = np.diff(stiffness, axis=0) / period_s
    return tilt_rate, p_rate, samples.segment[grid][1:]


def _peaks(checked: _Checked, period_s: float) -> PlanPeaks:
    samples = checked.samples
    n = samples.tilts_rad.shape[1]
    tilt_rate, p_rate, _ = _grid_rates(samples, period_s)
    zeros = np.zeros(n)
    return PlanPeaks(float(checked.tip_speed_m_s.max(initial=0.0)),
                     tilt_rate.max(axis=0) if tilt_rate.size else zeros,
                     np.maximum(p_rate, 0.0).max(axis=0) if p_rate.size else zeros,
                     np.maximum(-p_rate, 0.0).max(axis=0) if p_rate.size else zeros)


def _excess(samples: PlanSamples, limits: MotionLimits, period_s: float,
            segments: int) -> np.ndarray:
    """Largest ratio of rate to limit on every segment (1: at the limit)."""
    tilt_rate, p_rate, segment = _grid_rates(samples, period_s)
    ratio = np.zeros(segments)
    if segment.size == 0:
        return ratio
    tilt_ratio = tilt_rate.max(axis=1) / limits.tilt_rate_rad_s
    p_limit = limits.p_agr_rate_bar_s(p_rate > 0.0)
    p_ratio = (np.abs(p_rate) / p_limit).max(axis=1)
    np.maximum.at(ratio, segment, np.maximum(tilt_ratio, p_ratio))
    return ratio


def plan(spec: PathSpec, resolver: Resolver, start_tilts_rad: np.ndarray,
         start_stiffness_bar: np.ndarray, task_period_s: float) -> Plan:
    """Time a path under its limits and check every sample before anything moves.

    Args:
        spec: The path.
        resolver: The chain's resolver (its model, limits and feed-forward models).
        start_tilts_rad: Tilts ``(N, 2)`` the path starts from [rad] (the chain's current
            reference tilts).
        start_stiffness_bar: ``P_agr`` ``(N,)`` at the start [bar].
        task_period_s: Resolver period of the runtime [s]: the samples' spacing.

    Returns:
        The plan: its timed reference, or the first infeasible sample.

    Raises:
        PathError: If the path is malformed (see :func:`build_segments`).
        TimingError: If ruckig finds no timing.
    """
    started = time.perf_counter()
    chain = resolver.chain
    limits = spec.limits.with_regulator_rates(chain.profiles)
    tilts0 = np.asarray(start_tilts_rad, dtype=float).reshape(-1, 2)
    stiffness0 = np.asarray(start_stiffness_bar, dtype=float).reshape(-1)
    spec = spec.anchored(chain.model.tip_pose(tilts0).translation)
    approach = None
    here = chain.model.tip_pose(tilts0)
    if spec.start is not None and _at(spec, spec.start, here, stiffness0):
        here = pin.SE3(here.rotation, np.asarray(spec.start.position_m))
    elif spec.start is not None:
        approach = waypoint_goal(spec.start, spec.frame, stiffness0)
        sequence = _Sequence(resolver, spec, tilts0, stiffness0)
        result = sequence.solve(approach)
        if not _followable(result, spec):
            refused = _refusal(spec, 0.0, -1, result)
            n = tilts0.shape[0]
            return Plan(spec, approach, tilts0, None, limits, refused, _no_samples(n),
                        _no_peaks(n), float(task_period_s), 0, time.perf_counter() - started)
        tilts0, stiffness0 = sequence.tilts_rad, sequence.stiffness_bar
        # Exactly where the user put it, not the resolver's residual off.
        here = pin.SE3(chain.model.tip_pose(tilts0).rotation, np.asarray(approach.position_m))
    segments = build_segments(spec, here, stiffness0)
    n = tilts0.shape[0]
    seg_limits = [_segment_limits(s, limits, np.zeros(n)) for s in segments]
    retimes = 0
    while True:
        timed = time_segments(segments, seg_limits, spec.minimum_duration_s)
        checked = _check(spec, timed, _Sequence(resolver, spec, tilts0, stiffness0), task_period_s)
        infeasible = checked.infeasible
        if infeasible is not None:
            break
        # The Jacobian's speed limits at the resolved samples, and the rates between them.
        allowed = [_segment_limits(s, limits, r).velocity
                   for s, r in zip(segments, checked.tilt_per_parameter, strict=True)]
        too_fast = checked.peak_parameter_speed > np.asarray(allowed) * (1.0 + RATE_TOLERANCE)
        excess = _excess(checked.samples, limits, task_period_s, len(segments))
        over = excess > 1.0 + RATE_TOLERANCE
        if not (over.any() or too_fast.any()):
            break
        if retimes == RETIMES:
            if not over.any():
                break    # the rates hold: only the first-order estimate says otherwise
            worst = int(np.argmax(excess))
            item = segments[worst].waypoint_index
            infeasible = InfeasibleSample(
                float(timed.start_times_s[worst]), item, spec.describe_item(item), "rate",
                0.0, None, f"on the way to {spec.describe_item(item)} a tilt or P_agr rate "
                f"stays {excess[worst]:.2f} times its limit after {RETIMES} slow-downs")
            break
        retimes += 1
        seg_limits = [_slowed(lim, cap if fast else math.inf,
                              lim.velocity / (r * (1.0 + RATE_TOLERANCE)) if o else math.inf)
                      for lim, cap, fast, r, o in zip(seg_limits, allowed, too_fast, excess,
                                                      over, strict=True)]
    if infeasible is None:
        timed = timed.with_grid(task_period_s, checked.goals)
    return Plan(spec, approach, tilts0, timed, limits, infeasible, checked.samples,
                _peaks(checked, task_period_s), float(task_period_s), retimes,
                time.perf_counter() - started)


def _slowed(limits: SegmentLimits, *speeds: float) -> SegmentLimits:
    """``limits`` with the speed lowered to the lowest of ``speeds`` (if any is lower)."""
    speed = min(limits.velocity, *speeds)
    if speed >= limits.velocity:
        return limits
    return SegmentLimits(speed, limits.acceleration, limits.jerk)


__all__ = ["CENTRIPETAL_SHARE", "JACOBIAN_SAMPLE_M", "RATE_TOLERANCE", "RETIMES",
           "InfeasibleSample", "Plan", "PlanPeaks", "PlanSamples", "plan"]
