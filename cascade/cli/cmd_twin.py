"""``cascade twin report``: measure the module twin against the paper's facts."""

from __future__ import annotations

import argparse

from pneutrunk.cascade.cli import Subcommands
from pneutrunk.cascade.cli.output import format_table, print_json, progress_bar


def register(subparsers: Subcommands) -> None:
    """Add ``twin`` and its ``report`` action."""
    parser = subparsers.add_parser(
        "twin", help="inspect the simulated module twin",
        description="Inspect the simulated module twin (the plant every simulated run drives). "
                    "ACTION 'report' measures it against the paper's facts.")
    actions = parser.add_subparsers(dest="action", metavar="ACTION")
    actions.required = True
    report = actions.add_parser(
        "report", help="measure tilt extremes, step response, slow return and hysteresis",
        description="Measure the module twin against the paper: tilt extremes at 0-5 bar "
                    "(Table 1), the 0 -> 5 bar step (rise time, overshoot), the slow passive "
                    "return and the hysteresis of the free length, each beside its target.")
    source = report.add_mutually_exclusive_group()
    source.add_argument("--profile", default="pneutrunk", help="built-in module profile name")
    source.add_argument("--profile-file", metavar="YAML",
                        help="profile YAML file (a base profile plus overrides)")
    report.add_argument("--grid-step-bar", type=float, default=0.25,
                        help="pressure grid step of the tilt-extremes search [bar]")
    report.add_argument("--json", action="store_true", help="print one JSON object")
    report.set_defaults(func=run_report)
    statics = actions.add_parser(
        "statics", help="the twin's static map: tilts at rest for rows of pressures",
        description="Evaluate the twin's static map (its equilibrium solver plus the "
                    "sensors' zero errors) for every row of a CSV with columns "
                    "p1_bar,p2_bar,p3_bar (file order; the profile's bellows_order maps them "
                    "onto the geometry), and write the rows with alpha_x_deg,alpha_y_deg "
                    "added.")
    source = statics.add_mutually_exclusive_group()
    source.add_argument("--profile", default="pneutrunk", help="built-in module profile name")
    source.add_argument("--profile-file", metavar="YAML",
                        help="profile YAML file (e.g. written by 'cascade identify')")
    statics.add_argument("--input", required=True, help="CSV with p1_bar,p2_bar,p3_bar")
    statics.add_argument("--output", required=True, help="CSV to write")
    statics.set_defaults(func=run_statics)


def run_report(args: argparse.Namespace) -> int:
    """Run ``cascade twin report``."""
    from pneutrunk.modules.errors import InvalidInputError
    from pneutrunk.modules.profile.parameters import get_profile
    from pneutrunk.modules.profile.yaml_io import load_profile
    from pneutrunk.modules.twin.report import PAPER_TILT_EXTREMES_DEG, measure_twin

    if not 0.01 <= args.grid_step_bar <= 5.0:
        raise InvalidInputError("--grid-step-bar", "must be within 0.01..5 bar")
    profile = load_profile(args.profile_file) if args.profile_file else get_profile(args.profile)
    bar = progress_bar(1, "tilt extremes", enabled=not args.json)

    def progress(done: int, total: int) -> None:
        bar.total = total
        bar.n = done
        bar.refresh()

    report = measure_twin(profile, args.grid_step_bar, progress=progress)
    bar.close()
    if args.json:
        print_json(report.to_dict())
        return 0
    ext = report.tilt_extremes_deg
    rows = [
        ("tilt x min [deg]", ext.x_min, PAPER_TILT_EXTREMES_DEG["x_min"]),
        ("tilt x max [deg]", ext.x_max, PAPER_TILT_EXTREMES_DEG["x_max"]),
        ("tilt y min [deg]", ext.y_min, PAPER_TILT_EXTREMES_DEG["y_min"]),
        ("tilt y max [deg]", ext.y_max, PAPER_TILT_EXTREMES_DEG["y_max"]),
        ("step rise 0->5 bar, 95 % [s]", report.step_rise_s, "about 0.4"),
        ("step overshoot [%]", report.step_overshoot_pct, "none"),
        ("5->0 bar residual after 8 s [mm]", report.return_residual_8s_mm, "not settled"),
        ("hysteresis width at 0 bar [mm]", report.hysteresis_width_mm, "about 4 (+-2)"),
    ]
    print(f"Twin of module profile '{report.profile}'")
    print(format_table(("figure", "twin", "paper"), rows))
    return 0


def _read_pressures(path: str) -> tuple[list[str], list[list[str]], list[int]]:
    """Header, rows and the column index of p1_bar, p2_bar, p3_bar of a pressure CSV."""
    import csv

    from pneutrunk.modules.errors import DataFileError

    try:
        with open(path, newline="") as handle:
            table = [row for row in csv.reader(handle) if row]
    except OSError as exc:
        raise DataFileError(path, f"cannot read: {exc.strerror}") from None
    if not table:
        raise DataFileError(path, "the file has no rows")
    header = [c.strip() for c in table[0]]
    missing = [c for c in ("p1_bar", "p2_bar", "p3_bar") if c not in header]
    if missing:
        raise DataFileError(path, f"missing column(s) {missing} in the header {header}", row=1)
    return header, table[1:], [header.index(c) for c in ("p1_bar", "p2_bar", "p3_bar")]


def run_statics(args: argparse.Namespace) -> int:
    """Run ``cascade twin statics``; the output is written only when every row is valid."""
    import csv

    import numpy as np

    from pneutrunk.modules.errors import DataFileError
    from pneutrunk.modules.profile.parameters import get_profile
    from pneutrunk.modules.profile.yaml_io import load_profile
    from pneutrunk.modules.twin.identify import static_map_deg

    profile = load_profile(args.profile_file) if args.profile_file else get_profile(args.profile)
    header, rows, columns = _read_pressures(args.input)
    pressures = np.empty((len(rows), 3))
    limit = profile.regulator.absolute_max_bar
    for r, row in enumerate(rows):
        for j, c in enumerate(columns):
            try:
                value = float(row[c])
            except (IndexError, ValueError):
                raise DataFileError(args.input, f"not a number: {row[c] if c < len(row) else ''!r}",
                                    row=r + 2, column=header[c]) from None
            if not (np.isfinite(value) and 0.0 <= value <= limit):
                raise DataFileError(args.input, f"pressure {value} outside 0-{limit:g} bar",
                                    row=r + 2, column=header[c])
            pressures[r, j] = value
    order = list(profile.bellows_order)
    tilts = static_map_deg(profile, pressures[:, order]) if rows else np.zeros((0, 2))
    with open(args.output, "w", newline="") as handle:
        writer = csv.writer(handle)
        writer.writerow([*header, "alpha_x_deg", "alpha_y_deg"])
        for row, t in zip(rows, tilts, strict=True):
            writer.writerow([*row, f"{t[0]:.6f}", f"{t[1]:.6f}"])
    print(f"wrote {len(rows)} rows to {args.output}")
    return 0
