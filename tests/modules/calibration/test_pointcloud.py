"""Point-cloud and reference-table files: mappings, headers, validation by row and column."""

from __future__ import annotations

import hashlib

import numpy as np
import openpyxl
import pytest

from pneutrunk.modules.calibration.pointcloud import (
    COLUMN_NAMES,
    DataFileError,
    PointCloud,
    load_point_cloud,
    load_reference_table,
    parse_columns,
)
from tests.modules.conftest import LAB_COLUMNS

GOOD_ROWS = [[1.5, -2.0, 1.0, 2.0, 3.0], [0.0, 0.5, 0.3, 0.6, 0.9], [-3.25, 4.0, 4.8, 0.0, 0.0]]


def write_csv(path, rows, header=None, sep=","):
    lines = [sep.join(header)] if header else []
    lines += [sep.join(str(v) for v in r) for r in rows]
    path.write_text("\n".join(lines) + "\n")
    return path


@pytest.mark.parametrize("name", ["data1", "data2", "data3"])
def test_real_files_load_as_they_are(data_dir, name):
    cloud = load_point_cloud(data_dir / f"{name}.xlsx", LAB_COLUMNS)
    assert cloud.size == 4914
    assert cloud.sha256 == hashlib.sha256((data_dir / f"{name}.xlsx").read_bytes()).hexdigest()
    # README: pressures sweep 0..4.8 bar; the first row is the extra (0.001, 0, 0) triple.
    np.testing.assert_allclose(cloud.pressures_bar[0], [0.001, 0, 0], atol=1e-6)
    assert cloud.pressures_bar.max() == pytest.approx(4.8, abs=1e-5)
    assert cloud.aggregate_bar.max() == pytest.approx(14.4, abs=1e-5)
    assert np.all(np.abs(cloud.tilts_deg) < 40)


@pytest.mark.parametrize("header", [True, False])
@pytest.mark.parametrize("sep", [",", ";", "\t"])
def test_csv_with_or_without_header(tmp_path, header, sep):
    path = write_csv(tmp_path / "c.csv", GOOD_ROWS, COLUMN_NAMES if header else None, sep)
    cloud = load_point_cloud(path)
    np.testing.assert_allclose(np.c_[cloud.tilts_deg, cloud.pressures_bar], GOOD_ROWS)
    assert list(cloud.rows) == ([2, 3, 4] if header else [1, 2, 3])


def test_column_mapping_and_skip(tmp_path):
    rows = [[r[2], r[3], r[4], r[0], r[1], 7] for r in GOOD_ROWS]
    cloud = load_point_cloud(write_csv(tmp_path / "lab.csv", rows), LAB_COLUMNS)
    np.testing.assert_allclose(cloud.tilts_deg, np.array(GOOD_ROWS)[:, :2])
    np.testing.assert_allclose(cloud.pressures_bar, np.array(GOOD_ROWS)[:, 2:])


@pytest.mark.parametrize(
    ("cell_row", "column", "value", "needle"),
    [
        (1, 2, "abc", "not a number ('abc')"),
        (2, 0, "nan", "NaN"),
        (0, 4, "7.5", "outside 0-7 bar"),
        (2, 3, "-0.1", "outside 0-7 bar"),
        (1, 1, "", "empty cell"),
        (0, 0, "inf", "infinite"),
        (1, 0, "120", "beyond +-90 deg"),
    ],
)
def test_malformed_csv_names_row_and_column(tmp_path, cell_row, column, value, needle):
    rows = [list(map(str, r)) for r in GOOD_ROWS]
    rows[cell_row][column] = value
    path = write_csv(tmp_path / "bad.csv", rows, COLUMN_NAMES)
    with pytest.raises(DataFileError) as info:
        load_point_cloud(path)
    err = info.value
    assert err.row == cell_row + 2  # 1-based, after the header
    assert err.column == COLUMN_NAMES[column]
    assert needle in str(err) and f"bad.csv:{cell_row + 2}" in str(err)


