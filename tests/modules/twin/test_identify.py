"""Static identification: the fit recovers a twin's own map; bad clouds are refused."""

import dataclasses

import numpy as np
import pytest

from pneutrunk.cascade.cli import main
from pneutrunk.modules.errors import InvalidInputError
from pneutrunk.modules.profile.parameters import PNEUTRUNK
from pneutrunk.modules.twin.identify import (
    IdentificationError,
    IdentifySettings,
    identify_static,
    polynomial_floor_deg,
    static_map_deg,
)


def _grid(step_bar: float = 0.6) -> np.ndarray:
    levels = np.arange(0.0, 4.81, step_bar)
    return np.array([(a, b, c) for c in levels for b in levels for a in levels])


def test_polynomial_floor_is_zero_on_a_polynomial_and_positive_on_noise():
    p = _grid()
    tilts = np.c_[p[:, 0] ** 3 - 2 * p[:, 1] * p[:, 2], p[:, 2] ** 5 - p[:, 0]]
    assert polynomial_floor_deg(p, tilts) < 1e-8
    noisy = tilts + np.random.default_rng(2).normal(0, 0.5, tilts.shape)
    assert 0.3 < polynomial_floor_deg(p, noisy) < 0.5


def test_static_map_adds_the_sensor_zero_error():
    p = np.array([[2.0, 1.0, 0.5], [0.0, 3.0, 1.0]])
    biased = dataclasses.replace(PNEUTRUNK, sensor=dataclasses.replace(
        PNEUTRUNK.sensor, bias_x_deg=1.5, bias_y_deg=-0.5))
    np.testing.assert_allclose(static_map_deg(biased, p) - static_map_deg(PNEUTRUNK, p),
                               [[1.5, -0.5]] * 2, atol=1e-9)


def test_fit_recovers_a_plant_with_swapped_columns_and_a_zero_error():
    truth = dataclasses.replace(
        PNEUTRUNK, bellows=dataclasses.replace(PNEUTRUNK.bellows, free_length_scale=0.8),
        sensor=dataclasses.replace(PNEUTRUNK.sensor, bias_x_deg=0.7, bias_y_deg=-1.1))
    p_geo = _grid()
    tilts = static_map_deg(truth, p_geo)
    file_columns = p_geo[:, [1, 2, 0]]            # the file's P1 drives geometric bellows 3
    fit = identify_static(file_columns, tilts, "synthetic", PNEUTRUNK, "recovered",
                          IdentifySettings(max_fit_points=60, max_evaluations=40))
    assert fit.base_rms_deg > 1.0
    assert fit.rms_deg < 0.1 * fit.base_rms_deg and fit.rms_deg < 0.2
    assert fit.parameters["bias_x_deg"] == pytest.approx(0.7, abs=0.3)


def test_too_few_points_and_a_narrow_range_are_refused():
    p = _grid()
    tilts = np.zeros((len(p), 2))
    with pytest.raises(IdentificationError, match="too few points"):
        identify_static(p[:10], tilts[:10], "tiny.csv", PNEUTRUNK, "x")
    narrow = np.random.default_rng(1).uniform(1.3, 2.5, size=(200, 3))  # spans < 2 bar
    with pytest.raises(IdentificationError, match="too narrow"):
        identify_static(narrow, np.zeros((len(narrow), 2)), "narrow.csv", PNEUTRUNK, "x")


def test_cli_bad_cloud_exits_2_and_writes_nothing(tmp_path, capsys):
    cloud = tmp_path / "few.csv"
    cloud.write_text("alpha_x_deg,alpha_y_deg,p1_bar,p2_bar,p3_bar\n1,2,3,1,0\n0,0,2,2,2\n")
    out = tmp_path / "m.yaml"
    assert main(["identify", str(cloud), "-o", str(out)]) == 2
    err = capsys.readouterr().err.strip().splitlines()
    assert len(err) == 1 and "few.csv" in err[0] and "too few points" in err[0]
    assert not out.exists()


def test_cli_twin_statics_writes_the_map_and_refuses_a_bad_row(tmp_path, capsys):
    src = tmp_path / "p.csv"
    src.write_text("label,p1_bar,p2_bar,p3_bar\na,2.0,1.0,0.5\nb,0,3,1\n")
    out = tmp_path / "t.csv"
    assert main(["twin", "statics", "--input", str(src), "--output", str(out)]) == 0
    lines = out.read_text().strip().splitlines()
    assert lines[0] == "label,p1_bar,p2_bar,p3_bar,alpha_x_deg,alpha_y_deg"
    got = np.array([[float(v) for v in line.split(",")[-2:]] for line in lines[1:]])
    expected = static_map_deg(PNEUTRUNK, np.array([[2.0, 1.0, 0.5], [0, 3, 1]]))
    np.testing.assert_allclose(got, expected, atol=1e-5)
    capsys.readouterr()
    bad = tmp_path / "bad.csv"
    bad.write_text("p1_bar,p2_bar,p3_bar\n1,2,3\n1,x,3\n")
    out2 = tmp_path / "t2.csv"
    assert main(["twin", "statics", "--input", str(bad), "--output", str(out2)]) == 2
    err = capsys.readouterr().err
    assert "bad.csv" in err and "3" in err and "p2_bar" in err
    assert not out2.exists()


def test_held_parameters_keep_the_base_values_and_unknown_names_are_refused():
    p_geo = _grid()
    truth = dataclasses.replace(PNEUTRUNK, sensor=dataclasses.replace(
        PNEUTRUNK.sensor, bias_x_deg=0.4))
    held = ("effective_area_m2", "tube_volume_m3", "area_slope_m2_per_m")
    fit = identify_static(p_geo, static_map_deg(truth, p_geo), "synthetic", PNEUTRUNK, "held",
                          IdentifySettings(max_fit_points=60, max_evaluations=15, held=held))
    assert fit.profile.bellows.effective_area_m2 == PNEUTRUNK.bellows.effective_area_m2
    assert fit.profile.bellows.tube_volume_m3 == PNEUTRUNK.bellows.tube_volume_m3
    assert fit.profile.bellows.area_slope_m2_per_m == PNEUTRUNK.bellows.area_slope_m2_per_m
    assert fit.parameters["bias_x_deg"] == pytest.approx(0.4, abs=0.1)
    with pytest.raises(InvalidInputError, match="stiffness_scale"):
        IdentifySettings(held=("stiffness_scale",))
