"""`cascade sweep`, `cascade calibrate` and `cascade ff` through the command line, in-process."""

from __future__ import annotations

import json

import numpy as np
import pytest

from pneutrunk.cascade.cli import main
from pneutrunk.modules.calibration.feedforward import FeedForwardModel
from pneutrunk.modules.calibration.pointcloud import PointCloud, load_point_cloud

LEVELS = "3.6:10.2:0.6"
FAST = ["--levels", LEVELS, "--grid-step-deg", "1.0", "--no-anfis"]


def exact_pressures(ax, ay, agr):
    # Every pressure stays inside 0-7 bar on the +-10 deg box from 3.6 bar up.
    p1 = agr / 3 + 0.05 * ay + 0.001 * ax * ay + 0.0005 * agr * ax
    p2 = agr / 3 - 0.05 * ax - 0.03 * ay + 0.0004 * ax * ax
    return np.stack([p1, p2, agr - p1 - p2], axis=-1)


@pytest.fixture(scope="module")
def cloud_csv(tmp_path_factory):
    g = np.arange(-10.0, 10.01, 1.0)
    levels = np.round(3.6 + 0.6 * np.arange(12), 9)
    ax, ay, agr = (v.ravel() for v in np.meshgrid(g, g, levels, indexing="ij"))
    path = tmp_path_factory.mktemp("cloud") / "cloud.csv"
    PointCloud.from_arrays(np.c_[ax, ay], exact_pressures(ax, ay, agr)).save_csv(path)
    return path


@pytest.fixture(scope="module")
def model_json(cloud_csv, tmp_path_factory):
    out = tmp_path_factory.mktemp("model") / "model.json"
    assert main(["calibrate", str(cloud_csv), "-o", str(out), *FAST, "--json"]) == 0
    return out


def test_sweep_writes_a_loadable_cloud(tmp_path, capsys):
    out = tmp_path / "cloud.csv"
    assert main(["sweep", "--step-bar", "1.0", "-o", str(out), "--json"]) == 0
    summary = json.loads(capsys.readouterr().out)
    assert summary["points"] == 216
    cloud = load_point_cloud(out)
    assert cloud.size == 216 and cloud.pressures_bar.max() == 5.0


def test_calibrate_writes_model_report_and_plot(cloud_csv, tmp_path, capsys):
    out, report, plots = tmp_path / "m.json", tmp_path / "r.json", tmp_path / "plots"
    args = ["calibrate", str(cloud_csv), "-o", str(out), "--report", str(report),
            "--plots", str(plots), *FAST]
    assert main(args) == 0
    text = capsys.readouterr().out
    assert "valid for P_agr 3.6-10.2 bar" in text and "feed-forward" in text
    model = FeedForwardModel.load(out)
    np.testing.assert_allclose(model.pressures_bar(3.0, -4.0, 7.0),
                               exact_pressures(3.0, -4.0, 7.0), atol=1e-8)
    data = json.loads(report.read_text())
    assert [b["centre_bar"] for b in data["bands"]] == [6.0, 9.0, 12.0]
    assert (plots / "algorithm1_vs_model.png").stat().st_size > 1000


def test_ff_round_trip(model_json, tmp_path, capsys):
    refs = tmp_path / "refs.csv"
    rng = np.random.default_rng(3)
    table = np.c_[rng.uniform(-10, 10, (500, 2)), rng.uniform(3.6, 10.2, 500)]
    refs.write_text("alpha_x_deg,alpha_y_deg,stiffness_bar\n"
                    + "\n".join(",".join(f"{v:.6f}" for v in r) for r in table) + "\n")
    out = tmp_path / "out.csv"
    assert main(["ff", str(model_json), "--input", str(refs), "--output", str(out)]) == 0
    assert "wrote 500 rows" in capsys.readouterr().out
    header = out.read_text().splitlines()[0]
    assert header == "alpha_x_deg,alpha_y_deg,stiffness_bar,p1_bar,p2_bar,p3_bar,inside_validity"
    got = np.loadtxt(out, delimiter=",", skiprows=1)
    np.testing.assert_allclose(got[:, :3], np.round(table, 6), atol=1e-9)
    model = FeedForwardModel.load(model_json)
    np.testing.assert_allclose(got[:, 3:6], model.pressures_bar(got[:, 0], got[:, 1],
                                                                got[:, 2]), rtol=1e-8, atol=1e-8)
    np.testing.assert_allclose(got[:, 3:6], exact_pressures(got[:, 0], got[:, 1], got[:, 2]),
                               atol=1e-7)
    # The cloud covers the +-10 deg box: its region is the box shrunk by the 0.5 deg margin.
    inside = (np.abs(got[:, :2]) <= 9.5 + 1e-6).all(axis=1)
    np.testing.assert_array_equal(got[:, 6], inside.astype(float))
    assert 0 < got[:, 6].sum() < 500


