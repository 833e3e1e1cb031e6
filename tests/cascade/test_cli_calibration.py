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



def test_calibrate_drops_an_earlier_run_that_the_later_contradicts(cloud_csv, tmp_path, capsys):
    cloud = load_point_cloud(cloud_csv)
    twice = tmp_path / "twice.csv"
    # The same set points measured again, 3 deg off in alpha_x: the module changed between.
    PointCloud.from_arrays(np.r_[cloud.tilts_deg + [3.0, 0.0], cloud.tilts_deg],
                           np.r_[cloud.pressures_bar, cloud.pressures_bar]).save_csv(twice)
    out = tmp_path / "m.json"
    assert main(["calibrate", str(twice), "-o", str(out), *FAST, "--json"]) == 0
    captured = capsys.readouterr()
    (line,) = captured.err.strip().splitlines()
    n = cloud.size
    assert f"rows 2-{n + 1} (run 1 of 2, {n} points) dropped: {n} of their set points" in line
    assert "3.00/0.00 deg RMS (x/y) apart" in line and "--runs all" in line
    summary = json.loads(captured.out)
    assert summary["points"] == n and summary["runs_dropped"][0]["rows"] == [2, n + 1]
    runs = FeedForwardModel.load(out).provenance["runs"]
    assert runs["dropped"] == [1] and runs["rows_used"] == n and runs["rows_in_file"] == 2 * n
    assert main(["calibrate", str(twice), "-o", str(out), *FAST, "--runs", "all",
                 "--json"]) == 0
    captured = capsys.readouterr()
    assert captured.err == "" and json.loads(captured.out)["points"] == 2 * n

# -- cascade sweep --config: on the module's adapter, resumable ------------------------------

CHAIN_1 = """name: sweep_1
module_count: 1
module_defaults: {profile: pneutrunk, stiffness_bar: 9.0, adapter: sim}
rates: {task_rate_hz: 50, control_rate_hz: 100, physics_rate_hz: 1000}
"""
SHORT = ["--module", "1", "--step-bar", "2.4", "--samples", "40"]   # 27 points


@pytest.fixture()
def chain_1(tmp_path):
    path = tmp_path / "chain_1.yaml"
    path.write_text(CHAIN_1)
    return path


def _sweep_cli(*args, preexec=None, timeout=300):
    import subprocess
    import sys

    return subprocess.Popen([sys.executable, "-m", "pneutrunk.cascade", "sweep", *args],
                            stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True,
                            preexec_fn=preexec)


def _rows(path):
    return max(0, path.read_text().count("\n") - 1) if path.exists() else 0


@pytest.fixture(scope="module")
def uninterrupted(tmp_path_factory):
    tmp = tmp_path_factory.mktemp("sweep")
    (tmp / "chain_1.yaml").write_text(CHAIN_1)
    out = tmp / "full.csv"
    proc = _sweep_cli("--config", str(tmp / "chain_1.yaml"), *SHORT, "-o", str(out), "--json")
    stdout, stderr = proc.communicate(timeout=300)
    assert proc.returncode == 0, stderr
    assert json.loads(stdout)["points"] == 27
    return np.loadtxt(out, delimiter=",", skiprows=1)


def test_sweep_killed_three_times_resumes_to_the_uninterrupted_cloud(chain_1, tmp_path,
                                                                     uninterrupted):
    import signal
    import time

    from pneutrunk.modules.profile.parameters import get_profile

    out = tmp_path / "cloud.csv"
    kills = np.sort(np.random.default_rng(9).choice(np.arange(2, 25), 3, replace=False))
    for i, kill_at in enumerate(kills):
        proc = _sweep_cli("--config", str(chain_1), *SHORT, "-o", str(out),
                          *(["--resume"] if i else []))
        deadline = time.monotonic() + 240
        while _rows(out) < kill_at and proc.poll() is None and time.monotonic() < deadline:
            time.sleep(0.02)
        proc.send_signal(signal.SIGKILL)
        proc.communicate(timeout=30)
        assert proc.returncode == -signal.SIGKILL
    proc = _sweep_cli("--config", str(chain_1), *SHORT, "-o", str(out), "--resume", "--json")
    stdout, stderr = proc.communicate(timeout=300)
    assert proc.returncode == 0, stderr
    assert json.loads(stdout)["resumed_from"] >= kills[-1]
    got = np.loadtxt(out, delimiter=",", skiprows=1)
    assert got.shape == uninterrupted.shape == (27, 13)
    np.testing.assert_array_equal(got[:, 2:6], uninterrupted[:, 2:6])   # pressures, point
    adc_step = get_profile("pneutrunk").sensor.quantisation_deg
    assert np.abs(got[:, :2] - uninterrupted[:, :2]).max() <= adc_step


