"""The calibration sweep on a rig: every pressure triple of a grid, settled, measured, kept.

A sweep on a bench takes hours (the paper's 17^3 = 4913 points at a few seconds each), so a
recorded point must survive a crash, a power cut or a full disk, and an interrupted sweep must
continue where it stopped as if it had not been interrupted:

* the cloud (:class:`CloudLog`) is an append-only CSV, one row per point, flushed and
  fsynced after every row; its first five columns are the paper's
  ``alpha_x_deg,alpha_y_deg,p1_bar,p2_bar,p3_bar`` (``cascade calibrate`` reads it as is);
* a manifest beside it (:func:`manifest_path`) holds the fingerprint of what was swept (the
  module's configuration, the grid, the point order, the profile, the measurement plan);
  :func:`check_manifest` names what differs;
* resuming drops a torn last line (a write cut short) with a warning, checks every kept row
  against the grid, and re-approaches the last complete point along the pressure path the
  uninterrupted sweep took to it (each bellows from the same side, from the value it had
  before), so the bellows' hysteresis memory matches;
* between points the command ramps at a bounded rate; at each point the run waits for the
  tilt to settle (a minimum time, then the mean of one window against the previous one
  within a tolerance, or a timeout that is recorded), then records the mean and spread of M
  readings;
* any fault the rig reports vents the module and stops the sweep (:class:`SweepFaultError`);
  Ctrl-C vents and stops cleanly (:class:`SweepInterruptedError`); either leaves a resumable
  cloud.

The rig is anything with the :class:`Rig` protocol (one control cycle: command, wait, read;
vent; a latched fault): the CLI wraps a module's configured hardware adapter (the twin or a
PLC link) with its safety layer, so this module does not import the hardware layer.
"""

from __future__ import annotations

import hashlib
import json
import os
from collections.abc import Callable
from dataclasses import asdict, dataclass, field
from pathlib import Path
from typing import Protocol

import numpy as np

from pneutrunk.modules.calibration.pointcloud import COLUMN_NAMES, DataFileError
from pneutrunk.modules.errors import InvalidInputError, ModuleError

MANIFEST_FORMAT = "pneutrunk-cascade/sweep-manifest"
MANIFEST_VERSION = 1
POINT_ORDER = "P1 fastest, then P2, then P3 (the lab's files)"
CLOUD_COLUMNS = (*COLUMN_NAMES, "point", "alpha_x_std_deg", "alpha_y_std_deg", "p1_read_bar",
                 "p2_read_bar", "p3_read_bar", "settle_s", "settled")
_PRESSURE_MATCH_BAR = 1e-6   # a kept row's pressures must be the grid's (written with %.6f)

ProgressCallback = Callable[[int, int], None]


class SweepError(ModuleError):
    """Root of the rig sweep's errors; the cloud written so far is kept."""


class ManifestMismatchError(SweepError):
    """``--resume`` of a cloud swept with something else (config, grid, order, profile).

    Attributes:
        path: The manifest.
        differences: The fingerprint fields that differ.
    """

    def __init__(self, path: str, differences: list[str]) -> None:
        self.path = path
        self.differences = differences
        super().__init__(f"{path}: cannot resume, the sweep differs from the recorded one: "
                         + "; ".join(differences))


class SweepStorageError(SweepError):
    """The cloud or its manifest cannot be written (full disk, read-only output).

    Attributes:
        path: The file.
        reason: The operating system's reason.
        points_kept: Complete rows in the cloud.
    """

    def __init__(self, path: str, reason: str, points_kept: int) -> None:
        self.path = path
        self.reason = reason
        self.points_kept = points_kept
        super().__init__(f"{path}: cannot write ({reason}); stopped and vented, the "
                         f"{points_kept} point(s) recorded are kept; free space or fix the "
                         "output, then resume with --resume")


class SweepFaultError(SweepError):
    """The rig reported a fault: the module was vented and the sweep stopped.

    Attributes:
        point: Index of the point being approached or measured.
        reason: The fault.
        points_kept: Complete rows in the cloud.
    """

    def __init__(self, point: int, reason: str, points_kept: int) -> None:
        self.point = point
        self.reason = reason
        self.points_kept = points_kept
        super().__init__(f"fault at point {point}: {reason}; vented and stopped, "
                         f"{points_kept} point(s) kept (resume with --resume after the fault "
                         "is cleared)")


