"""Measured point clouds of one module: ``[alpha_x, alpha_y, P1, P2, P3]`` (paper eq. 9).

Loaders read CSV and XLSX files with an explicit column mapping (the lab's files put the
pressures first), an optional header row, and validate every row: non-numeric text, NaN or
empty cells, infinite values, pressures outside 0-7 bar and tilts beyond +-90 deg are
reported with their 1-based file row and column. Nothing is silently dropped: by default an
invalid row makes the load fail with :class:`DataFileError` listing the
rows; with ``drop_invalid=True`` the rows are dropped and listed in
:attr:`PointCloud.dropped`. Rows whose every cell is empty are not data rows and are skipped.
"""

from __future__ import annotations

import csv
import hashlib
import math
from collections.abc import Iterable, Sequence
from dataclasses import dataclass, field
from pathlib import Path

import numpy as np

from pneutrunk.modules.errors import DataFileError

COLUMN_NAMES = ("alpha_x_deg", "alpha_y_deg", "p1_bar", "p2_bar", "p3_bar")
SKIP = "skip"
DEFAULT_COLUMNS = COLUMN_NAMES
PRESSURE_LIMITS_BAR = (0.0, 7.0)
TILT_LIMIT_DEG = 90.0
_MAX_LISTED = 10


@dataclass(frozen=True)
class InvalidRow:
    """One rejected row.

    Attributes:
        row: 1-based row in the file (the header, when present, is row 1).
        column: Mapped name of the offending column, e.g. ``p2_bar``.
        reason: What is wrong with the cell.
    """

    row: int
    column: str
    reason: str

    def __str__(self) -> str:
        return f"row {self.row} column '{self.column}': {self.reason}"


@dataclass(frozen=True)
class PointCloud:
    """Stable tilts and the pressures that produced them.

    Attributes:
        tilts_deg: ``(M, 2)`` measured ``(alpha_x, alpha_y)`` [deg].
        pressures_bar: ``(M, 3)`` bellows pressures P1, P2, P3 [bar].
        source: Where the cloud came from (file path or a description).
        sha256: SHA-256 of the source file bytes (or of the arrays for in-memory clouds).
        rows: ``(M,)`` 1-based file row of each point.
        dropped: Rows dropped on request (``drop_invalid=True``), with the reasons.
    """

    tilts_deg: np.ndarray
    pressures_bar: np.ndarray
    source: str
    sha256: str
    rows: np.ndarray = field(default=None)  # type: ignore[assignment]
    dropped: tuple[InvalidRow, ...] = ()

    def __post_init__(self) -> None:
        tilts = np.asarray(self.tilts_deg, dtype=float)
        pressures = np.asarray(self.pressures_bar, dtype=float)
        if tilts.ndim != 2 or tilts.shape[1] != 2:
            raise DataFileError(self.source, f"tilts must have shape (M, 2), got {tilts.shape}")
        if pressures.shape != (tilts.shape[0], 3):
            raise DataFileError(self.source, f"pressures must have shape ({tilts.shape[0]}, 3),"
                                 f" got {pressures.shape}")
        if tilts.shape[0] == 0:
            raise DataFileError(self.source, "the point cloud has no points")
        if not (np.all(np.isfinite(tilts)) and np.all(np.isfinite(pressures))):
            raise DataFileError(self.source, "the point cloud contains NaN or infinite values")
        rows = (np.arange(1, tilts.shape[0] + 1) if self.rows is None
                else np.asarray(self.rows, dtype=int))
        for name, value in (("tilts_deg", tilts), ("pressures_bar", pressures), ("rows", rows)):
            value = np.array(value)
            value.setflags(write=False)
            object.__setattr__(self, name, value)

    @classmethod
    def from_arrays(cls, tilts_deg: np.ndarray, pressures_bar: np.ndarray,
                    source: str = "<memory>") -> PointCloud:
        """A cloud from arrays; its hash is that of the float64 arrays."""
        tilts = np.ascontiguousarray(tilts_deg, dtype=float)
        pressures = np.ascontiguousarray(pressures_bar, dtype=float)
        digest = hashlib.sha256(tilts.tobytes() + pressures.tobytes()).hexdigest()
        return cls(tilts, pressures, source, digest)

    @property
    def size(self) -> int:
        """Number of points."""
        return int(self.tilts_deg.shape[0])

    @property
    def aggregate_bar(self) -> np.ndarray:
        """Aggregate pressure ``P1 + P2 + P3`` of every point ``(M,)`` [bar]."""
        p = self.pressures_bar
        # Summed left to right explicitly so every consumer sees bit-identical values.
        return p[:, 0] + p[:, 1] + p[:, 2]

    def subset(self, mask_or_index: np.ndarray, source_suffix: str = "") -> PointCloud:
        """The points selected by a boolean mask or an index array (same hash and source)."""
        sel = np.asarray(mask_or_index)
        return PointCloud(self.tilts_deg[sel], self.pressures_bar[sel],
                          self.source + source_suffix, self.sha256, self.rows[sel], self.dropped)

    def save_csv(self, path: str | Path, decimals: int = 6) -> None:
        """Write the cloud as CSV with the header ``alpha_x_deg,...,p3_bar`` (paper order)."""
        data = np.c_[self.tilts_deg, self.pressures_bar] + 0.0  # no "-0.000000" cells
        with open(path, "w", newline="") as handle:
            handle.write(",".join(COLUMN_NAMES) + "\n")
            np.savetxt(handle, data, delimiter=",", fmt=f"%.{decimals}f")


