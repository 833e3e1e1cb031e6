"""Closed-form inverse kinematics of one module (paper eq. 1) and its analytic Jacobian.

``l_i = | a_i - H_t b_i |`` with ``H_t = Tz(h1) Ry(alpha_y) Rx(alpha_x) Tz(h2)``. This is the
per-bellows length map, not the chain's forward kinematics (that is Pinocchio's job): it is
written by hand because no library knows the bellows attachment geometry.

:func:`bellows_length_and_jacobian` is the only copy of the equation. It is compiled (Numba)
because the twin's force kernel, the FFvI control step and the resolver's load rule call it
in their hot loops; :class:`ModuleGeometry` evaluates it over any batch of tilts through one
compiled loop (:func:`bellows_kinematics_batch`).

Geometry layout: one record per module of :data:`GEOMETRY_DTYPE` (named fields, so kernels
read ``module.joint_height_m`` and not a column number). A structured array passes into a
compiled kernel as one argument at the cost of one plain array; a ``NamedTuple`` of arrays
costs about 1 us per array and call in Numba's dispatcher, too much for a 1 kHz twin step.
"""

from __future__ import annotations

import math
from collections.abc import Sequence
from dataclasses import dataclass

import numpy as np
from numba import njit
from numba.extending import register_jitable

from pneutrunk.modules.errors import InvalidInputError
from pneutrunk.modules.profile.parameters import ModuleProfile

#: One module's attachment geometry: top-plate points ``b_i`` in the top frame and
#: base-plate points ``a_i`` in the base frame, one row per bellows [m]; joint height
#: ``h1`` and top offset ``h2`` [m].
GEOMETRY_DTYPE = np.dtype([
    ("top_points_m", np.float64, (3, 3)),
    ("base_points_m", np.float64, (3, 3)),
    ("joint_height_m", np.float64),
    ("top_offset_m", np.float64),
], align=True)


@dataclass(frozen=True)
class BellowsKinematics:
    """Bellows lengths and their Jacobian at a batch of tilts.

    Attributes:
        lengths_m: Attachment-point distances, shape ``(..., 3)`` [m].
        jacobian_m_per_rad: ``d l_i / d (alpha_x, alpha_y)``, shape ``(..., 3, 2)`` [m/rad].
    """

    lengths_m: np.ndarray
    jacobian_m_per_rad: np.ndarray


def attachment_points(profile: ModuleProfile) -> tuple[np.ndarray, np.ndarray]:
    """Top-plate and base-plate attachment points ``(3, 3)`` each [m] of a profile."""
    angles = np.radians(np.asarray(profile.bellows_angles_deg, dtype=float))
    top = np.c_[profile.top_radius_m * np.cos(angles), profile.top_radius_m * np.sin(angles),
                np.zeros(3)]
    base = np.c_[profile.base_radius_m * np.cos(angles), profile.base_radius_m * np.sin(angles),
                 np.zeros(3)]
    return top, base


def geometry_records(profiles: Sequence[ModuleProfile]) -> np.ndarray:
    """The :data:`GEOMETRY_DTYPE` records ``(N,)`` of a sequence of module profiles."""
    out = np.zeros(len(profiles), dtype=GEOMETRY_DTYPE)
    for m, profile in enumerate(profiles):
        out[m]["top_points_m"], out[m]["base_points_m"] = attachment_points(profile)
        out[m]["joint_height_m"] = profile.joint_height_m
        out[m]["top_offset_m"] = profile.top_offset_m
    return out