class SweepInterruptedError(SweepError):
    """Stopped on request (Ctrl-C): vented, the cloud is complete up to the last point.

    Attributes:
        points_kept: Complete rows in the cloud.
    """

    def __init__(self, points_kept: int) -> None:
        self.points_kept = points_kept
        super().__init__(f"interrupted: vented and stopped with {points_kept} point(s) "
                         "recorded; continue with --resume")


@dataclass(frozen=True)
class RigSample:
    """One reading of the rig.

    Attributes:
        time_s: Rig clock [s].
        tilts_deg: ``(2,)`` measured tilts [deg].
        pressures_bar: ``(3,)`` pressure readbacks [bar].
    """

    time_s: float
    tilts_deg: np.ndarray
    pressures_bar: np.ndarray


class Rig(Protocol):
    """What the sweep needs of a module on a bench (or its twin)."""

    @property
    def control_period_s(self) -> float:
        """Period of one :meth:`cycle` [s]."""

    @property
    def fault(self) -> str | None:
        """The latched fault, if any (``None``: healthy)."""

    def cycle(self, pressures_bar: np.ndarray) -> RigSample:
        """Command three pressures, let one control period pass, read."""

    def vent(self) -> None:
        """Command 0 bar on every bellows and stop commanding (safe state)."""


@dataclass(frozen=True)
class MeasurementPlan:
    """How each point is approached and measured.

    Attributes:
        ramp_rate_bar_per_s: Largest change of any bellows' command between points [bar/s]
            (default 1 bar/s: the regulator lags a ramp by rate x time constant, 0.25 bar
            with the ITV1050's 0.25 s exhaust, half the safety layer's tracking tolerance).
        settle_min_s: Shortest wait at a point before the settle test [s].
        settle_window_s: Length of the windows whose mean tilts are compared [s].
        settle_tolerance_deg: Largest change of the window mean that counts as settled [deg].
        settle_timeout_s: Longest wait; a point not settled by then is recorded with
            ``settled = 0`` [s].
        samples: Readings averaged per point (M).
    """

    ramp_rate_bar_per_s: float = 1.0
    settle_min_s: float = 1.0
    settle_window_s: float = 0.3
    settle_tolerance_deg: float = 0.05
    settle_timeout_s: float = 20.0
    samples: int = 20

    def __post_init__(self) -> None:
        for name, value in asdict(self).items():
            if not (np.isfinite(value) and value > 0):
                raise InvalidInputError(name, f"must be finite and > 0, got {value}")
        if self.settle_timeout_s < self.settle_min_s:
            raise InvalidInputError("settle_timeout_s", "must be >= settle_min_s")


@dataclass(frozen=True)
class SweepPoint:
    """One recorded point (a cloud row).

    Attributes:
        index: Point number in the grid order.
        command_bar: ``(3,)`` commanded pressures [bar].
        tilts_deg: ``(2,)`` mean tilt of M readings [deg].
        tilts_std_deg: ``(2,)`` their standard deviation [deg].
        readback_bar: ``(3,)`` mean pressure readbacks [bar].
        settle_s: Time waited at the point before measuring [s].
        settled: The settle test passed (``False``: timed out).
    """

    index: int
    command_bar: np.ndarray
    tilts_deg: np.ndarray
    tilts_std_deg: np.ndarray
    readback_bar: np.ndarray
    settle_s: float
    settled: bool

    def csv_line(self) -> str:
        """The row as written (6 decimals, the paper's columns first)."""
        values = [*self.tilts_deg, *self.command_bar]
        extra = [*self.tilts_std_deg, *self.readback_bar]
        return (",".join(f"{v + 0.0:.6f}" for v in values) + f",{self.index},"
                + ",".join(f"{v + 0.0:.6f}" for v in extra)
                + f",{self.settle_s:.3f},{int(self.settled)}\n")


