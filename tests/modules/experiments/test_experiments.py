"""Experiments: metrics on known signals, the report writer, the load rig, and the CLI."""

from __future__ import annotations

import json
import math

import numpy as np
import pytest

from pneutrunk.cascade.cli import main
from pneutrunk.modules.errors import InvalidInputError
from pneutrunk.modules.experiments import EXPERIMENTS, experiment
from pneutrunk.modules.experiments.load_rig import LoadRig, Traverse, plate_rotation
from pneutrunk.modules.experiments.metrics import (
    error_integrals,
    first_maximum_s,
    response_lag_s,
    step_metrics,
    tracking_metrics,
)
from pneutrunk.modules.experiments.report import update_summary, write_table
from pneutrunk.modules.profile.parameters import PNEUTRUNK
from pneutrunk.modules.twin.module_twin import ModuleTwin

T = np.arange(0.0, 12.0, 0.001)


@pytest.mark.parametrize("start, end", [(-8.0, 8.0), (10.0, -10.0), (3.0, 5.0)])
def test_step_metrics_of_a_first_order_step_not_from_zero(start, end):
    tau = 0.5
    y = start + (end - start) * (1.0 - np.exp(-T / tau))
    m = step_metrics(T, y, start, end)
    assert m.rise_s == pytest.approx(tau * math.log(9.0), abs=0.01)
    assert m.settling_s == pytest.approx(tau * math.log(20.0), abs=0.01)
    assert m.overshoot_pct == pytest.approx(0.0, abs=1e-9)
    assert m.iae == pytest.approx(abs(end - start) * tau, rel=1e-3)
    assert m.ise == pytest.approx((end - start) ** 2 * tau / 2, rel=1e-3)
    assert m.itae == pytest.approx(abs(end - start) * tau ** 2, rel=1e-3)


def test_step_metrics_of_an_underdamped_step():
    zeta, wn = 0.3, 4.0
    wd = wn * math.sqrt(1 - zeta ** 2)
    phi = math.acos(zeta)
    unit = 1 - np.exp(-zeta * wn * T) * np.sin(wd * T + phi) / math.sqrt(1 - zeta ** 2)
    m = step_metrics(T, -8.0 + 16.0 * unit, -8.0, 8.0)
    expected_pct = 100 * math.exp(-zeta * math.pi / math.sqrt(1 - zeta ** 2))
    assert m.overshoot_pct == pytest.approx(expected_pct, abs=0.1)
    assert m.overshoot_deg == pytest.approx(0.16 * expected_pct, abs=0.02)
    assert m.first_max_s == pytest.approx(math.pi / wd, abs=0.005)


def test_a_response_that_never_arrives():
    y = 4.0 * (1 - np.exp(-T))  # stops at 4 of a 0 -> 10 step
    m = step_metrics(T, y, 0.0, 10.0)
    assert math.isnan(m.rise_s) and math.isinf(m.settling_s)
    assert m.to_dict()["settling_s"] is None


def test_first_maximum_ignores_noise_below_the_drop():
    p = np.minimum(T, 1.0) + 0.01 * np.sin(50 * T)
    assert first_maximum_s(T, p, drop=0.1) == pytest.approx(T[np.argmax(p)], abs=1e-9)


def test_error_integrals_of_a_constant():
    iae, ise, itae = error_integrals(np.array([0.0, 1.0, 2.0]), np.array([-2.0, -2.0, -2.0]))
    assert (iae, ise, itae) == pytest.approx((4.0, 8.0, 4.0))


def test_lag_and_tracking_of_a_delayed_sine():
    t = np.arange(0.0, 20.0, 0.01)
    ref = np.c_[10 * np.sin(t), 10 * np.cos(t)]
    delayed = np.c_[10 * np.sin(t - 0.3), 10 * np.cos(t - 0.3)]
    assert response_lag_s(t, ref, delayed) == pytest.approx(0.3, abs=0.006)
    m = tracking_metrics(t, ref, delayed)
    chord = 2 * 10 * math.sin(0.15)  # distance between the two points on the circle
    assert m.rms_deg == pytest.approx(chord, rel=0.01)
    assert m.max_err_deg == pytest.approx(chord, rel=0.01)


def test_write_table_and_summary(tmp_path):
    md, csv_path = write_table(tmp_path, "t", "Title", ["a", "b"], [[1.0, "x"], [math.inf, None]],
                               ["a note"])
    assert "| 1.000 | x |" in md.read_text() and "- a note" in md.read_text()
    assert csv_path.read_text().splitlines() == ["a,b", "1,x", "inf,"]
    update_summary(tmp_path, "one", {"v": math.inf, "w": [np.float64(1.5)]})
    update_summary(tmp_path, "two", {"v": 2})
    summary = json.loads((tmp_path / "summary.json").read_text())
    assert summary == {"one": {"v": None, "w": [1.5]}, "two": {"v": 2}}