@register_jitable
def top_point_in_base(module, i, sx, cx, sy, cy):  # pragma: no cover - compiled
    """``H_t b_i`` of bellows ``i`` in the base frame [m], and the Rx-rotated ``(y, z)``.

    Args:
        module: One :data:`GEOMETRY_DTYPE` record.
        i: Bellows index (0, 1, 2).
        sx: ``sin(alpha_x)``.
        cx: ``cos(alpha_x)``.
        sy: ``sin(alpha_y)``.
        cy: ``cos(alpha_y)``.

    Returns:
        ``(px, py, pz, rx_y, rx_z)``: the point and ``Rx (bx, by, h2)``'s y and z [m].
    """
    bx = module.top_points_m[i, 0]
    by = module.top_points_m[i, 1]
    h2 = module.top_offset_m
    rx_y = cx * by - sx * h2
    rx_z = sx * by + cx * h2
    return (cy * bx + sy * rx_z, rx_y, module.joint_height_m - sy * bx + cy * rx_z, rx_y,
            rx_z)


@njit(cache=True)  # shared by several kernels: compiled once
def bellows_length_and_jacobian(module, i, sx, cx, sy, cy):  # pragma: no cover - compiled
    """Eq. 1 for bellows ``i``: length ``l_i`` [m] and ``dl_i/d(alpha_x, alpha_y)`` [m/rad].

    Arguments as :func:`top_point_in_base`; returns ``(length, dl/dalpha_x, dl/dalpha_y)``.
    """
    px, py, pz, rx_y, rx_z = top_point_in_base(module, i, sx, cx, sy, cy)
    bx = module.top_points_m[i, 0]
    dx = px - module.base_points_m[i, 0]
    dy = py - module.base_points_m[i, 1]
    dz = pz - module.base_points_m[i, 2]
    length = math.sqrt(dx * dx + dy * dy + dz * dz)
    # d(rx_y)/dax = -rx_z, d(rx_z)/dax = rx_y; d/day rotates (bx, rx_z) in the x-z plane.
    jx = (dx * sy * rx_y - dy * rx_z + dz * cy * rx_y) / length
    jy = (dx * (-sy * bx + cy * rx_z) + dz * (-cy * bx - sy * rx_z)) / length
    return length, jx, jy


@njit(cache=True)
def bellows_kinematics_batch(geometry, module_index, tilts, points_out, lengths_out,
                             jacobian_out):  # pragma: no cover - compiled
    """Eq. 1 over a batch of tilts, each of one module of ``geometry``.

    Args:
        geometry: ``(N,)`` :data:`GEOMETRY_DTYPE` records.
        module_index: ``(K,)`` int64, the module each tilt belongs to.
        tilts: ``(K, 2)`` tilts ``(alpha_x, alpha_y)`` [rad].
        points_out: ``(K, 3, 3)`` top attachment points in the base frame [m], written.
        lengths_out: ``(K, 3)`` bellows lengths [m], written.
        jacobian_out: ``(K, 3, 2)`` ``dl/dalpha`` [m/rad], written.
    """
    for k in range(tilts.shape[0]):
        module = geometry[module_index[k]]
        sx = math.sin(tilts[k, 0])
        cx = math.cos(tilts[k, 0])
        sy = math.sin(tilts[k, 1])
        cy = math.cos(tilts[k, 1])
        for i in range(3):
            px, py, pz, _, _ = top_point_in_base(module, i, sx, cx, sy, cy)
            points_out[k, i, 0] = px
            points_out[k, i, 1] = py
            points_out[k, i, 2] = pz
            length, jx, jy = bellows_length_and_jacobian(module, i, sx, cx, sy, cy)
            lengths_out[k, i] = length
            jacobian_out[k, i, 0] = jx
            jacobian_out[k, i, 1] = jy


def chain_kinematics(geometry: np.ndarray, tilts_rad: np.ndarray
                     ) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """Eq. 1 for every module of a chain at its own tilt.

    Args:
        geometry: ``(N,)`` :data:`GEOMETRY_DTYPE` records.
        tilts_rad: ``(N, 2)`` tilts [rad], one per module.

    Returns:
        ``(points (N, 3, 3), lengths (N, 3), jacobian (N, 3, 2))`` in [m] and [m/rad].
    """
    tilts = np.ascontiguousarray(tilts_rad, dtype=float).reshape(-1, 2)
    n = tilts.shape[0]
    points, lengths, jac = np.empty((n, 3, 3)), np.empty((n, 3)), np.empty((n, 3, 2))
    bellows_kinematics_batch(geometry, np.arange(n, dtype=np.int64), tilts, points, lengths,
                             jac)
    return points, lengths, jac


