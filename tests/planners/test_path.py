"""The minimum-jerk SE3 path: endpoints, monotone progress, rest at both ends, derivatives."""

from __future__ import annotations

import numpy as np
import pinocchio as pin
import pytest

from pneutrunk.cascade.goals import AxisGoal, PoseGoal, PositionGoal
from pneutrunk.planners.path import (
    MinimumJerkPath,
    PathError,
    minimum_jerk,
    minimum_jerk_rate,
    slerp_axis,
)

START = pin.SE3(pin.rpy.rpyToMatrix(0.05, -0.03, 0.1), np.array([0.01, -0.02, 0.45]))
END = pin.SE3(pin.rpy.rpyToMatrix(-0.08, 0.06, -0.2), np.array([0.04, 0.03, 0.43]))
DURATION_S = 1.7


def _angle(a: np.ndarray, b: np.ndarray) -> float:
    return float(np.arccos(np.clip(a @ b / np.linalg.norm(a) / np.linalg.norm(b), -1.0, 1.0)))


@pytest.mark.parametrize("goal", [
    PositionGoal(tuple(END.translation)),
    PoseGoal.from_se3(END),
    AxisGoal(tuple(END.translation), axis=tuple(END.rotation[:, 2])),
], ids=["position", "pose", "axis"])
def test_endpoints(goal) -> None:
    path = MinimumJerkPath(START, goal, DURATION_S)
    first = path(0.0)
    np.testing.assert_allclose(first.position_m, START.translation, atol=1e-15)
    if isinstance(goal, PoseGoal):
        np.testing.assert_allclose(first.rotation, START.rotation, atol=1e-12)
    if isinstance(goal, AxisGoal):
        np.testing.assert_allclose(first.axis, START.rotation[:, 2], atol=1e-12)
    assert path(DURATION_S) is goal and path(DURATION_S + 5.0) is goal
    np.testing.assert_allclose(path(-1.0).position_m, START.translation, atol=1e-15)


def test_progress_is_monotone_and_rests_at_both_ends() -> None:
    path = MinimumJerkPath(START, PositionGoal(tuple(END.translation)), DURATION_S)
    times = np.linspace(0.0, DURATION_S, 401)
    s = np.array([path.progress(t) for t in times])
    assert s[0] == 0.0 and s[-1] == 1.0
    assert np.all(np.diff(s) > 0.0)
    assert path.progress(DURATION_S / 2) == pytest.approx(0.5)
    for t in (0.0, DURATION_S, -0.1, DURATION_S + 0.1):
        assert path.progress_rate(t) == 0.0
        np.testing.assert_array_equal(path.velocity_m_s(t), 0.0)


@pytest.mark.parametrize("tau", [0.05, 0.3, 0.5, 0.77, 0.95])
def test_derivatives_match_finite_differences(tau: float) -> None:
    path = MinimumJerkPath(START, PositionGoal(tuple(END.translation)), DURATION_S)
    t, h = tau * DURATION_S, 1e-6
    assert (minimum_jerk(tau + h) - minimum_jerk(tau - h)) / (2 * h) == pytest.approx(
        minimum_jerk_rate(tau), rel=1e-7)
    rate_fd = (path.progress(t + h) - path.progress(t - h)) / (2 * h)
    assert path.progress_rate(t) == pytest.approx(rate_fd, rel=1e-7)
    ahead, behind = np.asarray(path(t + h).position_m), np.asarray(path(t - h).position_m)
    velocity_fd = (ahead - behind) / (2 * h)
    np.testing.assert_allclose(path.velocity_m_s(t), velocity_fd, rtol=1e-6, atol=1e-12)


def test_orientation_follows_the_geodesic_at_the_progress() -> None:
    path = MinimumJerkPath(START, PoseGoal.from_se3(END), DURATION_S)
    total = pin.log3(START.rotation.T @ END.rotation)
    for t in (0.2, 0.85, 1.4):
        s = path.progress(t)
        step = pin.log3(START.rotation.T @ np.asarray(path(t).rotation))
        np.testing.assert_allclose(step, s * total, atol=1e-12)   # same axis, angle s times


def test_axis_slerps_at_constant_rate_of_angle() -> None:
    goal = AxisGoal(tuple(END.translation), axis=tuple(END.rotation[:, 2]))
    path = MinimumJerkPath(START, goal, DURATION_S)
    a0, a1 = START.rotation[:, 2], END.rotation[:, 2]
    for t in (0.3, 0.9):
        s = path.progress(t)
        axis = np.asarray(path(t).axis)
        assert np.linalg.norm(axis) == pytest.approx(1.0)
        assert _angle(a0, axis) == pytest.approx(s * _angle(a0, a1), rel=1e-9)
        assert _angle(axis, a1) == pytest.approx((1 - s) * _angle(a0, a1), rel=1e-9)
    np.testing.assert_array_equal(slerp_axis(a0, a0.copy(), 0.4), a0)  # parallel: the end


def test_samples_keep_the_goal_s_other_fields() -> None:
    goal = PoseGoal.from_se3(END, stiffness_bar=(10.0, 11.0))
    assert MinimumJerkPath(START, goal, DURATION_S)(0.5).stiffness_bar == (10.0, 11.0)


@pytest.mark.parametrize("duration", [0.0, -1.0, float("nan"), float("inf")])
def test_duration_must_be_positive_and_finite(duration: float) -> None:
    with pytest.raises(PathError):
        MinimumJerkPath(START, PositionGoal(tuple(END.translation)), duration)