@pytest.fixture()
def small_sweep(chain_1, tmp_path, capsys):
    out = tmp_path / "cloud.csv"
    assert main(["sweep", "--config", str(chain_1), "--module", "1", "--step-bar", "4.8",
                 "--samples", "5", "-o", str(out), "--json"]) == 0
    capsys.readouterr()
    return out


@pytest.mark.parametrize(
    ("change", "needle"),
    [(["--step-bar", "2.4"], "grid: "),
     (["--samples", "9"], "plan: samples 5 -> 9"),
     (["--seed", "3"], "config: sim_seed 0 -> 3")],
)
def test_resume_with_another_grid_or_config_is_refused(chain_1, small_sweep, capsys, change,
                                                       needle):
    before = small_sweep.read_bytes()
    args = ["sweep", "--config", str(chain_1), "--module", "1", "--step-bar", "4.8",
            "--samples", "5", "-o", str(small_sweep), "--resume"]
    for i in range(0, len(change), 2):   # replace the option's value (or add it)
        if change[i] in args:
            args[args.index(change[i]) + 1] = change[i + 1]
        else:
            args += change[i:i + 2]
    assert main(args) == 2
    err = capsys.readouterr().err.strip()
    assert needle in err and "cannot resume" in err and len(err.splitlines()) == 1
    assert small_sweep.read_bytes() == before


def test_resume_with_another_module_config_is_refused(chain_1, small_sweep, capsys):
    chain_1.write_text(CHAIN_1.replace("physics_rate_hz: 1000", "physics_rate_hz: 2000"))
    assert main(["sweep", "--config", str(chain_1), "--module", "1", "--step-bar", "4.8",
                 "--samples", "5", "-o", str(small_sweep), "--resume"]) == 2
    err = capsys.readouterr().err.strip()
    assert "config: rates" in err and len(err.splitlines()) == 1


def test_fresh_sweep_over_an_existing_cloud_is_refused(chain_1, small_sweep, capsys):
    before = small_sweep.read_bytes()
    assert main(["sweep", "--config", str(chain_1), "--module", "1", "--step-bar", "4.8",
                 "-o", str(small_sweep)]) == 2
    assert "pass --resume" in capsys.readouterr().err
    assert small_sweep.read_bytes() == before


def test_torn_last_line_is_dropped_and_measured_again(chain_1, small_sweep, capsys):
    lines = small_sweep.read_text().splitlines(keepends=True)
    small_sweep.write_text("".join(lines[:-2]) + lines[-2][:17])   # 6 rows and a torn 7th
    assert main(["sweep", "--config", str(chain_1), "--module", "1", "--step-bar", "4.8",
                 "--samples", "5", "-o", str(small_sweep), "--resume", "--json"]) == 0
    captured = capsys.readouterr()
    assert "dropped the torn last line" in captured.err
    assert json.loads(captured.out)["resumed_from"] == 6
    got = np.loadtxt(small_sweep, delimiter=",", skiprows=1)
    np.testing.assert_array_equal(got[:, 5], np.arange(8))


