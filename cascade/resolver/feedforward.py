"""Every module's feed-forward model evaluated at once, in resolver units (rad, bar).

:class:`StackedFeedForward` stacks the ``(3, 6, 8)`` coefficient arrays of N
:class:`pneutrunk.modules.calibration.feedforward.FeedForwardModel` objects and evaluates the
pressures and their derivatives of all modules in one compiled pass
(:func:`ff_evaluate`). It computes exactly what each model's
:meth:`~pneutrunk.modules.calibration.feedforward.FeedForwardModel.pressures_bar` and
:meth:`~pneutrunk.modules.calibration.feedforward.FeedForwardModel.jacobian` give (tested against
them), with tilts in radians instead of degrees.
"""

from __future__ import annotations

import math
from collections.abc import Sequence
from dataclasses import dataclass

import numpy as np
from numba import njit

from pneutrunk.modules.calibration.feedforward import FeedForwardModel, feedforward_records


@dataclass(frozen=True)
class StackedPressures:
    """Pressures of every bellows of every module and their derivatives.

    Attributes:
        pressures_bar: ``(N, 3)`` [bar].
        dp_dtilt_bar_per_rad: ``dP_b / d(alpha_x, alpha_y)``, ``(N, 3, 2)`` [bar/rad].
        dp_dagr: ``dP_b / dP_agr``, ``(N, 3)`` [bar/bar].
    """

    pressures_bar: np.ndarray
    dp_dtilt_bar_per_rad: np.ndarray
    dp_dagr: np.ndarray


class StackedFeedForward:
    """The feed-forward models of a chain, evaluated together.

    Args:
        models: One model per module, base to tip.
    """

    def __init__(self, models: Sequence[FeedForwardModel]) -> None:
        self.module_count = len(models)
        self.coefficients = np.ascontiguousarray(np.stack([m.coefficients for m in models]))
        self.centre_bar = np.array([m.p_agr_centre_bar for m in models])
        self.half_span_bar = np.array([m.p_agr_half_span_bar for m in models])
        #: The models as :data:`~pneutrunk.modules.calibration.feedforward.FEEDFORWARD_DTYPE`
        #: records ``(N,)``.
        self.records = feedforward_records(models)
        n = self.module_count
        self._p = np.empty((n, 3))
        self._dt = np.empty((n, 3, 2))
        self._ds = np.empty((n, 3))

    def pressures(self, tilts_rad: np.ndarray, p_agr_bar: np.ndarray) -> np.ndarray:
        """Bellows pressures ``(N, 3)`` [bar] at tilts ``(N, 2)`` [rad] and ``P_agr (N,)``."""
        out = np.empty((self.module_count, 3))
        ff_evaluate(self.coefficients, self.centre_bar, self.half_span_bar,
                    np.ascontiguousarray(tilts_rad, dtype=float),
                    np.ascontiguousarray(p_agr_bar, dtype=float), False, out, self._dt, self._ds)
        return out

    def linearise(self, tilts_rad: np.ndarray, p_agr_bar: np.ndarray
                  ) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
        """:meth:`evaluate` into buffers reused by the next call (the resolver's inner loop).

        Returns:
            ``(pressures (N, 3), dP/dtilt (N, 3, 2), dP/dP_agr (N, 3))``, overwritten by the
            next call: copy what must outlive it.
        """
        ff_evaluate(self.coefficients, self.centre_bar, self.half_span_bar, tilts_rad,
                    p_agr_bar, True, self._p, self._dt, self._ds)
        return self._p, self._dt, self._ds

    def evaluate(self, tilts_rad: np.ndarray, p_agr_bar: np.ndarray) -> StackedPressures:
        """Pressures and their analytic derivatives at tilts ``(N, 2)`` and ``P_agr (N,)``."""
        n = self.module_count
        p, dt, ds = np.empty((n, 3)), np.empty((n, 3, 2)), np.empty((n, 3))
        ff_evaluate(self.coefficients, self.centre_bar, self.half_span_bar,
                    np.ascontiguousarray(tilts_rad, dtype=float),
                    np.ascontiguousarray(p_agr_bar, dtype=float), True, p, dt, ds)
        return StackedPressures(p, dt, ds)


_DEG = 180.0 / math.pi


# -- compiled kernels --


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
def nan_max(a, b):  # pragma: no cover - compiled
    """``np.maximum`` of two floats (NaN propagates), so fused kernels match NumPy."""
    if a != a:
        return a
    if b != b:
        return b
    return a if a >= b else b


@njit(cache=True)
def nan_min(a, b):  # pragma: no cover - compiled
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
        tx = nan_min(nan_max(tilts[k, 0] + dq[k, 0], tilt_lo[k, 0]), tilt_hi[k, 0])
        ty = nan_min(nan_max(tilts[k, 1] + dq[k, 1], tilt_lo[k, 1]), tilt_hi[k, 1])
        sk = nan_min(nan_max(s[k] + ds[k], s_lo[k]), s_hi[k])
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
        tx = nan_min(nan_max(tilts[k, 0], tilt_lo[k, 0]), tilt_hi[k, 0])
        ty = nan_min(nan_max(tilts[k, 1], tilt_lo[k, 1]), tilt_hi[k, 1])
        sk = nan_min(nan_max(s[k], s_lo[k]), s_hi[k])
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
        target = nan_min(nan_max(wanted[k], lo[k]), hi[k])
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
