"""URDF and Pinocchio model of a serial chain of bellows tilt modules.

Per module ``k`` (1-based): a fixed translation ``h1`` to the universal joint, revolute
``m{k}_ry`` (about y), revolute ``m{k}_rx`` (about the new x), a fixed translation ``h2`` to
the top plate frame ``m{k}_top`` (DESIGN 4.1). The last top plate carries the tool frame
``tip`` and an optional point payload. A single module is a chain of length one.

Tilts are exchanged as ``(alpha_x, alpha_y)`` per module everywhere in the public API; the
Pinocchio configuration stores each module as ``(ry, rx)`` in joint order, and
:class:`ChainModel` converts.
"""

from __future__ import annotations

from collections.abc import Sequence
from dataclasses import dataclass
from xml.sax.saxutils import escape

import numpy as np
import pinocchio as pin

from pneutrunk.modules.errors import InvalidInputError
from pneutrunk.modules.profile.parameters import ModuleProfile

TIP_FRAME = "tip"


@dataclass(frozen=True)
class Payload:
    """A point mass rigidly attached to the tool frame.

    Attributes:
        mass_kg: Mass [kg].
        offset_m: Centre of mass in the tool frame [m].
    """

    mass_kg: float = 0.0
    offset_m: tuple[float, float, float] = (0.0, 0.0, 0.0)


def _fmt(values: Sequence[float]) -> str:
    return " ".join(f"{float(v):.6g}" for v in values)


def _inertial(mass: float, ixx: float, iyy: float, izz: float, z: float = 0.0) -> str:
    return (
        f'    <inertial><origin xyz="0 0 {z:.6g}" rpy="0 0 0"/><mass value="{mass:.6g}"/>'
        f'<inertia ixx="{ixx:.6g}" ixy="0" ixz="0" iyy="{iyy:.6g}" iyz="0" izz="{izz:.6g}"/>'
        "</inertial>\n"
    )


def _cylinder_visual(name: str, radius: float, length: float, xyz: Sequence[float],
                     rpy: Sequence[float], rgba: str) -> str:
    return (
        f'    <visual name="{name}"><origin xyz="{_fmt(xyz)}" rpy="{_fmt(rpy)}"/>'
        f'<geometry><cylinder radius="{radius:.6g}" length="{length:.6g}"/></geometry>'
        f'<material name="{name}_mat"><color rgba="{rgba}"/></material></visual>\n'
    )


def _plate_inertia(profile: ModuleProfile) -> tuple[float, float, float]:
    m, r, t = profile.plate_mass_kg, profile.plate_radius_m, profile.plate_thickness_m
    ixx = m * (3 * r * r + t * t) / 12.0
    return ixx, ixx, m * r * r / 2.0


def _bellows_visuals(profile: ModuleProfile, k: int) -> str:
    """Nominal (zero-tilt) bellows cylinders, attached to the plate below module ``k``."""
    angles = np.radians(profile.bellows_angles_deg)
    length = profile.joint_height_m + profile.top_offset_m
    out = []
    for i, a in enumerate(angles):
        x = 0.5 * (profile.base_radius_m + profile.top_radius_m) * np.cos(a)
        y = 0.5 * (profile.base_radius_m + profile.top_radius_m) * np.sin(a)
        out.append(_cylinder_visual(f"m{k}_bellows{i + 1}", 0.035, length,
                                    (x, y, length / 2), (0, 0, 0), "0.2 0.4 0.9 0.8"))
    return "".join(out)