def test_full_disk_stops_with_one_line_and_keeps_the_rows(chain_1, tmp_path):
    """RLIMIT_FSIZE: the kernel refuses to grow the cloud past a size (EFBIG), as on a full disk."""
    import resource

    out = tmp_path / "cloud.csv"
    size = 2600     # every file of the child: the manifest fits, the 27-point cloud does not

    def limit() -> None:
        resource.setrlimit(resource.RLIMIT_FSIZE, (size, size))

    proc = _sweep_cli("--config", str(chain_1), "--module", "1", "--step-bar", "2.4",
                      "--samples", "5", "-o", str(out), "--json", preexec=limit)
    _, stderr = proc.communicate(timeout=300)
    assert proc.returncode == 2
    err = stderr.strip().splitlines()
    assert len(err) == 1 and "File too large" in err[0] and "resume" in err[0]
    kept = _rows(out)
    assert kept >= 1 and f"{kept} point(s) recorded are kept" in err[0]
    assert kept < 27 and out.stat().st_size <= size
    data = np.loadtxt(out, delimiter=",", skiprows=1, ndmin=2)
    np.testing.assert_array_equal(data[:, 5], np.arange(kept))
    assert out.read_text().endswith("\n")


def test_read_only_output_stops_with_one_line(chain_1, small_sweep, capsys):
    """``chattr +i`` makes the cloud immutable: the file system refuses writes, also to root."""
    import shutil
    import subprocess

    lines = small_sweep.read_text().splitlines(keepends=True)
    small_sweep.write_text("".join(lines[:-3]))
    before = small_sweep.read_bytes()
    chattr = shutil.which("chattr")
    if chattr is None or subprocess.run([chattr, "+i", str(small_sweep)]).returncode != 0:
        pytest.skip("chattr +i is not available here")
    try:
        code = main(["sweep", "--config", str(chain_1), "--module", "1", "--step-bar", "4.8",
                     "--samples", "5", "-o", str(small_sweep), "--resume"])
    finally:
        subprocess.run([chattr, "-i", str(small_sweep)], check=True)
    err = capsys.readouterr().err.strip()
    assert code == 2 and "not permitted" in err and len(err.splitlines()) == 1
    assert small_sweep.read_bytes() == before


def test_sweep_module_out_of_range_exits_2(chain_1, tmp_path, capsys):
    assert main(["sweep", "--config", str(chain_1), "--module", "2", "-o",
                 str(tmp_path / "c.csv")]) == 2
    assert "--module must name one of the chain's 1 modules" in capsys.readouterr().err


# -- from sweep to chain: three calibrated real modules ---------------------------------------

REPO_ROOT = __import__("pathlib").Path(__file__).resolve().parents[2]
LAB = "p1_bar,p2_bar,p3_bar,alpha_x_deg,alpha_y_deg,skip"


@pytest.fixture(scope="module")
def calibrated_chain(tmp_path_factory):
    """examples/chain_calibrated.yaml with its three models calibrated from the lab's clouds.

    The models are written where the YAML expects them (``calibrated/`` beside it), in a temp
    copy of the example; the clouds are read from the shared folder, never copied.
    """
    import shutil

    data = REPO_ROOT.parent / "shared" / "data" / "pneutrunk"
    if not (data / "data1.xlsx").exists():
        pytest.skip(f"real PneuTrunk data not found at {data}")
    tmp = tmp_path_factory.mktemp("calibrated_chain")
    yaml_path = tmp / "chain_calibrated.yaml"
    shutil.copy(REPO_ROOT / "examples" / "chain_calibrated.yaml", yaml_path)
    for k in (1, 2, 3):
        # A 0.25 deg grid (the documented command uses the paper's 0.05 deg): 25x faster.
        # --runs all, as documented: data1 and data2 differ from data3 only in their first run.
        assert main(["calibrate", str(data / f"data{k}.xlsx"), "--columns", LAB, "-o",
                     str(tmp / "calibrated" / f"module_{k}.json"), "--grid-step-deg", "0.25",
                     "--runs", "all", "--json"]) == 0
    return yaml_path


def test_calibrated_chain_loads_three_different_models(calibrated_chain, capsys):
    from pneutrunk.cascade.config import load_config
    from pneutrunk.cascade.model import build_chain

    capsys.readouterr()
    chain = build_chain(load_config(calibrated_chain))
    sources = [ff.provenance["source"] for ff in chain.feedforward]
    assert [s.rsplit("/", 1)[-1] for s in sources] == ["data1.xlsx", "data2.xlsx", "data3.xlsx"]
    assert all(r is not None for r in chain.tilt_regions)
    assert not np.array_equal(chain.feedforward[0].coefficients,
                              chain.feedforward[1].coefficients)