def parse_columns(spec: str | Sequence[str]) -> tuple[str, ...]:
    """Validate a column mapping such as ``p1_bar,p2_bar,p3_bar,alpha_x_deg,alpha_y_deg,skip``.

    Every one of :data:`COLUMN_NAMES` must appear exactly once; ``skip`` any number of times.

    Raises:
        DataFileError: On unknown, missing or repeated names (file ``--columns``).
    """
    names = tuple(s.strip() for s in (spec.split(",") if isinstance(spec, str) else spec))
    known = set(COLUMN_NAMES) | {SKIP}
    unknown = [n for n in names if n not in known]
    if unknown:
        raise DataFileError("--columns", f"unknown column name(s) {unknown}; use "
                             f"{', '.join(COLUMN_NAMES)} or {SKIP}")
    repeated = sorted({n for n in names if n != SKIP and names.count(n) > 1})
    if repeated:
        raise DataFileError("--columns", f"column(s) {repeated} given more than once")
    missing = [n for n in COLUMN_NAMES if n not in names]
    if missing:
        raise DataFileError("--columns", f"missing column(s) {missing}")
    return names


def _number(cell: object) -> float | str:
    """The cell as a float, or the reason why it is not one."""
    if cell is None or (isinstance(cell, str) and not cell.strip()):
        return "empty cell"
    if isinstance(cell, bool):
        return f"not a number ({cell!r})"
    if isinstance(cell, (int, float)):
        value = float(cell)
    else:
        text = str(cell).strip()
        try:
            value = float(text)
        except ValueError:
            return f"not a number ({text[:30]!r})"
    if math.isnan(value):
        return "NaN"
    if math.isinf(value):
        return "infinite value"
    return value


def _is_header(cells: Sequence[object], columns: Sequence[str]) -> bool:
    """A first row whose every mapped cell is non-numeric text is a header."""
    mapped = [c for c, name in zip(cells, columns, strict=False) if name != SKIP]
    return bool(mapped) and all(isinstance(c, str) and c.strip() and
                                isinstance(_number(c), str) for c in mapped)


def _read_csv(path: Path) -> list[list[object]]:
    text = path.read_text(encoding="utf-8-sig", errors="replace")
    try:
        dialect = csv.Sniffer().sniff(text[:4096], delimiters=",;\t")
    except csv.Error:
        dialect = csv.excel
    return [list(r) for r in csv.reader(text.splitlines(), dialect)]


def _read_xlsx(path: Path, sheet: str | int) -> list[list[object]]:
    import openpyxl  # deferred: only XLSX loads need it

    try:
        workbook = openpyxl.load_workbook(path, read_only=True, data_only=True)
    except Exception as exc:  # openpyxl raises several unrelated types on bad files
        raise DataFileError(str(path), f"not a readable XLSX file ({exc})") from None
    try:
        if isinstance(sheet, int):
            if not 0 <= sheet < len(workbook.worksheets):
                raise DataFileError(str(path), f"no sheet number {sheet}")
            ws = workbook.worksheets[sheet]
        else:
            if sheet not in workbook.sheetnames:
                raise DataFileError(str(path), f"no sheet '{sheet}'; sheets: "
                                     f"{', '.join(workbook.sheetnames)}")
            ws = workbook[sheet]
        return [list(r) for r in ws.iter_rows(values_only=True)]
    finally:
        workbook.close()


