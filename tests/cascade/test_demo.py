"""``cascade demo`` and ``cascade run`` end to end, and an interrupted run (SIGINT)."""

from __future__ import annotations

import json
import signal
import subprocess
import sys
import time
from pathlib import Path

import numpy as np
import pytest

from pneutrunk.cascade.cli import main
from pneutrunk.cascade.runtime.run_log import read_run_log

ROOT = Path(__file__).resolve().parents[2]


def test_demo_json_every_reachable_goal_reached(capsys, tmp_path) -> None:
    code = main(["demo", "--no-viz", "--json", "--log", str(tmp_path / "demo.jsonl")])
    out = json.loads(capsys.readouterr().out)
    goals = out["goals"]
    assert code == 0 and out["ok"] and len(goals) >= 5
    for g in goals:
        assert set(g) >= {"status", "position_err_mm", "orientation_err_deg", "stiffness_bar"}
        assert len(g["stiffness_bar"]) == 3
        assert 0.0 <= g["pressure_min_bar"] and g["pressure_max_bar"] <= 5.0
        if g["expected_reachable"]:
            assert g["status"] in ("reached", "clamped")
            assert g["position_err_mm"] <= 2.0
            assert g["orientation_err_deg"] is None or g["orientation_err_deg"] <= 1.0
        else:
            assert g["status"] == "unreachable"
    assert sum(not g["expected_reachable"] for g in goals) == 1
    stiffer = next(g for g in goals if g["label"] == "stiffer")
    assert min(stiffer["stiffness_bar"]) > max(goals[0]["stiffness_bar"])
    run = read_run_log(tmp_path / "demo.jsonl")
    assert run.end["reason"] == "completed"
    assert [e["label"] for e in run.events if e["type"] == "goal_end"] == \
        [g["label"] for g in goals]


@pytest.mark.parametrize("plant_seed", [None, 1])
def test_demo_on_the_pneutrunk_s_seven_modules(capsys, plant_seed: int | None) -> None:
    """examples/chain_7.yaml (the robot's size): every reachable goal within 2 mm, exit 0."""
    args = ["demo", "--no-viz", "--json", "--config", str(ROOT / "examples" / "chain_7.yaml")]
    code = main(args + ([] if plant_seed is None else ["--plant-seed", str(plant_seed)]))
    out = json.loads(capsys.readouterr().out)
    assert out["modules"] == 7
    misses = [(g["label"], g["status"], g["position_err_mm"]) for g in out["goals"]
              if g["expected_reachable"] and not (g["status"] in ("reached", "clamped")
                                                  and g["position_err_mm"] <= 2.0)]
    assert misses == [] and code == 0 and out["ok"]
    # The base modules carry the chain: raised above the configured 9 bar at load.
    assert out["goals"][0]["stiffness_bar"][0] > 11.0


def test_demo_refuses_a_bad_plant_seed(capsys) -> None:
    assert main(["demo", "--no-viz", "--plant-seed", "-1"]) == 2
    err = capsys.readouterr().err.strip().splitlines()
    assert len(err) == 1 and "--plant-seed" in err[0] and ">= 0" in err[0]


def _config(directory: Path, modules: int) -> Path:
    path = directory / f"chain_{modules}.yaml"
    path.write_text(f"name: test_{modules}\nmodule_count: {modules}\n")
    return path


def test_run_one_pose(capsys, tmp_path) -> None:
    from pneutrunk.modules.physics.multibody import ChainModel
    from pneutrunk.modules.profile.parameters import PNEUTRUNK

    config = _config(tmp_path, 1)
    tip = ChainModel([PNEUTRUNK]).tip_pose(np.radians([[4.0, -3.0]])).translation
    code = main(["run", str(config), "--pose", *(f"{v:.6f}" for v in tip), "--json"])
    out = json.loads(capsys.readouterr().out)
    assert code == 0
    assert out["status"] in ("reached", "clamped") and out["position_err_mm"] <= 2.0
    assert out["orientation_err_deg"] is None and len(out["modules"]) == 1