# -- the grid and the path to a point -----------------------------------------------------------


def previous_values(grid_bar: np.ndarray, index: int) -> np.ndarray:
    """Each bellows' value just before it last changed to its value at ``index`` [bar].

    The uninterrupted sweep reached point ``index`` with bellows ``b`` coming from this value
    (from below or above); a bellows that never changed came from the vented start (0 bar).
    """
    grid = np.asarray(grid_bar, float)
    out = np.zeros(3)
    for b in range(3):
        changed = np.flatnonzero(np.abs(grid[:index, b] - grid[index, b]) > 1e-12)
        out[b] = grid[changed[-1], b] if changed.size else 0.0
    return out


def reapproach_path(grid_bar: np.ndarray, index: int) -> list[np.ndarray]:
    """Waypoints from the vented rig to point ``index`` along the original pressure path.

    The uninterrupted sweep came to ``index`` from point ``index - 1``, and to that one with
    every bellows from the value it had before its last change. So: those previous values
    (each bellows rising from 0 bar), then point ``index - 1``, then ``index``; every
    bellows' last motion then has the direction and at least the size of the original's, and
    the last step is the original step itself.
    """
    grid = np.asarray(grid_bar, float)
    if index == 0:
        return [grid[0].copy()]
    return [previous_values(grid, index - 1), grid[index - 1].copy(), grid[index].copy()]


# -- the manifest --------------------------------------------------------------------------------


def manifest_path(cloud_path: str | Path) -> Path:
    """The manifest beside a cloud: ``<cloud>.manifest.json``."""
    p = Path(cloud_path)
    return p.with_name(p.name + ".manifest.json")


def grid_sha256(grid_bar: np.ndarray) -> str:
    """SHA-256 of the grid's pressures rounded to 1e-9 bar (order included)."""
    return hashlib.sha256(np.round(np.asarray(grid_bar, float), 9).tobytes()).hexdigest()


@dataclass(frozen=True)
class SweepFingerprint:
    """What a cloud was swept with; a resume must match every field.

    Attributes:
        config: The module's configuration (profile, adapter, ...) as a JSON-ready dict.
        module: 1-based module number in the chain.
        grid: ``step_bar``, ``max_bar``, ``points`` and ``sha256`` of the grid.
        point_order: :data:`POINT_ORDER`.
        profile: Profile name and the SHA-256 of its parameters.
        plan: The :class:`MeasurementPlan` as a dict.
        others_bar: Pressures held on the chain's other modules [bar].
    """

    config: dict
    module: int
    grid: dict
    point_order: str
    profile: dict
    plan: dict
    others_bar: list = field(default_factory=list)

    def to_dict(self) -> dict:
        """JSON-ready dictionary."""
        return asdict(self)

    def differences(self, recorded: dict) -> list[str]:
        """Human-readable differences against a recorded fingerprint (empty: same)."""
        mine = self.to_dict()
        out = []
        for key, value in mine.items():
            old = recorded.get(key)
            if _canonical(old) == _canonical(value):
                continue
            if isinstance(value, dict) and isinstance(old, dict):
                keys = sorted(set(value) | set(old))
                parts = [f"{k} {old.get(k)!r} -> {value.get(k)!r}" for k in keys
                         if _canonical(old.get(k)) != _canonical(value.get(k))]
                out.append(f"{key}: " + ", ".join(parts))
            else:
                out.append(f"{key}: {old!r} -> {value!r}")
        return out


def _canonical(value: object) -> str:
    return json.dumps(value, sort_keys=True, default=str)


def write_manifest(cloud_path: str | Path, fingerprint: SweepFingerprint) -> Path:
    """Write the manifest atomically (temporary file, fsync, rename).

    Raises:
        SweepStorageError: If it cannot be written.
    """
    path = manifest_path(cloud_path)
    data = {"format": MANIFEST_FORMAT, "version": MANIFEST_VERSION,
            "cloud": Path(cloud_path).name, "columns": list(CLOUD_COLUMNS),
            "fingerprint": fingerprint.to_dict()}
    tmp = path.with_name(path.name + ".tmp")
    try:
        with open(tmp, "w") as handle:
            handle.write(json.dumps(data, indent=1) + "\n")
            handle.flush()
            os.fsync(handle.fileno())
        tmp.replace(path)
    except OSError as exc:
        _remove_quietly(tmp)
        raise SweepStorageError(str(path), exc.strerror or str(exc), 0) from None
    return path


