"""Algorithm 1 of the paper: bellows pressures for a reference tilt from a point cloud.

As intended (DESIGN 3.4; the printed version has two typos): the region holds the cloud
points within ``anT`` of the reference in the ``(alpha_x, alpha_y)`` plane (the printed first
test uses ``alpha_x`` only) and within ``aggrT`` of the requested aggregate pressure; while
it is empty both tolerances grow by their increments. The point of the region nearest to the
reference (plane distance ``sqrt(dx^2 + dy^2)``; the printed one has a minus) is taken if it
lies within ``acceptableTol``, otherwise the region's mean pressures.

Two implementations give the same answers: :func:`extract_pressures` (vectorised over all
references with KD-trees) and :func:`extract_pressures_loop` (the plain per-reference loop,
kept as the reference for tests and the benchmark ratio). Conventions both share, so they
agree bit for bit on the thresholds:

* after ``k`` growth steps the tolerances are ``anT + k * incrementAngle`` and
  ``aggrT + k * incrementPressure`` (not a running sum, which drifts in floating point);
* among equidistant nearest points the lowest cloud index wins (MATLAB ``min`` semantics);
* the region mean is the arithmetic mean of the region's pressures.
"""

from __future__ import annotations

import math
from dataclasses import asdict, dataclass

import numpy as np
from scipy.spatial import cKDTree

from pneutrunk.modules.calibration.pointcloud import PointCloud
from pneutrunk.modules.errors import InvalidInputError

_CANDIDATES = 8  # nearest candidates per query, enough to break ties among equidistant points


@dataclass(frozen=True)
class Algorithm1Params:
    """Parameters of Algorithm 1 (paper names in brackets).

    The paper does not print its values. The defaults were chosen on the twin's 0.2 bar
    sweep and the lab's 0.3 bar files (band errors at P_agr 6, 9 and 12, see the calibration
    report): a plane tolerance of 1.5 deg averages sensor noise; an aggregate tolerance of
    0.35 bar keeps the region within about one pressure step of the requested stiffness and
    is deliberately not a multiple of the usual steps: with 0.3 bar the lab's float32
    pressures (0.30000001) put the ``P_agr + 0.3`` points just outside and the ``- 0.3``
    points just inside, which biased data3's model by +0.045 bar (0.001 bar with 0.35).

    Attributes:
        an_t_deg: Initial plane tolerance around the reference (``anT``) [deg].
        aggr_t_bar: Initial aggregate-pressure tolerance (``aggrT``) [bar].
        increment_angle_deg: Growth of ``anT`` per empty region (``incrementAngle``) [deg].
        increment_pressure_bar: Growth of ``aggrT`` per empty region
            (``incrementPressure``) [bar].
        acceptable_tol_deg: Largest plane distance at which the nearest point is taken as
            is (``acceptableTol``) [deg]; beyond it the region mean is used.
    """

    an_t_deg: float = 1.5
    aggr_t_bar: float = 0.35
    increment_angle_deg: float = 0.1
    increment_pressure_bar: float = 0.05
    acceptable_tol_deg: float = 0.05

    def __post_init__(self) -> None:
        for name, value in asdict(self).items():
            if not math.isfinite(value):
                raise InvalidInputError(name, "must be finite")
        for name in ("an_t_deg", "aggr_t_bar", "acceptable_tol_deg"):
            if getattr(self, name) < 0:
                raise InvalidInputError(name, "must be >= 0")
        # Both must grow, or an empty region could stay empty forever.
        for name in ("increment_angle_deg", "increment_pressure_bar"):
            if not getattr(self, name) > 0:
                raise InvalidInputError(name, "must be > 0 so the search terminates")

    def an_t_at(self, steps: np.ndarray | int) -> np.ndarray | float:
        """Plane tolerance after ``steps`` growth steps [deg]."""
        return self.an_t_deg + steps * self.increment_angle_deg

    def aggr_t_at(self, steps: np.ndarray | int) -> np.ndarray | float:
        """Aggregate tolerance after ``steps`` growth steps [bar]."""
        return self.aggr_t_bar + steps * self.increment_pressure_bar

    def to_dict(self) -> dict:
        """Plain dictionary with the paper's names alongside."""
        return {**asdict(self), "paper_names": {
            "an_t_deg": "anT", "aggr_t_bar": "aggrT", "increment_angle_deg": "incrementAngle",
            "increment_pressure_bar": "incrementPressure",
            "acceptable_tol_deg": "acceptableTol"}}


