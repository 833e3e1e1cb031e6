"""Provable reach bounds: never violated by a configuration, and they catch what they claim."""

from __future__ import annotations

import math

import numpy as np
import pinocchio as pin
import pytest

from pneutrunk.cascade.goals import AxisGoal, PoseGoal, PositionGoal
from pneutrunk.cascade.resolver.reach import ReachBounds


@pytest.mark.parametrize("n", [1, 3, 6])
@pytest.mark.parametrize("frame", ["tip", "m1_top"])
def test_no_configuration_in_the_tilt_box_leaves_the_bounds(resolver_for, n, frame):
    r = resolver_for(n)
    reach = ReachBounds(r.chain)
    fid = r.chain.frame_id(frame)
    bounds = reach.frame(fid)
    model, data = r.chain.model.model, r.chain.model.model.createData()
    lim = r.tilt_limits_rad
    rng = np.random.default_rng(n)
    corners = np.where(rng.random((300, n, 2)) < 0.5, lim[None, :, :, 0], lim[None, :, :, 1])
    uniform = rng.uniform(lim[:, :, 0], lim[:, :, 1], (300, n, 2))
    for tilts in np.concatenate([corners, uniform]):
        pin.framesForwardKinematics(model, data, r.chain.model.tilts_to_q(tilts))
        pose = data.oMf[fid]
        assert np.linalg.norm(pose.translation - bounds.base_position_m) <= \
            bounds.radius_m + 1e-12
        relative = bounds.home_rotation.T @ pose.rotation
        assert np.linalg.norm(pin.log3(relative)) <= bounds.max_angle_rad + 1e-12
        assert abs(pin.Quaternion(relative).z) <= bounds.max_twist_z + 1e-12
        # The goals of these poses are never called out of reach.
        for goal in (PositionGoal(tuple(pose.translation), frame=frame),
                     PoseGoal.from_se3(pose, frame=frame),
                     AxisGoal(tuple(pose.translation), axis=tuple(pose.rotation[:, 2]),
                              frame=frame)):
            assert not reach.out_of_reach(goal, fid, 1e-9, 1e-9)


def test_the_bounds_catch_far_goals_and_twists(resolver_for):
    r = resolver_for(3)
    reach = ReachBounds(r.chain)
    fid = r.chain.frame_id("tip")
    bounds = reach.frame(fid)
    top = bounds.base_position_m + [0.0, 0.0, bounds.radius_m + 0.01]
    assert reach.out_of_reach(PositionGoal(tuple(top)), fid, 1e-5, 1e-4)
    home = r.chain.model.tip_pose(np.zeros((3, 2)))
    # A pure twist about the chain axis beyond the quaternion bound (about 10 deg for
    # three modules of +-10 deg).
    twist = 2.0 * math.asin(min(1.0, bounds.max_twist_z)) + math.radians(2.0)
    twisted = PoseGoal(tuple(home.translation), rotation=home.rotation @ pin.rpy.rpyToMatrix(
        0.0, 0.0, twist))
    assert reach.out_of_reach(twisted, fid, 1e-5, 1e-4)
    res = r.solve(twisted)
    assert res.out_of_reach and res.status == "unreachable" and res.restarts == 0
    # An axis goal pointing further from the chain axis than every joint can turn it.
    away = AxisGoal(tuple(home.translation), axis=(math.sin(bounds.max_angle_rad + 0.1), 0.0,
                                                  math.cos(bounds.max_angle_rad + 0.1)))
    assert reach.out_of_reach(away, fid, 1e-5, 1e-4)
    assert not reach.out_of_reach(PositionGoal(tuple(home.translation)), fid, 1e-5, 1e-4)