def check_manifest(cloud_path: str | Path, fingerprint: SweepFingerprint) -> None:
    """Refuse a resume whose fingerprint differs from the recorded one.

    Raises:
        DataFileError: If the manifest is missing or malformed.
        ManifestMismatchError: If a field differs (all differing fields are named).
    """
    path = manifest_path(cloud_path)
    try:
        data = json.loads(path.read_text())
    except OSError as exc:
        raise DataFileError(str(path), f"cannot resume without the sweep's manifest "
                            f"({exc.strerror})") from None
    except json.JSONDecodeError as exc:
        raise DataFileError(str(path), f"invalid JSON at line {exc.lineno}") from None
    if not isinstance(data, dict) or data.get("format") != MANIFEST_FORMAT:
        raise DataFileError(str(path), f"not a sweep manifest (format != {MANIFEST_FORMAT!r})")
    diffs = fingerprint.differences(data.get("fingerprint") or {})
    if diffs:
        raise ManifestMismatchError(str(path), diffs)


# -- the cloud file -------------------------------------------------------------------------------


@dataclass(frozen=True)
class ResumeState:
    """What an existing cloud holds.

    Attributes:
        points: Complete rows (the next point to measure).
        torn_line: The dropped incomplete last line (``None``: none).
    """

    points: int
    torn_line: str | None


class CloudLog:
    """Append-only cloud CSV: one row per point, flushed and fsynced after every row.

    Use :meth:`create` or :meth:`resume`.

    Args:
        path: The CSV.
        points: Complete rows already in it.
        mode: ``"x"`` (a new file) or ``"a"`` (append).
        header: Written first when given.

    Raises:
        OSError: If the file cannot be opened or the header written.
    """

    def __init__(self, path: str | Path, points: int, mode: str = "a",
                 header: str | None = None) -> None:
        self.path = Path(path)
        self.points = points
        self._handle = open(self.path, mode, newline="")  # noqa: SIM115 - closed by close()
        if header is not None:
            try:
                self._write(header)
            except OSError:
                self.close()
                raise

    @classmethod
    def create(cls, path: str | Path) -> CloudLog:
        """A new cloud with its header (refuses to overwrite an existing file).

        Raises:
            SweepStorageError: If the file cannot be created or written.
        """
        try:
            return cls(path, 0, "x", ",".join(CLOUD_COLUMNS) + "\n")
        except FileExistsError:
            raise DataFileError(str(path), "exists; pass --resume to continue that sweep "
                                "or choose another output") from None
        except OSError as exc:
            raise SweepStorageError(str(path), exc.strerror or str(exc), 0) from None

    @classmethod
    def resume(cls, path: str | Path, grid_bar: np.ndarray) -> tuple[CloudLog, ResumeState]:
        """Open an existing cloud for appending after checking it against the grid.

        A last line without its newline, or one that does not parse, is a torn write: it is
        cut off the file (reported in :attr:`ResumeState.torn_line`). Any other bad row is
        refused.

        Raises:
            DataFileError: On a missing file, a wrong header, or a complete row that does
                not parse or is not the grid's next point (named by row).
            SweepStorageError: If the file cannot be truncated or opened for appending.
        """
        p = Path(path)
        try:
            content = p.read_bytes()
        except OSError as exc:
            raise DataFileError(str(p), f"cannot resume: {exc.strerror}") from None
        header = (",".join(CLOUD_COLUMNS) + "\n").encode()
        if not content.startswith(header):
            if header.startswith(content):   # killed while writing the header
                content = b""
            else:
                raise DataFileError(str(p), "not a sweep cloud (header differs from "
                                    f"'{','.join(CLOUD_COLUMNS)}')", row=1)
        body = content[len(header):]
        lines = body.split(b"\n")
        complete, tail = lines[:-1], lines[-1]
        grid = np.asarray(grid_bar, float)
        torn: str | None = tail.decode(errors="replace") if tail else None
        rows = []
        for i, raw in enumerate(complete):
            parsed = _parse_row(raw)
            if parsed is None and i == len(complete) - 1 and not tail:
                torn = raw.decode(errors="replace")   # a cut that happened to end a line
                break
            row_number = i + 2
            if parsed is None:
                raise DataFileError(str(p), f"row {row_number} does not parse: "
                                    f"{raw.decode(errors='replace')[:80]!r}", row=row_number)
            point, pressures = parsed
            if point != i or i >= grid.shape[0] or np.max(np.abs(pressures - grid[i])) \
                    > _PRESSURE_MATCH_BAR:
                raise DataFileError(str(p), f"row {row_number} is point {point} at "
                                    f"{pressures.tolist()} bar, not the grid's point {i}",
                                    row=row_number)
            rows.append(raw)
        keep = len(header) + sum(len(r) + 1 for r in rows)
        try:
            if keep != len(content):
                os.truncate(p, keep)
            log = cls(p, len(rows), "a", None if content else header.decode())
        except OSError as exc:
            raise SweepStorageError(str(p), exc.strerror or str(exc), len(rows)) from None
        return log, ResumeState(len(rows), torn)

    def append(self, point: SweepPoint) -> None:
        """Write one row, flush and fsync it.

        Raises:
            SweepStorageError: If the row cannot be written (it is cut off again, so the
                file ends with the last complete row).
        """
        size = self.path.stat().st_size if self.path.exists() else None
        try:
            self._write(point.csv_line())
        except OSError as exc:
            reason = exc.strerror or str(exc)
            self.close()
            if size is not None:
                try:
                    os.truncate(self.path, size)   # drop a partial row if one got out
                except OSError:
                    pass   # a torn line is dropped on resume anyway
            raise SweepStorageError(str(self.path), reason, self.points) from None
        self.points += 1

    def _write(self, text: str) -> None:
        if self._handle is None:
            raise OSError(9, "the cloud is closed")
        self._handle.write(text)
        self._handle.flush()
        os.fsync(self._handle.fileno())

    def close(self) -> None:
        """Close the file (idempotent)."""
        if self._handle is not None:
            try:
                self._handle.close()
            except OSError:
                pass   # the data was fsynced row by row; a failing close loses nothing
            self._handle = None


