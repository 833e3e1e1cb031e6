"""`cascade twin report` through the command line: JSON fields, exit codes, one-line errors."""

import json

import pytest

from pneutrunk.cascade.cli import main


def test_twin_report_json_has_the_issue_fields(capsys):
    assert main(["twin", "report", "--json", "--grid-step-bar", "2.5"]) == 0
    data = json.loads(capsys.readouterr().out)
    assert set(data["tilt_extremes_deg"]) == {"x_min", "x_max", "y_min", "y_max"}
    for key in ("step_rise_s", "step_overshoot_pct", "return_residual_8s_mm",
                "hysteresis_width_mm"):
        assert isinstance(data[key], float)
    # Table 5: per controller the four transitions, each figure beside the paper's.
    assert set(data["table5"]) == {"pid", "ffvi"}
    for rows in data["table5"].values():
        assert [r["transition"] for r in rows] == ["x -8 -> 8", "y 10 -> -10", "x 8 -> -8",
                                                   "y -10 -> 10"]
        for r in rows:
            for figure in ("rise", "settling", "first_max"):
                assert r[f"{figure}_s"] is None or r[f"{figure}_s"] > 0
                assert r[f"{figure}_paper_s"] > 0
            assert r["overshoot_pct"] >= 0 and r["overshoot_paper_pct"] > 0
    assert data["table5"]["pid"][1]["settling_paper_s"] == 4.5


def test_twin_report_table(capsys):
    assert main(["twin", "report", "--grid-step-bar", "2.5", "--no-table5"]) == 0
    out = capsys.readouterr().out
    assert "tilt x min [deg]" in out and "-24.4" in out
    assert "Table 5" not in out


@pytest.mark.parametrize(
    ("args", "needle"),
    [
        (["twin", "report", "--profile", "nope"], "unknown module profile 'nope'"),
        (["twin", "report", "--grid-step-bar", "0"], "--grid-step-bar"),
        (["twin", "fit-dynamics", "-o", "never.yaml", "--max-evaluations", "3"],
         "--max-evaluations"),
    ],
)
def test_bad_input_exits_2_with_one_line(capsys, args, needle):
    assert main(args) == 2
    err = capsys.readouterr().err.strip()
    assert needle in err
    assert len(err.splitlines()) == 1


def test_invalid_profile_file_exits_2_naming_the_field(tmp_path, capsys):
    path = tmp_path / "collinear.yaml"
    path.write_text("bellows_angles_deg: [0, 180, 360]\n")
    assert main(["twin", "report", "--profile-file", str(path)]) == 2
    err = capsys.readouterr().err.strip()
    assert "bellows_angles_deg" in err and str(path) in err
    assert len(err.splitlines()) == 1
