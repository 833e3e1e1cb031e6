"""Compiled kernels of the resolver's per-iteration arithmetic (Numba).

A resolver iteration must cost tens of microseconds for a 10-module chain; the feed-forward
polynomials of every module and the load rule's stiffness scan are a few hundred flops each
but dozens of NumPy calls, so they are written here once and compiled. The closed forms
mirror :meth:`modules.feedforward.FeedForwardModel.pressures_bar` /
:meth:`~modules.feedforward.FeedForwardModel.jacobian` (eq. 10),
:func:`modules.bellows.stiffness_n_per_m` (eq. 8) and
:func:`modules.geometry.bellows_kinematics_arrays` (eq. 1); the tests compare against them.
Parameter rows are :func:`modules.kernels.pack_parameters` rows (columns
:data:`modules.kernels.PARAM_COLUMNS`).
"""

from __future__ import annotations

import math

import numpy as np
from numba import njit

from modules.kernels import COL, bellows_row

_DEG = 180.0 / math.pi
_ATM_PA = 101_325.0
_AREA, _SLOPE, _VOL = COL["area_m2"], COL["area_slope"], COL["tube_volume_m3"]
_POLY_N, _MAT_K, _BEND_K = COL["polytropic_n"], COL["material_k"], COL["bending_k"]


@njit(cache=True)
def _surface_row(coeffs, m, b, j, s, half, derivative):  # pragma: no cover - compiled
    acc = 0.0
    order = coeffs.shape[3]
    if derivative:
        for k in range(order - 1, 0, -1):
            acc = acc * s + k * coeffs[m, b, j, k]
        return acc / half
    for k in range(order - 1, -1, -1):
        acc = acc * s + coeffs[m, b, j, k]
    return acc


@njit(cache=True)
def ff_evaluate(coeffs, centre, half, tilts, p_agr, with_derivatives, p_out, dt_out,
                ds_out):  # pragma: no cover - compiled
    """Pressures (and derivatives) of every module's feed-forward model.

    Args:
        coeffs: ``(N, 3, 6, 8)`` model coefficients (powers of the normalised ``P_agr``).
        centre: ``(N,)`` normalisation centres [bar].
        half: ``(N,)`` normalisation half spans [bar].
        tilts: ``(N, 2)`` tilts ``(alpha_x, alpha_y)`` [rad].
        p_agr: ``(N,)`` aggregate pressures [bar].
        with_derivatives: Also fill ``dt_out`` and ``ds_out``.
        p_out: ``(N, 3)`` pressures [bar].
        dt_out: ``(N, 3, 2)`` ``dP/dalpha`` [bar/rad].
        ds_out: ``(N, 3)`` ``dP/dP_agr`` [1].
    """
    n = tilts.shape[0]
    for m in range(n):
        ax = tilts[m, 0] * _DEG
        ay = tilts[m, 1] * _DEG
        s = (p_agr[m] - centre[m]) / half[m]
        for b in range(3):
            c0 = _surface_row(coeffs, m, b, 0, s, half[m], False)
            c1 = _surface_row(coeffs, m, b, 1, s, half[m], False)
            c2 = _surface_row(coeffs, m, b, 2, s, half[m], False)
            c3 = _surface_row(coeffs, m, b, 3, s, half[m], False)
            c4 = _surface_row(coeffs, m, b, 4, s, half[m], False)
            c5 = _surface_row(coeffs, m, b, 5, s, half[m], False)
            p_out[m, b] = c0 + c1 * ax + c2 * ay + c3 * ax * ax + c4 * ax * ay + c5 * ay * ay
            if with_derivatives:
                dt_out[m, b, 0] = (c1 + 2.0 * c3 * ax + c4 * ay) * _DEG
                dt_out[m, b, 1] = (c2 + c4 * ax + 2.0 * c5 * ay) * _DEG
                d = 0.0
                basis = (1.0, ax, ay, ax * ax, ax * ay, ay * ay)
                for j in range(6):
                    d += _surface_row(coeffs, m, b, j, s, half[m], True) * basis[j]
                ds_out[m, b] = d