def _parse_row(raw: bytes) -> tuple[int, np.ndarray] | None:
    cells = raw.decode(errors="replace").split(",")
    if len(cells) != len(CLOUD_COLUMNS):
        return None
    try:
        values = [float(c) for c in cells]
    except ValueError:
        return None
    if not np.all(np.isfinite(values)) or values[5] != int(values[5]):
        return None
    return int(values[5]), np.array(values[2:5])


def _remove_quietly(path: Path) -> None:
    try:
        path.unlink()
    except OSError:
        pass


# -- the run --------------------------------------------------------------------------------------


@dataclass(frozen=True)
class SweepOutcome:
    """A finished sweep.

    Attributes:
        points: Rows in the cloud.
        resumed_from: Point the run started at (0: fresh).
        unsettled: Points recorded after the settle timeout.
        rig_time_s: Rig time this run took [s].
    """

    points: int
    resumed_from: int
    unsettled: int
    rig_time_s: float


class _Runner:
    """Drives one sweep on a rig (kept apart so every step checks the fault and the stop)."""

    def __init__(self, rig: Rig, plan: MeasurementPlan, log: CloudLog) -> None:
        self.rig = rig
        self.plan = plan
        self.log = log
        self.command = np.zeros(3)
        self.point = log.points
        self.last: RigSample | None = None

    def cycle(self, command: np.ndarray) -> RigSample:
        sample = self.rig.cycle(command)
        fault = self.rig.fault
        if fault is not None:
            raise SweepFaultError(self.point, fault, self.log.points)
        self.command = np.array(command, float)
        self.last = sample
        return sample

    def ramp_to(self, target: np.ndarray) -> None:
        """Linear ramp of the command at the plan's rate, one step per control period."""
        dt = self.rig.control_period_s
        start = self.command.copy()
        span = float(np.max(np.abs(target - start)))
        steps = max(1, int(np.ceil(span / (self.plan.ramp_rate_bar_per_s * dt))))
        for k in range(1, steps + 1):
            self.cycle(start + (target - start) * (k / steps))

    def settle(self, target: np.ndarray) -> tuple[float, bool]:
        """Hold ``target`` until the tilt settles (or the timeout) -> (waited [s], settled)."""
        plan, dt = self.plan, self.rig.control_period_s
        window = max(1, int(round(plan.settle_window_s / dt)))
        history: list[np.ndarray] = []
        waited = 0.0
        while True:
            history.append(self.cycle(target).tilts_deg)
            waited += dt
            if waited + 1e-9 >= plan.settle_min_s and len(history) >= 2 * window:
                recent = np.mean(history[-window:], axis=0)
                before = np.mean(history[-2 * window:-window], axis=0)
                if np.max(np.abs(recent - before)) <= plan.settle_tolerance_deg:
                    return waited, True
            if waited + 1e-9 >= plan.settle_timeout_s:
                return waited, False
            if len(history) > 2 * window:
                del history[0]

    def measure(self, index: int, target: np.ndarray, waited: float,
                settled: bool) -> SweepPoint:
        samples = [self.cycle(target) for _ in range(self.plan.samples)]
        tilts = np.array([s.tilts_deg for s in samples])
        readback = np.array([s.pressures_bar for s in samples])
        return SweepPoint(index, np.asarray(target, float), tilts.mean(axis=0),
                          tilts.std(axis=0), readback.mean(axis=0), waited, settled)