def _validate_rows(raw: Iterable[tuple[int, Sequence[object]]],
                   columns: Sequence[str]) -> tuple[np.ndarray, np.ndarray, list[InvalidRow]]:
    """Parse data rows; returns the values ``(M, 5)`` in :data:`COLUMN_NAMES` order."""
    positions = [columns.index(n) for n in COLUMN_NAMES]
    width = len(columns)
    values: list[list[float]] = []
    rows: list[int] = []
    problems: list[InvalidRow] = []
    for row_number, cells in raw:
        cells = list(cells)
        # Trailing empty cells (spreadsheet padding) do not count as extra columns.
        while len(cells) > width and (cells[-1] is None or str(cells[-1]).strip() == ""):
            cells.pop()
        if len(cells) != width:
            problems.append(InvalidRow(row_number, "*",
                                       f"expected {width} columns, found {len(cells)}"))
            continue
        parsed: list[float] = []
        bad = None
        for name, pos in zip(COLUMN_NAMES, positions, strict=True):
            value = _number(cells[pos])
            if isinstance(value, str):
                bad = InvalidRow(row_number, name, value)
            elif name.startswith("p") and not (
                    PRESSURE_LIMITS_BAR[0] <= value <= PRESSURE_LIMITS_BAR[1]):
                bad = InvalidRow(row_number, name, f"pressure {value:g} bar outside "
                                 f"{PRESSURE_LIMITS_BAR[0]:g}-{PRESSURE_LIMITS_BAR[1]:g} bar")
            elif name.startswith("alpha") and abs(value) > TILT_LIMIT_DEG:
                bad = InvalidRow(row_number, name, f"tilt {value:g} deg beyond "
                                 f"+-{TILT_LIMIT_DEG:g} deg")
            if bad is not None:
                break
            parsed.append(value)
        if bad is not None:
            problems.append(bad)
            continue
        values.append(parsed)
        rows.append(row_number)
    return np.array(values, dtype=float).reshape(-1, 5), np.array(rows, dtype=int), problems


def load_point_cloud(path: str | Path, columns: str | Sequence[str] = DEFAULT_COLUMNS,
                     header: bool | None = None, drop_invalid: bool = False,
                     sheet: str | int = 0) -> PointCloud:
    """Load a point cloud from a CSV or XLSX file.

    Args:
        path: The file (``.csv``/``.txt`` or ``.xlsx``/``.xlsm``).
        columns: The file's columns in order, from :data:`COLUMN_NAMES` and ``skip``
            (comma-separated string or sequence). Default: the paper's order.
        header: ``True``/``False`` forces the first row to be / not be a header; ``None``
            detects it (every mapped cell of the first row is text). A header whose cells
            are known column names must agree with ``columns``.
        drop_invalid: Drop invalid rows (listed in :attr:`PointCloud.dropped`) instead of
            failing.
        sheet: XLSX sheet name or 0-based number.

    Returns:
        The validated cloud.

    Raises:
        DataFileError: On a missing or unreadable file, a bad mapping, a header that
            contradicts the mapping, or invalid rows (the first is named by row and
            column, up to ten are listed, with the total count).
    """
    p = Path(path)
    file = str(p)
    names = parse_columns(columns)
    try:
        content = p.read_bytes()
    except OSError as exc:
        raise DataFileError(file, f"cannot read: {exc.strerror}") from None
    suffix = p.suffix.lower()
    if suffix in (".xlsx", ".xlsm"):
        table = _read_xlsx(p, sheet)
    elif suffix in (".csv", ".txt", ".tsv", ""):
        table = _read_csv(p)
    else:
        raise DataFileError(file, f"unsupported file type '{suffix}' (use .csv or .xlsx)")
    numbered = [(i + 1, r) for i, r in enumerate(table)
                if any(c is not None and str(c).strip() != "" for c in r)]
    if not numbered:
        raise DataFileError(file, "the file has no rows")
    first_row, first_cells = numbered[0]
    has_header = _is_header(first_cells, names) if header is None else header
    labels = [str(c).strip() if c is not None else "" for c in first_cells]
    if (has_header and tuple(names) == DEFAULT_COLUMNS and len(labels) > len(names)
            and all(n in labels for n in COLUMN_NAMES)):
        # A wider file whose header names the paper's columns (a rig sweep's cloud, with
        # spreads and readbacks beside them): read those, skip the rest.
        names = tuple(label if label in COLUMN_NAMES else SKIP for label in labels)
    if has_header:
        for pos, cell in enumerate(first_cells[:len(names)]):
            label = str(cell).strip() if cell is not None else ""
            if label in COLUMN_NAMES and label != names[pos]:
                raise DataFileError(file, f"header names this column '{label}' but --columns "
                                     f"maps it to '{names[pos]}'", row=first_row,
                                     column=f"{pos + 1}")
        numbered = numbered[1:]
    values, rows, problems = _validate_rows(numbered, names)
    if problems and not drop_invalid:
        listed = "; ".join(str(q) for q in problems[:_MAX_LISTED])
        more = f" (and {len(problems) - _MAX_LISTED} more)" if len(problems) > _MAX_LISTED else ""
        first = problems[0]
        what = first.reason if len(problems) == 1 else \
            f"{len(problems)} invalid rows: {listed}{more}"
        raise DataFileError(
            file, f"{what}; fix the file or pass --drop-invalid to drop invalid rows (each "
            "dropped row is reported)", row=first.row, column=first.column)
    if values.shape[0] == 0:
        raise DataFileError(file, "no valid data rows")
    return PointCloud(values[:, :2], values[:, 2:], file, hashlib.sha256(content).hexdigest(),
                      rows, tuple(problems))


