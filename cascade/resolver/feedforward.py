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
from numba.extending import register_jitable

from pneutrunk.modules.calibration.feedforward import (
    FeedForwardModel,
    coefficient_at,
    coefficient_slope,
    feedforward_records,
    model_pressure,
    normalised_level,
    surface_gradient,
    surface_pressure,
)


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
        ff_evaluate(self.records, np.ascontiguousarray(tilts_rad, dtype=float),
                    np.ascontiguousarray(p_agr_bar, dtype=float), False, out, self._dt, self._ds)
        return out

    def linearise(self, tilts_rad: np.ndarray, p_agr_bar: np.ndarray
                  ) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
        """:meth:`evaluate` into buffers reused by the next call (the resolver's inner loop).

        Returns:
            ``(pressures (N, 3), dP/dtilt (N, 3, 2), dP/dP_agr (N, 3))``, overwritten by the
            next call: copy what must outlive it.
        """
        ff_evaluate(self.records, tilts_rad, p_agr_bar, True, self._p, self._dt, self._ds)
        return self._p, self._dt, self._ds

    def evaluate(self, tilts_rad: np.ndarray, p_agr_bar: np.ndarray) -> StackedPressures:
        """Pressures and their analytic derivatives at tilts ``(N, 2)`` and ``P_agr (N,)``."""
        n = self.module_count
        p, dt, ds = np.empty((n, 3)), np.empty((n, 3, 2)), np.empty((n, 3))
        ff_evaluate(self.records, np.ascontiguousarray(tilts_rad, dtype=float),
                    np.ascontiguousarray(p_agr_bar, dtype=float), True, p, dt, ds)
        return StackedPressures(p, dt, ds)


_DEG = 180.0 / math.pi

#: The fixed band of a resolver, per module: tilt limits [rad], the upper ``P_agr`` limit
#: [bar] and the lowest and highest bellows pressures [bar].
BAND_DTYPE = np.dtype([
    ("tilt_lower_rad", np.float64, (2,)),
    ("tilt_upper_rad", np.float64, (2,)),
    ("stiffness_upper_bar", np.float64),
    ("pressure_lower_bar", np.float64, (3,)),
    ("pressure_upper_bar", np.float64, (3,)),
], align=True)


def band_records(tilt_lower_rad: np.ndarray, tilt_upper_rad: np.ndarray,
                 stiffness_upper_bar: np.ndarray, pressure_lower_bar: np.ndarray,
                 pressure_upper_bar: np.ndarray) -> np.ndarray:
    """The :data:`BAND_DTYPE` records ``(N,)`` of a resolver's limits.

    Args:
        tilt_lower_rad: ``(N, 2)`` lower tilt limits [rad].
        tilt_upper_rad: ``(N, 2)`` upper tilt limits [rad].
        stiffness_upper_bar: ``(N,)`` upper ``P_agr`` limits [bar].
        pressure_lower_bar: ``(N, 3)`` lowest bellows pressures [bar].
        pressure_upper_bar: ``(N, 3)`` highest bellows pressures [bar].
    """
    out = np.zeros(len(stiffness_upper_bar), dtype=BAND_DTYPE)
    out["tilt_lower_rad"] = tilt_lower_rad
    out["tilt_upper_rad"] = tilt_upper_rad
    out["stiffness_upper_bar"] = stiffness_upper_bar
    out["pressure_lower_bar"] = pressure_lower_bar
    out["pressure_upper_bar"] = pressure_upper_bar
    return out


# -- compiled kernels --


@njit(cache=True)
def ff_evaluate(models, tilts, p_agr, with_derivatives, p_out, dt_out,
                ds_out):  # pragma: no cover - compiled
    """Pressures (and derivatives) of every module's feed-forward model (eq. 10).

    Args:
        models: ``(N,)`` :data:`~pneutrunk.modules.calibration.feedforward.FEEDFORWARD_DTYPE`
            records.
        tilts: ``(N, 2)`` tilts ``(alpha_x, alpha_y)`` [rad].
        p_agr: ``(N,)`` aggregate pressures [bar].
        with_derivatives: Also fill ``dt_out`` and ``ds_out``.
        p_out: ``(N, 3)`` pressures [bar].
        dt_out: ``(N, 3, 2)`` ``dP/dalpha`` [bar/rad].
        ds_out: ``(N, 3)`` ``dP/dP_agr`` [1].
    """
    for m in range(tilts.shape[0]):
        model = models[m]
        ax = tilts[m, 0] * _DEG
        ay = tilts[m, 1] * _DEG
        s = normalised_level(model, p_agr[m])
        for b in range(3):
            c0 = coefficient_at(model, b, 0, s)
            c1 = coefficient_at(model, b, 1, s)
            c2 = coefficient_at(model, b, 2, s)
            c3 = coefficient_at(model, b, 3, s)
            c4 = coefficient_at(model, b, 4, s)
            c5 = coefficient_at(model, b, 5, s)
            p_out[m, b] = surface_pressure(c0, c1, c2, c3, c4, c5, ax, ay)
            if with_derivatives:
                gx, gy = surface_gradient(c1, c2, c3, c4, c5, ax, ay)
                dt_out[m, b, 0] = gx * _DEG
                dt_out[m, b, 1] = gy * _DEG
                # Eq. 10 is linear in its coefficients: dP/dP_agr is the slopes' surface.
                ds_out[m, b] = surface_pressure(
                    coefficient_slope(model, b, 0, s), coefficient_slope(model, b, 1, s),
                    coefficient_slope(model, b, 2, s), coefficient_slope(model, b, 3, s),
                    coefficient_slope(model, b, 4, s), coefficient_slope(model, b, 5, s),
                    ax, ay)


