"""A path as a user writes it (waypoints and arcs) and the segments it becomes, with blends.

A :class:`PathSpec` is a start (the chain's current tool pose and stiffness, given when the
path is planned) followed by items:

- :class:`Waypoint`: go in a straight line to a position, pose or pointing axis (the goal
  kinds of :mod:`pneutrunk.cascade.goals`), with an optional stiffness, duration and blend;
- :class:`ArcMove`: turn about a centre by an angle (a full turn is a circle), keeping the
  attitude, with an optional stiffness and duration.

**Blending.** A waypoint with ``blend_m > 0`` between two lines is not passed through: the
two lines are cut ``d = r tan(theta / 2)`` short of it (``theta``: the turn between them) and
joined by the tangent arc of radius ``r`` (shrunk so that ``d`` is at most half of either
line), so the tip keeps moving through the corner instead of stopping there. The waypoint's
attitude and stiffness are reached where the blend starts and held along it. Without a blend
the path stops at a corner (a change of direction at speed would need infinite acceleration).

Positions are relative to the start's tip position when ``origin == "start"`` (default), in
the world otherwise; orientations and axes are always world directions.

**Approach.** A path may name a ``start`` waypoint: the chain first moves there point to point
(``Chain.move_to``) and the path is timed from there. The home pose of a chain (every tilt
zero) is singular (its tip cannot move along the chain's axis to first order), so a path in
the workspace is best entered this way rather than by a line out of home.
"""

from __future__ import annotations

import math
from dataclasses import dataclass, replace
from typing import Literal

import numpy as np
import pinocchio as pin

from pneutrunk.cascade.goals import AxisGoal, Goal, PoseGoal, PositionGoal
from pneutrunk.planners.errors import PathError
from pneutrunk.planners.limits import MotionLimits
from pneutrunk.planners.segments import (
    STILL_M,
    Arc,
    Attitude,
    GoalKind,
    GoalTemplate,
    Line,
    Segment,
)

#: Turns below this [rad] between two lines are straight on: nothing to blend.
_STRAIGHT_RAD = 1e-6


@dataclass(frozen=True)
class Waypoint:
    """Go in a straight line to a goal.

    Attributes:
        position_m: Tip position ``(3,)`` [m] (relative to the start with ``origin: start``).
        kind: ``position``, ``pose`` (then ``rotation``) or ``axis`` (then ``axis``).
        rotation: Tool orientation ``R_world_tool`` (pose waypoints).
        axis: World direction of ``tool_axis`` (axis waypoints).
        tool_axis: The tool's pointing axis in its frame.
        stiffness_bar: ``P_agr`` per module reached here ``(N,)`` [bar] (``None``: keep).
        duration_s: Time to get here from the previous item [s] (``None``: as fast as the
            limits allow; otherwise the longer of the two).
        blend_m: Blend radius at this waypoint [m] (0: stop here).
        line: Line of the YAML file that declared it (for messages).
    """

    position_m: tuple[float, float, float]
    kind: GoalKind = "position"
    rotation: np.ndarray | None = None
    axis: tuple[float, float, float] | None = None
    tool_axis: tuple[float, float, float] = (0.0, 0.0, 1.0)
    stiffness_bar: tuple[float, ...] | None = None
    duration_s: float | None = None
    blend_m: float = 0.0
    line: int | None = None


@dataclass(frozen=True)
class ArcMove:
    """Turn the tip about a centre, keeping the attitude.

    Attributes:
        center_m: Centre ``(3,)`` [m] (relative to the start with ``origin: start``).
        angle_rad: Angle to turn [rad], signed (counter-clockwise about ``normal``).
        normal: Axis of the turn (default +z, a horizontal circle).
        stiffness_bar: ``P_agr`` per module at the end ``(N,)`` [bar] (``None``: keep).
        duration_s: Time for the arc [s] (``None``: as fast as the limits allow).
        line: Line of the YAML file that declared it.
    """

    center_m: tuple[float, float, float]
    angle_rad: float
    normal: tuple[float, float, float] = (0.0, 0.0, 1.0)
    stiffness_bar: tuple[float, ...] | None = None
    duration_s: float | None = None
    line: int | None = None


