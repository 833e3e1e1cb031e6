"""The rig sweep: append-only fsynced cloud, manifest, resume, re-approach path, faults, storage.

The rig here is a small deterministic stand-in (tilt = a linear map of the applied pressure
with a first-order lag), so each test sees exactly what the sweep commands; the twin and the
real protocols are exercised through ``cascade sweep`` in ``tests/cascade``.
"""

from __future__ import annotations

import os
import shutil
import subprocess
import sys

import numpy as np
import pytest

from pneutrunk.modules.calibration.pointcloud import DataFileError, load_point_cloud
from pneutrunk.modules.calibration.rig_sweep import (
    CLOUD_COLUMNS,
    CloudLog,
    ManifestMismatchError,
    MeasurementPlan,
    RigSample,
    SweepFaultError,
    SweepFingerprint,
    SweepInterruptedError,
    SweepStorageError,
    check_manifest,
    manifest_path,
    previous_values,
    reapproach_path,
    run_sweep,
    write_manifest,
)
from pneutrunk.modules.calibration.sweep import pressure_grid
from pneutrunk.modules.errors import InvalidInputError

GRID = pressure_grid(1.0, 2.0)            # 27 points, P1 fastest
FAST = MeasurementPlan(ramp_rate_bar_per_s=5.0, settle_min_s=0.05, settle_window_s=0.02,
                       settle_tolerance_deg=0.01, settle_timeout_s=1.0, samples=3)


class LagRig:
    """Tilt follows ``M @ p`` with a first-order lag; records every command."""

    control_period_s = 0.01

    def __init__(self, fault_after_cycles: int | None = None,
                 interrupt_after_cycles: int | None = None) -> None:
        self.commands: list[np.ndarray] = []
        self.tilt = np.zeros(2)
        self.vented = 0
        self.t = 0.0
        self._fault_after = fault_after_cycles
        self._interrupt_after = interrupt_after_cycles
        self.fault: str | None = None

    def cycle(self, pressures_bar: np.ndarray) -> RigSample:
        self.commands.append(np.array(pressures_bar, float))
        if self._interrupt_after is not None and len(self.commands) > self._interrupt_after:
            raise KeyboardInterrupt
        if self._fault_after is not None and len(self.commands) > self._fault_after:
            self.fault = "injected: tilt sensor stuck"
        target = np.array([[4.0, -2.0, -2.0], [0.0, 3.5, -3.5]]) @ pressures_bar
        self.tilt += 0.3 * (target - self.tilt)
        self.t += self.control_period_s
        return RigSample(self.t, self.tilt.copy(), np.array(pressures_bar, float))

    def vent(self) -> None:
        self.vented += 1


def fingerprint(step: float = 1.0, seed: int = 0) -> SweepFingerprint:
    return SweepFingerprint(config={"module": {"profile": "pneutrunk"}, "sim_seed": seed},
                            module=1, grid={"step_bar": step, "points": 27},
                            point_order="P1 fastest", profile={"name": "pneutrunk"},
                            plan={"samples": 3})


def test_previous_values_and_reapproach_follow_the_grid_order():
    # Point 4 = (1, 1, 0): P1 came from 0 (point 3 -> 4), P2 from 0 (point 2 -> 3).
    np.testing.assert_allclose(previous_values(GRID, 4), [0.0, 0.0, 0.0])
    # Point 9 = (0, 0, 1): P1 came down from 2, P2 down from 2, P3 up from 0.
    np.testing.assert_allclose(GRID[9], [0, 0, 1])
    np.testing.assert_allclose(previous_values(GRID, 9), [2.0, 2.0, 0.0])
    path = reapproach_path(GRID, 10)
    np.testing.assert_allclose(path[0], previous_values(GRID, 9))
    np.testing.assert_allclose(path[1], GRID[9])
    np.testing.assert_allclose(path[2], GRID[10])