@register_jitable
def nan_max(a, b):  # pragma: no cover - compiled
    """``np.maximum`` of two floats (NaN propagates), so fused kernels match NumPy."""
    if a != a:
        return a
    if b != b:
        return b
    return a if a >= b else b


@register_jitable
def nan_min(a, b):  # pragma: no cover - compiled
    """``np.minimum`` of two floats (NaN propagates)."""
    if a != a:
        return a
    if b != b:
        return b
    return a if a <= b else b


@register_jitable
def band_excess(models, band, m, tilt_x, tilt_y, stiffness, excess_out
                ):  # pragma: no cover - compiled
    """How far each bellows pressure of module ``m`` leaves its band (``<= 0`` inside) [bar].

    Args:
        models: ``(N,)`` feed-forward model records.
        band: ``(N,)`` :data:`BAND_DTYPE` records.
        m: Module index.
        tilt_x: Tilt about x [rad].
        tilt_y: Tilt about y [rad].
        stiffness: ``P_agr`` [bar].
        excess_out: ``(3,)`` (a row of an ``(N, 3)`` array) written [bar].

    Returns:
        The largest of the three.
    """
    worst = -math.inf
    for b in range(3):
        p = model_pressure(models[m], b, stiffness, tilt_x * _DEG, tilt_y * _DEG)
        v = max(p - band[m].pressure_upper_bar[b], band[m].pressure_lower_bar[b] - p)
        excess_out[b] = v
        worst = max(worst, v)
    return worst


@njit(cache=True)
def clip_into_band(models, band, stiffness_floor, tilts, stiffness,
                   excess_out):  # pragma: no cover - compiled
    """Clip tilts and ``P_agr`` into their boxes in place (as ``np.clip``), check the band.

    The tilts go into the band's tilt limits, every ``P_agr`` into
    ``[stiffness_floor, stiffness_upper_bar]``; then the feed-forward pressures there are
    compared with the pressure band (:func:`band_excess`).

    Args:
        models: ``(N,)`` :data:`~pneutrunk.modules.calibration.feedforward.FEEDFORWARD_DTYPE`
            records.
        band: ``(N,)`` :data:`BAND_DTYPE` records.
        stiffness_floor: ``(N,)`` lowest ``P_agr`` [bar] (range and load minimum).
        tilts: ``(N, 2)`` tilts [rad], clipped in place.
        stiffness: ``(N,)`` ``P_agr`` [bar], clipped in place.
        excess_out: ``(N, 3)`` excursions beyond the band (``<= 0`` inside) [bar].

    Returns:
        The largest excursion.
    """
    worst = -math.inf
    for k in range(stiffness.shape[0]):
        limits = band[k]
        for a in range(2):
            tilts[k, a] = nan_min(nan_max(tilts[k, a], limits.tilt_lower_rad[a]),
                                  limits.tilt_upper_rad[a])
        stiffness[k] = nan_min(nan_max(stiffness[k], stiffness_floor[k]),
                               limits.stiffness_upper_bar)
        worst = max(worst, band_excess(models, band, k, tilts[k, 0], tilts[k, 1], stiffness[k],
                                       excess_out[k]))
    return worst


@njit(cache=True)
def toward_preference(models, band, tilts, stiffness, wanted, lowest, highest,
                      out):  # pragma: no cover - compiled
    """Move every ``P_agr`` towards its target as far as the bellows band allows.

    The target is ``wanted`` clipped into ``[lowest, highest]`` (as ``np.clip``). Per module
    (its pressures depend on its own tilt and ``P_agr`` only) the largest fraction of the way
    in ``1, 1/2, ..., 1/64`` whose pressures stay in the band; a module within ``1e-12`` bar
    of its target, or with no such fraction, keeps its ``P_agr``.

    Args:
        models: ``(N,)`` feed-forward model records.
        band: ``(N,)`` :data:`BAND_DTYPE` records.
        tilts: ``(N, 2)`` tilts [rad].
        stiffness: ``(N,)`` current ``P_agr`` [bar].
        wanted: ``(N,)`` wanted ``P_agr`` [bar].
        lowest: ``(N,)`` lowest target [bar].
        highest: ``(N,)`` highest target [bar].
        out: ``(N,)`` the moved ``P_agr`` [bar].
    """
    excess = np.empty(3)
    for k in range(stiffness.shape[0]):
        out[k] = stiffness[k]
        target = nan_min(nan_max(wanted[k], lowest[k]), highest[k])
        if not abs(target - stiffness[k]) > 1e-12:
            continue
        frac = 1.0
        for _ in range(7):
            trial = stiffness[k] + frac * (target - stiffness[k])
            if band_excess(models, band, k, tilts[k, 0], tilts[k, 1], trial, excess) <= 0.0:
                out[k] = trial
                break
            frac *= 0.5
