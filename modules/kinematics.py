"""Closed-form inverse kinematics of one module (paper eq. 1) and its analytic Jacobian.

``l_i = | a_i - H_t b_i |`` with ``H_t = Tz(h1) Ry(alpha_y) Rx(alpha_x) Tz(h2)``. This is the
per-bellows length map, not the chain's forward kinematics (that is Pinocchio's job): it is
written by hand because no library knows the bellows attachment geometry, and it is
vectorised over any leading batch shape so the twin can evaluate all modules at once.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from pneutrunk.modules.errors import InvalidInputError
from pneutrunk.modules.profile.parameters import ModuleProfile


@dataclass(frozen=True)
class BellowsKinematics:
    """Bellows lengths and their Jacobian at a batch of tilts.

    Attributes:
        lengths_m: Attachment-point distances, shape ``(..., 3)`` [m].
        jacobian_m_per_rad: ``d l_i / d (alpha_x, alpha_y)``, shape ``(..., 3, 2)`` [m/rad].
    """

    lengths_m: np.ndarray
    jacobian_m_per_rad: np.ndarray


class ModuleGeometry:
    """Attachment geometry of one module profile.

    Args:
        profile: The module profile.
    """

    def __init__(self, profile: ModuleProfile) -> None:
        self.profile = profile
        angles = np.radians(np.asarray(profile.bellows_angles_deg, dtype=float))
        self.base_points_m = np.c_[
            profile.base_radius_m * np.cos(angles),
            profile.base_radius_m * np.sin(angles),
            np.zeros(3),
        ]
        self.top_points_m = np.c_[
            profile.top_radius_m * np.cos(angles),
            profile.top_radius_m * np.sin(angles),
            np.zeros(3),
        ]
        self.joint_height_m = profile.joint_height_m
        self.top_offset_m = profile.top_offset_m
        self.nominal_lengths_m = self.bellows_lengths(0.0, 0.0)

    def top_points_in_base(self, alpha_x_rad: np.ndarray | float,
                           alpha_y_rad: np.ndarray | float) -> np.ndarray:
        """Top-plate attachment points ``H_t b_i`` in the base frame, shape ``(..., 3, 3)`` [m]."""
        ax = np.asarray(alpha_x_rad, dtype=float)[..., None]
        ay = np.asarray(alpha_y_rad, dtype=float)[..., None]
        sx, cx, sy, cy = np.sin(ax), np.cos(ax), np.sin(ay), np.cos(ay)
        bx, by, h2 = self.top_points_m[:, 0], self.top_points_m[:, 1], self.top_offset_m
        # R = Ry(ay) Rx(ax) applied to (bx, by, h2), then Tz(h1).
        px = cy * bx + sy * sx * by + sy * cx * h2
        py = cx * by - sx * h2
        pz = self.joint_height_m - sy * bx + cy * sx * by + cy * cx * h2
        return np.stack([px, py, pz], axis=-1)

    def bellows_lengths(self, alpha_x_rad: np.ndarray | float,
                        alpha_y_rad: np.ndarray | float) -> np.ndarray:
        """Bellows attachment distances at the given tilts, shape ``(..., 3)`` [m]."""
        d = self.top_points_in_base(alpha_x_rad, alpha_y_rad) - self.base_points_m
        return np.sqrt(np.einsum("...k,...k->...", d, d))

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
        lengths, jac = bellows_kinematics_arrays(
            ax, ay, self.top_points_m, self.base_points_m, self.joint_height_m, self.top_offset_m
        )
        return BellowsKinematics(lengths_m=lengths, jacobian_m_per_rad=jac)


def bellows_kinematics_arrays(ax: np.ndarray, ay: np.ndarray, top_points_m: np.ndarray,
                              base_points_m: np.ndarray, h1_m: np.ndarray | float,
                              h2_m: np.ndarray | float) -> tuple[np.ndarray, np.ndarray]:
    """Array kernel of :meth:`ModuleGeometry.kinematics`, batched over modules.

    Args:
        ax: Tilts about x, shape ``(...)`` [rad].
        ay: Tilts about y, shape ``(...)`` [rad].
        top_points_m: Top attachment points, ``(3, 3)`` or ``(..., 3, 3)`` [m].
        base_points_m: Base attachment points, same shape rules [m].
        h1_m: Joint heights, scalar or ``(...)`` [m].
        h2_m: Top offsets, scalar or ``(...)`` [m].

    Returns:
        ``(lengths (..., 3), jacobian (..., 3, 2))`` in [m] and [m/rad].
    """
    ax = ax[..., None]
    ay = ay[..., None]
    h1 = np.asarray(h1_m, dtype=float)[..., None] if np.ndim(h1_m) else h1_m
    h2 = np.asarray(h2_m, dtype=float)[..., None] if np.ndim(h2_m) else h2_m
    sx, cx, sy, cy = np.sin(ax), np.cos(ax), np.sin(ay), np.cos(ay)
    bx, by = top_points_m[..., 0], top_points_m[..., 1]
    # Rotated top-plate vector v = Ry Rx (bx, by, h2).
    rx_y = cx * by - sx * h2            # Rx applied: y component
    rx_z = sx * by + cx * h2            # Rx applied: z component
    dx = cy * bx + sy * rx_z - base_points_m[..., 0]
    dy = rx_y - base_points_m[..., 1]
    dz = h1 - sy * bx + cy * rx_z - base_points_m[..., 2]
    lengths = np.sqrt(dx * dx + dy * dy + dz * dz)
    inv = 1.0 / lengths
    # d(rx_y)/dax = -rx_z, d(rx_z)/dax = rx_y.
    ddx_dax = sy * rx_y
    ddy_dax = -rx_z
    ddz_dax = cy * rx_y
    ddx_day = -sy * bx + cy * rx_z
    ddz_day = -cy * bx - sy * rx_z
    jac = np.empty(lengths.shape + (2,))
    jac[..., 0] = (dx * ddx_dax + dy * ddy_dax + dz * ddz_dax) * inv
    jac[..., 1] = (dx * ddx_day + dz * ddz_day) * inv
    return lengths, jac