def test_run_accepts_the_default_config_and_an_axis_goal(capsys) -> None:
    from pneutrunk.modules.physics.multibody import ChainModel
    from pneutrunk.modules.profile.parameters import PNEUTRUNK

    tip = ChainModel([PNEUTRUNK] * 3).tip_pose(np.radians(np.tile([[3.0, -2.0]], (3, 1))))
    code = main(["run", "default", "--pose", *(f"{v:.6f}" for v in tip.translation),
                 "--axis", *(f"{v:.6f}" for v in tip.rotation[:, 2]), "--json"])
    out = json.loads(capsys.readouterr().out)
    assert code == 0
    assert out["status"] in ("reached", "clamped") and out["position_err_mm"] <= 2.0
    assert out["orientation_err_deg"] <= 1.0 and len(out["modules"]) == 3


def test_demo_table_on_a_config(capsys, tmp_path) -> None:
    code = main(["demo", "--no-viz", "--config", str(_config(tmp_path, 1))])
    text = capsys.readouterr().out
    assert code == 0
    assert "P_agr per module [bar]" in text and "unreachable" in text and "stiffer" in text


def test_run_bad_config_exits_2(capsys, tmp_path) -> None:
    bad = tmp_path / "bad.yaml"
    bad.write_text("name: x\nmodule_count: -1\n")
    assert main(["run", str(bad), "--pose", "0", "0", "0.2"]) == 2
    assert "bad.yaml" in capsys.readouterr().err


def _children(pid: int) -> list[int]:
    out = []
    for entry in Path("/proc").iterdir():
        if entry.name.isdigit():
            try:
                stat = (entry / "stat").read_text()
            except OSError:
                continue
            if int(stat.rsplit(")", 1)[1].split()[1]) == pid:
                out.append(int(entry.name))
    return out


def _default_sigint() -> None:
    """In the child: Ctrl-C's default action (a shell's background job starts with SIGINT
    ignored, which a child would inherit, and Python then installs no KeyboardInterrupt)."""
    signal.signal(signal.SIGINT, signal.SIG_DFL)


def _is_running(pid: int) -> bool:
    try:
        state = Path(f"/proc/{pid}/stat").read_text().rsplit(")", 1)[1].split()[0]
    except OSError:
        return False
    return state != "Z"


@pytest.mark.skipif(sys.platform != "linux", reason="reads /proc")
@pytest.mark.parametrize(("sig", "code", "reason"), [(signal.SIGINT, 130, "interrupted"),
                                                     (signal.SIGTERM, 143, "terminated")])
def test_signal_keeps_the_log_and_leaves_no_meshcat_server(tmp_path, sig, code,
                                                           reason) -> None:
    log = tmp_path / "run.jsonl"
    proc = subprocess.Popen([sys.executable, "-m", "cascade", "demo", "--log", str(log)],
                            cwd=ROOT, stdout=subprocess.PIPE, stderr=subprocess.PIPE,
                            text=True, preexec_fn=_default_sigint)
    try:
        server = None
        deadline = time.monotonic() + 60
        while time.monotonic() < deadline:
            kids = [c for c in _children(proc.pid)
                    if b"meshcat" in Path(f"/proc/{c}/cmdline").read_bytes()]
            if kids and log.exists() and log.read_text().count('"sample"') > 100:
                server = kids[0]
                break
            assert proc.poll() is None, proc.stderr.read()
            time.sleep(0.1)
        assert server is not None, "the demo did not start its viewer and log in time"
        proc.send_signal(sig)
        out, err = proc.communicate(timeout=30)
    finally:
        if proc.poll() is None:
            proc.kill()
            proc.wait()
    assert proc.returncode == code, err
    assert "MeshCat: http://" in out
    run = read_run_log(log)
    assert run.end is not None and run.end["reason"] == reason
    assert len(run.time_s) > 100 and not run.truncated_tail
    assert np.allclose(np.diff(run.time_s), 0.01)  # every cycle up to the interrupt
    deadline = time.monotonic() + 5
    while _is_running(server) and time.monotonic() < deadline:
        time.sleep(0.05)
    assert not _is_running(server), "the meshcat server outlived the interrupted run"


