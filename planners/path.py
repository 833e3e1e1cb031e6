"""The straight task-space path to one goal, timed by the minimum-jerk profile.

:class:`MinimumJerkPath` goes from the tool pose ``T_0`` at the start to a goal of
:mod:`pneutrunk.cascade.goals` in ``D`` seconds. Its progress is the minimum-jerk profile of the
normalised time ``tau = t / D`` (clamped to ``[0, 1]``)::

    s(tau) = 10 tau^3 - 15 tau^4 + 6 tau^5        ds/dt = 30 tau^2 (1 - tau)^2 / D

so the path starts and ends at rest with zero acceleration. At progress ``s``:

- position: the straight line ``p(s) = p_0 + s (p_goal - p_0)``;
- orientation (pose goals): the SO(3) geodesic ``R(s) = R_0 exp(s log(R_0^T R_goal))``
  (Pinocchio's ``log3`` / ``exp3``);
- pointing axis (axis goals): the great-circle slerp from the start's tool axis
  ``a_0 = R_0 a_tool`` to the goal axis.

Each sample is the goal itself with its position (and rotation or axis) replaced, so its
stiffness request and weights travel along; from ``t >= D`` on the path returns the goal itself.

The cascade runtime (:class:`~pneutrunk.cascade.runtime.runtime.Chain`) follows any *task
reference* (``reference(t_s) -> Goal`` with a ``duration_s``); this path is the default one it
builds for :meth:`~pneutrunk.cascade.runtime.runtime.Chain.move_to`, loaded by name so that
``cascade`` never imports ``planners`` (see ``DEFAULT_PATH_PLANNER`` there). Calling the class,
``MinimumJerkPath(start, goal, duration_s)``, is the runtime's ``PathPlanner`` signature.
"""

from __future__ import annotations

import dataclasses
import math
from dataclasses import dataclass

import numpy as np
import pinocchio as pin

from pneutrunk.cascade.goals import AxisGoal, Goal, PoseGoal
from pneutrunk.planners.errors import PathError

#: Axes closer than this [rad-ish, the cross product's norm] count as parallel: no slerp.
_PARALLEL_AXES = 1e-12


def minimum_jerk(tau: float) -> float:
    """Minimum-jerk progress ``s`` in ``[0, 1]`` at normalised time ``tau`` (clamped)."""
    tau = min(max(tau, 0.0), 1.0)
    return tau * tau * tau * (10.0 - 15.0 * tau + 6.0 * tau * tau)


def minimum_jerk_rate(tau: float) -> float:
    """``ds/dtau`` of :func:`minimum_jerk` (zero outside ``[0, 1]``)."""
    if tau <= 0.0 or tau >= 1.0:
        return 0.0
    return 30.0 * tau * tau * (1.0 - tau) * (1.0 - tau)


def slerp_axis(start: np.ndarray, end: np.ndarray, s: float) -> np.ndarray:
    """Unit vector a fraction ``s`` of the way along the great circle from ``start`` to ``end``.

    Parallel (or antiparallel, where the circle is not unique) axes give ``end``.
    """
    cross = np.cross(start, end)
    sin_angle = float(np.linalg.norm(cross))
    if sin_angle < _PARALLEL_AXES:
        return np.array(end, dtype=float)
    angle = math.atan2(sin_angle, float(start @ end))
    return pin.exp3(cross / sin_angle * angle * s) @ start


@dataclass(frozen=True)
class MinimumJerkPath:
    """Straight SE3 path from a start pose to a goal, minimum-jerk in time.

    Args:
        start: Tool pose ``T_world_tip`` at ``t = 0``.
        goal: Position, pose or axis goal reached at ``t = duration_s``.
        duration_s: Duration ``D`` [s].

    Raises:
        PathError: If ``duration_s`` is not finite and positive.
    """

    start: pin.SE3
    goal: Goal
    duration_s: float

    def __post_init__(self) -> None:
        if not (math.isfinite(self.duration_s) and self.duration_s > 0.0):
            raise PathError(f"duration_s must be finite and > 0, got {self.duration_s}")

    def progress(self, t_s: float) -> float:
        """Path progress ``s(t)`` in ``[0, 1]`` at time ``t_s`` [s] from the start."""
        return minimum_jerk(t_s / self.duration_s)

    def progress_rate(self, t_s: float) -> float:
        """``ds/dt`` [1/s] at ``t_s`` [s]; zero at both ends."""
        return minimum_jerk_rate(t_s / self.duration_s) / self.duration_s

    def position_m(self, s: float) -> np.ndarray:
        """Tool position at progress ``s`` [m]."""
        p0 = self.start.translation
        return p0 + s * (np.asarray(self.goal.position_m) - p0)

    def velocity_m_s(self, t_s: float) -> np.ndarray:
        """Tool linear velocity along the path at ``t_s`` [m/s]."""
        delta = np.asarray(self.goal.position_m) - self.start.translation
        return self.progress_rate(t_s) * delta

    def goal_at_progress(self, s: float) -> Goal:
        """The goal of the path point at progress ``s`` (``s >= 1``: the goal itself)."""
        goal = self.goal
        if s >= 1.0:
            return goal
        position = tuple(self.position_m(s))
        if isinstance(goal, PoseGoal):
            r0 = self.start.rotation
            rotation = r0 @ pin.exp3(s * pin.log3(r0.T @ goal.rotation))
            return dataclasses.replace(goal, position_m=position, rotation=rotation)
        if isinstance(goal, AxisGoal):
            a0 = self.start.rotation @ np.asarray(goal.tool_axis)
            axis = tuple(slerp_axis(a0, np.asarray(goal.axis), s))
            return dataclasses.replace(goal, position_m=position, axis=axis)
        return dataclasses.replace(goal, position_m=position)

    def __call__(self, t_s: float) -> Goal:
        """The task reference: the goal to resolve at ``t_s`` [s] from the start."""
        return self.goal_at_progress(self.progress(t_s))


__all__ = ["MinimumJerkPath", "PathError", "minimum_jerk", "minimum_jerk_rate", "slerp_axis"]