@njit(cache=True)
def surface_table(coeffs, centre, half, p_agr_grid, out):  # pragma: no cover - compiled
    """Surface coefficients of every module's model at each level of a grid.

    Args:
        coeffs: ``(N, 3, 6, 8)`` feed-forward coefficients (see :func:`ff_evaluate`).
        centre: ``(N,)`` normalisation centres [bar].
        half: ``(N,)`` normalisation half spans [bar].
        p_agr_grid: ``(N, G)`` aggregate pressure levels [bar].
        out: ``(N, G, 3, 6)`` the eq. 10 coefficients ``c0..c5`` per bellows.
    """
    for m in range(p_agr_grid.shape[0]):
        for q in range(p_agr_grid.shape[1]):
            s = (p_agr_grid[m, q] - centre[m]) / half[m]
            for b in range(3):
                for j in range(6):
                    out[m, q, b, j] = _surface_row(coeffs, m, b, j, s, half[m], False)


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
def fill_bounds(tilts, s, tilt_lo, tilt_hi, step_tilt, s_lo, s_hi, step_s, p, p_lo, p_hi,
                margin, lower, upper):  # pragma: no cover - compiled
    """Bounds of the resolver QP's rows (see :mod:`cascade.resolver_problem`).

    Variable rows: each box intersected with the step bound; pressure rows: the band,
    shrunk by ``margin``, minus the current pressures (never crossing).

    Args:
        tilts: ``(2N,)`` current tilts [rad].
        s: ``(N,)`` current ``P_agr`` [bar].
        tilt_lo: ``(2N,)`` lower tilt limits [rad].
        tilt_hi: ``(2N,)`` upper tilt limits [rad].
        step_tilt: Tilt step bound [rad].
        s_lo: ``(N,)`` lower ``P_agr`` bounds [bar].
        s_hi: ``(N,)`` upper ``P_agr`` bounds [bar].
        step_s: ``P_agr`` step bound [bar].
        p: ``(3N,)`` current pressures [bar].
        p_lo: ``(3N,)`` lowest pressures [bar].
        p_hi: ``(3N,)`` highest pressures [bar].
        margin: ``(3N,)`` tightening of the pressure band [bar].
        lower: ``(6N,)`` output lower bounds.
        upper: ``(6N,)`` output upper bounds.
    """
    nt = tilts.shape[0]
    n = s.shape[0]
    for j in range(nt):
        lower[j] = min(max(tilt_lo[j] - tilts[j], -step_tilt), step_tilt)
        upper[j] = min(max(tilt_hi[j] - tilts[j], -step_tilt), step_tilt)
    for k in range(n):
        lower[nt + k] = min(max(s_lo[k] - s[k], -step_s), step_s)
        upper[nt + k] = min(max(s_hi[k] - s[k], -step_s), step_s)
    for r in range(3 * n):
        hi = p_hi[r] - margin[r] - p[r]
        lower[3 * n + r] = min(p_lo[r] + margin[r] - p[r], hi)
        upper[3 * n + r] = hi


@njit(cache=True)
def tilt_step_feasible(dq, ax, lower, upper, n):  # pragma: no cover - compiled
    """Whether ``x = (dq, 0)`` satisfies every row of the resolver QP.

    Args:
        dq: ``(2N,)`` tilt step [rad].
        ax: ``(3N, 4)`` the constraint matrix values in column order (identity entry, then
            the three pressure-row entries of the column).
        lower: ``(6N,)`` lower bounds.
        upper: ``(6N,)`` upper bounds.
        n: Module count.
    """
    nt = 2 * n
    for j in range(nt):
        if not (lower[j] <= dq[j] <= upper[j]):   # NaN (a singular solve) fails too
            return False
    for k in range(n):
        if lower[nt + k] > 0.0 or upper[nt + k] < 0.0:
            return False
        for b in range(3):
            dp = ax[2 * k, 1 + b] * dq[2 * k] + ax[2 * k + 1, 1 + b] * dq[2 * k + 1]
            r = 3 * n + 3 * k + b
            if dp < lower[r] or dp > upper[r]:
                return False
    return True