@pytest.mark.parametrize(
    ("rows", "strict", "needle"),
    [("1,2,9\n1,x,9\n", [], "refs.csv:3 column 'alpha_y_deg': not a number ('x')"),
     ("1,2,9\n1,2,14\n", ["--strict"], "outside the model's validity"),
     ("1,2,9\n12,2,9\n9.8,0,5\n", ["--strict"], "2 reference(s) outside the model's "
                                                  "validity"),
     ("1,2,9\n12,2,9\n", ["--strict"], "at row(s) 3")],
)
def test_ff_bad_rows_exit_2_naming_the_row(model_json, tmp_path, capsys, rows, strict, needle):
    refs = tmp_path / "refs.csv"
    refs.write_text("alpha_x_deg,alpha_y_deg,stiffness_bar\n" + rows)
    out = tmp_path / "o.csv"
    code = main(["ff", str(model_json), "--input", str(refs), "--output", str(out), *strict])
    err = capsys.readouterr().err.strip()
    assert code == 2 and needle in err and len(err.splitlines()) == 1
    assert not out.exists()


def test_ff_evaluates_rows_outside_and_counts_them(model_json, tmp_path, capsys):
    refs = tmp_path / "refs.csv"
    refs.write_text("alpha_x_deg,alpha_y_deg,stiffness_bar\n1,2,14\n1,2,9\n9.8,0,5\n")
    out = tmp_path / "o.csv"
    assert main(["ff", str(model_json), "--input", str(refs), "--output", str(out),
                 "--json"]) == 0
    summary = json.loads(capsys.readouterr().out)
    assert (summary["outside_validity"], summary["inside_validity"]) == (2, 1)
    np.testing.assert_array_equal(np.loadtxt(out, delimiter=",", skiprows=1)[:, 6], [0, 1, 0])
    assert main(["ff", str(model_json), "--input", str(refs), "--output", str(out)]) == 0
    assert "1 inside the validity, 2 outside" in capsys.readouterr().out


def test_calibrate_malformed_cloud_exits_2(cloud_csv, tmp_path, capsys):
    lines = cloud_csv.read_text().splitlines()
    lines[5] = lines[5].replace(lines[5].split(",")[3], "nan", 1)
    bad = tmp_path / "bad.csv"
    bad.write_text("\n".join(lines) + "\n")
    code = main(["calibrate", str(bad), "-o", str(tmp_path / "m.json"), *FAST])
    err = capsys.readouterr().err.strip()
    assert code == 2 and "bad.csv:6 column 'p2_bar': NaN" in err and len(err.splitlines()) == 1
    # Dropping is explicit and reported.
    assert main(["calibrate", str(bad), "-o", str(tmp_path / "m.json"), *FAST,
                 "--drop-invalid"]) == 0
    err = capsys.readouterr().err
    assert "dropped" in err and "row 6 column 'p2_bar': NaN" in err


@pytest.mark.parametrize(
    ("extra", "needle"),
    [(["--levels", "a:b"], "--levels"),
     (["--levels", "3.6,4.2"], "need at least 8 levels"),
     (["--columns", "p1_bar,p2_bar"], "missing column"),
     (["--increment-angle-deg", "0"], "increment_angle_deg")],
)
def test_calibrate_bad_options_exit_2(cloud_csv, tmp_path, capsys, extra, needle):
    args = ["calibrate", str(cloud_csv), "-o", str(tmp_path / "m.json"), "--grid-step-deg",
            "1.0", "--no-anfis", *extra]
    assert main(args) == 2
    assert needle in capsys.readouterr().err


def test_calibrate_real_file_as_it_is(tmp_path, capsys):
    from pathlib import Path

    data = Path(__file__).resolve().parents[2].parent / "shared" / "data" / "pneutrunk"
    if not (data / "data3.xlsx").exists():
        pytest.skip(f"real PneuTrunk data not found at {data}")
    out = tmp_path / "m3.json"
    assert main(["calibrate", str(data / "data3.xlsx"), "-o", str(out), "--columns",
                 "p1_bar,p2_bar,p3_bar,alpha_x_deg,alpha_y_deg,skip", "--grid-step-deg",
                 "0.5", "--json"]) == 0
    summary = json.loads(capsys.readouterr().out)
    assert summary["points"] == 4914
    assert summary["levels_dropped_bar"] == [15.0]  # the lab's cloud stops at 14.4 bar
    # The validity is the measured region of each level, so the 7.5-10.5 bar the lab's
    # experiments use lies inside (a box refused them above 9.6 bar).
    lo, hi = summary["validity"]["p_agr_range_bar"]
    assert lo <= 7.5 and hi >= 10.5
    assert summary["validity"]["region_levels"] >= 6