@dataclass(frozen=True)
class Algorithm1Result:
    """Output of Algorithm 1 for a batch of references at one aggregate pressure.

    Attributes:
        pressures_bar: ``(Q, 3)`` pressures P1, P2, P3 [bar].
        growth_steps: ``(Q,)`` how many times the tolerances grew before the region was
            non-empty (0: found at the initial tolerances).
        used_nearest: ``(Q,)`` True where the nearest point was within ``acceptableTol``.
        nearest_distance_deg: ``(Q,)`` plane distance of the nearest region point [deg].
    """

    pressures_bar: np.ndarray
    growth_steps: np.ndarray
    used_nearest: np.ndarray
    nearest_distance_deg: np.ndarray


def planar_distance_deg(ax: np.ndarray, ay: np.ndarray, ref_x: np.ndarray,
                        ref_y: np.ndarray) -> np.ndarray:
    """Distance in the ``(alpha_x, alpha_y)`` plane [deg] (one formula for both versions)."""
    dx = ax - ref_x
    dy = ay - ref_y
    return np.sqrt(dx * dx + dy * dy)


def _smallest_step(value: np.ndarray, base: float, increment: float) -> np.ndarray:
    """Smallest ``k >= 0`` with ``value <= base + k * increment``, evaluated exactly so."""
    k = np.maximum(np.ceil((value - base) / increment), 0.0)
    # The division may round across the boundary: settle it with the comparison itself.
    down = (k > 0) & (value <= base + (k - 1) * increment)
    k = np.where(down, k - 1, k)
    k = np.where(value > base + k * increment, k + 1, k)
    return k.astype(np.int64)


def _check_refs(ref_x_deg: np.ndarray, ref_y_deg: np.ndarray,
                p_agr_bar: float) -> tuple[np.ndarray, np.ndarray]:
    rx, ry = (np.asarray(v, dtype=float).ravel() for v in np.broadcast_arrays(ref_x_deg,
                                                                              ref_y_deg))
    if not (np.all(np.isfinite(rx)) and np.all(np.isfinite(ry))):
        raise InvalidInputError("reference tilts", "contain NaN or infinite values")
    if not math.isfinite(p_agr_bar):
        raise InvalidInputError("p_agr_bar", "must be finite")
    return rx, ry