@njit(cache=True)
def _pressure(coeffs, centre, half, m, b, tx, ty, p_agr):  # pragma: no cover - compiled
    """Pressure of bellows ``b`` of module ``m`` (the arithmetic of :func:`ff_evaluate`)."""
    ax = tx * _DEG
    ay = ty * _DEG
    s = (p_agr - centre[m]) / half[m]
    c0 = _surface_row(coeffs, m, b, 0, s, half[m], False)
    c1 = _surface_row(coeffs, m, b, 1, s, half[m], False)
    c2 = _surface_row(coeffs, m, b, 2, s, half[m], False)
    c3 = _surface_row(coeffs, m, b, 3, s, half[m], False)
    c4 = _surface_row(coeffs, m, b, 4, s, half[m], False)
    c5 = _surface_row(coeffs, m, b, 5, s, half[m], False)
    return c0 + c1 * ax + c2 * ay + c3 * ax * ax + c4 * ax * ay + c5 * ay * ay


@njit(cache=True)
def _np_max(a, b):  # pragma: no cover - compiled
    """``np.maximum`` of two floats (NaN propagates), so fused kernels match NumPy."""
    if a != a:
        return a
    if b != b:
        return b
    return a if a >= b else b


@njit(cache=True)
def _np_min(a, b):  # pragma: no cover - compiled
    """``np.minimum`` of two floats (NaN propagates)."""
    if a != a:
        return a
    if b != b:
        return b
    return a if a <= b else b


@njit(cache=True)
def candidate(tilts, dq, tilt_lo, tilt_hi, s, ds, s_lo, s_hi, coeffs, centre, half, p_lo,
              p_hi, tilts_out, s_out, viol):  # pragma: no cover - compiled
    """A QP step clipped into the boxes, and its bellows band check, in one pass.

    ``tilts_out = min(max(tilts + dq, tilt_lo), tilt_hi)``, ``s_out`` likewise in
    ``[s_lo, s_hi]``; the feed-forward pressures there are checked against the band as
    :func:`band_violation` does.

    Args:
        tilts: ``(N, 2)`` current tilts [rad].
        dq: ``(N, 2)`` tilt step [rad].
        tilt_lo: ``(N, 2)`` lower tilt limits [rad].
        tilt_hi: ``(N, 2)`` upper tilt limits [rad].
        s: ``(N,)`` current ``P_agr`` [bar].
        ds: ``(N,)`` ``P_agr`` step [bar].
        s_lo: ``(N,)`` lower ``P_agr`` bounds [bar].
        s_hi: ``(N,)`` upper ``P_agr`` bounds [bar].
        coeffs: ``(N, 3, 6, 8)`` feed-forward coefficients (see :func:`ff_evaluate`).
        centre: ``(N,)`` normalisation centres [bar].
        half: ``(N,)`` normalisation half spans [bar].
        p_lo: ``(N, 3)`` lowest pressures [bar].
        p_hi: ``(N, 3)`` highest pressures [bar].
        tilts_out: ``(N, 2)`` the clipped tilts [rad].
        s_out: ``(N,)`` the clipped ``P_agr`` [bar].
        viol: ``(N, 3)`` excursions beyond the band (``<= 0`` inside) [bar].

    Returns:
        The largest excursion.
    """
    worst = -math.inf
    for k in range(s.shape[0]):
        tx = _np_min(_np_max(tilts[k, 0] + dq[k, 0], tilt_lo[k, 0]), tilt_hi[k, 0])
        ty = _np_min(_np_max(tilts[k, 1] + dq[k, 1], tilt_lo[k, 1]), tilt_hi[k, 1])
        sk = _np_min(_np_max(s[k] + ds[k], s_lo[k]), s_hi[k])
        tilts_out[k, 0] = tx
        tilts_out[k, 1] = ty
        s_out[k] = sk
        for b in range(3):
            p = _pressure(coeffs, centre, half, k, b, tx, ty, sk)
            v = max(p - p_hi[k, b], p_lo[k, b] - p)
            viol[k, b] = v
            worst = max(worst, v)
    return worst


