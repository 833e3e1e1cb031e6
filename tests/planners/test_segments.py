"""Segments: lines and arcs of the tip, the orientation geodesic, the axis slerp, stiffness."""

from __future__ import annotations

import math

import numpy as np
import pinocchio as pin
import pytest

from pneutrunk.cascade.goals import AxisGoal, PoseGoal, PositionGoal
from pneutrunk.planners.errors import PathError
from pneutrunk.planners.segments import Arc, Attitude, GoalTemplate, Line, Segment

R0 = pin.rpy.rpyToMatrix(0.05, -0.03, 0.1)
R1 = pin.rpy.rpyToMatrix(-0.08, 0.06, -0.2)


def _segment(curve, kind: str = "position") -> Segment:
    start = Attitude(R0, R0[:, 2].copy(), np.array([9.0, 8.0]))
    end = Attitude(R1, R1[:, 2].copy(), np.array([10.0, 6.0]))
    return Segment(curve, start, end, GoalTemplate(kind), waypoint_index=0)


def test_line_runs_straight_at_unit_speed_of_its_parameter() -> None:
    line = Line(np.array([0.0, 0.0, 0.5]), np.array([0.03, 0.04, 0.5]))
    assert line.length_m == pytest.approx(0.05)
    np.testing.assert_allclose(line.position_m(0.025), [0.015, 0.02, 0.5])
    np.testing.assert_allclose(line.direction(0.0), [0.6, 0.8, 0.0])


@pytest.mark.parametrize("angle_deg", [90.0, -250.0, 360.0])
def test_arc_keeps_its_radius_and_its_tangent_is_the_derivative(angle_deg: float) -> None:
    arc = Arc(np.array([0.0, 0.0, 0.4]), np.array([0.015, 0.0, 0.4]), np.array([0.0, 0.0, 2.0]),
              math.radians(angle_deg))
    assert arc.length_m == pytest.approx(0.015 * math.radians(abs(angle_deg)))
    for s in np.linspace(0.0, arc.length_m, 7):
        assert np.linalg.norm(arc.position_m(s) - arc.center_m) == pytest.approx(0.015)
        h = 1e-7
        numeric = (arc.position_m(s + h) - arc.position_m(s - h)) / (2 * h)
        np.testing.assert_allclose(arc.direction(s), numeric, atol=1e-6)
    if angle_deg == 360.0:
        np.testing.assert_allclose(arc.end_m, arc.start_m, atol=1e-12)


def test_arc_out_of_its_plane_or_degenerate_is_refused() -> None:
    with pytest.raises(PathError, match="perpendicular"):
        Arc(np.zeros(3), np.array([0.01, 0.0, 0.001]), np.array([0.0, 0.0, 1.0]), 1.0)
    with pytest.raises(PathError, match="radius"):
        Arc(np.zeros(3), np.zeros(3), np.array([0.0, 0.0, 1.0]), 1.0)
    with pytest.raises(PathError, match="angle"):
        Arc(np.zeros(3), np.array([0.01, 0.0, 0.0]), np.array([0.0, 0.0, 1.0]), 0.0)


def test_pose_samples_follow_the_geodesic_and_stiffness_is_linear() -> None:
    segment = _segment(Line(np.array([0.0, 0.0, 0.5]), np.array([0.02, 0.0, 0.49])), "pose")
    total = pin.log3(R0.T @ R1)
    for u in (0.0, 0.3, 1.0):
        goal = segment.goal_at(u * segment.parameter_length)
        assert isinstance(goal, PoseGoal)
        np.testing.assert_allclose(pin.log3(R0.T @ goal.rotation), u * total, atol=1e-12)
        np.testing.assert_allclose(goal.stiffness_bar, [9.0 + u, 8.0 - 2.0 * u])


def test_axis_samples_slerp_and_position_goals_carry_the_stiffness() -> None:
    curve = Line(np.array([0.0, 0.0, 0.5]), np.array([0.0, 0.01, 0.5]))
    axis_goal = _segment(curve, "axis").goal_at(0.005)
    assert isinstance(axis_goal, AxisGoal)
    angle = lambda a, b: math.acos(np.clip(np.dot(a, b), -1.0, 1.0))  # noqa: E731
    assert angle(axis_goal.axis, R0[:, 2]) == pytest.approx(0.5 * angle(R0[:, 2], R1[:, 2]))
    position_goal = _segment(curve).goal_at(0.01)
    assert isinstance(position_goal, PositionGoal)
    assert position_goal.stiffness_bar == (10.0, 6.0)


def test_angular_rate_per_parameter_matches_finite_differences() -> None:
    segment = _segment(Line(np.array([0.0, 0.0, 0.5]), np.array([0.02, 0.0, 0.49])), "pose")
    s, h = 0.4 * segment.parameter_length, 1e-6
    numeric = pin.log3(segment.rotation(s + h) @ segment.rotation(s - h).T) / (2 * h)
    np.testing.assert_allclose(segment.angular_rate_per_parameter(), numeric, rtol=1e-5)


def test_a_still_segment_is_parameterised_by_its_fraction() -> None:
    point = np.array([0.0, 0.0, 0.5])
    segment = _segment(Line(point, point.copy()))
    assert not segment.moves_tip and segment.parameter_length == 1.0 and segment.changes
    np.testing.assert_allclose(segment.stiffness_bar(0.5), [9.5, 7.0])
