"""``cascade plan`` and ``cascade run --path`` as a user runs them: exit codes, refusals, logs."""

from __future__ import annotations

import json
from pathlib import Path

import pytest

from pneutrunk.cascade.cli import main
from pneutrunk.cascade.runtime.run_log import read_run_log

REPO = Path(__file__).resolve().parents[2]
SQUARE = REPO / "examples" / "paths" / "square_40mm.yaml"
OUT_OF_REACH = """\
name: too_far
start: {position_mm: [20, 0, -3]}
path:
  - {position_mm: [20, 20, -3]}
  - {position_mm: [250, 20, -3]}
  - {position_mm: [20, 0, -3]}
"""


def run(capsys, *argv: str) -> tuple[int, str, str]:
    code = main(list(argv))
    out, err = capsys.readouterr()
    return code, out, err


@pytest.fixture
def too_far(tmp_path) -> Path:
    path = tmp_path / "too_far.yaml"
    path.write_text(OUT_OF_REACH)
    return path


def test_plan_of_a_feasible_path_exits_0_with_its_figures(capsys) -> None:
    code, out, _ = run(capsys, "plan", "default", "--path", str(SQUARE), "--json")
    report = json.loads(out)
    assert code == 0 and report["feasible"] and report["infeasible"] is None
    assert report["duration_s"] > 8.0          # 160 mm at <= 20 mm/s, blends, rests
    assert report["peak_tip_speed_mm_s"] <= report["limits"]["speed_mm_s"] + 1e-6
    assert max(report["peak_tilt_rate_deg_s"]) <= report["limits"]["tilt_rate_deg_s"] * 1.02
    code, out, _ = run(capsys, "plan", "default", "--path", str(SQUARE))
    assert code == 0 and "feasible" in out and "peak tilt rate" in out


def test_plan_refuses_a_path_out_of_reach_naming_the_waypoint(capsys, too_far) -> None:
    code, out, _ = run(capsys, "plan", "default", "--path", str(too_far), "--json")
    report = json.loads(out)
    assert code == 1 and not report["feasible"]
    refused = report["infeasible"]
    assert refused["waypoint_index"] == 1 and refused["status"] == "unreachable"
    assert refused["waypoint"] == f"waypoint 2 ({too_far}:5)"
    assert refused["position_residual_mm"] > 0.1
    code, out, _ = run(capsys, "plan", "default", "--path", str(too_far))
    assert code == 1 and f"waypoint 2 ({too_far}:5)" in out


def test_run_refuses_before_any_command_is_written(capsys, too_far, tmp_path) -> None:
    log = tmp_path / "run.jsonl"
    code, out, _ = run(capsys, "run", "default", "--path", str(too_far), "--log", str(log),
                       "--json")
    assert code == 1 and json.loads(out)["status"] == "refused"
    recorded = read_run_log(log)
    assert recorded.time_s.size == 0 and recorded.command_bar.shape[0] == 0   # no command
    kinds = [e["type"] for e in recorded.events]
    assert kinds == ["path_refused", "end"]
    assert recorded.end["reason"].startswith("refused: ")
    assert recorded.events[0]["waypoint_index"] == 1


def test_run_follows_a_feasible_path_and_reports_its_tracking(capsys, tmp_path) -> None:
    log = tmp_path / "run.jsonl"
    circle = REPO / "examples" / "paths" / "circle_30mm.yaml"
    code, out, _ = run(capsys, "run", "default", "--path", str(circle), "--log", str(log),
                       "--json")
    report = json.loads(out)
    assert code == 0 and report["status"] == "followed" and report["settled"]
    assert report["duration_s"] == pytest.approx(report["plan"]["duration_s"])
    assert 0.0 < report["tracking_rms_mm"] <= report["tracking_max_mm"]
    assert report["final_position_err_mm"] <= 2.0 and report["faults"] == []
    recorded = read_run_log(log)
    kinds = [e["type"] for e in recorded.events]
    assert kinds == ["goal_start", "goal_end", "path_start", "path_end", "end"]   # approach
    assert recorded.end["reason"] == "completed" and recorded.time_s.size > 900


@pytest.mark.parametrize(("argv", "message"), [
    (("run", "default"), "exactly one of --pose and --path"),
    (("run", "default", "--pose", "0", "0", "0.45", "--path", "x.yaml"), "exactly one"),
    (("plan", "default", "--path", "missing.yaml"), "cannot read the path file"),
    (("run", "default", "--path", str(SQUARE), "--lead-s", "5"), "--lead-s"),
])
def test_bad_input_exits_2_in_one_line(capsys, argv, message) -> None:
    code, _, err = run(capsys, *argv)
    assert code == 2 and message in err and len(err.strip().splitlines()) == 1


def test_a_bad_path_file_names_file_line_and_field(capsys, tmp_path) -> None:
    bad = tmp_path / "bad.yaml"
    bad.write_text("path:\n  - {position_mm: [1, 2, 3]}\n  - {position_mm: [1, 2, 3], speed: 4}\n")
    code, _, err = run(capsys, "plan", "default", "--path", str(bad))
    assert code == 2 and f"{bad}:3: path[1].speed: unknown field" in err
