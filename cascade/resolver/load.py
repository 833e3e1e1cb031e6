"""Load-dependent minimum aggregate pressure of every module (DESIGN 4.3).

A module must be stiff enough to carry what sits above it. At the current tilts the gravity
torque on each module's two joints is Pinocchio's generalised gravity
(``computeGeneralizedGravity``, the ``rnea`` of a chain at rest); the module's tilt
stiffness at aggregate pressure ``P_agr`` is ``K = J^T diag(k_i) J + k_bend I`` with
``J = dl/dalpha`` the bellows-length Jacobian (eq. 1) and ``k_i`` the bellows' axial
stiffness (eq. 8) at the feed-forward pressures of that ``P_agr``. The rule: the static sag
``|K^-1 tau_g|`` may not exceed ``max_gravity_sag_deg``. The smallest ``P_agr`` meeting it
is found on a grid over the model's range and refined by linear interpolation of the sag
(conservative, the sag being convex and decreasing in ``P_agr``).

The FFvI controller's integral term removes the sag in operation; the rule keeps the
module out of the soft regime where a small load change means a large tilt change. It is
evaluated at the iterate's tilts (lagged by one iteration) and re-checked at the final one.
"""

from __future__ import annotations

import math

import numpy as np
import pinocchio as pin
from numba import njit

from pneutrunk.cascade.model import BuiltChain
from pneutrunk.cascade.resolver.feedforward import StackedFeedForward, nan_max, nan_min
from pneutrunk.modules.calibration.feedforward import (
    surface_coefficients_batch,
    surface_pressure,
)
from pneutrunk.modules.kinematics import bellows_length_and_jacobian, geometry_records
from pneutrunk.modules.physics.bellows import axial_stiffness, bellows_records

_DEG = 180.0 / math.pi


def load_level_dtype(grid_size: int) -> np.dtype:
    """Record type of the load rule's per-module data, for a grid of ``grid_size`` levels.

    Fields: the ``P_agr`` grid [bar], eq. 10's surface coefficients at each level, and the
    bending stiffness in parallel with the bellows [N m/rad].
    """
    return np.dtype([
        ("p_agr_bar", np.float64, (grid_size,)),
        ("surface", np.float64, (grid_size, 3, 6)),
        ("bending_stiffness_nm_per_rad", np.float64),
    ], align=True)


class LoadRule:
    """Minimum ``P_agr`` per module from the gravity torques.

    Args:
        chain: The built chain.
        feedforward: Its stacked feed-forward models.
        max_sag_rad: Largest allowed static gravity sag [rad].
        grid_size: Number of ``P_agr`` levels scanned over each model's range.
    """

    def __init__(self, chain: BuiltChain, feedforward: StackedFeedForward, max_sag_rad: float,
                 grid_size: int = 24) -> None:
        self._model = chain.model.model
        self._data = self._model.createData()
        self._index = np.ascontiguousarray(chain.model.tilt_q_index, dtype=np.int64)
        self.max_sag_rad = float(max_sag_rad)
        n = len(chain.profiles)
        self._geometry = geometry_records(chain.profiles)
        self._bellows = bellows_records([p.bellows for p in chain.profiles])
        lo, hi = chain.p_agr_range_bar[:, 0], chain.p_agr_range_bar[:, 1]
        self.grid_bar = np.ascontiguousarray(
            lo[:, None] + (hi - lo)[:, None] * np.linspace(0.0, 1.0, grid_size)[None, :])
        self._levels = np.zeros(n, dtype=load_level_dtype(grid_size))
        self._levels["p_agr_bar"] = self.grid_bar
        self._levels["bending_stiffness_nm_per_rad"] = [
            p.bending_stiffness_nm_per_rad for p in chain.profiles]
        table = np.empty((n * grid_size, 3, 6))
        surface_coefficients_batch(feedforward.records,
                                   np.repeat(np.arange(n, dtype=np.int64), grid_size),
                                   self.grid_bar.reshape(-1), False, table)
        self._levels["surface"] = table.reshape(n, grid_size, 3, 6)
        self._sag = np.empty_like(self.grid_bar)

    def gravity_torques(self, q: np.ndarray) -> np.ndarray:
        """Gravity torques ``(N, 2)`` on ``(alpha_x, alpha_y)`` at configuration ``q`` [N m]."""
        tau = pin.computeGeneralizedGravity(self._model, self._data, q)
        return tau[self._index]

    def sag_rad(self, tilts_rad: np.ndarray, q: np.ndarray) -> np.ndarray:
        """Gravity sag ``(N, G)`` of every module at every grid level [rad]."""
        minimum = np.empty(self.grid_bar.shape[0])
        # A negative limit is never met: the scan covers every level.
        gravity_sag_scan(self._geometry, self._bellows, self._levels,
                         np.ascontiguousarray(tilts_rad, dtype=float),
                         self.gravity_torques(q), -1.0, self._sag, minimum)
        return self._sag

    def minimum_bar(self, tilts_rad: np.ndarray, q: np.ndarray) -> np.ndarray:
        """Smallest ``P_agr`` ``(N,)`` keeping each module's sag within the limit [bar].

        ``inf`` marks a module whose load the model's whole range cannot carry.
        """
        out = np.empty(self.grid_bar.shape[0])
        # One compiled call for the sag scan and the level search (this runs at every
        # resolver iterate); it stops at the first level within the limit.
        gravity_sag_scan(self._geometry, self._bellows, self._levels,
                         np.ascontiguousarray(tilts_rad, dtype=float),
                         self.gravity_torques(q), self.max_sag_rad, self._sag, out)
        return out


