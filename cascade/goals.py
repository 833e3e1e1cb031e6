"""End-effector goals of the resolver and the error terms they contribute.

Three goal types, each for a frame of the chain (``tip`` by default):

* :class:`PositionGoal`: position only;
* :class:`PoseGoal`: position and full orientation;
* :class:`AxisGoal`: position and a pointing direction of one tool axis (the roll about it
  is free).

Each goal turns the frame's pose and its ``LOCAL_WORLD_ALIGNED`` Jacobian into a linear
least-squares term ``|| W (J dq - e) ||^2`` (:class:`ErrorTerm`): ``e`` is the error to
remove, ``J`` its first-order change per tilt step, ``W`` the row weights (position rows use
the position weight [1/m], orientation rows the orientation weight [1/rad]).
"""

from __future__ import annotations

import functools
import math
from dataclasses import dataclass, field

import numpy as np
import pinocchio as pin

from pneutrunk.cascade.errors import CascadeError

_POSITION_ROWS = np.array([True, True, True, False, False, False])
_POSITION_ROWS.setflags(write=False)
_EYE3 = np.eye(3)
# ``np.allclose(R R^T, I, atol=1e-6)`` (default rtol 1e-5), written out: the run loop builds
# a goal at every task tick and allclose's generic path costs more than the rest of it.
_ORTHO_TOL = 1e-6 + 1e-5 * np.abs(_EYE3)


class GoalError(CascadeError, ValueError):
    """A goal is malformed (non-finite, not a rotation, zero axis, wrong size)."""


def _vec3(value: object, name: str) -> np.ndarray:
    v = np.asarray(value, dtype=float)
    if v.shape != (3,) or not np.isfinite(v).all():
        raise GoalError(f"{name} must be three finite numbers, got {value!r}")
    return v


def _unit(value: object, name: str) -> np.ndarray:
    v = _vec3(value, name)
    norm = float(np.linalg.norm(v))
    if norm < 1e-9:
        raise GoalError(f"{name} must be a non-zero direction")
    return v / norm


@dataclass(frozen=True)
class ErrorTerm:
    """Linearised error of a goal at the current tilts.

    Attributes:
        error: ``e`` ``(m,)`` [m and rad].
        jacobian: ``J`` ``(m, 2N)``: change of the achieved value per tilt [m/rad, 1].
        row_is_position: ``(m,)`` True for position rows, False for orientation rows.
        position_error_m: Distance to the target position [m].
        orientation_error_rad: Remaining orientation angle [rad] (``None``: position goal).
    """

    error: np.ndarray
    jacobian: np.ndarray
    row_is_position: np.ndarray
    position_error_m: float
    orientation_error_rad: float | None


