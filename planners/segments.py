"""Geometric pieces of a task-space path: lines and arcs of the tip, with attitude and stiffness.

A :class:`Segment` is one piece between two path states. Its tip position runs along a
:class:`Line` or an :class:`Arc`, parameterised by the arc length ``s`` in ``[0, L]`` [m]. A
segment whose tip does not move (it only turns the tool, changes the stiffness, or dwells)
is parameterised by its fraction ``s`` in ``[0, 1]`` instead (:attr:`Segment.moves_tip`).

Along the segment, at the fraction ``u = s / L``:

- orientation (pose goals): the SO(3) geodesic ``R(u) = R_0 exp(u log(R_0^T R_1))``
  (Pinocchio's ``log3`` / ``exp3``), so a straight line in SE3 is the straight position line
  plus this geodesic;
- pointing axis (axis goals): the great-circle slerp of :func:`~pneutrunk.planners.path.slerp_axis`;
- stiffness: every module's ``P_agr`` linearly from the start's to the end's [bar].

:meth:`Segment.goal_at` returns the goal of :mod:`pneutrunk.cascade.goals` the resolver solves
there, with the stiffness as its ``stiffness_bar`` request.
"""

from __future__ import annotations

import functools
import math
from dataclasses import dataclass
from typing import Literal

import numpy as np
import pinocchio as pin

from pneutrunk.cascade.goals import AxisGoal, Goal, PoseGoal, PositionGoal
from pneutrunk.planners.errors import PathError
from pneutrunk.planners.path import slerp_axis

#: Below this [m] a segment does not move the tip.
STILL_M = 1e-9

GoalKind = Literal["position", "pose", "axis"]


@dataclass(frozen=True)
class Line:
    """Straight tip line.

    Attributes:
        start_m: Start position ``(3,)`` [m].
        end_m: End position ``(3,)`` [m].
    """

    start_m: np.ndarray
    end_m: np.ndarray

    @functools.cached_property
    def length_m(self) -> float:
        """Length [m]."""
        return float(np.linalg.norm(self.end_m - self.start_m))

    @property
    def radius_m(self) -> float:
        """Radius of curvature [m] (``inf``: straight)."""
        return math.inf

    def position_m(self, s_m: float) -> np.ndarray:
        """Position at arc length ``s_m`` [m] from the start."""
        length = self.length_m
        if length < STILL_M:
            return self.start_m.copy()
        return self.start_m + (s_m / length) * (self.end_m - self.start_m)

    def direction(self, s_m: float) -> np.ndarray:
        """Unit tangent at ``s_m`` (zero for a line of no length)."""
        length = self.length_m
        return (self.end_m - self.start_m) / length if length >= STILL_M else np.zeros(3)


