"""Run log of a cascade run: JSON lines, one record per line, flushed as written.

Each line is one JSON object with a ``type``: ``header`` (first line: format, version,
module count, rates), ``sample`` (time, and per module the tilt reference and measurement
[deg], the commanded and read-back pressures [bar] and the stiffness target [bar]; from the
run loop also ``wall_s``, the wall-clock time since the loop started [s]),
``goal`` (an event: a goal started or ended, with its result), ``fault`` (a module's fault
that ended the run: module, code, message and the chain's fault policy; written after the
sample of the cycle that saw it) and ``end`` (last line of a run that closed, with the
reason: ``completed``, ``interrupted``, ``fault: ...`` or ``error: ...``, and the loop's
``timing``). Every record is
flushed to the operating system when written, so a run that is interrupted keeps everything
it recorded; :func:`read_run_log` skips a last line cut in the middle of writing and reports
whether the ``end`` record is there.
"""

from __future__ import annotations

import json
from collections.abc import Sequence
from dataclasses import dataclass
from pathlib import Path
from typing import IO

import numpy as np

from pneutrunk.cascade.errors import InputFileError

FORMAT = "pneutrunk-cascade/run-log"
VERSION = 1


def _round(values: np.ndarray | Sequence[float], digits: int) -> list:
    return np.round(np.asarray(values, dtype=float), digits).tolist()


class RunLogWriter:
    """Writes a run log incrementally.

    Args:
        path: Output file (overwritten).
        module_count: Number of modules.
        metadata: Extra header fields (rates, config name, ...), JSON-serialisable.
    """

    def __init__(self, path: str | Path, module_count: int,
                 metadata: dict | None = None) -> None:
        self.path = Path(path)
        self.module_count = int(module_count)
        self.records = 0
        self._file: IO[str] | None = open(self.path, "w", encoding="utf-8")  # noqa: SIM115
        header = {"type": "header", "format": FORMAT, "version": VERSION,
                  "modules": self.module_count}
        header.update(metadata or {})
        self._write(header)

    @property
    def closed(self) -> bool:
        """True once :meth:`close` ran."""
        return self._file is None

    def _write(self, record: dict) -> None:
        if self._file is None:
            raise ValueError(f"run log {self.path} is closed")
        self._file.write(json.dumps(record, allow_nan=True) + "\n")
        self._file.flush()
        self.records += 1

    def sample(self, time_s: float, reference_tilts_rad: np.ndarray,
               measured_tilts_rad: np.ndarray, command_bar: np.ndarray,
               readback_bar: np.ndarray, stiffness_bar: np.ndarray,
               wall_s: float | None = None) -> None:
        """Append one sample of every module.

        Args:
            time_s: Run time [s].
            reference_tilts_rad: ``(N, 2)`` tilt references [rad].
            measured_tilts_rad: ``(N, 2)`` measured tilts [rad].
            command_bar: ``(N, 3)`` applied setpoints [bar].
            readback_bar: ``(N, 3)`` pressure readbacks [bar].
            stiffness_bar: ``(N,)`` aggregate-pressure targets [bar].
            wall_s: Wall-clock time since the loop started [s] (written as ``wall_s``).
        """
        self._write({
            "type": "sample", "t_s": round(float(time_s), 6),
            "ref_deg": _round(np.degrees(reference_tilts_rad), 4),
            "tilt_deg": _round(np.degrees(measured_tilts_rad), 4),
            "cmd_bar": _round(command_bar, 4),
            "p_bar": _round(readback_bar, 4),
            "stiffness_bar": _round(stiffness_bar, 4),
            **({} if wall_s is None else {"wall_s": round(float(wall_s), 6)}),
        })

    def event(self, kind: str, time_s: float, **fields: object) -> None:
        """Append an event record (``type`` = ``kind``), e.g. a goal and its result."""
        record = {"type": kind, "t_s": round(float(time_s), 6)}
        record.update(fields)
        self._write(record)

    def fault(self, time_s: float, module: str, code: str, message: str,
              policy: str) -> None:
        """Append a ``fault`` record.

        Args:
            time_s: Run time of the cycle that saw the fault [s].
            module: Module name (``m2``), or ``loop`` for an overrun.
            code: Fault code.
            message: What was seen.
            policy: The chain's fault policy applied.
        """
        self.event("fault", time_s, module=module, code=code, message=message, policy=policy)

    def close(self, reason: str = "completed", timing: dict | None = None) -> None:
        """Write the ``end`` record and close the file (idempotent).

        Args:
            reason: Why the run ended.
            timing: The loop's timing statistics, written into the ``end`` record.
        """
        if self._file is None:
            return
        record = {"type": "end", "reason": reason, "records": self.records + 1}
        if timing is not None:
            record["timing"] = timing
        self._write(record)
        self._file.close()
        self._file = None

    def __enter__(self) -> RunLogWriter:
        return self

    def __exit__(self, exc_type: type | None, exc: BaseException | None, tb: object) -> None:
        if exc_type is KeyboardInterrupt:
            self.close("interrupted")
        elif exc_type is not None:
            self.close(f"error: {exc_type.__name__}")
        else:
            self.close()


