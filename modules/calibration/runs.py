"""Sweep runs inside one point cloud, and which of them describe the same module.

A cloud file may hold more than one sweep. The lab's ``data1`` and ``data2`` begin with an
11^3 sweep of 0-3 bar (file rows 1-1331) followed by the rest of a 17^3 sweep of 0-4.8 bar,
which starts at its own 1332nd set point. On the 732 set points both sweeps measured, their
tilts differ by 4.5 deg on average in ``alpha_x`` (RMS 5.6 and 3.5 deg per axis), while
neighbouring points within either sweep are consistent to 0.3-0.4 deg (the noise of
:func:`neighbour_noise_deg`). No single map ``tilt(P1, P2, P3)`` fits both, so a model
calibrated on the mixture is off by degrees wherever the two overlap (P_agr below about
9 bar). The later sweep is the module as it is now.

The rules (no maintained library splits sweep logs, so they are written here):

* **Runs.** Rows are read in file order; a row whose set point (pressures rounded to
  :data:`SET_POINT_DECIMALS`: the lab's float32 pressures differ by 1e-7 bar) already
  occurred in the current run starts a new run: a sweep restarted or resumed over points it
  had measured.
* **Agreement.** Two runs agree when, over the set points both measured, the RMS difference
  of each tilt axis is at most ``agreement_deg`` (default :data:`DEFAULT_AGREEMENT_DEG`, the
  lab's sensor step: two readings of one static tilt by a sensor quantised to whole degrees,
  its noise below half a step, differ by at most one step).
* **Selection.** The last run is kept. Going backwards, each earlier run is kept unless it
  disagrees with a kept run on the set points they share; then the later measurement
  supersedes the whole earlier run (the module changed between the runs, so its points
  outside the overlap are of the old state too). A run sharing no set point with a kept run
  cannot be compared and is kept.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from pneutrunk.modules.calibration.pointcloud import PointCloud
from pneutrunk.modules.errors import InvalidInputError

SET_POINT_DECIMALS = 3
DEFAULT_AGREEMENT_DEG = 1.0


@dataclass(frozen=True)
class SweepRun:
    """One run of a cloud: consecutive rows without a repeated set point.

    Attributes:
        number: 1-based run number in file order.
        first_row: 1-based file row of its first point.
        last_row: 1-based file row of its last point.
        points: Number of points.
        noise_deg: ``(x, y)`` noise of neighbouring points [deg] (:func:`neighbour_noise_deg`),
            ``None`` when the run holds no three equally spaced set points on a line.
    """

    number: int
    first_row: int
    last_row: int
    points: int
    noise_deg: tuple[float, float] | None

    def to_dict(self) -> dict:
        """JSON-ready dictionary."""
        return {"run": self.number, "rows": [self.first_row, self.last_row],
                "points": self.points,
                "noise_deg": None if self.noise_deg is None else list(self.noise_deg)}


@dataclass(frozen=True)
class RunComparison:
    """Two runs on the set points both measured.

    Attributes:
        earlier: Number of the earlier run.
        later: Number of the later run.
        shared_points: Set points both measured.
        rms_difference_deg: ``(x, y)`` RMS of later minus earlier tilt [deg].
        mean_difference_deg: ``(x, y)`` mean of later minus earlier tilt [deg].
        agree: Whether both RMS values are within the agreement limit.
    """

    earlier: int
    later: int
    shared_points: int
    rms_difference_deg: tuple[float, float]
    mean_difference_deg: tuple[float, float]
    agree: bool

    def to_dict(self) -> dict:
        """JSON-ready dictionary."""
        return {"runs": [self.earlier, self.later], "shared_points": self.shared_points,
                "rms_difference_deg": list(self.rms_difference_deg),
                "mean_difference_deg": list(self.mean_difference_deg), "agree": self.agree}


@dataclass(frozen=True)
class RunSelection:
    """The runs of a cloud and the consistent part of it.

    Attributes:
        cloud: The points of the kept runs (file order).
        runs: Every run.
        comparisons: The comparisons made (each earlier run against each kept later run it
            shares set points with).
        kept: Numbers of the kept runs.
        dropped: Numbers of the dropped runs.
        agreement_deg: The agreement limit [deg].
    """

    cloud: PointCloud
    runs: tuple[SweepRun, ...]
    comparisons: tuple[RunComparison, ...]
    kept: tuple[int, ...]
    dropped: tuple[int, ...]
    agreement_deg: float

    def messages(self) -> list[str]:
        """One line per dropped run, naming its rows and what it disagrees with."""
        out = []
        by_number = {r.number: r for r in self.runs}
        for number in self.dropped:
            run = by_number[number]
            worst = max((c for c in self.comparisons if c.earlier == number and not c.agree),
                        key=lambda c: max(c.rms_difference_deg))
            later = by_number[worst.later]
            rms = "/".join(f"{v:.2f}" for v in worst.rms_difference_deg)
            noise = ("" if run.noise_deg is None else
                     ", neighbouring points within it agree to "
                     + "/".join(f"{v:.2f}" for v in run.noise_deg) + " deg")
            out.append(f"rows {run.first_row}-{run.last_row} (run {number} of "
                       f"{len(self.runs)}, {run.points} points) dropped: "
                       f"{worst.shared_points} of their set points are measured again in rows "
                       f"{later.first_row}-{later.last_row} with tilts {rms} deg RMS (x/y) "
                       f"apart (limit {self.agreement_deg:g} deg){noise}; the later run is "
                       "kept")
        return out

    def to_dict(self) -> dict:
        """JSON-ready dictionary (for a model's provenance)."""
        return {"rule": "runs split where a set point repeats within a run; an earlier run "
                        "whose tilts differ from a kept later run's on their shared set points "
                        f"by more than {self.agreement_deg:g} deg RMS (either axis) is dropped",
                "runs": [r.to_dict() for r in self.runs],
                "comparisons": [c.to_dict() for c in self.comparisons],
                "kept": list(self.kept), "dropped": list(self.dropped)}


def set_point_keys(pressures_bar: np.ndarray) -> np.ndarray:
    """``(M, 3)`` integer keys of the set points (pressures in units of 10^-decimals bar)."""
    return np.round(np.asarray(pressures_bar, float) * 10 ** SET_POINT_DECIMALS).astype(np.int64)


def split_runs(cloud: PointCloud) -> np.ndarray:
    """``(M,)`` 0-based run index of every point (a repeated set point starts a new run)."""
    keys = set_point_keys(cloud.pressures_bar)
    run = np.empty(cloud.size, dtype=np.int64)
    current = 0
    seen: set[tuple[int, int, int]] = set()
    for i, key in enumerate(map(tuple, keys)):
        if key in seen:
            current += 1
            seen = set()
        seen.add(key)
        run[i] = current
    return run


def neighbour_noise_deg(cloud: PointCloud) -> tuple[float, float] | None:
    """Tilt noise estimated from second differences along each bellows' pressure [deg].

    For every three set points ``p, p + s e_b, p + 2 s e_b`` of the cloud (``s`` the smallest
    step of bellows ``b``), the second difference of the tilts has variance ``6 sigma^2``
    for independent noise of variance ``sigma^2`` (the map's own curvature adds a little).

    Returns:
        ``(sigma_x, sigma_y)`` [deg], or ``None`` when no such triple exists.
    """
    keys = set_point_keys(cloud.pressures_bar)
    index = {k: i for i, k in enumerate(map(tuple, keys))}
    seconds = []
    for b in range(3):
        levels = np.unique(keys[:, b])
        if levels.size < 3:
            continue
        step = int(np.min(np.diff(levels)))
        shift = np.zeros(3, dtype=np.int64)
        shift[b] = step
        for i, key in enumerate(keys):
            j = index.get(tuple(key + shift))
            k = index.get(tuple(key + 2 * shift))
            if j is not None and k is not None:
                t = cloud.tilts_deg
                seconds.append(t[k] - 2 * t[j] + t[i])
    if not seconds:
        return None
    sigma = np.sqrt(np.mean(np.square(seconds), axis=0) / 6.0)
    return round(float(sigma[0]), 4), round(float(sigma[1]), 4)


def _compare(cloud: PointCloud, run: np.ndarray, earlier: int, later: int,
             agreement_deg: float) -> RunComparison | None:
    keys = set_point_keys(cloud.pressures_bar)
    late = {tuple(keys[i]): i for i in np.flatnonzero(run == later)}
    pairs = [(i, late[tuple(keys[i])]) for i in np.flatnonzero(run == earlier)
             if tuple(keys[i]) in late]
    if not pairs:
        return None
    a, b = np.array(pairs).T
    diff = cloud.tilts_deg[b] - cloud.tilts_deg[a]
    rms = np.sqrt(np.mean(diff ** 2, axis=0))
    return RunComparison(earlier + 1, later + 1, len(pairs),
                         (round(float(rms[0]), 4), round(float(rms[1]), 4)),
                         tuple(round(float(v), 4) for v in diff.mean(axis=0)),
                         bool(np.all(rms <= agreement_deg)))


def select_consistent_runs(cloud: PointCloud,
                           agreement_deg: float = DEFAULT_AGREEMENT_DEG) -> RunSelection:
    """Split a cloud into runs and keep the ones consistent with the last (module notes).

    Args:
        cloud: The cloud, rows in file order.
        agreement_deg: Largest RMS tilt difference per axis of two runs that agree [deg].

    Raises:
        InvalidInputError: If ``agreement_deg`` is not a finite number > 0.
    """
    if not (np.isfinite(agreement_deg) and agreement_deg > 0):
        raise InvalidInputError("agreement_deg", "must be a finite number > 0")
    run = split_runs(cloud)
    count = int(run.max()) + 1
    runs = []
    for r in range(count):
        sel = np.flatnonzero(run == r)
        part = cloud.subset(sel)
        runs.append(SweepRun(r + 1, int(part.rows[0]), int(part.rows[-1]), part.size,
                             neighbour_noise_deg(part)))
    kept = [count - 1]
    comparisons: list[RunComparison] = []
    for r in range(count - 2, -1, -1):
        checks = [c for c in (_compare(cloud, run, r, k, agreement_deg) for k in kept)
                  if c is not None]
        comparisons.extend(checks)
        if all(c.agree for c in checks):
            kept.append(r)
    kept_sorted = tuple(sorted(k + 1 for k in kept))
    dropped = tuple(r + 1 for r in range(count) if r not in kept)
    selected = cloud if not dropped else cloud.subset(np.isin(run, kept))
    return RunSelection(selected, tuple(runs), tuple(comparisons), kept_sorted, dropped,
                        float(agreement_deg))