def run_sweep(rig: Rig, grid_bar: np.ndarray, plan: MeasurementPlan, log: CloudLog,
              progress: ProgressCallback | None = None) -> SweepOutcome:
    """Measure the grid's points from ``log.points`` on, appending each to ``log``.

    A resumed log (``log.points > 0``) first re-approaches its last point along
    :func:`reapproach_path` (settling at each waypoint, recording nothing).

    Args:
        rig: The module on its bench (or the twin).
        grid_bar: ``(K, 3)`` pressure triples in sweep order [bar].
        plan: Ramp, settle and averaging settings.
        log: The cloud, opened with :meth:`CloudLog.create` or :meth:`CloudLog.resume`.
        progress: Called as ``progress(points_done, total)`` after every point.

    Returns:
        The outcome.

    Raises:
        SweepFaultError: The rig reported a fault (vented, stopped).
        SweepStorageError: A row could not be written (vented, stopped).
        SweepInterruptedError: Ctrl-C (vented, stopped).
    """
    grid = np.asarray(grid_bar, float)
    runner = _Runner(rig, plan, log)
    start = log.points
    unsettled = 0
    t0 = None
    try:
        first = runner.cycle(np.zeros(3))
        t0 = first.time_s
        if start > 0:
            # Held as long as a measured point is (settle, then M readings), unrecorded.
            for waypoint in reapproach_path(grid, start - 1):
                runner.ramp_to(waypoint)
                runner.settle(waypoint)
                runner.measure(-1, waypoint, 0.0, True)
        for index in range(start, grid.shape[0]):
            runner.point = index
            target = grid[index]
            runner.ramp_to(target)
            waited, settled = runner.settle(target)
            point = runner.measure(index, target, waited, settled)
            log.append(point)
            unsettled += not settled
            if progress is not None:
                progress(index + 1, grid.shape[0])
    except BaseException as exc:
        _vent(rig)   # whatever stopped the sweep, the module is vented first
        if isinstance(exc, KeyboardInterrupt):
            raise SweepInterruptedError(log.points) from None
        raise
    finally:
        log.close()
    end = runner.last.time_s if runner.last is not None else t0
    _vent(rig)
    return SweepOutcome(log.points, start, unsettled, float((end or 0.0) - (t0 or 0.0)))


def _vent(rig: Rig) -> None:
    try:
        rig.vent()
    except Exception:  # noqa: BLE001 - venting is best effort; the hardware exhaust is the backstop
        pass