@njit(cache=True)
def clipped_start(tilts, s, tilt_lo, tilt_hi, s_lo, s_hi, coeffs, centre, half, p_lo, p_hi,
                  tilts_out, s_out, bad_out):  # pragma: no cover - compiled
    """A start clipped into the boxes (``np.clip``) and which modules leave the band there.

    Args:
        tilts: ``(N, 2)`` start tilts [rad].
        s: ``(N,)`` start ``P_agr`` [bar].
        tilt_lo: ``(N, 2)`` lower tilt limits [rad].
        tilt_hi: ``(N, 2)`` upper tilt limits [rad].
        s_lo: ``(N,)`` lower ``P_agr`` bounds [bar].
        s_hi: ``(N,)`` upper ``P_agr`` bounds [bar].
        coeffs: ``(N, 3, 6, 8)`` feed-forward coefficients (see :func:`ff_evaluate`).
        centre: ``(N,)`` normalisation centres [bar].
        half: ``(N,)`` normalisation half spans [bar].
        p_lo: ``(N, 3)`` lowest pressures [bar].
        p_hi: ``(N, 3)`` highest pressures [bar].
        tilts_out: ``(N, 2)`` the clipped tilts [rad].
        s_out: ``(N,)`` the clipped ``P_agr`` [bar].
        bad_out: ``(N,)`` whether a bellows pressure of the module is outside the band.

    Returns:
        Whether any module is outside the band.
    """
    anybad = False
    for k in range(s.shape[0]):
        tx = _np_min(_np_max(tilts[k, 0], tilt_lo[k, 0]), tilt_hi[k, 0])
        ty = _np_min(_np_max(tilts[k, 1], tilt_lo[k, 1]), tilt_hi[k, 1])
        sk = _np_min(_np_max(s[k], s_lo[k]), s_hi[k])
        tilts_out[k, 0] = tx
        tilts_out[k, 1] = ty
        s_out[k] = sk
        bad = False
        for b in range(3):
            p = _pressure(coeffs, centre, half, k, b, tx, ty, sk)
            if max(p - p_hi[k, b], p_lo[k, b] - p) > 0.0:
                bad = True
        bad_out[k] = bad
        anybad = anybad or bad
    return anybad


@njit(cache=True)
def toward_preference(tilts, stiffness, wanted, lo, hi, coeffs, centre, half, p_lo, p_hi,
                      out):  # pragma: no cover - compiled
    """Move every ``P_agr`` towards ``target`` as far as the bellows band allows.

    The target is ``wanted`` clipped into ``[lo, hi]`` (as ``np.clip``). Per module (its
    pressures depend on its own tilt and ``P_agr`` only) the largest fraction of the way in
    ``1, 1/2, ..., 1/64`` whose pressures stay in the band; a module within ``1e-12`` bar of
    its target, or with no such fraction, keeps its ``P_agr``.

    Args:
        tilts: ``(N, 2)`` tilts [rad].
        stiffness: ``(N,)`` current ``P_agr`` [bar].
        wanted: ``(N,)`` wanted ``P_agr`` [bar].
        lo: ``(N,)`` lowest target [bar].
        hi: ``(N,)`` highest target [bar].
        coeffs: ``(N, 3, 6, 8)`` feed-forward coefficients (see :func:`ff_evaluate`).
        centre: ``(N,)`` normalisation centres [bar].
        half: ``(N,)`` normalisation half spans [bar].
        p_lo: ``(N, 3)`` lowest pressures [bar].
        p_hi: ``(N, 3)`` highest pressures [bar].
        out: ``(N,)`` the moved ``P_agr`` [bar].
    """
    for k in range(stiffness.shape[0]):
        out[k] = stiffness[k]
        target = _np_min(_np_max(wanted[k], lo[k]), hi[k])
        if not abs(target - stiffness[k]) > 1e-12:
            continue
        frac = 1.0
        for _ in range(7):
            trial = stiffness[k] + frac * (target - stiffness[k])
            ok = True
            for b in range(3):
                p = _pressure(coeffs, centre, half, k, b, tilts[k, 0], tilts[k, 1], trial)
                if not max(p - p_hi[k, b], p_lo[k, b] - p) <= 0.0:
                    ok = False
                    break
            if ok:
                out[k] = trial
                break
            frac *= 0.5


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
        v = _np_max(floor[k], _np_min(minimum[k], s_hi[k]))
        s_lo_out[k] = v
        if not stiffness[k] >= v - tol:
            ok = False
    return ok


@njit(cache=True)
def pressure_rows(dt, ds, ax):  # pragma: no cover - compiled
    """Write the linearised pressure rows into the constraint values ``ax`` ``(3N, 4)``.

    Args:
        dt: ``(N, 3, 2)`` pressure derivatives per tilt [bar/rad].
        ds: ``(N, 3)`` pressure derivatives per ``P_agr`` [1].
        ax: ``(3N, 4)`` constraint values in column order (see :func:`tilt_step_feasible`).
    """
    n = ds.shape[0]
    for k in range(n):
        for b in range(3):
            ax[2 * k, 1 + b] = dt[k, b, 0]
            ax[2 * k + 1, 1 + b] = dt[k, b, 1]
            ax[2 * n + k, 1 + b] = ds[k, b]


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