def test_resolver_keeps_targets_inside_each_region_on_random_reachable_goals(calibrated_chain):
    from pneutrunk.cascade.config import load_config
    from pneutrunk.cascade.goals import PositionGoal
    from pneutrunk.cascade.model import build_chain
    from pneutrunk.cascade.resolver.limits import check_targets, sample_feasible_targets
    from pneutrunk.cascade.resolver.solver import Resolver
    from pneutrunk.modules.calibration.validity import ChainRegions

    chain = build_chain(load_config(calibrated_chain))
    resolver = Resolver(chain)
    regions = ChainRegions(chain.tilt_regions)
    rng = np.random.default_rng(2026)
    statuses: dict[str, int] = {}
    worst_region_deg, worst_pressure = -np.inf, (np.inf, -np.inf)
    for _ in range(200):
        tilts, _ = sample_feasible_targets(resolver, rng)
        goal = PositionGoal(tuple(chain.model.tip_pose(tilts).translation))
        result = resolver.solve(goal)
        statuses[result.status] = statuses.get(result.status, 0) + 1
        check = check_targets(resolver, result.tilts_rad, result.stiffness_bar)
        assert check.ok(), check
        excess = regions.excess_deg(result.tilts_rad, result.stiffness_bar)
        worst_region_deg = max(worst_region_deg, float(excess.max()))
        p = result.pressures_bar
        worst_pressure = (min(worst_pressure[0], float(p.min())),
                          max(worst_pressure[1], float(p.max())))
        assert np.all(np.isfinite(p)) and p.min() >= -1e-9 and p.max() <= 5.0 + 1e-9
    print(f"statuses {statuses}, worst region excess {worst_region_deg:.3g} deg, pressures "
          f"{worst_pressure[0]:.3f}..{worst_pressure[1]:.3f} bar")
    assert worst_region_deg <= 1e-9
    # Reachable goals: most are met (the figure is reported, the bound is loose on purpose).
    assert statuses.get("unreachable", 0) <= 20


def test_cascade_resolve_on_the_calibrated_chain(calibrated_chain, capsys):
    from pneutrunk.cascade.config import load_config
    from pneutrunk.cascade.model import build_chain

    chain = build_chain(load_config(calibrated_chain))
    tilts = np.radians([[3.0, -2.0], [-2.0, 4.0], [1.0, 1.0]])
    x, y, z = chain.model.tip_pose(tilts).translation
    capsys.readouterr()
    code = main(["resolve", str(calibrated_chain), "--pose", f"{x:.6f}", f"{y:.6f}",
                 f"{z:.6f}", "--json"])
    out = json.loads(capsys.readouterr().out)
    assert code == 0 and out["status"] in ("reached", "clamped")


def test_ctrl_c_stops_cleanly_and_the_sweep_resumes(chain_1, tmp_path):
    import signal
    import time

    out = tmp_path / "cloud.csv"
    # Ctrl-C's default action in the child: a test run started as a background job has
    # SIGINT ignored, which the child would inherit (Python then installs no handler).
    proc = _sweep_cli("--config", str(chain_1), "--module", "1", "--step-bar", "2.4",
                      "--samples", "5", "-o", str(out), "--json",
                      preexec=lambda: signal.signal(signal.SIGINT, signal.SIG_DFL))
    deadline = time.monotonic() + 240
    while _rows(out) < 4 and proc.poll() is None and time.monotonic() < deadline:
        time.sleep(0.02)
    proc.send_signal(signal.SIGINT)
    _, stderr = proc.communicate(timeout=60)
    assert proc.returncode == 130
    assert "interrupted: vented and stopped" in stderr and "--resume" in stderr
    kept = _rows(out)
    assert 4 <= kept < 27 and out.read_text().endswith("\n")
    proc = _sweep_cli("--config", str(chain_1), "--module", "1", "--step-bar", "2.4",
                      "--samples", "5", "-o", str(out), "--resume", "--json")
    stdout, stderr = proc.communicate(timeout=300)
    assert proc.returncode == 0, stderr
    assert json.loads(stdout)["resumed_from"] == kept
    np.testing.assert_array_equal(np.loadtxt(out, delimiter=",", skiprows=1)[:, 5],
                                  np.arange(27))


