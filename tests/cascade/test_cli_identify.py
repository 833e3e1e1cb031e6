"""``cascade identify``: the run selection of the calibration, and the sensor scale it fits."""

import dataclasses
import json

import numpy as np
import pytest

from pneutrunk.cascade.cli import main
from pneutrunk.modules.profile.parameters import PNEUTRUNK
from pneutrunk.modules.profile.yaml_io import load_profile
from pneutrunk.modules.twin.identify import static_map_deg

COLUMNS = "p1_bar,p2_bar,p3_bar,alpha_x_deg,alpha_y_deg"


def _grid(step_bar: float) -> np.ndarray:
    levels = np.arange(0.0, 4.81, step_bar)
    return np.array([(a, b, c) for c in levels for b in levels for a in levels])


@pytest.fixture(scope="module")
def truth():
    """A plant whose y potentiometer reads 10 % short and whose zero errs in x."""
    sensor = dataclasses.replace(PNEUTRUNK.sensor, bias_x_deg=0.6, scale_y=0.9)
    return dataclasses.replace(PNEUTRUNK, sensor=sensor)


def _write(path, pressures, tilts):
    rows = [",".join(f"{v:.6g}" for v in (*p, *t)) for p, t in zip(pressures, tilts,
                                                                    strict=True)]
    path.write_text("\n".join(rows) + "\n")


def test_an_earlier_sweep_that_contradicts_the_later_is_dropped(tmp_path, capsys, truth):
    later = _grid(0.6)
    earlier = _grid(1.2)                          # a coarser sweep first, 5 deg off in x
    tilts_later = static_map_deg(truth, later)
    tilts_earlier = static_map_deg(truth, earlier) + np.array([5.0, 0.0])
    cloud = tmp_path / "two_sweeps.csv"
    _write(cloud, np.r_[earlier, later], np.r_[tilts_earlier, tilts_later])
    out = tmp_path / "m.yaml"
    args = ["identify", str(cloud), "--columns", COLUMNS, "-o", str(out), "--base",
            "pneutrunk", "--fit-points", "80", "--max-evaluations", "30", "--json"]
    assert main(args) == 0
    captured = capsys.readouterr()
    summary = json.loads(captured.out)
    first = len(earlier)
    assert f"rows 1-{first}" in captured.err and "dropped" in captured.err
    assert summary["rows"] == f"rows {first + 1}-{first + len(later)}"
    # Fitted on the later sweep alone: the twin's map recovers it, scale error included.
    assert summary["rms_deg"] < 0.2
    assert summary["parameters"]["sensor_scale_y"] == pytest.approx(0.9, abs=0.03)
    profile = load_profile(out)
    assert profile.sensor.scale_y == pytest.approx(summary["parameters"]["sensor_scale_y"])


def test_runs_all_fits_the_contradicting_sweeps_together_and_fits_worse(tmp_path, capsys,
                                                                         truth):
    later = _grid(0.6)
    earlier = _grid(1.2)
    tilts = np.r_[static_map_deg(truth, earlier) + np.array([5.0, 0.0]),
                  static_map_deg(truth, later)]
    cloud = tmp_path / "two_sweeps.csv"
    _write(cloud, np.r_[earlier, later], tilts)
    out = tmp_path / "m.yaml"
    assert main(["identify", str(cloud), "--columns", COLUMNS, "-o", str(out), "--runs", "all",
                 "--fit-points", "80", "--max-evaluations", "10", "--json"]) == 0
    captured = capsys.readouterr()
    summary = json.loads(captured.out)
    assert summary["rows"] == "all rows" and "dropped" not in captured.err
    assert summary["points"] > 0 and summary["floor_rms_deg"] > 0.5


def test_a_warm_start_from_a_shipped_fit_writes_a_file_that_loads(tmp_path):
    from pneutrunk.cascade.cli.cmd_identify import _written_overrides
    from pneutrunk.modules.profile.parameters import get_profile
    from pneutrunk.modules.twin.identify import StaticIdentification

    start = get_profile("pneutrunk_m3")
    refit = dataclasses.replace(start, name="refit", sensor=dataclasses.replace(
        start.sensor, scale_y=0.95))
    result = StaticIdentification(refit, {}, 100, 50, 0.5, 0.4, 0.6, 10)
    written = _written_overrides(result, "pneutrunk_m3")
    assert written["base"] == "pneutrunk"            # never the file it started from
    import yaml

    path = tmp_path / "refit.yaml"
    path.write_text(yaml.safe_dump(written, sort_keys=False))
    loaded = load_profile(path)
    assert loaded == refit
