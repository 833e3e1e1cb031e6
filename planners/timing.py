"""Time scaling of a segment chain with ``ruckig``: the timed reference the runtime follows.

Each segment's parameter ``s`` (arc length [m], or the fraction [1] of a segment that does not
move the tip) gets a time-optimal, jerk-limited profile from ``ruckig`` (1 degree of freedom:
``s`` from 0 to ``L``, from the entry speed to the exit speed, zero acceleration at both
ends, never backwards: ``min_velocity = 0``) under the segment's :class:`SegmentLimits`. A
requested segment duration is ruckig's ``minimum_duration``.

Junction speeds: zero at both ends of the path and wherever the tip's direction jumps or a
segment does not move the tip; elsewhere (a line into its blend arc, arc into arc) the lower
of the two segments' speed limits. Where ruckig finds no profile (a short segment cannot
brake from its entry speed to its exit speed), the higher of its two junction speeds is
lowered and the chain timed again. A path-wide ``minimum_duration_s`` slows every segment by
the same factor.

:class:`TimedPath` is the timed reference: ``reference(t_s) -> Goal`` and ``duration_s``, the
runtime's ``TaskReference``; ``plan()`` stores the goals of its task-period samples in it so a
control tick on that grid only looks one up.
"""

from __future__ import annotations

import bisect
from collections.abc import Sequence
from dataclasses import dataclass, field

import numpy as np
from ruckig import InputParameter, Ruckig, RuckigError, Trajectory

from pneutrunk.cascade.goals import Goal
from pneutrunk.planners.errors import TimingError
from pneutrunk.planners.segments import Segment

#: Junction speeds are lowered by this factor per failed attempt [1].
_LOWER_BY = 0.7
_MAX_ATTEMPTS = 200
#: Tangent directions closer than this [1, cosine distance] count as continuous.
_TANGENT_TOL = 1e-6
#: Times within this of a stored sample [s] use it.
_GRID_TOL_S = 1e-6


@dataclass(frozen=True)
class SegmentLimits:
    """Limits of the path parameter on one segment (units of ``s``: m, or 1 for a still tip).

    Attributes:
        velocity: Largest ``ds/dt`` [m/s or 1/s].
        acceleration: Largest ``|d2s/dt2|`` [m/s^2 or 1/s^2].
        jerk: Largest ``|d3s/dt3|`` [m/s^3 or 1/s^3].
    """

    velocity: float
    acceleration: float
    jerk: float


def _profile(length: float, v_in: float, v_out: float, limits: SegmentLimits,
             minimum_duration_s: float | None) -> Trajectory:
    """Ruckig's profile of one segment (raises ``RuckigError`` when none exists)."""
    inp = InputParameter(1)
    inp.current_position = [0.0]
    inp.current_velocity = [v_in]
    inp.current_acceleration = [0.0]
    inp.target_position = [length]
    inp.target_velocity = [v_out]
    inp.target_acceleration = [0.0]
    inp.max_velocity = [limits.velocity]
    inp.min_velocity = [0.0]           # the path never runs backwards
    inp.max_acceleration = [limits.acceleration]
    inp.max_jerk = [limits.jerk]
    if minimum_duration_s is not None:
        inp.minimum_duration = float(minimum_duration_s)
    trajectory = Trajectory(1)
    Ruckig(1).calculate(inp, trajectory)
    return trajectory


def _junction_speeds(segments: Sequence[Segment], limits: Sequence[SegmentLimits]) -> np.ndarray:
    """Highest speed allowed at every junction (0 at the ends and at kinks)."""
    speeds = np.zeros(len(segments) + 1)
    for i in range(1, len(segments)):
        a, b = segments[i - 1], segments[i]
        if not (a.moves_tip and b.moves_tip):
            continue
        t_a = a.curve.direction(a.curve.length_m)
        t_b = b.curve.direction(0.0)
        if 1.0 - float(t_a @ t_b) < _TANGENT_TOL:
            speeds[i] = min(limits[i - 1].velocity, limits[i].velocity)
    return speeds


