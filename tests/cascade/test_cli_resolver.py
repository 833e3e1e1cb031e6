"""``cascade urdf``, ``fk``, ``resolve`` and ``bench`` as a user runs them."""

from __future__ import annotations

import json
import math
from pathlib import Path

import numpy as np
import pinocchio as pin
import pytest

from pneutrunk.cascade.cli import main

REPO = Path(__file__).resolve().parents[2]


def run(capsys, *argv: str) -> tuple[int, str, str]:
    code = main(list(argv))
    out, err = capsys.readouterr()
    return code, out, err


def test_urdf_to_file_matches_the_checked_in_one(capsys, tmp_path):
    target = tmp_path / "chain.urdf"
    code, _, err = run(capsys, "urdf", "default", "-o", str(target))
    assert code == 0 and "wrote" in err
    assert target.read_text() == (REPO / "urdf" / "pneutrunk_3.urdf").read_text()


def test_urdf_of_an_example_to_stdout(capsys):
    code, out, _ = run(capsys, "urdf", str(REPO / "examples" / "chain_6.yaml"))
    assert code == 0
    assert pin.buildModelFromXML(out).nq == 12


def test_fk_json_is_the_pinocchio_pose(capsys, default_chain):
    tilts_deg = [5.0, -3.0, 2.0, 4.0, -6.0, 1.0]
    code, out, _ = run(capsys, "fk", "default", "--tilts-deg", *map(str, tilts_deg), "--json")
    assert code == 0
    data = json.loads(out)
    pose = default_chain.model.tip_pose(np.radians(np.reshape(tilts_deg, (3, 2))))
    assert data["position_m"] == pytest.approx(pose.translation, abs=1e-12)
    assert np.radians(data["rpy_deg"]) == pytest.approx(pin.rpy.matrixToRpy(pose.rotation))


def test_fk_table_output(capsys):
    code, out, _ = run(capsys, "fk", "default", "--tilts-deg", *["0"] * 6)
    assert code == 0 and "0.480000" in out


@pytest.mark.parametrize("tilts", [["1", "2"], ["0", "0", "0", "0", "0", "nan"]])
def test_fk_rejects_bad_tilts_with_exit_2(capsys, tilts):
    code, _, err = run(capsys, "fk", "default", "--tilts-deg", *tilts)
    assert code == 2 and "--tilts-deg" in err and len(err.strip().splitlines()) == 1


@pytest.mark.parametrize("orientation", [[], ["--rpy-deg"], ["--axis"]])
def test_resolve_reaches_the_pose_of_feasible_tilts(capsys, orientation):
    tilts_deg = [4.0, -3.0, 2.0, 5.0, -4.0, 1.0]
    _, out, _ = run(capsys, "fk", "default", "--tilts-deg", *map(str, tilts_deg), "--json")
    pose = json.loads(out)
    extra = []
    if orientation == ["--rpy-deg"]:
        extra = ["--rpy-deg", *map(str, pose["rpy_deg"])]
    elif orientation == ["--axis"]:
        rot = pin.rpy.rpyToMatrix(*np.radians(pose["rpy_deg"]))
        extra = ["--axis", *map(str, rot[:, 2])]
    code, out, _ = run(capsys, "resolve", "default", "--pose", *map(str, pose["position_m"]),
                       *extra, "--json")
    assert code == 0
    data = json.loads(out)
    assert data["status"] in ("reached", "clamped")
    assert data["position_err_mm"] <= 0.1
    if orientation:
        assert data["orientation_err_deg"] <= 0.05
    else:
        assert data["orientation_err_deg"] is None
    assert len(data["modules"]) == 3
    for m in data["modules"]:
        assert set(m) >= {"alpha_x_deg", "alpha_y_deg", "stiffness_bar", "pressures_bar"}
        assert all(0.0 <= p <= 5.0 for p in m["pressures_bar"])
        assert math.isclose(sum(m["pressures_bar"]), m["stiffness_bar"], rel_tol=0.05)


def test_resolve_reports_an_unreachable_goal_with_exit_1(capsys):
    code, out, _ = run(capsys, "resolve", "default", "--pose", "0", "0", "1.5")
    assert code == 1
    assert "status: unreachable" in out and "mm" in out


def test_resolve_says_when_a_goal_is_provably_out_of_reach(capsys):
    """0.4 m above the first joint of the 3-module chain (reach 0.4 m) plus 0.1 m."""
    code, out, _ = run(capsys, "resolve", "default", "--pose", "0", "0", "0.58", "--json")
    data = json.loads(out)
    assert code == 1 and data["status"] == "unreachable" and data["out_of_reach"]
    assert data["restarts"] == 0


def test_resolve_with_a_budget_reports_a_timeout(capsys):
    """A goal just off the workspace (it stalls near the goal, so a cold solve would search
    with restarts) under a 1 ms budget: cut short, with the residual of the best targets."""
    code, out, _ = run(capsys, "resolve", "default", "--pose", "0.08", "0", "0.45",
                       "--budget-ms", "1", "--json")
    data = json.loads(out)
    assert code == 1 and data["status"] in ("timed_out", "unreachable")
    assert data["solve_ms"] < 50.0 and math.isfinite(data["position_err_mm"])