def test_every_bad_row_is_listed_or_dropped_on_request(tmp_path):
    rows = [list(map(str, r)) for r in GOOD_ROWS * 2]
    rows[1][2] = "x"
    rows[4][4] = "9"
    rows.append(["1", "2", "3"])  # too few columns
    path = write_csv(tmp_path / "bad.csv", rows)
    with pytest.raises(DataFileError) as info:
        load_point_cloud(path)
    message = str(info.value)
    assert "3 invalid rows" in message
    for needle in ("row 2 column 'p1_bar'", "row 5 column 'p3_bar'", "row 7",
                   "expected 5 columns, found 3", "--drop-invalid"):
        assert needle in message
    cloud = load_point_cloud(path, drop_invalid=True)
    assert cloud.size == 4
    assert [d.row for d in cloud.dropped] == [2, 5, 7]
    assert list(cloud.rows) == [1, 3, 4, 6]


def test_xlsx_errors_name_row_and_column(tmp_path):
    wb = openpyxl.Workbook()
    ws = wb.active
    for r in GOOD_ROWS:
        ws.append([r[2], r[3], r[4], r[0], r[1], 1])
    ws.cell(row=3, column=2, value="oops")
    path = tmp_path / "bad.xlsx"
    wb.save(path)
    with pytest.raises(DataFileError) as info:
        load_point_cloud(path, LAB_COLUMNS)
    assert (info.value.row, info.value.column) == (3, "p2_bar")


def test_header_contradicting_columns_is_an_error(tmp_path):
    header = ["alpha_y_deg", "alpha_x_deg", "p1_bar", "p2_bar", "p3_bar"]
    path = write_csv(tmp_path / "swapped.csv", GOOD_ROWS, header)
    with pytest.raises(DataFileError, match="header names this column 'alpha_y_deg'"):
        load_point_cloud(path)


@pytest.mark.parametrize(
    ("spec", "needle"),
    [("alpha_x_deg,alpha_y_deg,p1_bar,p2_bar", "missing"),
     ("alpha_x_deg,alpha_x_deg,alpha_y_deg,p1_bar,p2_bar,p3_bar", "more than once"),
     ("ax,alpha_y_deg,p1_bar,p2_bar,p3_bar", "unknown")],
)
def test_bad_column_mapping(spec, needle):
    with pytest.raises(DataFileError, match=needle):
        parse_columns(spec)


def test_missing_and_unsupported_files(tmp_path):
    with pytest.raises(DataFileError, match="cannot read"):
        load_point_cloud(tmp_path / "nope.csv")
    (tmp_path / "x.json").write_text("{}")
    with pytest.raises(DataFileError, match="unsupported file type"):
        load_point_cloud(tmp_path / "x.json")


def test_save_csv_round_trip(tmp_path):
    cloud = PointCloud.from_arrays(np.array(GOOD_ROWS)[:, :2], np.array(GOOD_ROWS)[:, 2:])
    cloud.save_csv(tmp_path / "c.csv")
    again = load_point_cloud(tmp_path / "c.csv")
    np.testing.assert_allclose(again.tilts_deg, cloud.tilts_deg)
    np.testing.assert_allclose(again.pressures_bar, cloud.pressures_bar)
    assert again.sha256 == hashlib.sha256((tmp_path / "c.csv").read_bytes()).hexdigest()


def test_reference_table_by_header_in_any_order(tmp_path):
    path = tmp_path / "refs.csv"
    path.write_text("stiffness_bar,note,alpha_y_deg,alpha_x_deg\n9,a,2,1\n6,b,-3,-5\n")
    refs = load_reference_table(path)
    np.testing.assert_allclose(refs.alpha_x_deg, [1, -5])
    np.testing.assert_allclose(refs.alpha_y_deg, [2, -3])
    np.testing.assert_allclose(refs.stiffness_bar, [9, 6])
    assert list(refs.rows) == [2, 3]


def test_reference_table_errors(tmp_path):
    path = tmp_path / "refs.csv"
    path.write_text("alpha_x_deg,alpha_y_deg,stiffness_bar\n1,2,9\n1,,9\n")
    with pytest.raises(DataFileError) as info:
        load_reference_table(path)
    assert (info.value.row, info.value.column) == (3, "alpha_y_deg")
    path.write_text("alpha_x_deg,alpha_y_deg\n1,2\n")
    with pytest.raises(DataFileError, match="lacks column"):
        load_reference_table(path)