class ModuleGeometry:
    """Attachment geometry of one module profile.

    Args:
        profile: The module profile.
    """

    def __init__(self, profile: ModuleProfile) -> None:
        self.profile = profile
        #: The module's :data:`GEOMETRY_DTYPE` record array ``(1,)`` (what kernels read).
        self.records = geometry_records([profile])
        self.top_points_m = self.records[0]["top_points_m"].copy()
        self.base_points_m = self.records[0]["base_points_m"].copy()
        self.joint_height_m = profile.joint_height_m
        self.top_offset_m = profile.top_offset_m
        self.nominal_lengths_m = self.bellows_lengths(0.0, 0.0)

    def _evaluate(self, alpha_x_rad: np.ndarray | float, alpha_y_rad: np.ndarray | float
                  ) -> tuple[tuple[int, ...], np.ndarray, np.ndarray, np.ndarray]:
        ax, ay = np.broadcast_arrays(np.asarray(alpha_x_rad, dtype=float),
                                     np.asarray(alpha_y_rad, dtype=float))
        shape = ax.shape
        tilts = np.stack([ax.reshape(-1), ay.reshape(-1)], axis=-1)
        k = tilts.shape[0]
        points, lengths, jac = np.empty((k, 3, 3)), np.empty((k, 3)), np.empty((k, 3, 2))
        bellows_kinematics_batch(self.records, np.zeros(k, dtype=np.int64), tilts, points,
                                 lengths, jac)
        return shape, points, lengths, jac

    def top_points_in_base(self, alpha_x_rad: np.ndarray | float,
                           alpha_y_rad: np.ndarray | float) -> np.ndarray:
        """Top-plate attachment points ``H_t b_i`` in the base frame, shape ``(..., 3, 3)`` [m]."""
        shape, points, _, _ = self._evaluate(alpha_x_rad, alpha_y_rad)
        return points.reshape(shape + (3, 3))

    def bellows_lengths(self, alpha_x_rad: np.ndarray | float,
                        alpha_y_rad: np.ndarray | float) -> np.ndarray:
        """Bellows attachment distances at the given tilts, shape ``(..., 3)`` [m]."""
        shape, _, lengths, _ = self._evaluate(alpha_x_rad, alpha_y_rad)
        return lengths.reshape(shape + (3,))

    def kinematics(self, alpha_x_rad: np.ndarray | float,
                   alpha_y_rad: np.ndarray | float) -> BellowsKinematics:
        """Bellows lengths and the analytic Jacobian ``dl/dalpha``.

        Args:
            alpha_x_rad: Tilt about x, any shape [rad].
            alpha_y_rad: Tilt about y, same shape [rad].

        Returns:
            Lengths ``(..., 3)`` [m] and Jacobian ``(..., 3, 2)`` [m/rad], columns
            ``(d/dalpha_x, d/dalpha_y)``.

        Raises:
            InvalidInputError: If a tilt is NaN or infinite.
        """
        ax = np.asarray(alpha_x_rad, dtype=float)
        ay = np.asarray(alpha_y_rad, dtype=float)
        if not (np.all(np.isfinite(ax)) and np.all(np.isfinite(ay))):
            raise InvalidInputError("alpha_rad", "tilts must be finite")
        shape, _, lengths, jac = self._evaluate(ax, ay)
        return BellowsKinematics(lengths_m=lengths.reshape(shape + (3,)),
                                 jacobian_m_per_rad=jac.reshape(shape + (3, 2)))