PathItem = Waypoint | ArcMove


@dataclass(frozen=True)
class PathSpec:
    """A path to plan: items after the start, limits, timing requests.

    Attributes:
        items: Waypoints and arcs, in order.
        start: Where to move point to point before the path (``None``: the path starts
            where the chain is).
        limits: Motion limits.
        origin: ``start`` (positions relative to the start's tip position) or ``world``.
        frame: Goal frame of the chain model.
        minimum_duration_s: Stretch the whole path to at least this long [s] (``None``:
            time-optimal).
        tolerance_mm: A sample the resolver leaves farther than this from its position
            refuses the path [mm]. The resolver's own tolerance (0.01 mm by default) is a
            convergence threshold; a sample it ends within a tenth of a millimetre of is
            followable when the closed loop tracks to millimetres.
        tolerance_deg: The same for the orientation (pose, axis goals) [deg].
        name: Name for reports.
        source: File it was read from (``None``: built in code).
    """

    items: tuple[PathItem, ...]
    start: Waypoint | None = None
    limits: MotionLimits = MotionLimits()
    origin: Literal["start", "world"] = "start"
    frame: str = "tip"
    minimum_duration_s: float | None = None
    tolerance_mm: float = 0.1
    tolerance_deg: float = 0.1
    name: str = "path"
    source: str | None = None

    def anchored(self, origin_m: np.ndarray) -> PathSpec:
        """The same path in world coordinates.

        Positions relative to the start move by ``origin_m`` ``(3,)`` [m], the start's tip
        position; a world path is returned as it is.
        """
        if self.origin == "world":
            return self
        offset = np.asarray(origin_m, dtype=float)

        def moved(item: PathItem | None) -> PathItem | None:
            if isinstance(item, Waypoint):
                return replace(item, position_m=tuple((offset + item.position_m).tolist()))
            if isinstance(item, ArcMove):
                return replace(item, center_m=tuple((offset + item.center_m).tolist()))
            return None

        return replace(self, items=tuple(moved(i) for i in self.items),
                       start=moved(self.start), origin="world")

    def describe_item(self, index: int) -> str:
        """``waypoint 3 (path.yaml:12)``: how messages name item ``index``."""
        item = self.items[index]
        what = "arc" if isinstance(item, ArcMove) else "waypoint"
        where = f" ({self.source or '<path>'}:{item.line})" if item.line is not None else ""
        return f"{what} {index + 1}{where}"


def waypoint_goal(waypoint: Waypoint, frame: str, stiffness_bar: np.ndarray) -> Goal:
    """The resolver goal of a waypoint in world coordinates (its stiffness, or the given)."""
    stiffness = tuple(_stiffness(waypoint.stiffness_bar, np.asarray(stiffness_bar)).tolist())
    if waypoint.kind == "pose":
        return PoseGoal(waypoint.position_m, rotation=np.asarray(waypoint.rotation),
                        frame=frame, stiffness_bar=stiffness)
    if waypoint.kind == "axis":
        return AxisGoal(waypoint.position_m, axis=waypoint.axis, tool_axis=waypoint.tool_axis,
                        frame=frame, stiffness_bar=stiffness)
    return PositionGoal(waypoint.position_m, frame=frame, stiffness_bar=stiffness)


def _stiffness(requested: tuple[float, ...] | None, current: np.ndarray) -> np.ndarray:
    if requested is None:
        return current
    values = np.asarray(requested, dtype=float).ravel()
    if values.size == 1:
        return np.full(current.size, float(values[0]))
    if values.size != current.size:
        raise PathError(f"stiffness_bar has {values.size} values for {current.size} modules "
                        "(give one for all, or one per module)")
    return values