def chain_urdf(profiles: Sequence[ModuleProfile], name: str = "pneutrunk_chain",
               tool_offset_m: Sequence[float] = (0.0, 0.0, 0.0),
               payload: Payload | None = None) -> str:
    """URDF text of a chain of modules, with visual geometry (plates, joints, bellows).

    Args:
        profiles: One profile per module, base to tip.
        name: Robot name.
        tool_offset_m: Tool frame ``tip`` in the last top plate frame [m].
        payload: Optional point payload on the tool frame.

    Returns:
        The URDF document as a string (deterministic: same input, same text).

    Raises:
        InvalidInputError: If there are no modules or the tool offset is not 3 finite values.
    """
    if len(profiles) < 1:
        raise InvalidInputError("profiles", "a chain needs at least one module")
    tool = np.asarray(tool_offset_m, dtype=float)
    if tool.shape != (3,) or not np.all(np.isfinite(tool)):
        raise InvalidInputError("tool_offset_m", "must be three finite numbers [m]")
    payload = payload or Payload()
    lines = [f'<?xml version="1.0"?>\n<robot name="{escape(name)}">\n']
    base = profiles[0]
    lines.append('  <link name="base">\n')
    lines.append(_inertial(1.0, 0.01, 0.01, 0.01))
    lines.append(_cylinder_visual("base_plate", base.plate_radius_m, base.plate_thickness_m,
                                  (0, 0, -base.plate_thickness_m / 2), (0, 0, 0),
                                  "0.6 0.6 0.65 1"))
    lines.append(_bellows_visuals(base, 1))
    lines.append("  </link>\n")
    parent = "base"
    for k, profile in enumerate(profiles, start=1):
        lim_x = np.radians(profile.tilt_limits_x_deg)
        lim_y = np.radians(profile.tilt_limits_y_deg)
        cross_i = max(profile.cross_mass_kg, 1e-6) * 1e-4
        lines.append(f'  <link name="m{k}_cross">\n')
        lines.append(_inertial(max(profile.cross_mass_kg, 1e-6), cross_i, cross_i, cross_i))
        lines.append(_cylinder_visual(f"m{k}_joint", 0.015, 0.05, (0, 0, 0),
                                      (1.5707963, 0, 0), "0.9 0.7 0.1 1"))
        lines.append("  </link>\n")
        lines.append(f'  <link name="m{k}_upper">\n')
        lines.append(_inertial(1e-6, 1e-10, 1e-10, 1e-10))
        lines.append("  </link>\n")
        ixx, iyy, izz = _plate_inertia(profile)
        lines.append(f'  <link name="m{k}_top">\n')
        lines.append(_inertial(profile.plate_mass_kg, ixx, iyy, izz,
                               z=profile.plate_thickness_m / 2))
        lines.append(_cylinder_visual(f"m{k}_plate", profile.plate_radius_m,
                                      profile.plate_thickness_m,
                                      (0, 0, profile.plate_thickness_m / 2), (0, 0, 0),
                                      "0.6 0.6 0.65 1"))
        if k < len(profiles):
            lines.append(_bellows_visuals(profiles[k], k + 1))
        lines.append("  </link>\n")
        lines.append(
            f'  <joint name="m{k}_ry" type="revolute"><parent link="{parent}"/>'
            f'<child link="m{k}_cross"/><origin xyz="0 0 {profile.joint_height_m:.6g}" '
            f'rpy="0 0 0"/><axis xyz="0 1 0"/><limit lower="{lim_y[0]:.6g}" '
            f'upper="{lim_y[1]:.6g}" effort="100" velocity="10"/>'
            f'<dynamics damping="{profile.joint_damping_nm_s_per_rad:.6g}"/></joint>\n'
        )
        lines.append(
            f'  <joint name="m{k}_rx" type="revolute"><parent link="m{k}_cross"/>'
            f'<child link="m{k}_upper"/><origin xyz="0 0 0" rpy="0 0 0"/>'
            f'<axis xyz="1 0 0"/><limit lower="{lim_x[0]:.6g}" upper="{lim_x[1]:.6g}" '
            f'effort="100" velocity="10"/>'
            f'<dynamics damping="{profile.joint_damping_nm_s_per_rad:.6g}"/></joint>\n'
        )
        lines.append(
            f'  <joint name="m{k}_plate" type="fixed"><parent link="m{k}_upper"/>'
            f'<child link="m{k}_top"/><origin xyz="0 0 {profile.top_offset_m:.6g}" '
            f'rpy="0 0 0"/></joint>\n'
        )
        parent = f"m{k}_top"
    lines.append(f'  <link name="{TIP_FRAME}">\n')
    if payload.mass_kg > 0:
        i = payload.mass_kg * 1e-4
        lines.append(
            f'    <inertial><origin xyz="{_fmt(payload.offset_m)}" rpy="0 0 0"/>'
            f'<mass value="{payload.mass_kg:.6g}"/><inertia ixx="{i:.6g}" ixy="0" ixz="0" '
            f'iyy="{i:.6g}" iyz="0" izz="{i:.6g}"/></inertial>\n'
        )
    lines.append("  </link>\n")
    lines.append(
        f'  <joint name="tool" type="fixed"><parent link="{parent}"/><child link="{TIP_FRAME}"/>'
        f'<origin xyz="{_fmt(tool)}" rpy="0 0 0"/></joint>\n'
    )
    lines.append("</robot>\n")
    return "".join(lines)