def test_a_full_sweep_writes_one_fsynced_row_per_point(tmp_path):
    log = CloudLog.create(tmp_path / "c.csv")
    rig = LagRig()
    outcome = run_sweep(rig, GRID, FAST, log)
    assert outcome.points == 27 and outcome.resumed_from == 0 and outcome.unsettled == 0
    lines = (tmp_path / "c.csv").read_text().splitlines()
    assert lines[0] == ",".join(CLOUD_COLUMNS) and len(lines) == 28
    data = np.loadtxt(tmp_path / "c.csv", delimiter=",", skiprows=1)
    np.testing.assert_allclose(data[:, 2:5], GRID)
    np.testing.assert_array_equal(data[:, 5], np.arange(27))
    # The settled tilt is the rig's static map; the spread of the M readings is recorded.
    np.testing.assert_allclose(data[:, :2], (np.array([[4.0, -2.0, -2.0], [0.0, 3.5, -3.5]])
                                             @ GRID.T).T, atol=0.05)
    assert rig.vented >= 1
    # calibrate reads the wider file through its header.
    cloud = load_point_cloud(tmp_path / "c.csv")
    assert cloud.size == 27
    np.testing.assert_allclose(cloud.pressures_bar, GRID)


def test_commands_ramp_at_the_plan_rate(tmp_path):
    rig = LagRig()
    plan = MeasurementPlan(ramp_rate_bar_per_s=1.0, settle_min_s=0.05, settle_window_s=0.02,
                           settle_tolerance_deg=0.01, settle_timeout_s=1.0, samples=2)
    run_sweep(rig, GRID[:4], plan, CloudLog.create(tmp_path / "c.csv"))
    steps = np.abs(np.diff(np.array(rig.commands), axis=0)).max()
    assert steps <= 1.0 * rig.control_period_s + 1e-12


def test_resume_continues_after_the_last_point_along_the_original_path(tmp_path):
    path = tmp_path / "c.csv"
    full = LagRig()
    run_sweep(full, GRID, FAST, CloudLog.create(tmp_path / "full.csv"))
    with pytest.raises(SweepInterruptedError) as info:
        run_sweep(LagRig(interrupt_after_cycles=300), GRID, FAST, CloudLog.create(path))
    kept = info.value.points_kept
    assert 0 < kept < 27
    log, state = CloudLog.resume(path, GRID)
    assert state.points == kept and state.torn_line is None
    rig = LagRig()
    outcome = run_sweep(rig, GRID, FAST, log)
    assert outcome.resumed_from == kept and outcome.points == 27
    # Before the first new point the rig passed the re-approach waypoints, in order.
    waypoints = reapproach_path(GRID, kept - 1)
    cmds = np.array(rig.commands)
    hits = [int(np.flatnonzero(np.all(np.abs(cmds - w) < 1e-12, axis=1))[0]) for w in waypoints]
    assert hits == sorted(hits)
    a = np.loadtxt(tmp_path / "full.csv", delimiter=",", skiprows=1)
    b = np.loadtxt(path, delimiter=",", skiprows=1)
    np.testing.assert_array_equal(a[:, 2:6], b[:, 2:6])
    np.testing.assert_allclose(a[:, :2], b[:, :2], atol=0.02)


@pytest.mark.parametrize("tail", [b"0.1,0.2,1.0", b"0.1,0.2,1.000000,0.000000,0.0000"])
def test_a_torn_last_line_is_dropped(tmp_path, tail):
    path = tmp_path / "c.csv"
    run_sweep(LagRig(), GRID[:5], FAST, CloudLog.create(path))
    with open(path, "ab") as handle:
        handle.write(tail)
    log, state = CloudLog.resume(path, GRID)
    assert state.points == 5 and state.torn_line == tail.decode()
    log.close()
    assert path.read_bytes().endswith(b"\n") and path.read_text().count("\n") == 6


def test_a_bad_complete_row_is_refused_naming_it(tmp_path):
    path = tmp_path / "c.csv"
    run_sweep(LagRig(), GRID[:5], FAST, CloudLog.create(path))
    lines = path.read_text().splitlines()
    assert ",1.000000,0.000000,0.000000,1," in lines[2]     # row 3 is point 1 at (1, 0, 0)
    lines[2] = lines[2].replace(",1.000000,0.000000,0.000000,1,", ",2.000000,0.000000,0.000000,1,")
    path.write_text("\n".join(lines) + "\n")
    with pytest.raises(DataFileError) as info:
        CloudLog.resume(path, GRID)
    assert "row 3" in str(info.value) and "not the grid's point 1" in str(info.value)