def _segments_of_items(spec: PathSpec, start: pin.SE3,
                       start_stiffness_bar: np.ndarray) -> list[Segment]:
    """One line or arc per item, before blending."""
    offset = start.translation if spec.origin == "start" else np.zeros(3)
    position = start.translation.copy()
    attitude = Attitude(start.rotation.copy(), start.rotation[:, 2].copy(),
                        np.asarray(start_stiffness_bar, dtype=float).copy())
    template = GoalTemplate("position", spec.frame)
    out: list[Segment] = []
    for index, item in enumerate(spec.items):
        stiffness = _stiffness(item.stiffness_bar, attitude.stiffness_bar)
        if isinstance(item, Waypoint):
            end_position = offset + np.asarray(item.position_m, dtype=float)
            rotation, axis = attitude.rotation, attitude.axis
            if item.kind == "pose":
                rotation = np.asarray(item.rotation, dtype=float)
                axis = rotation @ np.asarray(item.tool_axis, dtype=float)
            elif item.kind == "axis":
                axis = np.asarray(item.axis, dtype=float) / np.linalg.norm(item.axis)
            template = GoalTemplate(item.kind, spec.frame, tuple(item.tool_axis))
            curve = Line(position, end_position)
        else:
            center = offset + np.asarray(item.center_m, dtype=float)
            curve = Arc(center, position, np.asarray(item.normal, dtype=float), item.angle_rad)
            end_position = curve.end_m
            rotation, axis = attitude.rotation, attitude.axis
        end = Attitude(rotation, axis, stiffness)
        segment = Segment(curve, attitude, end, template, index, item.duration_s)
        if segment.changes or item.duration_s is not None:
            out.append(segment)
        position, attitude = end_position, end
    if not out:
        raise PathError("the path does not move: every item is where the start is")
    return out


def _blend(incoming: Segment, outgoing: Segment,
           radius_m: float) -> tuple[Segment, Segment, Segment] | None:
    """The incoming line cut short, the blend arc and the outgoing line (``None``: no blend)."""
    if not (isinstance(incoming.curve, Line) and isinstance(outgoing.curve, Line)
            and incoming.moves_tip and outgoing.moves_tip):
        return None
    u_in, u_out = incoming.curve.direction(0.0), outgoing.curve.direction(0.0)
    turn = math.acos(min(max(float(u_in @ u_out), -1.0), 1.0))
    if turn < _STRAIGHT_RAD or turn > math.pi - _STRAIGHT_RAD:
        return None   # straight on: nothing to blend; a reversal cannot be blended
    half = math.tan(turn / 2.0)
    cut = min(radius_m * half, 0.5 * incoming.curve.length_m, 0.5 * outgoing.curve.length_m)
    radius = cut / half
    corner = incoming.curve.end_m
    arc_start, arc_end = corner - cut * u_in, corner + cut * u_out
    inward = u_out - (u_out @ u_in) * u_in
    inward /= np.linalg.norm(inward)
    arc = Arc(arc_start + radius * inward, arc_start, np.cross(u_in, u_out), turn)
    held = incoming.end
    return (replace(incoming, curve=Line(incoming.curve.start_m, arc_start)),
            Segment(arc, held, held, incoming.template, incoming.waypoint_index, blend=True),
            replace(outgoing, curve=Line(arc_end, outgoing.curve.end_m)))


def build_segments(spec: PathSpec, start: pin.SE3,
                   start_stiffness_bar: np.ndarray) -> tuple[Segment, ...]:
    """The segments of ``spec`` from the tool pose ``start``, with the corners blended.

    Args:
        spec: The path.
        start: Tool pose ``T_world_tool`` where the path starts.
        start_stiffness_bar: Every module's ``P_agr`` at the start ``(N,)`` [bar].

    Raises:
        PathError: If the path does not move, an arc is degenerate or a stiffness has the
            wrong number of values.
    """
    pieces = _segments_of_items(spec, start, start_stiffness_bar)
    out: list[Segment] = [pieces[0]]
    for nxt in pieces[1:]:
        previous = out[-1]
        item = spec.items[previous.waypoint_index]
        radius = item.blend_m if isinstance(item, Waypoint) else 0.0
        blended = _blend(previous, nxt, radius) if radius > 0.0 else None
        if blended is None:
            out.append(nxt)
        else:
            out[-1:] = list(blended)
    return tuple(s for s in out if s.changes or s.duration_s is not None
                 or s.curve.length_m >= STILL_M)


__all__ = ["ArcMove", "PathItem", "PathSpec", "Waypoint", "build_segments", "waypoint_goal"]