def _api_example():
    import importlib.util

    spec = importlib.util.spec_from_file_location("api_example", ROOT / "examples" /
                                                  "api_example.py")
    module = importlib.util.module_from_spec(spec)
    spec.loader.exec_module(module)
    return module


def test_api_example_runs_headless(capsys, tmp_path) -> None:
    module = _api_example()
    assert module.main([str(_config(tmp_path, 2)), "--log", str(tmp_path / "api.jsonl")]) == 0
    out = capsys.readouterr().out
    lines = [line for line in out.splitlines() if " mm" in line]
    assert len(lines) == 4 and all(" reached " in line for line in lines)
    # Every goal's outcome carries each module's commanded and measured bellows pressures.
    assert out.count("    module 1: commanded ") == 4 and out.count("    module 2: ") == 4
    assert read_run_log(tmp_path / "api.jsonl").end["reason"] == "completed"


def test_api_example_logs_to_a_temporary_folder_by_default(capsys, tmp_path,
                                                           monkeypatch) -> None:
    work = tmp_path / "work"
    work.mkdir()
    monkeypatch.chdir(work)
    assert _api_example().main([str(_config(tmp_path, 1))]) == 0
    log = Path(capsys.readouterr().out.strip().splitlines()[-1].removeprefix("run log: "))
    assert list(work.iterdir()) == [] and log.is_file() and work not in log.parents
    assert read_run_log(log).end["reason"] == "completed"


def test_record_alone_opens_no_live_viewer(capsys, tmp_path) -> None:
    record = tmp_path / "demo.html"
    code = main(["demo", "--config", str(_config(tmp_path, 1)), "--record", str(record)])
    out = capsys.readouterr().out
    assert code == 0 and "MeshCat: http" not in out and "keeps showing" not in out
    assert f"recorded animation: {record}" in out and "MeshCat.Viewer" in record.read_text()


def _meshcat_children(pid: int) -> list[int]:
    return [c for c in _children(pid) if b"meshcat" in Path(f"/proc/{c}/cmdline").read_bytes()]


@pytest.mark.skipif(sys.platform != "linux", reason="reads /proc")
def test_viewer_stays_after_the_goals_until_ctrl_c(tmp_path) -> None:
    import urllib.request

    proc = subprocess.Popen([sys.executable, "-m", "cascade", "demo", "--config",
                             str(_config(tmp_path, 1))], cwd=ROOT, stdout=subprocess.PIPE,
                            stderr=subprocess.PIPE, text=True, preexec_fn=_default_sigint)
    try:
        lines = []
        deadline = time.monotonic() + 240
        while time.monotonic() < deadline:   # the demo runs on the wall clock
            line = proc.stdout.readline()
            assert line or proc.poll() is None, proc.stderr.read()
            lines.append(line)
            if "keeps showing the final scene" in line:
                break
        url = next(x.split()[-1] for x in lines if x.startswith("MeshCat: http"))
        servers = _meshcat_children(proc.pid)
        time.sleep(3.0)   # goals done, the process stays and the page is served
        assert proc.poll() is None and servers
        with urllib.request.urlopen(url, timeout=10) as page:
            assert page.status == 200
        proc.send_signal(signal.SIGINT)
        proc.communicate(timeout=30)
    finally:
        if proc.poll() is None:
            proc.kill()
            proc.wait()
    assert proc.returncode == 130
    assert "Ctrl-C" in lines[-1] and url in lines[-1] and any("status" in x for x in lines)
    deadline = time.monotonic() + 5
    while any(_is_running(s) for s in servers) and time.monotonic() < deadline:
        time.sleep(0.05)
    assert not any(_is_running(s) for s in servers), "the meshcat server outlived Ctrl-C"


def test_run_unreachable_pose_exits_1(capsys, tmp_path) -> None:
    code = main(["run", str(_config(tmp_path, 1)), "--pose", "0.3", "0", "0.1", "--json",
                 "--timeout-s", "3"])
    out = json.loads(capsys.readouterr().out)
    assert code == 1 and out["status"] == "unreachable"
    assert 0.0 <= out["pressure_min_bar"] and out["pressure_max_bar"] <= 5.0