def test_traverse_profile():
    tr = Traverse((0.0, 0.165, -0.165, 0.0), 0.05, 0.5)
    assert tr.duration_s == pytest.approx(0.66 / 0.05 + 3 * 0.05 / 0.5, rel=1e-9)
    t = np.linspace(0.0, tr.duration_s + 1.0, 4000)
    x = np.array([tr.state(s)[0] for s in t])
    assert np.max(np.abs(np.diff(x))) < 0.05 * (t[1] - t[0]) * 1.01  # never faster than v
    assert x.max() == pytest.approx(0.165, abs=1e-5) and x.min() == pytest.approx(-0.165, abs=1e-5)
    assert x[-1] == pytest.approx(0.0, abs=1e-12)


def test_plate_rotation_matches_pinocchio():
    twin = ModuleTwin(PNEUTRUNK)
    tilts = np.radians([7.0, -4.0])
    np.testing.assert_allclose(plate_rotation(*tilts), twin.chain.top_poses(tilts)[0].rotation,
                               atol=1e-12)


def test_load_rig_wrench_is_gravity_and_inertia_of_the_masses():
    rig = LoadRig(speed_m_s=0.07)
    tilts = np.radians([5.0, -3.0])
    for t in (0.05, 2.0, 4.8, 9.7):
        w = rig.wrench(t, tilts)
        r = plate_rotation(*tilts)
        axis_pos, axis_acc, load_pos, load_acc = rig.carriage_positions(t)
        force, torque = np.zeros(3), np.zeros(3)
        for mass, pos, acc in ((2.467, axis_pos, axis_acc), (1.802, load_pos, load_acc)):
            f = mass * (np.array([0.0, 0.0, -9.81]) - r @ acc)
            force += f
            torque += np.cross(r @ pos, f)
        np.testing.assert_allclose(w.force_n, force, atol=1e-12)
        np.testing.assert_allclose(w.torque_nm, torque, atol=1e-12)
    # At the ends of travel the gravity torque is the masses times the lever arm.
    end = rig.wrench(rig.traverse().duration_s * 0.25, np.zeros(2))
    assert abs(end.torque_nm[1]) == pytest.approx((2.467 + 1.802) * 9.81 * 0.165, rel=0.02)


def test_unknown_experiment():
    with pytest.raises(InvalidInputError, match="step"):
        experiment("walk")


ISSUE_FIELDS = {
    "step": {"axis", "from_deg", "to_deg", "rise_s", "settling_s", "first_max_s",
             "overshoot_pct", "overshoot_deg", "iae", "ise", "itae"},
    "sine": {"rms_deg", "max_err_deg", "lag_s"},
}


@pytest.fixture(scope="module")
def quick_run(tmp_path_factory):
    out = tmp_path_factory.mktemp("experiments")
    code = main(["experiment", "all", "--quick", "--out", str(out), "--json"])
    return code, out


def test_cli_all_quick_writes_every_artifact(quick_run):
    code, out = quick_run
    assert code == 0
    for name in EXPERIMENTS:
        for ext in ("md", "csv", "png"):
            assert (out / f"{name}.{ext}").stat().st_size > 0
    run = json.loads((out / "run.json").read_text())
    assert set(run["checks"]) == set(EXPERIMENTS)


def test_cli_summary_has_the_issue_field_names(quick_run):
    _, out = quick_run
    s = json.loads((out / "summary.json").read_text())
    for controller in ("ffvi", "pid"):
        assert len(s["step"][controller]) == 4
        for t in s["step"][controller]:
            assert ISSUE_FIELDS["step"] <= set(t)
        assert ISSUE_FIELDS["sine"] <= set(s["sine"][controller])
    for mode in ("step", "ramp"):
        assert len(s["stiffness"][mode]) == 4
        assert all("max_err_deg" in c for c in s["stiffness"][mode])
    assert len(s["load"]["cases"]) == 16
    assert {"speed_mm_s", "stiffness_bar", "i_on_max_deg", "i_off_max_deg"} <= \
        set(s["load"]["cases"][0])
    assert {"mean_i_on_deg", "mean_i_off_deg"} <= set(s["load"])
    for case in ("large_step", "small_step", "large_residual"):
        for gain in ("ki350", "ki75", "variable"):
            assert {"overshoot_deg", "settling_s"} <= set(s["gain"][case][gain])


def test_cli_rejects_a_missing_model(tmp_path, capsys):
    code = main(["experiment", "step", "--quick", "--out", str(tmp_path),
                 "--ff-model", str(tmp_path / "none.json")])
    assert code == 2
    assert "none.json" in capsys.readouterr().err


@pytest.fixture(scope="module")
def two_plants(tmp_path_factory):
    out = tmp_path_factory.mktemp("plants")
    code = main(["experiment", "step", "--quick", "--out", str(out), "--plants", "2",
                 "--strict", "--json"])
    return code, out


