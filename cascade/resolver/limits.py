"""Check targets against every limit the resolver enforces, and sample feasible ones.

:func:`check_targets` evaluates tilts and aggregate pressures against the calibrated tilt
ranges, the ``P_agr`` ranges, the load-dependent minimum ``P_agr`` and the bellows pressure
band, using the feed-forward models themselves (not a linearisation). Tests and benchmarks
use :func:`sample_feasible_targets` to draw random targets that satisfy all of them, whose
tip poses are then reachable goals by construction.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from pneutrunk.cascade.resolver.solver import Resolver
from pneutrunk.modules.calibration.validity import ChainRegions


@dataclass(frozen=True)
class TargetCheck:
    """Largest violation of each limit (``<= 0`` means satisfied).

    Attributes:
        finite: Every value is finite.
        tilt_rad: Largest excursion beyond a calibrated tilt range [rad].
        p_agr_bar: Largest excursion beyond a model's ``P_agr`` range [bar].
        load_bar: Largest shortfall below the load-dependent minimum ``P_agr`` [bar]
            (modules whose load no ``P_agr`` in range carries are held to the range top).
        pressure_bar: Largest excursion of a feed-forward bellows pressure beyond its band
            [bar].
        region_deg: Largest excursion of a module's tilt beyond its measured tilt region at
            its ``P_agr`` [deg] (``-inf`` when no module's model has a region).
    """

    finite: bool
    tilt_rad: float
    p_agr_bar: float
    load_bar: float
    pressure_bar: float
    region_deg: float = -np.inf

    def ok(self, tol: float = 1e-9, load_tol_bar: float = 1e-3) -> bool:
        """All limits hold and nothing is NaN.

        Args:
            tol: Tolerance of the tilt ranges, ``P_agr`` ranges and bellows band.
            load_tol_bar: Tolerance of the load minimum [bar]: the resolver re-evaluates it
                at every iterate, so ``P_agr`` may trail it by this much where the bellows
                band stops the final settle.
        """
        return self.finite and max(self.tilt_rad, self.p_agr_bar, self.pressure_bar,
                                   self.region_deg) <= tol and self.load_bar <= load_tol_bar


def check_targets(resolver: Resolver, tilts_rad: np.ndarray,
                  stiffness_bar: np.ndarray) -> TargetCheck:
    """Evaluate targets against every limit of ``resolver``.

    Args:
        resolver: The resolver whose limits apply.
        tilts_rad: ``(N, 2)`` tilts [rad].
        stiffness_bar: ``(N,)`` aggregate pressures [bar].
    """
    n = resolver.module_count
    tilts = np.asarray(tilts_rad, dtype=float).reshape(n, 2)
    s = np.asarray(stiffness_bar, dtype=float).reshape(n)
    if not (np.all(np.isfinite(tilts)) and np.all(np.isfinite(s))):
        return TargetCheck(False, np.inf, np.inf, np.inf, np.inf)
    lim = resolver.tilt_limits_rad
    tilt = float(np.max(np.maximum(lim[:, :, 0] - tilts, tilts - lim[:, :, 1])))
    rng = resolver.p_agr_range_bar
    p_agr = float(np.max(np.maximum(rng[:, 0] - s, s - rng[:, 1])))
    s_min = np.minimum(resolver.minimum_stiffness_bar(tilts), rng[:, 1])
    load = float(np.max(s_min - s))
    p = resolver.ff.pressures(tilts, s)
    lo, hi = resolver.pressure_band_bar
    pressure = float(np.max(np.maximum(lo - p, p - hi)))
    region = float(np.max(ChainRegions(resolver.chain.tilt_regions).excess_deg(tilts, s)))
    return TargetCheck(bool(np.all(np.isfinite(p))), tilt, p_agr, load, pressure, region)


def sample_feasible_targets(resolver: Resolver, rng: np.random.Generator | None = None,
                            spread: float = 1.0,
                            fractions: np.ndarray | None = None) -> tuple[np.ndarray, np.ndarray]:
    """Random tilts and ``P_agr`` that satisfy every limit of ``resolver``.

    Tilts are drawn uniformly from ``spread`` times each calibrated range (or placed at the
    given ``fractions`` of it); a module for which no ``P_agr`` level of the load rule's grid
    satisfies the bellows band and the load minimum has its tilts shrunk by 0.7 and the
    search repeats (the load depends on every tilt); a set that fails a coupled limit has
    all its tilts shrunk.

    Args:
        resolver: The resolver whose limits apply.
        rng: Random generator for the tilts and the choice among feasible levels; without
            it, ``fractions`` are required and the feasible level nearest each module's
            preferred stiffness is taken.
        spread: Fraction of each tilt range to draw from, in ``(0, 1]``.
        fractions: ``(N, 2)`` positions in ``[-1, 1]`` within each range (instead of drawing).

    Returns:
        ``(tilts (N, 2) [rad], stiffness (N,) [bar])`` with :func:`check_targets` ok.
    """
    n = resolver.module_count
    lim = resolver.tilt_limits_rad
    mid, half = lim.mean(axis=2), 0.5 * (lim[:, :, 1] - lim[:, :, 0])
    if fractions is None:
        if rng is None:
            raise ValueError("give rng or fractions")
        fractions = rng.uniform(-1.0, 1.0, (n, 2))
    tilts = mid + spread * half * np.clip(np.asarray(fractions, float).reshape(n, 2), -1, 1)
    grid = resolver.load.grid_bar
    lo, hi = resolver.pressure_band_bar
    pref = resolver.chain.stiffness_bar
    s = np.empty(n)
    for _ in range(60):
        s_min = resolver.minimum_stiffness_bar(tilts)
        bad = np.zeros(n, dtype=bool)
        for k in range(n):
            levels = grid[k][grid[k] >= s_min[k]]
            if levels.size:
                t = np.repeat(tilts[k:k + 1], levels.size, axis=0)
                p = _single_module(resolver, k, levels.size).pressures(t, levels)
                levels = levels[np.all((p >= lo[k]) & (p <= hi[k]), axis=1)]
            region = resolver.chain.tilt_regions[k] if resolver.chain.tilt_regions else None
            if levels.size and region is not None:   # inside the measured region there
                deg = np.degrees(tilts[k])
                levels = levels[region.contains(deg[0], deg[1], levels)]
            if not levels.size:
                bad[k] = True
            elif rng is None:
                s[k] = levels[np.argmin(np.abs(levels - pref[k]))]
            else:
                s[k] = levels[rng.integers(levels.size)]
        if not bad.any():
            if check_targets(resolver, tilts, s).ok():
                return tilts, s
            bad[:] = True  # a coupled limit fails: shrink every module
        elif np.any(s_min[bad] > np.array([g.max() for g in grid])[bad]):
            # Overloaded: the load minimum of a module depends on the tilts of the whole
            # chain above it, so shrinking that module alone would not help.
            bad[:] = True
        tilts = np.where(bad[:, None], 0.7 * tilts, tilts)
    raise RuntimeError("no feasible targets found; the limits leave no room")


def _single_module(resolver: Resolver, k: int, copies: int):  # noqa: ANN202
    from pneutrunk.cascade.resolver.feedforward import StackedFeedForward

    return StackedFeedForward([resolver.chain.feedforward[k]] * copies)
