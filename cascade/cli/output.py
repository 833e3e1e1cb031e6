"""Shared output helpers of the CLI: tables, JSON, progress bars."""

from __future__ import annotations

import json
import sys
from collections.abc import Iterable, Sequence

from tqdm import tqdm


def print_json(obj: object) -> None:
    """Print one JSON object on stdout."""
    json.dump(obj, sys.stdout, indent=2, allow_nan=False)
    sys.stdout.write("\n")


def format_table(headers: Sequence[str], rows: Iterable[Sequence[object]]) -> str:
    """A plain-text table with right-aligned numeric columns."""
    def cell(v: object) -> str:
        if isinstance(v, float):
            return f"{v:.3f}"
        return str(v)

    raw = [list(row) for row in rows]
    body = [[cell(v) for v in row] for row in raw]
    widths = [max([len(h)] + [len(r[i]) for r in body]) for i, h in enumerate(headers)]
    lines = ["  ".join(h.ljust(w) for h, w in zip(headers, widths, strict=True)).rstrip(),
             "  ".join("-" * w for w in widths)]
    for values, cells in zip(raw, body, strict=True):
        lines.append("  ".join(
            c.rjust(w) if isinstance(v, int | float) else c.ljust(w)
            for v, c, w in zip(values, cells, widths, strict=True)).rstrip())
    return "\n".join(lines)


def progress_bar(total: int, description: str, enabled: bool = True) -> tqdm:
    """A progress bar on stderr (hidden when not enabled, e.g. with ``--json``)."""
    return tqdm(total=total, desc=description, disable=not enabled, file=sys.stderr,
                leave=False, dynamic_ncols=True)