def test_cli_plants_report_each_check_and_the_spread_of_every_figure(two_plants):
    code, out = two_plants
    info = json.loads((out / "plants.json").read_text())
    assert info["plants"] == 2 and info["plant_seeds"] == [0, 1]
    for k in (0, 1):
        assert (out / f"plant_{k}" / "step.md").stat().st_size > 0
    met = info["checks_met_on_plants"]
    assert met and all(0 <= v <= 2 for v in met.values())
    rise = info["figures_over_plants"]["step"]["ffvi[0].rise_s"]
    assert rise["min"] <= rise["median"] <= rise["max"]
    # Two different plants: some figure differs between them.
    assert any(f["min"] < f["max"] for f in info["figures_over_plants"]["step"].values())
    # --strict: exit 1 exactly when a check failed on some plant.
    assert code == (1 if any(v < 2 for v in met.values()) else 0)


def test_cli_plants_report_median_and_worst_ffvi_against_pid(two_plants):
    _, out = two_plants
    info = json.loads((out / "plants.json").read_text())
    rows = {(r["figure"], r["controller"]): r for r in info["robustness"]}
    for controller in ("FFvI", "PID"):
        iae = rows["sum of IAE [deg s]", controller]
        assert iae["plants"] == 2 and iae["median"] <= iae["worst"]
        per_plant = [sum(t["iae"] for t in json.loads(
            (out / f"plant_{k}" / "summary.json").read_text())["step"][controller.lower()])
            for k in (0, 1)]
        assert iae["worst"] == pytest.approx(max(per_plant))
    table = (out / "plants.md").read_text()
    assert "| step | sum of IAE [deg s] | FFvI |" in table and "never the plant's" in table
    for key, count in info["checks_met_on_plants"].items():
        assert f"| {key} | {count}/2 |" in table


def test_cli_default_runs_a_drawn_plant_and_says_what_it_does_not_reproduce(tmp_path):
    assert main(["experiment", "sine", "--quick", "--out", str(tmp_path / "a")]) == 0
    run = json.loads((tmp_path / "a" / "run.json").read_text())
    assert run["plant_seed"] == 0
    failed = [c for c, ok in run["checks"]["sine"].items() if not ok]
    assert len(run["not_reproduced"]) == len(failed)
    text = (tmp_path / "a" / "sine.md").read_text()
    assert all(f"check {c} failed" in text for c in failed)
    assert main(["experiment", "sine", "--quick", "--out", str(tmp_path / "b"),
                 "--nominal-plant"]) == 0
    nominal = json.loads((tmp_path / "b" / "run.json").read_text())
    assert nominal["plant_seed"] is None and nominal["plant_profile"] == "pneutrunk"
    # An identified profile as the plant; the controllers keep the nominal one and its model.
    assert main(["experiment", "sine", "--quick", "--out", str(tmp_path / "c"),
                 "--nominal-plant", "--plant-profile", "pneutrunk_table5"]) == 0
    identified = json.loads((tmp_path / "c" / "run.json").read_text())
    assert (identified["profile"], identified["plant_profile"]) == ("pneutrunk",
                                                                    "pneutrunk_table5")
    sine = [json.loads((tmp_path / d / "summary.json").read_text())["sine"]["pid"]["lag_s"]
            for d in ("b", "c")]
    assert sine[0] != sine[1]


def test_cli_jobs_run_the_same_plants_in_worker_processes(tmp_path):
    args = ["experiment", "step", "--quick", "--plants", "2", "--json"]
    main([*args, "--out", str(tmp_path / "one")])
    main([*args, "--out", str(tmp_path / "two"), "--jobs", "2"])
    one, two = (json.loads((tmp_path / d / "plants.json").read_text())
                for d in ("one", "two"))
    assert one["robustness"] == two["robustness"]   # the same seeds, the same figures


@pytest.mark.parametrize("option", ["--plants", "--jobs"])
def test_cli_rejects_fewer_than_one(tmp_path, capsys, option):
    assert main(["experiment", "step", "--quick", "--out", str(tmp_path), option, "0"]) == 2
    assert option in capsys.readouterr().err


def test_cli_strict_fails_on_a_check_that_is_not_met(tmp_path, monkeypatch):
    from pneutrunk.modules.experiments import step

    monkeypatch.setattr(step, "evaluate_checks", lambda section: {"always_fails": False})
    args = ["experiment", "step", "--quick", "--out", str(tmp_path), "--plant-seed", "3"]
    assert main(args) == 0            # the report alone never fails
    assert main([*args, "--strict"]) == 1
    run = json.loads((tmp_path / "run.json").read_text())
    assert run["plant_seed"] == 3
    assert run["not_reproduced"] == ["step: NOT REPRODUCED: always_fails (check always_fails "
                                     "failed)."]