@dataclass(frozen=True)
class TimedPath:
    """The timed reference: a goal for every time of the path.

    Attributes:
        segments: The segments, in order.
        trajectories: Ruckig's profile of each segment's parameter.
        start_times_s: When each segment starts [s].
        duration_s: When the path ends [s]; from then on the last goal holds.
        grid_period_s: Period of the stored samples [s] (``None``: none stored).
        grid_goals: Goals at ``k * grid_period_s`` for ``k = 0, 1, ...`` (from ``plan()``).
    """

    segments: tuple[Segment, ...]
    trajectories: tuple[Trajectory, ...]
    start_times_s: tuple[float, ...]
    duration_s: float
    grid_period_s: float | None = None
    grid_goals: tuple[Goal, ...] = ()
    _final: Goal = field(init=False, repr=False, compare=False)

    def __post_init__(self) -> None:
        last = self.segments[-1]
        object.__setattr__(self, "_final", last.goal_at(last.parameter_length))

    def locate(self, t_s: float) -> tuple[int, float, float, float]:
        """``(segment index, s, ds/dt, d2s/dt2)`` at time ``t_s`` [s] (clamped to the path)."""
        t = min(max(t_s, 0.0), self.duration_s)
        i = max(0, min(bisect.bisect_right(self.start_times_s, t) - 1, len(self.segments) - 1))
        local = min(t - self.start_times_s[i], self.trajectories[i].duration)
        p, v, a = self.trajectories[i].at_time(local)
        length = self.segments[i].parameter_length
        return i, min(max(p[0], 0.0), length), v[0], a[0]

    @property
    def final_goal(self) -> Goal:
        """The goal at the end of the path, which holds from ``duration_s`` on."""
        return self._final

    def segment_index(self, t_s: float) -> int:
        """Index of the segment the path is on at ``t_s`` [s]."""
        return self.locate(t_s)[0]

    def tip_speed_m_s(self, t_s: float) -> float:
        """Tip speed of the reference at ``t_s`` [m/s] (zero where the tip stands still)."""
        i, _, v, _ = self.locate(t_s)
        return float(v) if self.segments[i].moves_tip else 0.0

    def evaluate(self, t_s: float) -> Goal:
        """The goal at ``t_s`` [s], computed (no stored sample)."""
        if t_s >= self.duration_s:
            return self._final
        i, s, _, _ = self.locate(t_s)
        return self.segments[i].goal_at(s)

    def __call__(self, t_s: float) -> Goal:
        """The task reference: the goal to resolve at ``t_s`` [s] from the start."""
        if self.grid_period_s is not None:
            k = round(t_s / self.grid_period_s)
            if 0 <= k < len(self.grid_goals) and abs(t_s - k * self.grid_period_s) < _GRID_TOL_S:
                return self.grid_goals[k]
        return self.evaluate(t_s)

    def with_grid(self, period_s: float, goals: Sequence[Goal]) -> TimedPath:
        """The same path with the goals of its samples every ``period_s`` [s] stored."""
        return TimedPath(self.segments, self.trajectories, self.start_times_s,
                         self.duration_s, float(period_s), tuple(goals))


def time_segments(segments: Sequence[Segment], limits: Sequence[SegmentLimits],
                  minimum_duration_s: float | None = None) -> TimedPath:
    """Time-optimal jerk-limited timing of the segments (see the module docstring).

    Args:
        segments: The segments, in order.
        limits: Parameter limits of each segment.
        minimum_duration_s: Stretch the whole path to at least this long [s].

    Raises:
        TimingError: If ruckig finds no profile even from rest to rest.
    """
    if len(segments) != len(limits) or not segments:
        raise TimingError(f"{len(segments)} segments with {len(limits)} limits")
    speeds = _junction_speeds(segments, limits)
    requested = [s.duration_s for s in segments]
    trajectories = _time_with(segments, limits, speeds, requested)
    total = sum(t.duration for t in trajectories)
    if minimum_duration_s is not None and total < minimum_duration_s:
        factor = total / minimum_duration_s
        stretched = [t.duration / factor for t in trajectories]
        trajectories = _time_with(segments, limits, speeds * factor, stretched)
    starts = np.concatenate(([0.0], np.cumsum([t.duration for t in trajectories])))
    return TimedPath(tuple(segments), tuple(trajectories), tuple(starts[:-1].tolist()),
                     float(starts[-1]))


def _time_with(segments: Sequence[Segment], limits: Sequence[SegmentLimits],
               speeds: np.ndarray, durations: Sequence[float | None]) -> list[Trajectory]:
    speeds = speeds.copy()
    for _ in range(_MAX_ATTEMPTS):
        out: list[Trajectory] = []
        for i, (segment, lim) in enumerate(zip(segments, limits, strict=True)):
            try:
                out.append(_profile(segment.parameter_length, speeds[i], speeds[i + 1], lim,
                                    durations[i]))
            except RuckigError:
                j = i if speeds[i] >= speeds[i + 1] else i + 1
                if speeds[j] == 0.0:
                    raise TimingError(f"ruckig found no profile for segment {i + 1} from rest "
                                      f"to rest (limits {lim})") from None
                speeds[j] = speeds[j] * _LOWER_BY if speeds[j] > 1e-6 else 0.0
                break
        else:
            return out
    raise TimingError(f"no junction speeds found in {_MAX_ATTEMPTS} attempts")


__all__ = ["SegmentLimits", "TimedPath", "time_segments"]