@dataclass(frozen=True)
class _GoalBase:
    """Fields every goal has.

    Attributes:
        position_m: Target position of the frame in the world [m].
        frame: Frame name in the chain model.
        stiffness_bar: Optional per-module ``P_agr`` request ``(N,)`` [bar]; ``None`` uses
            the configuration's ``stiffness_bar`` of each module.
        position_weight_per_m: Optional override of the configured position weight [1/m].
        orientation_weight_per_rad: Optional override of the orientation weight [1/rad].
    """

    position_m: tuple[float, float, float]
    frame: str = field(default="tip", kw_only=True)
    stiffness_bar: tuple[float, ...] | None = field(default=None, kw_only=True)
    position_weight_per_m: float | None = field(default=None, kw_only=True)
    orientation_weight_per_rad: float | None = field(default=None, kw_only=True)

    def __post_init__(self) -> None:
        object.__setattr__(self, "position_m", tuple(_vec3(self.position_m, "position_m")))
        if self.stiffness_bar is not None:
            s = np.asarray(self.stiffness_bar, dtype=float).ravel()
            if not (np.isfinite(s).all() and (s > 0).all()):
                raise GoalError("stiffness_bar must be positive finite values [bar]")
            object.__setattr__(self, "stiffness_bar", tuple(s.tolist()))
        for name in ("position_weight_per_m", "orientation_weight_per_rad"):
            w = getattr(self, name)
            if w is not None and not (math.isfinite(w) and w >= 0):
                raise GoalError(f"{name} must be a finite value >= 0")

    def _position_rows(self, pose: pin.SE3, jac6: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        return self._target - pose.translation, jac6[:3]

    @functools.cached_property
    def _target(self) -> np.ndarray:
        return np.array(self.position_m)

    def orientation_error_rad(self, pose: pin.SE3) -> float | None:
        """Remaining orientation error [rad] (``None`` for a position-only goal)."""
        return None

    def position_error_m(self, pose: pin.SE3) -> float:
        """Remaining position error [m]."""
        return float(np.linalg.norm(np.asarray(self.position_m) - pose.translation))


@dataclass(frozen=True)
class PositionGoal(_GoalBase):
    """Reach a position; the orientation is free."""

    def error_term(self, pose: pin.SE3, jac6: np.ndarray) -> ErrorTerm:
        """Error term at frame pose ``pose`` with world-aligned Jacobian ``jac6`` (6, 2N)."""
        e, j = self._position_rows(pose, jac6)
        return ErrorTerm(e, j, _POSITION_ROWS[:3], float(np.sqrt(e @ e)), None)


@dataclass(frozen=True)
class PoseGoal(_GoalBase):
    """Reach a position and an orientation.

    Attributes:
        rotation: Target orientation ``R_world_frame`` (3 x 3, proper rotation).
    """

    rotation: np.ndarray = field(default_factory=lambda: np.eye(3))

    def __post_init__(self) -> None:
        super().__post_init__()
        r = np.array(self.rotation, dtype=float)
        if r.shape != (3, 3) or not np.isfinite(r).all() or \
                not (np.abs(r @ r.T - _EYE3) <= _ORTHO_TOL).all() or np.linalg.det(r) < 0:
            raise GoalError("rotation must be a 3 x 3 proper rotation matrix")
        r.setflags(write=False)
        object.__setattr__(self, "rotation", r)

    @classmethod
    def from_rpy_rad(cls, position_m: tuple[float, float, float],
                     rpy_rad: tuple[float, float, float], **kwargs: object) -> PoseGoal:
        """Goal from a position [m] and fixed-axis roll, pitch, yaw (``pinocchio.rpy``) [rad]."""
        return cls(position_m, rotation=pin.rpy.rpyToMatrix(*_vec3(rpy_rad, "rpy_rad")),
                   **kwargs)

    @classmethod
    def from_rpy_deg(cls, position_m: tuple[float, float, float],
                     rpy_deg: tuple[float, float, float], **kwargs: object) -> PoseGoal:
        """Goal from a position [m] and fixed-axis roll, pitch, yaw [deg] (``--rpy-deg``)."""
        return cls.from_rpy_rad(position_m, tuple(np.radians(_vec3(rpy_deg, "rpy_deg"))),
                                **kwargs)

    #: The earlier name of :meth:`from_rpy_rad` (radians), kept for existing callers.
    from_rpy = from_rpy_rad

    @classmethod
    def from_se3(cls, pose: pin.SE3, **kwargs: object) -> PoseGoal:
        """Goal from a Pinocchio ``SE3`` ``T_world_frame``."""
        return cls(tuple(pose.translation), rotation=pose.rotation.copy(), **kwargs)

    def error_term(self, pose: pin.SE3, jac6: np.ndarray) -> ErrorTerm:
        """Error term (position rows, then ``log3(R_goal R^T)`` rows)."""
        e_p, j_p = self._position_rows(pose, jac6)
        r_err = self.rotation @ pose.rotation.T
        phi = pin.log3(r_err)
        j_r = pin.Jlog3(r_err) @ jac6[3:]
        return ErrorTerm(np.concatenate((e_p, phi)), np.concatenate((j_p, j_r)),
                         _POSITION_ROWS, math.sqrt(e_p @ e_p), math.sqrt(phi @ phi))

    def orientation_error_rad(self, pose: pin.SE3) -> float:
        """Angle of the remaining rotation [rad]."""
        return float(np.linalg.norm(pin.log3(self.rotation @ pose.rotation.T)))


@dataclass(frozen=True)
class AxisGoal(_GoalBase):
    """Reach a position and point one tool axis along a world direction.

    Attributes:
        axis: Target direction in the world (normalised on construction).
        tool_axis: The frame's axis that should point there, in the frame (default +z).
    """

    axis: tuple[float, float, float] = (0.0, 0.0, 1.0)
    tool_axis: tuple[float, float, float] = (0.0, 0.0, 1.0)

    def __post_init__(self) -> None:
        super().__post_init__()
        object.__setattr__(self, "axis", tuple(_unit(self.axis, "axis")))
        object.__setattr__(self, "tool_axis", tuple(_unit(self.tool_axis, "tool_axis")))

    @functools.cached_property
    def _axes(self) -> tuple[np.ndarray, np.ndarray]:
        return np.array(self.axis), np.array(self.tool_axis)

    def error_term(self, pose: pin.SE3, jac6: np.ndarray) -> ErrorTerm:
        """Error term (position rows, then ``axis - R tool_axis`` rows)."""
        e_p, j_p = self._position_rows(pose, jac6)
        a, tool = self._axes
        z = pose.rotation @ tool
        j_z = -pin.skew(z) @ jac6[3:]       # d(R t) = omega x (R t)
        return ErrorTerm(np.concatenate((e_p, a - z)), np.concatenate((j_p, j_z)),
                         _POSITION_ROWS, math.sqrt(e_p @ e_p), _angle_between(z, a))

    def orientation_error_rad(self, pose: pin.SE3) -> float:
        """Angle between the tool axis and the target direction [rad]."""
        a, tool = self._axes
        return _angle_between(pose.rotation @ tool, a)


def _angle_between(u: np.ndarray, v: np.ndarray) -> float:
    """Angle between two 3-vectors [rad], by ``atan2(|u x v|, u . v)`` (exact near 0 and pi).

    The cross product in plain floats: ``numpy.cross`` costs about 30 us per call here, more
    than the rest of a goal's error term.
    """
    ux, uy, uz = float(u[0]), float(u[1]), float(u[2])
    vx, vy, vz = float(v[0]), float(v[1]), float(v[2])
    cx, cy, cz = uy * vz - uz * vy, uz * vx - ux * vz, ux * vy - uy * vx
    return math.atan2(math.sqrt(cx * cx + cy * cy + cz * cz), ux * vx + uy * vy + uz * vz)


Goal = PositionGoal | PoseGoal | AxisGoal