def test_resolve_says_when_a_module_cannot_carry_its_load(capsys, tmp_path):
    """4 kg at the tip of the 3-module chain, the tip of every module at 80 % of its alpha_x
    range: the goal is met, but no P_agr of the base module's range carries the load within
    the sag limit. That is not 'clamped' with a zero residual: 'overloaded', exit 1."""
    from pneutrunk.cascade.config import ChainConfig
    from pneutrunk.cascade.model import build_chain

    config = tmp_path / "loaded.yaml"
    config.write_text("name: loaded\nmodule_count: 3\npayload:\n  mass_kg: 4.0\n"
                      "  offset_m: [0.0, 0.0, 0.0]\n")
    chain = build_chain(ChainConfig(name="loaded", module_count=3,
                                    payload={"mass_kg": 4.0, "offset_m": (0.0, 0.0, 0.0)}))
    tilts = np.tile([0.8 * chain.tilt_limits_rad[0, 0, 1], 0.0], (3, 1))
    tip = chain.model.tip_pose(tilts).translation
    code, out, _ = run(capsys, "resolve", str(config), "--pose", *(f"{v:.6f}" for v in tip),
                       "--json")
    data = json.loads(out)
    assert data["status"] == "overloaded" and code == 1
    assert data["overloaded_modules"] == [1] and data["position_err_mm"] < 0.01
    assert data["modules"][0]["min_stiffness_bar"] is None


@pytest.mark.parametrize("budget", ["0", "-1"])
def test_resolve_rejects_a_bad_budget_with_exit_2(capsys, budget):
    code, _, err = run(capsys, "resolve", "default", "--pose", "0", "0", "0.4",
                       "--budget-ms", budget)
    assert code == 2 and "--budget-ms" in err


BAD_CONFIGS = {
    "missing field": ("module_count: 2\n", 1, "name"),
    "unknown field": ("name: c\nmodule_count: 2\ncolour: red\n", 3, "colour"),
    "wrong type": ("name: c\nmodule_count: 2\npayload:\n  mass_kg: heavy\n", 4,
                   "payload.mass_kg"),
    "negative count": ("name: c\nmodule_count: -1\n", 2, "module_count"),
    "missing model file": ("name: c\nmodules:\n  - feedforward: gone.json\n", 3,
                           "modules[0].feedforward"),
}


@pytest.mark.parametrize("command", [["urdf"], ["resolve", "--pose", "0", "0", "0.4"],
                                     ["fk", "--tilts-deg", "0", "0"]])
@pytest.mark.parametrize("case", sorted(BAD_CONFIGS))
def test_config_errors_exit_2_with_file_line_and_field(capsys, tmp_path, command, case):
    text, line, field = BAD_CONFIGS[case]
    path = tmp_path / "chain.yaml"
    path.write_text(text)
    code, out, err = run(capsys, command[0], str(path), *command[1:])
    assert code == 2 and out == ""
    assert len(err.strip().splitlines()) == 1
    assert f"{path}:{line}: {field}:" in err


def test_missing_config_file_exits_2(capsys, tmp_path):
    code, _, err = run(capsys, "resolve", str(tmp_path / "nope.yaml"), "--pose", "0", "0", "1")
    assert code == 2 and "nope.yaml" in err and "cannot read" in err


def test_bench_json_compares_with_mink_and_pink(capsys):
    code, out, _ = run(capsys, "bench", "--sizes", "2", "--goals", "3", "--json")
    assert code == 0
    (row,) = json.loads(out)["resolver"]
    assert row["modules"] == 2 and row["goals"] == 3 and row["frame"] == "m2_upper"
    for key in ("solve_ms_median", "solve_ms_p95", "position_err_mm", "pink_solve_ms_median",
                "pink_position_err_mm", "mink_solve_ms_median", "mink_position_err_mm",
                "nopress_solve_ms_median"):
        assert math.isfinite(row[key]) and row[key] >= 0.0
    assert row["solve_ms_p95"] >= row["solve_ms_median"] > 0.0
    # Every solver meets the same tolerances on the same goals (0.01 mm, 0.005 deg).
    for prefix in ("", "nopress_", "mink_", "pink_"):
        assert row[f"{prefix}converged"] == 1.0
        assert row[f"{prefix}position_err_mm"] <= 0.01
        assert row[f"{prefix}orientation_err_deg"] <= 0.005


def test_the_mink_peer_sees_the_same_chain(default_chain):
    """MuJoCo's import of our URDF puts body m3_upper where Pinocchio puts frame m3_upper."""
    from pneutrunk.cascade.bench import MinkIK

    ik = MinkIK(default_chain, "m3_upper", 1.0, 0.2, 1e-5, 1e-4)
    tilts = np.radians([[4.0, -3.0], [-6.0, 2.0], [1.0, 7.0]])
    q = np.empty(ik.model.nq)
    for j in range(ik.model.njnt):
        k, axis = int(ik.model.joint(j).name[1]) - 1, ik.model.joint(j).name[-1]
        q[ik.model.jnt_qposadr[j]] = tilts[k, 0 if axis == "x" else 1]
    ik.configuration.update(q)
    theirs = ik.configuration.get_transform_frame_to_world("m3_upper", "body")
    model = default_chain.model.model
    data = model.createData()
    pin.framesForwardKinematics(model, data, default_chain.model.tilts_to_q(tilts))
    ours = data.oMf[default_chain.frame_id("m3_upper")]
    assert theirs.translation() == pytest.approx(ours.translation, abs=1e-12)
    assert theirs.rotation().as_matrix() == pytest.approx(ours.rotation, abs=1e-12)
    expected = [default_chain.tilt_limits_rad[k, 1 - i] for k in range(3) for i in range(2)]
    np.testing.assert_allclose(ik.model.jnt_range, expected, atol=1e-12)