REFERENCE_COLUMNS = ("alpha_x_deg", "alpha_y_deg", "stiffness_bar")


@dataclass(frozen=True)
class ReferenceTable:
    """Reference tilts and stiffnesses for batch feed-forward evaluation.

    Attributes:
        alpha_x_deg: ``(Q,)`` reference ``alpha_x`` [deg].
        alpha_y_deg: ``(Q,)`` reference ``alpha_y`` [deg].
        stiffness_bar: ``(Q,)`` aggregate pressure ``P_agr`` [bar].
        rows: ``(Q,)`` 1-based file row of each reference.
        source: The file.
    """

    alpha_x_deg: np.ndarray
    alpha_y_deg: np.ndarray
    stiffness_bar: np.ndarray
    rows: np.ndarray
    source: str


def load_reference_table(path: str | Path) -> ReferenceTable:
    """Read a CSV of ``alpha_x_deg, alpha_y_deg, stiffness_bar``.

    A header row, if present, names the columns (any order, extra columns ignored);
    without one the first three columns are taken in that order.

    Raises:
        DataFileError: On a missing file, a header without the needed columns, or rows that
            are not three finite numbers (up to ten are listed with row and column).
    """
    p = Path(path)
    file = str(p)
    if not p.is_file():
        raise DataFileError(file, "no such file")
    table = [(i + 1, r) for i, r in enumerate(_read_csv(p))
             if any(str(c).strip() for c in r)]
    if not table:
        raise DataFileError(file, "the file has no rows")
    positions = [0, 1, 2]
    first_row, first = table[0]
    if any(isinstance(_number(c), str) for c in first[:3]):
        labels = [str(c).strip() for c in first]
        missing = [n for n in REFERENCE_COLUMNS if n not in labels]
        if missing:
            raise DataFileError(file, f"header lacks column(s) {missing}; need "
                                f"{', '.join(REFERENCE_COLUMNS)}", row=first_row)
        positions = [labels.index(n) for n in REFERENCE_COLUMNS]
        table = table[1:]
    values = np.empty((len(table), 3))
    rows = np.empty(len(table), dtype=int)
    problems: list[InvalidRow] = []
    for n, (row_number, cells) in enumerate(table):
        rows[n] = row_number
        for k, (name, pos) in enumerate(zip(REFERENCE_COLUMNS, positions, strict=True)):
            value = _number(cells[pos]) if pos < len(cells) else "missing cell"
            if isinstance(value, str):
                problems.append(InvalidRow(row_number, name, value))
                break
            values[n, k] = value
    if problems:
        listed = "; ".join(str(q) for q in problems[:_MAX_LISTED])
        more = f" (and {len(problems) - _MAX_LISTED} more)" if len(problems) > _MAX_LISTED else ""
        what = problems[0].reason if len(problems) == 1 else \
            f"{len(problems)} invalid rows: {listed}{more}"
        raise DataFileError(file, what, row=problems[0].row, column=problems[0].column)
    if values.shape[0] == 0:
        raise DataFileError(file, "no data rows")
    return ReferenceTable(values[:, 0], values[:, 1], values[:, 2], rows, file)
