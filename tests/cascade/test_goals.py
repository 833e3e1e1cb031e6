"""Goals: the orientation error an axis goal reports."""

from __future__ import annotations

import math

import numpy as np
import pinocchio as pin
import pytest

from pneutrunk.cascade.goals import AxisGoal


@pytest.mark.parametrize("angle_deg", [0.0, 1e-6, 0.5, 30.0, 90.0, 179.0, 180.0])
def test_an_axis_goal_reports_the_angle_between_the_axes(angle_deg):
    goal = AxisGoal((0.0, 0.0, 0.4), axis=(0.0, 0.0, 1.0), tool_axis=(0.0, 0.0, 1.0))
    pose = pin.SE3(pin.rpy.rpyToMatrix(math.radians(angle_deg), 0.0, 0.0), np.zeros(3))
    expected = math.radians(angle_deg)
    assert goal.orientation_error_rad(pose) == pytest.approx(expected, abs=1e-12)
    jac6 = np.zeros((6, 2))
    assert goal.error_term(pose, jac6).orientation_error_rad == pytest.approx(expected,
                                                                              abs=1e-12)