# -- the sweep through a PLC link (the UDP text link to the PLC simulator, real datagrams) ----

UDP_CHAIN = """name: udp_1
module_count: 1
module_defaults: {{profile: pneutrunk, stiffness_bar: 9.0}}
adapter:
  kind: udp
  plc_address: 127.0.0.1
  plc_port: {plc}
  plc_reading_port: {reading}
  pc_address: 127.0.0.1
  pc_port: {pc}
  scale_per_bar: 100
rates: {{task_rate_hz: 50, control_rate_hz: 100, physics_rate_hz: 1000}}
"""


def _free_udp_ports() -> tuple[int, int]:
    """A free pair (p, p + 1) for the PLC and a free port for the PC, on loopback."""
    import socket

    for _ in range(50):
        with socket.socket(socket.AF_INET, socket.SOCK_DGRAM) as a:
            a.bind(("127.0.0.1", 0))
            p = a.getsockname()[1]
            try:
                with socket.socket(socket.AF_INET, socket.SOCK_DGRAM) as b, \
                        socket.socket(socket.AF_INET, socket.SOCK_DGRAM) as c:
                    b.bind(("127.0.0.1", p + 1))
                    c.bind(("127.0.0.1", 0))
                    return p, c.getsockname()[1]
            except OSError:
                continue
    pytest.skip("no free pair of UDP ports on loopback")


@pytest.fixture()
def udp_plc(tmp_path):
    """A simulated PLC speaking the lab's UDP link in a child process; yields (yaml, start)."""
    import subprocess
    import sys
    import time

    plc, pc = _free_udp_ports()
    path = tmp_path / "udp_1.yaml"
    path.write_text(UDP_CHAIN.format(plc=plc, reading=plc + 1, pc=pc))
    children = []

    def start(*knobs: str) -> subprocess.Popen:
        child = subprocess.Popen([sys.executable, "-m", "pneutrunk.cascade", "plc-sim",
                                  str(path), "--protocol", "udp", "--port", str(plc),
                                  "--pc-port", str(pc), *knobs],
                                 stdout=subprocess.DEVNULL, stderr=subprocess.PIPE, text=True)
        children.append(child)
        time.sleep(3.0)     # imports and the twin's first step
        assert child.poll() is None, child.stderr.read()
        return child

    yield path, start
    for child in children:
        if child.poll() is None:
            child.terminate()
            child.communicate(timeout=30)


def test_sweep_through_the_udp_link_to_a_plc(udp_plc, tmp_path):
    path, start = udp_plc
    start()
    out = tmp_path / "cloud.csv"
    proc = _sweep_cli("--config", str(path), "--module", "1", "--step-bar", "4.8", "--samples",
                      "5", "--ramp-bar-per-s", "4", "-o", str(out), "--json")
    stdout, stderr = proc.communicate(timeout=300)
    assert proc.returncode == 0, stderr
    assert json.loads(stdout)["points"] == 8
    data = np.loadtxt(out, delimiter=",", skiprows=1)
    # P1 alone tilts +x, P2 alone -x/+y (the twin behind the link).
    assert data[1, 0] > 10 and data[2, 0] < -10 and data[2, 1] > 10


def test_a_plc_that_stops_answering_vents_and_stops_the_sweep(udp_plc, tmp_path):
    path, start = udp_plc
    start("--exit-after-s", "12")
    out = tmp_path / "cloud.csv"
    proc = _sweep_cli("--config", str(path), "--module", "1", "--step-bar", "2.4", "--samples",
                      "5", "--ramp-bar-per-s", "4", "-o", str(out), "--json")
    _, stderr = proc.communicate(timeout=300)
    assert proc.returncode == 1
    line = stderr.strip().splitlines()[-1]
    assert "fault at point" in line and "vented and stopped" in line and "watchdog" in line
    kept = _rows(out)
    assert 1 <= kept < 27 and f"{kept} point(s) kept" in line
    np.testing.assert_array_equal(np.loadtxt(out, delimiter=",", skiprows=1,
                                             ndmin=2)[:, 5], np.arange(kept))