@dataclass(frozen=True)
class Arc:
    """Circular tip arc about an axis through a centre (a full turn is a circle).

    Attributes:
        center_m: Centre ``(3,)`` [m].
        start_m: Start position ``(3,)`` [m]; ``start_m - center_m`` is perpendicular to
            ``normal``.
        normal: Unit axis ``(3,)``; positive angles turn counter-clockwise about it.
        angle_rad: Turned angle [rad], signed.

    Raises:
        PathError: If the radius is zero, the normal is zero or not perpendicular to the
            radius, or the angle is zero or not finite.
    """

    center_m: np.ndarray
    start_m: np.ndarray
    normal: np.ndarray
    angle_rad: float

    def __post_init__(self) -> None:
        radius = self.start_m - self.center_m
        r = float(np.linalg.norm(radius))
        n = float(np.linalg.norm(self.normal))
        if r < 1e-6 or n < 1e-9:
            raise PathError(f"arc needs a radius > 1 um and a non-zero normal, got radius "
                            f"{r * 1e3:.4g} mm")
        normal = self.normal / n
        if abs(float(radius @ normal)) > 1e-6 * max(r, 1.0):
            raise PathError("arc normal must be perpendicular to the start's radius "
                            "(the start point lies in the arc's plane)")
        if not (math.isfinite(self.angle_rad) and abs(self.angle_rad) > 1e-9):
            raise PathError(f"arc angle must be finite and non-zero, got {self.angle_rad}")
        object.__setattr__(self, "normal", normal)

    @functools.cached_property
    def radius_m(self) -> float:
        """Radius [m]."""
        return float(np.linalg.norm(self.start_m - self.center_m))

    @functools.cached_property
    def length_m(self) -> float:
        """Length [m]."""
        return self.radius_m * abs(self.angle_rad)

    @property
    def end_m(self) -> np.ndarray:
        """End position [m]."""
        return self.position_m(self.length_m)

    @functools.cached_property
    def _basis(self) -> tuple[np.ndarray, np.ndarray]:
        """The start's radius ``r0`` and ``n x r0``: the plane of the arc [m]."""
        radius = self.start_m - self.center_m
        return radius, np.cross(self.normal, radius)

    def position_m(self, s_m: float) -> np.ndarray:
        """Position at arc length ``s_m`` [m] from the start.

        The rotation about ``n`` by the turned angle applied to ``r0`` (perpendicular to
        ``n``): ``r0 cos(turn) + (n x r0) sin(turn)``, Rodrigues' formula without its axial
        term (a fifth of ``exp3`` and a matrix product; the samples of every path call it).
        """
        turn = self.angle_rad * (s_m / self.length_m)
        radius, across = self._basis
        return self.center_m + math.cos(turn) * radius + math.sin(turn) * across

    def direction(self, s_m: float) -> np.ndarray:
        """Unit tangent at ``s_m`` (the derivative of :meth:`position_m` over its length)."""
        turn = self.angle_rad * (s_m / self.length_m)
        radius, across = self._basis
        tangent = (math.cos(turn) * across - math.sin(turn) * radius) / self.radius_m
        return tangent * math.copysign(1.0, self.angle_rad)


Curve = Line | Arc


@dataclass(frozen=True)
class Attitude:
    """What a path state asks for besides the tip position.

    Attributes:
        rotation: Tool orientation ``R_world_tool`` (3 x 3): the target of pose goals and
            the start of the next orientation geodesic.
        axis: Pointing direction of the tool axis in the world (axis goals).
        stiffness_bar: ``P_agr`` of every module ``(N,)`` [bar].
    """

    rotation: np.ndarray
    axis: np.ndarray
    stiffness_bar: np.ndarray


@dataclass(frozen=True)
class GoalTemplate:
    """The goal kind a segment builds and the fields its samples share.

    Attributes:
        kind: ``position``, ``pose`` or ``axis``.
        frame: Goal frame of the chain model.
        tool_axis: The frame's axis that points (axis goals).
    """

    kind: GoalKind = "position"
    frame: str = "tip"
    tool_axis: tuple[float, float, float] = (0.0, 0.0, 1.0)