@dataclass(frozen=True)
class RunLog:
    """A run log read back.

    Attributes:
        header: The header record.
        time_s: Sample times ``(S,)`` [s].
        reference_deg: ``(S, N, 2)`` [deg].
        tilt_deg: ``(S, N, 2)`` [deg].
        command_bar: ``(S, N, 3)`` [bar].
        pressure_bar: ``(S, N, 3)`` [bar].
        stiffness_bar: ``(S, N)`` [bar].
        events: Every non-sample record after the header, in order.
        end: The ``end`` record, or ``None`` if the run did not close (interrupted hard).
        truncated_tail: True if a last, partially written line was skipped.
        wall_s: Wall-clock time of each sample since the loop started ``(S,)`` [s]
            (``None`` when the samples do not carry it).
    """

    header: dict
    time_s: np.ndarray
    reference_deg: np.ndarray
    tilt_deg: np.ndarray
    command_bar: np.ndarray
    pressure_bar: np.ndarray
    stiffness_bar: np.ndarray
    events: tuple[dict, ...]
    end: dict | None
    truncated_tail: bool
    wall_s: np.ndarray | None = None

    @property
    def timing(self) -> dict | None:
        """The loop's timing statistics from the ``end`` record (``None`` if not written).

        Cycle times, overruns, task ticks that found the resolver still busy
        (``resolver_late``) and solves cut short by the budget (``resolver_timed_out``).
        """
        return None if self.end is None else self.end.get("timing")

    @property
    def faults(self) -> tuple[dict, ...]:
        """The ``fault`` records, in order."""
        return tuple(e for e in self.events if e.get("type") == "fault")


def read_run_log(path: str | Path) -> RunLog:
    """Read a run log written by :class:`RunLogWriter`.

    Raises:
        InputFileError: If the file is not a run log or a line other than the last one is
            not valid JSON.
    """
    path = Path(path)
    lines = path.read_text(encoding="utf-8").split("\n")
    if lines and lines[-1] == "":
        lines.pop()
    records: list[dict] = []
    truncated = False
    for i, line in enumerate(lines, start=1):
        try:
            records.append(json.loads(line))
        except json.JSONDecodeError:
            if i == len(lines):
                truncated = True
                break
            raise InputFileError(str(path), "not a JSON line", row=i) from None
    if not records or records[0].get("format") != FORMAT:
        raise InputFileError(str(path), f"not a run log (expected format '{FORMAT}')", row=1)
    header, n = records[0], int(records[0]["modules"])
    samples = [r for r in records[1:] if r.get("type") == "sample"]
    events = tuple(r for r in records[1:] if r.get("type") != "sample")
    end = next((r for r in events if r.get("type") == "end"), None)

    def stack(key: str, shape: tuple[int, ...]) -> np.ndarray:
        if not samples:
            return np.zeros((0, *shape))
        return np.array([r[key] for r in samples], dtype=float).reshape(len(samples), *shape)

    return RunLog(header=header,
                  time_s=np.array([r["t_s"] for r in samples], dtype=float),
                  reference_deg=stack("ref_deg", (n, 2)), tilt_deg=stack("tilt_deg", (n, 2)),
                  command_bar=stack("cmd_bar", (n, 3)), pressure_bar=stack("p_bar", (n, 3)),
                  stiffness_bar=stack("stiffness_bar", (n,)), events=events, end=end,
                  truncated_tail=truncated,
                  wall_s=np.array([r["wall_s"] for r in samples], dtype=float)
                  if samples and all("wall_s" in r for r in samples) else None)