def test_manifest_mismatch_names_every_difference(tmp_path):
    cloud = tmp_path / "c.csv"
    write_manifest(cloud, fingerprint())
    assert manifest_path(cloud).exists()
    check_manifest(cloud, fingerprint())          # the same sweep: accepted
    with pytest.raises(ManifestMismatchError) as info:
        check_manifest(cloud, fingerprint(step=0.5, seed=3))
    text = str(info.value)
    assert "grid: step_bar 1.0 -> 0.5" in text and "sim_seed" in text and "\n" not in text


def test_missing_manifest_is_refused(tmp_path):
    with pytest.raises(DataFileError, match="manifest"):
        check_manifest(tmp_path / "c.csv", fingerprint())


def test_a_fault_vents_and_stops_keeping_the_rows(tmp_path):
    path = tmp_path / "c.csv"
    rig = LagRig(fault_after_cycles=200)
    with pytest.raises(SweepFaultError) as info:
        run_sweep(rig, GRID, FAST, CloudLog.create(path))
    assert rig.vented >= 1 and "injected" in str(info.value)
    kept = info.value.points_kept
    assert kept == len(path.read_text().splitlines()) - 1 > 0


def test_existing_output_is_not_overwritten(tmp_path):
    (tmp_path / "c.csv").write_text("precious\n")
    with pytest.raises(DataFileError, match="exists"):
        CloudLog.create(tmp_path / "c.csv")
    assert (tmp_path / "c.csv").read_text() == "precious\n"


FULL_AFTER_ROWS = r"""
import resource, sys
import numpy as np
from pneutrunk.modules.calibration.rig_sweep import CloudLog, run_sweep, SweepStorageError
from pneutrunk.modules.calibration.sweep import pressure_grid
sys.path.insert(0, sys.argv[2])
from test_rig_sweep import FAST, LagRig
log = CloudLog.create(sys.argv[1])
header = len(open(sys.argv[1]).read())
# The file may not grow past the header and about 4 rows: the kernel refuses the rest (EFBIG).
limit = header + 4 * 120
resource.setrlimit(resource.RLIMIT_FSIZE, (limit, limit))
try:
    run_sweep(LagRig(), pressure_grid(1.0, 2.0), FAST, log)
except SweepStorageError as exc:
    print("STOPPED", exc.points_kept, exc.reason)
"""


def test_full_disk_mid_sweep_keeps_every_complete_row(tmp_path):
    """A real size limit (RLIMIT_FSIZE) makes the kernel refuse the row that does not fit."""
    path = tmp_path / "c.csv"
    here = os.path.dirname(__file__)
    out = subprocess.run([sys.executable, "-c", FULL_AFTER_ROWS, str(path), here],
                         capture_output=True, text=True, timeout=120, check=True).stdout
    assert out.startswith("STOPPED"), out
    kept = int(out.split()[1])
    assert kept >= 1 and "File too large" in out
    log, state = CloudLog.resume(path, GRID)
    log.close()
    assert state.points == kept and state.torn_line is None
    np.testing.assert_allclose(np.loadtxt(path, delimiter=",", skiprows=1)[:, 2:5],
                               GRID[:kept])


def test_read_only_output_stops_with_the_rows_kept(tmp_path):
    """``chattr +i``: the file system refuses every write, also to root."""
    chattr = shutil.which("chattr")
    path = tmp_path / "c.csv"
    run_sweep(LagRig(), GRID[:3], FAST, CloudLog.create(path))
    before = path.read_bytes()
    if chattr is None or subprocess.run([chattr, "+i", str(path)]).returncode != 0:
        pytest.skip("chattr +i is not available here")
    try:
        with pytest.raises(SweepStorageError) as info:
            log, _ = CloudLog.resume(path, GRID)
            run_sweep(LagRig(), GRID, FAST, log)
        assert info.value.points_kept == 3 and "not permitted" in info.value.reason
    finally:
        subprocess.run([chattr, "-i", str(path)], check=True)
    assert path.read_bytes() == before


@pytest.mark.parametrize("field", ["ramp_rate_bar_per_s", "samples", "settle_timeout_s"])
def test_bad_plan_is_refused(field):
    with pytest.raises(InvalidInputError):
        MeasurementPlan(**{field: 0})
