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
from pneutrunk.cascade.resolver.feedforward import (
    StackedFeedForward,
    nan_max,
    nan_min,
    surface_table,
)
from pneutrunk.modules.physics.forces import COL, bellows_row, pack_parameters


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
        self._prm, self._top, self._base = pack_parameters(chain.profiles)
        lo, hi = chain.p_agr_range_bar[:, 0], chain.p_agr_range_bar[:, 1]
        self.grid_bar = np.ascontiguousarray(
            lo[:, None] + (hi - lo)[:, None] * np.linspace(0.0, 1.0, grid_size)[None, :])
        self._sag = np.empty_like(self.grid_bar)
        self._table = np.empty(self.grid_bar.shape + (3, 6))
        surface_table(feedforward.coefficients, feedforward.centre_bar,
                      feedforward.half_span_bar, self.grid_bar, self._table)

    def gravity_torques(self, q: np.ndarray) -> np.ndarray:
        """Gravity torques ``(N, 2)`` on ``(alpha_x, alpha_y)`` at configuration ``q`` [N m]."""
        tau = pin.computeGeneralizedGravity(self._model, self._data, q)
        return tau[self._index]

    def sag_rad(self, tilts_rad: np.ndarray, q: np.ndarray) -> np.ndarray:
        """Gravity sag ``(N, G)`` of every module at every grid level [rad]."""
        gravity_sag(self._table, self._prm, self._top, self._base,
                    np.ascontiguousarray(tilts_rad, dtype=float),
                    np.ascontiguousarray(self.gravity_torques(q)), self._sag)
        return self._sag

    def minimum_bar(self, tilts_rad: np.ndarray, q: np.ndarray) -> np.ndarray:
        """Smallest ``P_agr`` ``(N,)`` keeping each module's sag within the limit [bar].

        ``inf`` marks a module whose load the model's whole range cannot carry.
        """
        out = np.empty(self.grid_bar.shape[0])
        # One compiled call for the sag scan and the level search (this runs at every
        # resolver iterate).
        load_minimum(self._table, self._prm, self._top, self._base,
                     np.ascontiguousarray(tilts_rad, dtype=float),
                     pin.computeGeneralizedGravity(self._model, self._data, q), self._index,
                     self.grid_bar, self.max_sag_rad, out)
        return out


_DEG = 180.0 / math.pi
_ATM_PA = 101_325.0
_AREA, _SLOPE, _VOL = COL["area_m2"], COL["area_slope"], COL["tube_volume_m3"]
_POLY_N, _MAT_K, _BEND_K = COL["polytropic_n"], COL["material_k"], COL["bending_k"]


# -- compiled kernels --


@njit(cache=True)
def _module_stiffness_terms(prm, top, base, tilts, m, jxs, jys, a_k, b_k):  # pragma: no cover
    """Length Jacobian rows and ``k(P) = a + b P`` [N/m] of module ``m``'s bellows."""
    sx = math.sin(tilts[m, 0])
    cx = math.cos(tilts[m, 0])
    sy = math.sin(tilts[m, 1])
    cy = math.cos(tilts[m, 1])
    area = prm[m, _AREA]
    for i in range(3):
        z, jx, jy = bellows_row(prm, top, base, m, i, sx, cx, sy, cy)
        jxs[i] = jx
        jys[i] = jy
        volume = prm[m, _VOL] + area * max(z, 1e-3)
        air = prm[m, _POLY_N] * area * area / volume
        # k(P) = a + b P [N/m], P gauge [bar] (eq. 8 with the rubber in parallel).
        a_k[i] = _ATM_PA * air + prm[m, _MAT_K]
        b_k[i] = 1e5 * (air + prm[m, _SLOPE])


@njit(cache=True)
def _level_sag(table, prm, m, q, basis, jxs, jys, a_k, b_k, t0, t1):  # pragma: no cover
    """``|K^-1 tau|`` [rad] of module ``m`` at level ``q`` of the surface table."""
    kxx = prm[m, _BEND_K]
    kyy = prm[m, _BEND_K]
    kxy = 0.0
    for i in range(3):
        p = 0.0
        for j in range(6):
            p += table[m, q, i, j] * basis[j]
        k = a_k[i] + b_k[i] * max(p, 0.0)
        kxx += k * jxs[i] * jxs[i]
        kyy += k * jys[i] * jys[i]
        kxy += k * jxs[i] * jys[i]
    det = kxx * kyy - kxy * kxy
    dx = (kyy * t0 - kxy * t1) / det
    dy = (-kxy * t0 + kxx * t1) / det
    return math.sqrt(dx * dx + dy * dy)


