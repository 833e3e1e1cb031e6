"""Path YAML: the examples load; bad files fail as file:line: field: reason."""

from __future__ import annotations

import math
from pathlib import Path

import numpy as np
import pytest

from pneutrunk.planners.errors import PathFileError
from pneutrunk.planners.path_file import load_path, parse_path
from pneutrunk.planners.waypoints import ArcMove, Waypoint

EXAMPLES = Path(__file__).resolve().parents[2] / "examples" / "paths"


@pytest.mark.parametrize("name", sorted(p.name for p in EXAMPLES.glob("*.yaml")))
def test_every_example_loads(name: str) -> None:
    spec = load_path(EXAMPLES / name)
    assert spec.items and spec.source == str(EXAMPLES / name)
    assert all(i.line is not None for i in spec.items)


def test_units_kinds_and_lines() -> None:
    spec = parse_path(
        "name: p\n"
        "limits: {speed_mm_s: 12, tilt_rate_deg_s: 10}\n"
        "start: {position_mm: [1, 2, -3]}\n"
        "path:\n"
        "  - {position_mm: [10, 0, -3], rpy_deg: [0, 0, 90], blend_mm: 2}\n"
        "  - {position_mm: [10, 5, -3], axis: [0, 0, 2], stiffness_bar: [9, 10, 11]}\n"
        "  - arc: {center_mm: [0, 5, -3], angle_deg: -90}\n"
        "    duration_s: 3\n", "p.yaml")
    pose, axis, arc = spec.items
    assert isinstance(pose, Waypoint) and pose.kind == "pose" and pose.line == 5
    np.testing.assert_allclose(pose.rotation[:, 0], [0.0, 1.0, 0.0], atol=1e-12)
    assert pose.blend_m == pytest.approx(0.002)
    assert pose.position_m == pytest.approx((0.01, 0, -0.003))
    assert axis.kind == "axis" and axis.stiffness_bar == (9.0, 10.0, 11.0)
    assert isinstance(arc, ArcMove) and arc.angle_rad == pytest.approx(-math.pi / 2)
    assert arc.duration_s == 3.0 and arc.line == 7
    assert spec.limits.tip_speed_m_s == pytest.approx(0.012)
    assert spec.limits.tilt_rate_rad_s == pytest.approx(math.radians(10.0))
    assert spec.start.position_m == pytest.approx((0.001, 0.002, -0.003))


@pytest.mark.parametrize(("text", "where"), [
    ("path:\n  - {position_mm: [1, 2, 3], colour: red}\n",
     r"p\.yaml:2: path\[0\]\.colour: unknown field"),
    ("path:\n  - {position_mm: [1, 2]}\n", r"p\.yaml:2: path\[0\]\.position_mm"),
    ("path:\n  - {position_mm: [1, 2, 3]}\n  - {position_mm: [1, 2, 3], blend_mm: -1}\n",
     r"p\.yaml:3: path\[1\]\.blend_mm: .*greater than or equal to 0"),
    ("path:\n  - {position_mm: [1, 2, 3], rpy_deg: [0, 0, 0], axis: [0, 0, 1]}\n",
     r"p\.yaml:2: path\[0\]: .*at most one of rpy_deg"),
    ("path:\n  - arc: {center_mm: [0, 0, 0], angle_deg: 0}\n",
     r"p\.yaml:2: path\[0\]\.arc: .*zero"),
    ("limits: {speed_mm_s: 0}\npath:\n  - {position_mm: [1, 2, 3]}\n",
     r"p\.yaml:1: limits\.speed_mm_s: .*greater than 0"),
    ("name: p\n", r"p\.yaml:1: path: required field is missing"),
    ("path:\n  - {position_mm: [1, 2, 3]}\npath: []\n", r"p\.yaml:3: path: duplicate key"),
    ("path: [\n", r"p\.yaml:2: invalid YAML"),
    ("path:\n  - {position_mm: [1, 2, 3], stiffness_bar: -2}\n",
     r"p\.yaml:2: path\[0\]\.stiffness_bar"),
])
def test_bad_files_name_file_line_and_field(text: str, where: str) -> None:
    with pytest.raises(PathFileError, match=where):
        parse_path(text, "p.yaml")


def test_a_missing_file_is_one_clear_error(tmp_path) -> None:
    with pytest.raises(PathFileError, match="cannot read the path file"):
        load_path(tmp_path / "nope.yaml")
