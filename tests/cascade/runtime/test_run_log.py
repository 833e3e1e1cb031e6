"""The run log: incremental JSON lines that survive an interrupted run."""

from __future__ import annotations

import numpy as np
import pytest

from pneutrunk.cascade.errors import InputFileError
from pneutrunk.cascade.runtime.run_log import RunLogWriter, read_run_log


def _sample(log: RunLogWriter, t: float, n: int) -> None:
    log.sample(t, np.full((n, 2), np.radians(t)), np.full((n, 2), np.radians(t) * 0.9),
               np.full((n, 3), t), np.full((n, 3), t * 0.99), np.full(n, 9.0))


@pytest.mark.parametrize("n", [1, 3])
def test_round_trip(tmp_path, n: int) -> None:
    path = tmp_path / "run.jsonl"
    with RunLogWriter(path, n, {"control_rate_hz": 200}) as log:
        for k in range(10):
            _sample(log, 0.01 * k, n)
        log.event("goal", 0.05, index=0, status="reached")
    run = read_run_log(path)
    assert run.header["control_rate_hz"] == 200
    assert run.tilt_deg.shape == (10, n, 2) and run.command_bar.shape == (10, n, 3)
    np.testing.assert_allclose(run.reference_deg[:, 0, 0], 0.01 * np.arange(10), atol=1e-4)
    np.testing.assert_allclose(run.stiffness_bar, 9.0)
    assert run.end["reason"] == "completed" and not run.truncated_tail
    assert [e["type"] for e in run.events] == ["goal", "end"]


def test_every_record_is_on_disk_before_close(tmp_path) -> None:
    """What was written is readable while the writer is still open (as after a crash)."""
    path = tmp_path / "run.jsonl"
    log = RunLogWriter(path, 2)
    for k in range(5):
        _sample(log, 0.1 * k, 2)
    run = read_run_log(path)
    assert len(run.time_s) == 5 and run.end is None
    log.close()


def test_interrupt_closes_with_reason(tmp_path) -> None:
    path = tmp_path / "run.jsonl"
    with pytest.raises(KeyboardInterrupt), RunLogWriter(path, 1) as log:
        _sample(log, 0.0, 1)
        raise KeyboardInterrupt
    assert read_run_log(path).end["reason"] == "interrupted"


def test_half_written_last_line_is_skipped(tmp_path) -> None:
    path = tmp_path / "run.jsonl"
    log = RunLogWriter(path, 1)
    _sample(log, 0.0, 1)
    _sample(log, 0.1, 1)
    log.close()
    text = path.read_text().splitlines()
    path.write_text("\n".join(text[:-1]) + "\n" + text[-1][:10])
    run = read_run_log(path)
    assert run.truncated_tail and len(run.time_s) == 2 and run.end is None


def test_bad_files_report_the_line(tmp_path) -> None:
    path = tmp_path / "run.jsonl"
    path.write_text('{"type": "header", "format": "other"}\n')
    with pytest.raises(InputFileError, match="not a run log"):
        read_run_log(path)
    log = RunLogWriter(path, 1)
    log.close()
    lines = path.read_text().splitlines()
    path.write_text(lines[0] + "\nnot json\n" + lines[1] + "\n")
    with pytest.raises(InputFileError, match=":2"):
        read_run_log(path)