@njit(cache=True)
def gravity_sag(table, prm, top, base, tilts, tau, sag_out):  # pragma: no cover - compiled
    """Static sag ``|K(P_agr)^-1 tau|`` of every module at each level of a grid.

    ``K = J^T diag(k_i(P_i)) J + k_bend I`` is the module's tilt stiffness: the bellows'
    axial stiffness (eq. 8, at the feed-forward pressures ``P_i`` of the level and the
    current heights) mapped through the length Jacobian ``J = dl/dalpha``, plus the
    bending stiffness of the profile.

    Args:
        table: ``(N, G, 3, 6)`` surface coefficients per level (:func:`surface_table`).
        prm: ``(N, C)`` packed module parameters.
        top: ``(N, 3, 3)`` top attachment points [m].
        base: ``(N, 3, 3)`` base attachment points [m].
        tilts: ``(N, 2)`` current tilts [rad].
        tau: ``(N, 2)`` gravity torques on ``(alpha_x, alpha_y)`` [N m].
        sag_out: ``(N, G)`` sag angles [rad].
    """
    n = tilts.shape[0]
    g = table.shape[1]
    jxs = np.empty(3)
    jys = np.empty(3)
    a_k = np.empty(3)
    b_k = np.empty(3)
    for m in range(n):
        _module_stiffness_terms(prm, top, base, tilts, m, jxs, jys, a_k, b_k)
        ax = tilts[m, 0] * _DEG
        ay = tilts[m, 1] * _DEG
        basis = (1.0, ax, ay, ax * ax, ax * ay, ay * ay)
        for q in range(g):
            sag_out[m, q] = _level_sag(table, prm, m, q, basis, jxs, jys, a_k, b_k,
                                       tau[m, 0], tau[m, 1])


@njit(cache=True)
def minimum_level(sag, grid, max_sag, out):  # pragma: no cover - compiled
    """Smallest level of each row of ``grid`` whose sag is within ``max_sag``.

    Linear interpolation of the sag between the last failing and the first passing level;
    ``inf`` when no level passes.

    Args:
        sag: ``(N, G)`` sag per level [rad].
        grid: ``(N, G)`` increasing levels [bar].
        max_sag: Allowed sag [rad].
        out: ``(N,)`` result [bar].
    """
    for m in range(sag.shape[0]):
        out[m] = math.inf
        for i in range(sag.shape[1]):
            if sag[m, i] <= max_sag:
                if i == 0:
                    out[m] = grid[m, 0]
                else:
                    frac = (sag[m, i - 1] - max_sag) / (sag[m, i - 1] - sag[m, i])
                    out[m] = grid[m, i - 1] + frac * (grid[m, i] - grid[m, i - 1])
                break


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


@njit(cache=True)
def load_minimum(table, prm, top, base, tilts, tau_full, index, grid, max_sag,
                 out):  # pragma: no cover - compiled
    """:func:`gravity_sag` followed by :func:`minimum_level`, scanning only what is needed.

    The level search stops at the first level within ``max_sag``, so the sag of each module
    is evaluated level by level up to there (the same arithmetic as :func:`gravity_sag`;
    the result equals the two kernels' to the last bit).

    Args:
        table: ``(N, G, 3, 6)`` surface coefficients per level (:func:`surface_table`).
        prm: ``(N, C)`` packed module parameters.
        top: ``(N, 3, 3)`` top attachment points [m].
        base: ``(N, 3, 3)`` base attachment points [m].
        tilts: ``(N, 2)`` current tilts [rad].
        tau_full: ``(nv,)`` generalised gravity of the chain [N m].
        index: ``(N, 2)`` velocity index of each module's ``(alpha_x, alpha_y)``.
        grid: ``(N, G)`` increasing levels [bar].
        max_sag: Allowed sag [rad].
        out: ``(N,)`` smallest level within ``max_sag`` [bar] (``inf``: none).
    """
    n = tilts.shape[0]
    g = table.shape[1]
    jxs = np.empty(3)
    jys = np.empty(3)
    a_k = np.empty(3)
    b_k = np.empty(3)
    for m in range(n):
        t0 = tau_full[index[m, 0]]
        t1 = tau_full[index[m, 1]]
        _module_stiffness_terms(prm, top, base, tilts, m, jxs, jys, a_k, b_k)
        ax = tilts[m, 0] * _DEG
        ay = tilts[m, 1] * _DEG
        basis = (1.0, ax, ay, ax * ax, ax * ay, ay * ay)
        out[m] = math.inf
        prev = 0.0
        for q in range(g):
            sag = _level_sag(table, prm, m, q, basis, jxs, jys, a_k, b_k, t0, t1)
            if sag <= max_sag:
                if q == 0:
                    out[m] = grid[m, 0]
                else:
                    frac = (prev - max_sag) / (prev - sag)
                    out[m] = grid[m, q - 1] + frac * (grid[m, q] - grid[m, q - 1])
                break
            prev = sag