# -- compiled kernels --


@njit(cache=True)
def gravity_sag_scan(geometry, bellows, levels, tilts, gravity_torque, max_sag_rad, sag_out,
                     minimum_out):  # pragma: no cover - compiled
    """Static sag ``|K(P_agr)^-1 tau|`` of every module, level by level, and the load minimum.

    ``K = J^T diag(k_i(P_i)) J + k_bend I`` is the module's tilt stiffness: the bellows'
    axial stiffness (eq. 8, at the feed-forward pressures ``P_i`` of the level and the
    current heights) mapped through the length Jacobian ``J = dl/dalpha`` (eq. 1), plus the
    bending stiffness. The scan of a module stops at the first level within
    ``max_sag_rad``; the minimum interpolates the sag linearly between the last failing and
    that level (``inf`` when none passes).

    Args:
        geometry: ``(N,)`` geometry records (:data:`~pneutrunk.modules.kinematics.GEOMETRY_DTYPE`).
        bellows: ``(N,)`` bellows records
            (:data:`~pneutrunk.modules.physics.bellows.BELLOWS_DTYPE`).
        levels: ``(N,)`` :func:`load_level_dtype` records.
        tilts: ``(N, 2)`` current tilts [rad].
        gravity_torque: ``(N, 2)`` gravity torques on ``(alpha_x, alpha_y)`` [N m].
        max_sag_rad: Allowed sag [rad] (negative: scan every level).
        sag_out: ``(N, G)`` sag per level [rad], written up to where the scan stops.
        minimum_out: ``(N,)`` smallest level within the limit [bar], written.
    """
    jx = np.empty(3)
    jy = np.empty(3)
    height = np.empty(3)
    for m in range(tilts.shape[0]):
        module = geometry[m]
        bell = bellows[m]
        level = levels[m]
        sx = math.sin(tilts[m, 0])
        cx = math.cos(tilts[m, 0])
        sy = math.sin(tilts[m, 1])
        cy = math.cos(tilts[m, 1])
        for i in range(3):
            length, jx[i], jy[i] = bellows_length_and_jacobian(module, i, sx, cx, sy, cy)
            height[i] = length - bell.fitting_length_m
        ax = tilts[m, 0] * _DEG
        ay = tilts[m, 1] * _DEG
        t0 = gravity_torque[m, 0]
        t1 = gravity_torque[m, 1]
        grid = level.p_agr_bar
        minimum_out[m] = math.inf
        previous = 0.0
        for q in range(grid.shape[0]):
            kxx = level.bending_stiffness_nm_per_rad
            kyy = level.bending_stiffness_nm_per_rad
            kxy = 0.0
            for i in range(3):
                c = level.surface[q, i]
                p = surface_pressure(c[0], c[1], c[2], c[3], c[4], c[5], ax, ay)
                k = axial_stiffness(bell, max(p, 0.0), height[i])
                kxx += k * jx[i] * jx[i]
                kyy += k * jy[i] * jy[i]
                kxy += k * jx[i] * jy[i]
            det = kxx * kyy - kxy * kxy
            dx = (kyy * t0 - kxy * t1) / det
            dy = (-kxy * t0 + kxx * t1) / det
            sag = math.sqrt(dx * dx + dy * dy)
            sag_out[m, q] = sag
            if sag <= max_sag_rad:
                if q == 0:
                    minimum_out[m] = grid[0]
                else:
                    frac = (previous - max_sag_rad) / (previous - sag)
                    minimum_out[m] = grid[q - 1] + frac * (grid[q] - grid[q - 1])
                break
            previous = sag


@njit(cache=True)
def load_floor(minimum, floor, s_hi, stiffness, tol, s_lo_out):  # pragma: no cover
    """The iterate's ``P_agr`` floor ``max(floor, min(minimum, s_hi))`` and whether it holds.

    Args:
        minimum: ``(N,)`` load minimum at the iterate [bar] (``inf``: not carried).
        floor: ``(N,)`` the floor so far (it only ratchets up) [bar].
        s_hi: ``(N,)`` upper ``P_agr`` bounds [bar].
        stiffness: ``(N,)`` the iterate's ``P_agr`` [bar].
        tol: Tolerance of the load check [bar].
        s_lo_out: ``(N,)`` the new floor [bar].

    Returns:
        Whether every ``stiffness >= floor - tol``.
    """
    ok = True
    for k in range(minimum.shape[0]):
        v = nan_max(floor[k], nan_min(minimum[k], s_hi[k]))
        s_lo_out[k] = v
        if not stiffness[k] >= v - tol:
            ok = False
    return ok