@njit(cache=True)
def band_violation(p, p_lo, p_hi, out):  # pragma: no cover - compiled
    """Excursion of every pressure beyond its band into ``out``; returns the largest.

    Args:
        p: ``(N, 3)`` pressures [bar].
        p_lo: ``(N, 3)`` lowest pressures [bar].
        p_hi: ``(N, 3)`` highest pressures [bar].
        out: ``(N, 3)`` excursions (``<= 0`` inside) [bar].
    """
    worst = -math.inf
    for k in range(p.shape[0]):
        for b in range(3):
            v = max(p[k, b] - p_hi[k, b], p_lo[k, b] - p[k, b])
            out[k, b] = v
            worst = max(worst, v)
    return worst


@njit(cache=True)
def row_values(x, ax, n, out):  # pragma: no cover - compiled
    """``A x`` of the resolver QP for a full step ``x = (dq, ds)``.

    Args:
        x: ``(3N,)`` step.
        ax: ``(3N, 4)`` constraint values in column order (see :func:`tilt_step_feasible`).
        n: Module count.
        out: ``(6N,)`` row values.
    """
    nt = 2 * n
    for j in range(3 * n):
        out[j] = x[j]
    for k in range(n):
        for b in range(3):
            out[3 * n + 3 * k + b] = (ax[2 * k, 1 + b] * x[2 * k]
                                      + ax[2 * k + 1, 1 + b] * x[2 * k + 1]
                                      + ax[nt + k, 1 + b] * x[nt + k])


@njit(cache=True)
def refine_active_set(p_dense, g, ax, lower, upper, y, n, x_out):  # pragma: no cover
    """Exact minimiser of the resolver QP on the active set its duals ``y`` show.

    Rows with ``|y_i| > 1e-6 max|y|`` are held at their bound (lower for ``y < 0``, upper for
    ``y > 0``, OSQP's sign convention); the equality-constrained QP is solved through its
    KKT system. The result is the QP's solution if it satisfies every row and the
    multipliers have the right signs (then it meets the KKT conditions of the convex QP).

    Args:
        p_dense: ``(3N, 3N)`` cost matrix.
        g: ``(3N,)`` linear cost.
        ax: ``(3N, 4)`` constraint values in column order.
        lower: ``(6N,)`` lower bounds.
        upper: ``(6N,)`` upper bounds.
        y: ``(6N,)`` OSQP duals.
        n: Module count.
        x_out: ``(3N,)`` the refined solution (valid when True is returned).

    Returns:
        Whether the refined solution checks out.
    """
    nx, nt, m_rows = 3 * n, 2 * n, 6 * n
    scale = 0.0
    for i in range(m_rows):
        if not math.isfinite(y[i]):
            return False
        scale = max(scale, abs(y[i]))
    thr = 1e-6 * max(scale, 1e-300)
    active = np.empty(m_rows, dtype=np.int64)
    side = np.empty(m_rows, dtype=np.int64)
    m = 0
    for i in range(m_rows):
        if y[i] < -thr or y[i] > thr:
            active[m] = i
            side[m] = -1 if y[i] < 0.0 else 1
            m += 1
    if m > nx:
        return False
    size = nx + m
    kkt = np.zeros((size, size))
    rhs = np.zeros(size)
    for i in range(nx):
        for j in range(nx):
            kkt[i, j] = p_dense[i, j]
        rhs[i] = -g[i]
    for a in range(m):
        r = active[a]
        row = nx + a
        if r < nx:
            kkt[row, r] = 1.0
            kkt[r, row] = 1.0
        else:
            k = (r - nx) // 3
            b = (r - nx) % 3
            for col in (2 * k, 2 * k + 1, nt + k):
                kkt[row, col] = ax[col, 1 + b]
                kkt[col, row] = ax[col, 1 + b]
        rhs[row] = lower[r] if side[a] < 0 else upper[r]
    sol = np.linalg.solve(kkt, rhs)
    for a in range(m):
        nu = sol[nx + a]
        if (side[a] < 0 and nu > 1e-12) or (side[a] > 0 and nu < -1e-12):
            return False
    rows = np.empty(m_rows)
    row_values(sol[:nx], ax, n, rows)
    for i in range(m_rows):
        tol = 1e-9 * (1.0 + abs(rows[i]))
        if rows[i] < lower[i] - tol or rows[i] > upper[i] + tol or not math.isfinite(rows[i]):
            return False
    for i in range(nx):
        x_out[i] = sol[i]
    return True