def extract_pressures(cloud: PointCloud, ref_x_deg: np.ndarray, ref_y_deg: np.ndarray,
                      p_agr_bar: float, params: Algorithm1Params = Algorithm1Params()
                      ) -> Algorithm1Result:
    """Algorithm 1 for many references at one aggregate pressure (vectorised).

    The growth loop is run in "epochs": between two growth steps at which a new aggregate
    band is reached the candidate set is fixed, so a KD-tree over it answers, for every
    pending reference at once, the step at which the plane tolerance reaches its nearest
    candidate.

    Args:
        cloud: The point cloud.
        ref_x_deg: Reference ``alpha_x`` (any shape, flattened) [deg].
        ref_y_deg: Reference ``alpha_y`` (broadcast with ``ref_x_deg``) [deg].
        p_agr_bar: Requested aggregate pressure [bar].
        params: Algorithm parameters.

    Returns:
        Pressures and diagnostics per reference, in flattened reference order.
    """
    rx, ry = _check_refs(ref_x_deg, ref_y_deg, p_agr_bar)
    tilts, pressures = cloud.tilts_deg, cloud.pressures_bar
    band_step = _smallest_step(np.abs(cloud.aggregate_bar - p_agr_bar), params.aggr_t_bar,
                               params.increment_pressure_bar)
    epochs = np.unique(band_step)
    q = rx.size
    steps = np.full(q, -1, dtype=np.int64)
    nearest = np.full(q, -1, dtype=np.int64)
    nearest_d = np.full(q, np.inf)
    pending = np.arange(q)
    for e, k_start in enumerate(epochs):
        if pending.size == 0:
            break
        members = np.flatnonzero(band_step <= k_start)
        # One representative (the lowest index) per distinct tilt keeps ties breakable.
        _, first = np.unique(tilts[members], axis=0, return_index=True)
        reps = members[np.sort(first)]
        kq = min(_CANDIDATES, reps.size)
        _, cand = cKDTree(tilts[reps]).query(np.c_[rx[pending], ry[pending]], k=kq)
        cidx = reps[np.asarray(cand).reshape(pending.size, kq)]
        d = planar_distance_deg(tilts[cidx, 0], tilts[cidx, 1], rx[pending, None],
                                ry[pending, None])
        dmin = d.min(axis=1)
        best = np.where(d == dmin[:, None], cidx, np.iinfo(np.int64).max).min(axis=1)
        k_need = np.maximum(_smallest_step(dmin, params.an_t_deg, params.increment_angle_deg),
                            k_start)
        done = np.ones(pending.size, bool) if e + 1 == epochs.size else k_need < epochs[e + 1]
        idx = pending[done]
        steps[idx], nearest[idx], nearest_d[idx] = k_need[done], best[done], dmin[done]
        pending = pending[~done]

    out = pressures[nearest].copy()
    used_nearest = nearest_d <= params.acceptable_tol_deg
    need_mean = np.flatnonzero(~used_nearest)
    for k in np.unique(steps[need_mean]):
        group = need_mean[steps[need_mean] == k]
        members = np.flatnonzero(band_step <= k)
        radius = float(params.an_t_at(k))
        tree = cKDTree(tilts[members])
        # Gather with a hair of slack, then decide membership with the exact formula.
        pairs = tree.sparse_distance_matrix(cKDTree(np.c_[rx[group], ry[group]]),
                                            radius * (1 + 1e-9) + 1e-12, output_type="ndarray")
        pi, gj = members[pairs["i"]], pairs["j"]
        inside = planar_distance_deg(tilts[pi, 0], tilts[pi, 1], rx[group[gj]],
                                     ry[group[gj]]) <= radius
        pi, gj = pi[inside], gj[inside]
        counts = np.bincount(gj, minlength=group.size)
        for b in range(3):
            out[group, b] = np.bincount(gj, weights=pressures[pi, b],
                                        minlength=group.size) / counts
    return Algorithm1Result(out, steps, used_nearest, nearest_d)


def extract_pressures_loop(cloud: PointCloud, ref_x_deg: np.ndarray, ref_y_deg: np.ndarray,
                           p_agr_bar: float, params: Algorithm1Params = Algorithm1Params()
                           ) -> Algorithm1Result:
    """Algorithm 1 as a plain loop over references (reference implementation, slow)."""
    rx, ry = _check_refs(ref_x_deg, ref_y_deg, p_agr_bar)
    tilts, pressures = cloud.tilts_deg, cloud.pressures_bar
    delta = np.abs(cloud.aggregate_bar - p_agr_bar)
    q = rx.size
    out = np.empty((q, 3))
    steps = np.empty(q, dtype=np.int64)
    used = np.empty(q, dtype=bool)
    dist = np.empty(q)
    for n in range(q):
        d = planar_distance_deg(tilts[:, 0], tilts[:, 1], rx[n], ry[n])
        k = 0
        while True:
            region = np.flatnonzero((d <= params.an_t_at(k)) & (delta <= params.aggr_t_at(k)))
            if region.size:
                break
            k += 1
        j = region[np.argmin(d[region])]  # argmin returns the first (lowest index) minimum
        steps[n], dist[n] = k, d[j]
        used[n] = d[j] <= params.acceptable_tol_deg
        out[n] = pressures[j] if used[n] else pressures[region].mean(axis=0)
    return Algorithm1Result(out, steps, used, dist)
