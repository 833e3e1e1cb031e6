"""Ruckig time scaling: rest at both ends, limits kept, speed carried through blends."""

from __future__ import annotations

import math

import numpy as np
import pinocchio as pin
import pytest

from pneutrunk.planners.timing import SegmentLimits, TimedPath, time_segments
from pneutrunk.planners.waypoints import ArcMove, PathSpec, Waypoint, build_segments

HOME = pin.SE3(np.eye(3), np.array([0.0, 0.0, 0.48]))
LIMITS = SegmentLimits(velocity=0.02, acceleration=0.05, jerk=0.5)


def _timed(spec: PathSpec, minimum_duration_s: float | None = None) -> TimedPath:
    segments = build_segments(spec, HOME, np.full(3, 9.0))
    return time_segments(segments, [LIMITS] * len(segments), minimum_duration_s)


def _square(blend_m: float) -> PathSpec:
    corners = ((0.02, 0.0, 0.0), (0.02, 0.02, 0.0), (0.0, 0.02, 0.0), (0.0, 0.0, 0.0))
    return PathSpec(tuple(Waypoint(c, blend_m=blend_m) for c in corners))


def _positions(path: TimedPath, dt_s: float = 1e-3) -> tuple[np.ndarray, np.ndarray]:
    times = np.arange(0.0, path.duration_s + dt_s / 2, dt_s)
    return times, np.array([path.evaluate(float(t)).position_m for t in times])


@pytest.mark.parametrize("blend_m", [0.0, 0.004])
def test_speed_acceleration_and_rest_at_the_ends_hold(blend_m: float) -> None:
    path = _timed(_square(blend_m))
    times, p = _positions(path)
    v = np.diff(p, axis=0) / np.diff(times)[:, None]
    speed = np.linalg.norm(v, axis=1)
    tangential = np.abs(np.diff(speed)) / 1e-3   # the path parameter's (plan.py adds turns)
    assert speed.max() <= LIMITS.velocity * (1 + 1e-6)
    assert tangential.max() <= LIMITS.acceleration * 1.02   # finite differences, 1 ms grid
    assert path.locate(0.0)[2] == 0.0 and abs(path.locate(path.duration_s)[2]) < 1e-9
    np.testing.assert_allclose(p[-1], HOME.translation, atol=1e-9)


def test_blends_keep_the_tip_moving_and_corners_without_them_stop_it() -> None:
    stopping, blended = _timed(_square(0.0)), _timed(_square(0.004))
    assert max(stopping.locate(t)[2] for t in stopping.start_times_s[1:]) < 1e-9
    speeds = [blended.locate(t)[2] for t in blended.start_times_s[1:]]
    assert min(speeds) > 0.3 * LIMITS.velocity
    assert blended.duration_s < stopping.duration_s


def test_arc_speed_respects_the_given_limit_and_segment_durations_are_minimums() -> None:
    circle = PathSpec((ArcMove((0.0, -0.015, 0.0), 2 * math.pi),))
    path = _timed(circle)
    times, p = _positions(path)
    assert np.linalg.norm(np.diff(p, axis=0), axis=1).max() / 1e-3 <= LIMITS.velocity * 1.0001
    slow = PathSpec((Waypoint((0.01, 0.0, 0.0), duration_s=4.0),))
    assert _timed(slow).duration_s == pytest.approx(4.0)


def test_minimum_duration_stretches_the_whole_path() -> None:
    fast = _timed(_square(0.004))
    slow = _timed(_square(0.004), minimum_duration_s=2.0 * fast.duration_s)
    assert slow.duration_s == pytest.approx(2.0 * fast.duration_s, rel=1e-6)
    _, p_fast = _positions(fast)
    times, p_slow = _positions(slow)
    assert np.linalg.norm(np.diff(p_slow, axis=0), axis=1).max() / 1e-3 < 0.75 * LIMITS.velocity


def test_stored_grid_goals_are_returned_on_the_grid_only() -> None:
    path = _timed(_square(0.004))
    period = 0.02
    goals = [path.evaluate(k * period) for k in range(int(path.duration_s / period) + 1)]
    gridded = path.with_grid(period, goals)
    assert gridded(3 * period + 1e-9) is goals[3]          # chain time is a float sum
    off = gridded(3.5 * period)
    assert off is not goals[3] and off.position_m == path.evaluate(3.5 * period).position_m
    np.testing.assert_allclose(gridded(path.duration_s + 1.0).position_m, HOME.translation,
                               atol=1e-12)