class ChainModel:
    """Pinocchio model of a module chain, with tilt <-> configuration conversion.

    Args:
        profiles: One profile per module, base to tip.
        tool_offset_m: Tool frame in the last top plate [m].
        payload: Optional tip payload.
        urdf: Build from this URDF text instead of generating one (must describe the same
            joints).
    """

    def __init__(self, profiles: Sequence[ModuleProfile],
                 tool_offset_m: Sequence[float] = (0.0, 0.0, 0.0),
                 payload: Payload | None = None, urdf: str | None = None) -> None:
        self.profiles = tuple(profiles)
        self.urdf = urdf if urdf is not None else chain_urdf(self.profiles,
                                                             tool_offset_m=tool_offset_m,
                                                             payload=payload)
        self.model = pin.buildModelFromXML(self.urdf)
        self.data = self.model.createData()
        n = len(self.profiles)
        self.module_count = n
        # q index of (alpha_x, alpha_y) of every module, looked up by joint name.
        idx = np.empty((n, 2), dtype=int)
        for k in range(n):
            idx[k, 0] = self.model.joints[self.model.getJointId(f"m{k + 1}_rx")].idx_q
            idx[k, 1] = self.model.joints[self.model.getJointId(f"m{k + 1}_ry")].idx_q
        self.tilt_q_index = idx
        self.tip_frame_id = self.model.getFrameId(TIP_FRAME)
        self.top_frame_ids = tuple(self.model.getFrameId(f"m{k + 1}_top") for k in range(n))

    @property
    def nq(self) -> int:
        """Configuration size (two per module)."""
        return self.model.nq

    def tilts_to_q(self, tilts_rad: np.ndarray) -> np.ndarray:
        """Pinocchio configuration from tilts ``(N, 2)`` as ``(alpha_x, alpha_y)`` [rad]."""
        tilts = np.asarray(tilts_rad, dtype=float).reshape(self.module_count, 2)
        q = np.empty(self.model.nq)
        q[self.tilt_q_index] = tilts
        return q

    def q_to_tilts(self, q: np.ndarray) -> np.ndarray:
        """Tilts ``(N, 2)`` as ``(alpha_x, alpha_y)`` [rad] from a configuration."""
        return np.asarray(q, dtype=float)[self.tilt_q_index]

    def tip_pose(self, tilts_rad: np.ndarray) -> pin.SE3:
        """Pose ``T_world_tip`` of the tool frame at the given tilts (Pinocchio FK)."""
        q = self.tilts_to_q(tilts_rad)
        pin.framesForwardKinematics(self.model, self.data, q)
        return self.data.oMf[self.tip_frame_id].copy()

    def top_poses(self, tilts_rad: np.ndarray) -> list[pin.SE3]:
        """Poses ``T_world_top_k`` of every module's top plate (Pinocchio FK)."""
        q = self.tilts_to_q(tilts_rad)
        pin.framesForwardKinematics(self.model, self.data, q)
        return [self.data.oMf[f].copy() for f in self.top_frame_ids]