@dataclass(frozen=True)
class Segment:
    """One piece of a path: a curve of the tip, with attitude and stiffness alongside.

    Attributes:
        curve: The tip's line or arc.
        start: Attitude at the start.
        end: Attitude at the end (reached at the end of the curve).
        template: Kind and shared fields of the goals.
        waypoint_index: Index of the path item (waypoint or arc) this segment leads to.
        duration_s: Requested duration [s] (``None``: as fast as the limits allow); the
            timing takes the longer of this and the fastest.
        blend: True for the arc the planner put between two lines at a blended waypoint.
    """

    curve: Curve
    start: Attitude
    end: Attitude
    template: GoalTemplate
    waypoint_index: int
    duration_s: float | None = None
    blend: bool = False

    @functools.cached_property
    def _delta_rotation(self) -> np.ndarray:
        """``log(R_0^T R_1)``: the orientation geodesic's axis times its angle [rad]."""
        return pin.log3(self.start.rotation.T @ self.end.rotation)

    @functools.cached_property
    def moves_tip(self) -> bool:
        """Whether the tip travels (then ``s`` is arc length [m], else a fraction [1])."""
        return self.curve.length_m >= STILL_M

    @functools.cached_property
    def parameter_length(self) -> float:
        """Length ``L`` of the parameter: arc length [m], or 1 for a still tip."""
        return self.curve.length_m if self.moves_tip else 1.0

    @property
    def changes(self) -> bool:
        """Whether anything changes along the segment (tip, attitude or stiffness)."""
        return (self.moves_tip or float(np.linalg.norm(self._delta_rotation)) > 1e-9
                or float(np.linalg.norm(self.end.axis - self.start.axis)) > 1e-9
                or float(np.max(np.abs(self.end.stiffness_bar - self.start.stiffness_bar),
                                initial=0.0)) > 1e-9)

    def fraction(self, s: float) -> float:
        """Fraction ``u`` in ``[0, 1]`` at parameter ``s``."""
        return min(max(s / self.parameter_length, 0.0), 1.0)

    def position_m(self, s: float) -> np.ndarray:
        """Tip position at parameter ``s`` [m]."""
        return self.curve.position_m(self.fraction(s) * self.curve.length_m)

    def rotation(self, s: float) -> np.ndarray:
        """Orientation on the geodesic at parameter ``s``."""
        return self.start.rotation @ pin.exp3(self.fraction(s) * self._delta_rotation)

    def stiffness_bar(self, s: float) -> np.ndarray:
        """``P_agr`` of every module at parameter ``s`` [bar]."""
        u = self.fraction(s)
        return self.start.stiffness_bar + u * (self.end.stiffness_bar - self.start.stiffness_bar)

    def angular_rate_per_parameter(self) -> np.ndarray:
        """World angular velocity of the tool per unit of ``s`` ``(3,)`` [rad/m or rad].

        Pose goals turn along the geodesic at ``R_0 log(R_0^T R_1) / L``; axis goals turn
        the axis about ``a_0 x a_1`` at its angle over ``L``.
        """
        length = self.parameter_length
        if self.template.kind == "pose":
            return self.start.rotation @ self._delta_rotation / length
        if self.template.kind == "axis":
            a0, a1 = self.start.axis, self.end.axis
            cross = np.cross(a0, a1)
            sin_angle = float(np.linalg.norm(cross))
            if sin_angle < 1e-12:
                return np.zeros(3)
            return cross / sin_angle * math.atan2(sin_angle, float(a0 @ a1)) / length
        return np.zeros(3)

    @functools.cached_property
    def _held_stiffness(self) -> tuple[float, ...] | None:
        """The ``P_agr`` request of every sample when the segment keeps it (else ``None``)."""
        if np.array_equal(self.start.stiffness_bar, self.end.stiffness_bar):
            return tuple(np.asarray(self.start.stiffness_bar, dtype=float).tolist())
        return None

    def goal_at(self, s: float) -> Goal:
        """The resolver's goal at parameter ``s``, with its stiffness request."""
        position = tuple(self.position_m(s).tolist())
        stiffness = self._held_stiffness
        if stiffness is None:
            stiffness = tuple(self.stiffness_bar(s).tolist())
        t = self.template
        if t.kind == "pose":
            return PoseGoal(position, rotation=self.rotation(s), frame=t.frame,
                            stiffness_bar=stiffness)
        if t.kind == "axis":
            axis = slerp_axis(self.start.axis, self.end.axis, self.fraction(s))
            return AxisGoal(position, axis=tuple(axis.tolist()), tool_axis=t.tool_axis,
                            frame=t.frame, stiffness_bar=stiffness)
        return PositionGoal(position, frame=t.frame, stiffness_bar=stiffness)


__all__ = ["STILL_M", "Arc", "Attitude", "Curve", "GoalKind", "GoalTemplate", "Line",
           "Segment"]