@njit(cache=True)
def assemble_cost(jac, w, err, tilts, mu, reg, w_post2, c_s, px, p_dense,
                  g):  # pragma: no cover - compiled
    """Cost of the resolver QP from the weighted goal error (one pass, no temporaries).

    ``H = J_w^T J_w + (mu + reg d + w_post^2) I`` with ``J_w = diag(w) J`` and ``d`` the
    largest diagonal entry of ``J_w^T J_w``; ``g = w_post^2 t - J_w^T (w e)``; the stiffness
    block is ``c_s d I`` with no linear term.

    Args:
        jac: ``(m, 2N)`` goal Jacobian.
        w: ``(m,)`` row weights.
        err: ``(m,)`` goal error.
        tilts: ``(2N,)`` current tilts [rad].
        mu: Levenberg-Marquardt damping.
        reg: Tikhonov term relative to ``d``.
        w_post2: Squared posture weight.
        c_s: Stiffness step cost relative to ``d``.
        px: ``P`` values in CSC order (upper triangle of ``H`` column by column, then the
            stiffness diagonal), written in place.
        p_dense: ``(3N, 3N)`` dense ``P``, written in place.
        g: ``(3N,)`` linear term, written in place.

    Returns:
        ``(d, add)`` with ``add = mu + reg d + w_post^2`` the term added to the diagonal of
        the tilt block (``p_dense`` minus it is ``J_w^T J_w``).
    """
    m, nt = jac.shape
    nx = p_dense.shape[0]
    jw = np.empty((m, nt))
    for i in range(m):
        for j in range(nt):
            jw[i, j] = w[i] * jac[i, j]
    d = 1e-12
    for a in range(nt):
        for b in range(a, nt):
            acc = 0.0
            for i in range(m):
                acc += jw[i, a] * jw[i, b]
            p_dense[a, b] = acc
            p_dense[b, a] = acc
        d = max(d, p_dense[a, a])
    add = mu + reg * d + w_post2
    for a in range(nt):
        p_dense[a, a] += add
        acc = 0.0
        for i in range(m):
            acc += jw[i, a] * w[i] * err[i]
        g[a] = w_post2 * tilts[a] - acc
    k = 0
    for b in range(nt):
        for a in range(b + 1):
            px[k] = p_dense[a, b]
            k += 1
    for j in range(nt, nx):
        p_dense[j, j] = c_s * d
        px[k] = c_s * d
        g[j] = 0.0
        k += 1
    return d, add


@njit(cache=True)
def prepare_step(coeffs, centre, half, tilts, s, jac, w, err, mu, reg, w_post2, c_s, px,
                 p_dense, g, ax, p_now, dt, ds, tilt_lo, tilt_hi, step_tilt, s_lo, s_hi,
                 step_s, p_lo, p_hi, margin, lower, upper):  # pragma: no cover - compiled
    """Everything a resolver step writes into its QP before the solve, in one call.

    :func:`ff_evaluate` with derivatives at the iterate, :func:`assemble_cost`,
    :func:`pressure_rows` and :func:`fill_bounds` (see each for the arguments; ``tilts`` is
    ``(N, 2)``, ``p_now`` ``(N, 3)``, the limits flat as :func:`fill_bounds` takes them).

    Returns:
        ``add`` of :func:`assemble_cost`.
    """
    ff_evaluate(coeffs, centre, half, tilts, s, True, p_now, dt, ds)
    t = tilts.reshape(-1)
    _, add = assemble_cost(jac, w, err, t, mu, reg, w_post2, c_s, px, p_dense, g)
    pressure_rows(dt, ds, ax)
    fill_bounds(t, s, tilt_lo, tilt_hi, step_tilt, s_lo, s_hi, step_s, p_now.reshape(-1),
                p_lo, p_hi, margin, lower, upper)
    return add
