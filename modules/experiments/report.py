"""Writing experiment results: Markdown + CSV tables, PNG figures, ``summary.json``."""

from __future__ import annotations

import csv
import fcntl
import json
import math
from collections.abc import Sequence
from pathlib import Path
from typing import Any


def _cell(value: object) -> str:
    if isinstance(value, float):
        if not math.isfinite(value):
            return "-" if math.isnan(value) else ("inf" if value > 0 else "-inf")
        return f"{value:.3f}"
    if value is None:
        return "-"
    return str(value)


def write_table(out_dir: Path, name: str, title: str, headers: Sequence[str],
                rows: Sequence[Sequence[object]], notes: Sequence[str] = ()) -> tuple[Path, Path]:
    """Write ``name.md`` (title, table, notes) and ``name.csv`` into ``out_dir``.

    Returns:
        The Markdown and CSV paths.
    """
    out_dir.mkdir(parents=True, exist_ok=True)
    md = out_dir / f"{name}.md"
    lines = [f"# {title}", "", "| " + " | ".join(headers) + " |",
             "|" + "|".join(" --- " for _ in headers) + "|"]
    lines += ["| " + " | ".join(_cell(v) for v in row) + " |" for row in rows]
    if notes:
        lines += [""] + [f"- {n}" for n in notes]
    md.write_text("\n".join(lines) + "\n")
    path_csv = out_dir / f"{name}.csv"
    with path_csv.open("w", newline="") as fh:
        writer = csv.writer(fh)
        writer.writerow(headers)
        for row in rows:
            writer.writerow(["" if v is None else (f"{v:.6g}" if isinstance(v, float) else v)
                             for v in row])
    return md, path_csv


def not_reproduced(checks: dict[str, bool], claims: dict[str, str]) -> list[str]:
    """One plain line per check not met, naming the paper's claim it stands for."""
    return [f"NOT REPRODUCED: {claims.get(name, name)} (check {name} failed)."
            for name, ok in checks.items() if not ok]


def jsonable(obj: Any) -> Any:
    """``obj`` with non-finite floats as ``None`` and numpy scalars as Python numbers."""
    if isinstance(obj, float):
        return obj if math.isfinite(obj) else None
    if isinstance(obj, dict):
        return {str(k): jsonable(v) for k, v in obj.items()}
    if isinstance(obj, (list, tuple)):
        return [jsonable(v) for v in obj]
    if hasattr(obj, "item"):  # numpy scalars
        return jsonable(obj.item())
    return obj


def update_summary(out_dir: Path, key: str, section: dict[str, Any]) -> Path:
    """Set ``summary[key] = section`` in ``out_dir/summary.json`` (others kept).

    Non-finite numbers are written as ``null`` (JSON has no infinity).
    """
    out_dir.mkdir(parents=True, exist_ok=True)
    path = out_dir / "summary.json"
    # Experiments of one plant may run in parallel processes (--jobs): one writer at a time.
    with (out_dir / "summary.json.lock").open("w") as lock:
        fcntl.flock(lock, fcntl.LOCK_EX)
        summary: dict[str, Any] = {}
        if path.exists():
            try:
                summary = json.loads(path.read_text())
            except json.JSONDecodeError:
                summary = {}  # a broken summary from an interrupted run is rebuilt
        summary[key] = jsonable(section)
        path.write_text(json.dumps(summary, indent=2, allow_nan=False) + "\n")
    return path


def pyplot():
    """Return matplotlib's pyplot on the headless Agg backend (imported on first use)."""
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    return plt


def save_figure(fig: Any, path: Path) -> Path:
    """Save a figure as PNG and close it."""
    path.parent.mkdir(parents=True, exist_ok=True)
    fig.tight_layout()
    fig.savefig(path, dpi=110)
    pyplot().close(fig)
    return path
