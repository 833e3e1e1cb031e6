"""Cheap, provable "out of reach" verdicts: bounds every configuration of the chain obeys.

Three bounds of a frame of the chain, from the Pinocchio model and the calibrated tilt
ranges (each joint of the chain is a revolute about an axis through its joint origin):

* **reach sphere**: the frame's origin lies within ``R = sum |t_i| + |t_frame|`` of the first
  joint's origin, ``t_i`` the fixed translations between consecutive joint origins and
  ``t_frame`` the frame's placement in its joint (the chain stretched straight is the
  longest it gets);
* **rotation ball**: the frame's rotation is within ``sum max|q_i|`` (the geodesic angle on
  SO(3)) of its rotation at zero tilt: inserting one joint rotation ``J_i`` into the product
  of fixed placements moves the result by exactly the angle of ``J_i``, and the angle is a
  metric (triangle inequality); the pointing axis of an axis goal turns by at most as much;
* **twist bound**: with every fixed placement a pure translation (true of the generated
  chain), the frame's rotation relative to zero tilt is the product of the modules'
  ``R_y(alpha_y) R_x(alpha_x)``; the z part of its unit quaternion (twist about the base's
  z axis) obeys ``|z_{k+1}| <= |z_k| + |m_z| + |v_xy,k| |m_xy|`` from the quaternion product,
  with ``m`` a module's quaternion ``(c_a c_b, c_a s_b, s_a c_b, -s_a s_b)`` (half angles).

A goal outside a bound by more than its tolerance is unreachable whatever the solver does,
so the resolver does not search for it with restarts. Inside the bounds nothing is claimed.
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np
import pinocchio as pin

from pneutrunk.cascade.goals import AxisGoal, Goal, PoseGoal
from pneutrunk.cascade.model import BuiltChain


@dataclass(frozen=True)
class FrameReach:
    """Reach bounds of one frame.

    Attributes:
        base_position_m: Origin of the first joint in the world [m].
        radius_m: Largest distance of the frame's origin from it [m].
        home_rotation: The frame's rotation ``R_world_frame`` at zero tilt.
        max_angle_rad: Largest rotation of the frame away from ``home_rotation`` [rad].
        max_twist_z: Largest ``|z|`` of the unit quaternion of that rotation (taken in the
            base frame); ``None`` when a fixed placement rotates (the bound does not apply).
    """

    base_position_m: np.ndarray
    radius_m: float
    home_rotation: np.ndarray
    max_angle_rad: float
    max_twist_z: float | None


def _quaternion_z(rotation: np.ndarray) -> float:
    """``|z|`` of the unit quaternion of ``rotation`` (sign-free)."""
    return abs(float(pin.Quaternion(rotation).z))


class ReachBounds:
    """Reach bounds of a built chain's frames, computed once per frame.

    Args:
        chain: The chain.
    """

    def __init__(self, chain: BuiltChain) -> None:
        self._chain = chain
        self._model = chain.model.model
        self._limits_rad = chain.tilt_limits_rad
        self._cache: dict[int, FrameReach] = {}

    def frame(self, frame_id: int) -> FrameReach:
        """The bounds of frame ``frame_id``."""
        if frame_id not in self._cache:
            self._cache[frame_id] = self._bounds(frame_id)
        return self._cache[frame_id]

    def _bounds(self, frame_id: int) -> FrameReach:
        model = self._model
        frame = model.frames[frame_id]
        chain_joints = []
        j = int(frame.parentJoint)
        while j > 0:
            chain_joints.append(j)
            j = int(model.parents[j])
        chain_joints.reverse()
        data = model.createData()
        q0 = pin.neutral(model)
        pin.framesForwardKinematics(model, data, q0)
        home = data.oMf[frame_id].rotation.copy()
        if not chain_joints:   # a frame on the fixed base: it never moves
            return FrameReach(data.oMf[frame_id].translation.copy(), 0.0, home, 0.0, 0.0)
        base = data.oMi[chain_joints[0]].translation.copy()
        radius = sum(float(np.linalg.norm(model.jointPlacements[i].translation))
                     for i in chain_joints[1:]) + float(np.linalg.norm(frame.placement.translation))
        lo = np.asarray(model.lowerPositionLimit)
        hi = np.asarray(model.upperPositionLimit)
        index = self._chain.model.tilt_q_index
        lo, hi = lo.copy(), hi.copy()
        lo[index] = self._limits_rad[:, :, 0]
        hi[index] = self._limits_rad[:, :, 1]
        largest = [max(abs(lo[model.joints[i].idx_q]), abs(hi[model.joints[i].idx_q]))
                   for i in chain_joints]
        max_angle = float(sum(largest))
        rotating = any(not np.allclose(model.jointPlacements[i].rotation, np.eye(3))
                       for i in chain_joints) or not np.allclose(frame.placement.rotation,
                                                                 np.eye(3))
        return FrameReach(base, radius, home, max_angle,
                          None if rotating else self._twist_bound(chain_joints, largest))

    def _twist_bound(self, chain_joints: list[int], largest: list[float]) -> float:
        """Largest ``|z|`` of the rotation's quaternion over the tilt box (see module doc)."""
        model = self._model
        z_bound, xy_bound, angle = 0.0, 0.0, 0.0
        # Joints come in pairs (ry then rx) per module; a lone revolute has no z part.
        i = 0
        while i < len(chain_joints):
            pair = i + 1 < len(chain_joints) and \
                model.names[chain_joints[i]].endswith("_ry") and \
                model.names[chain_joints[i + 1]].endswith("_rx")
            if pair:
                sa, sb = math.sin(0.5 * largest[i]), math.sin(0.5 * largest[i + 1])
                m_z, m_xy = sa * sb, math.hypot(sa, sb)
                step = largest[i] + largest[i + 1]
                i += 2
            else:
                m_z, m_xy = 0.0, math.sin(0.5 * largest[i])
                step = largest[i]
                i += 1
            z_bound = z_bound + m_z + xy_bound * m_xy
            angle += step
            xy_bound = math.sin(0.5 * min(angle, math.pi))
        return min(z_bound, 1.0)

    def out_of_reach(self, goal: Goal, frame_id: int, position_tolerance_m: float,
                     orientation_tolerance_rad: float) -> bool:
        """Whether ``goal`` provably cannot be met within the tolerances.

        Args:
            goal: The goal.
            frame_id: Its frame.
            position_tolerance_m: Position tolerance [m].
            orientation_tolerance_rad: Orientation tolerance [rad].
        """
        bounds = self.frame(frame_id)
        distance = float(np.linalg.norm(np.asarray(goal.position_m) - bounds.base_position_m))
        if distance > bounds.radius_m + position_tolerance_m:
            return True
        if isinstance(goal, PoseGoal):
            relative = bounds.home_rotation.T @ np.asarray(goal.rotation)
            angle = float(np.linalg.norm(pin.log3(relative)))
            if angle > bounds.max_angle_rad + orientation_tolerance_rad:
                return True
            if bounds.max_twist_z is not None:
                # Base frame = world frame at zero tilt up to the home rotation.
                twist_z = _quaternion_z(relative)
                # Rotations within angle d have quaternions within 2 sin(d / 4) <= d / 2.
                return twist_z > bounds.max_twist_z + 0.5 * orientation_tolerance_rad
            return False
        if isinstance(goal, AxisGoal):
            home_axis = bounds.home_rotation @ np.asarray(goal.tool_axis)
            cos = float(np.clip(home_axis @ np.asarray(goal.axis), -1.0, 1.0))
            return math.acos(cos) > bounds.max_angle_rad + orientation_tolerance_rad
        return False
