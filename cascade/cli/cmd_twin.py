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
        "report", help="measure tilt extremes, step response, slow return, hysteresis and "
                       "Table 5",
        description="Measure the module twin against the paper: tilt extremes at 0-5 bar "
                    "(Table 1), the 0 -> 5 bar step (rise time, overshoot), the slow passive "
                    "return and the hysteresis of the free length, each beside its target; "
                    "and Table 5: the step sequence (-8, 10) <-> (8, -10) deg with the "
                    "paper's PID and FFvI, rise, settling, first maximum and overshoot of "
                    "each transition beside the paper's.")
    source = report.add_mutually_exclusive_group()
    source.add_argument("--profile", default="pneutrunk", help="built-in module profile name")
    source.add_argument("--profile-file", metavar="YAML",
                        help="profile YAML file (a base profile plus overrides)")
    report.add_argument("--grid-step-bar", type=float, default=0.25,
                        help="pressure grid step of the tilt-extremes search [bar]")
    report.add_argument("--no-table5", action="store_true",
                        help="skip Table 5 (the step sequence with PID and FFvI, about 70 s "
                             "of simulated time)")
    report.add_argument("--json", action="store_true", help="print one JSON object")
    report.set_defaults(func=run_report)
    fit = actions.add_parser(
        "fit-dynamics", help="fit the twin's dynamics to the paper's Table 5 PID column",
        description="Fit the regulator lag and dead time, the bent bellows' creep and the "
                    "joint friction so that the paper's PID (Table 4 gains) reproduces Table "
                    "5's PID column on the twin (bounded Nelder-Mead over the step "
                    "experiment's closed loop, plus Fig. 5's 0.4 s bellows rise), then "
                    "predict the FFvI column without further tuning. Writes a profile YAML "
                    "(the base profile plus the fitted fields).")
    source = fit.add_mutually_exclusive_group()
    source.add_argument("--profile", default="pneutrunk", help="built-in module profile name")
    source.add_argument("--profile-file", metavar="YAML", help="profile YAML file to start from")
    fit.add_argument("-o", "--output", required=True, help="profile YAML to write")
    fit.add_argument("--name", default=None,
                     help="name of the fitted profile (default: the output file's stem)")
    fit.add_argument("--max-evaluations", type=int, default=80,
                     help="budget of the search [closed-loop step simulations, 26 s of "
                          "simulated time each]")
    fit.add_argument("--start-file", metavar="YAML", default=None,
                     help="profile YAML whose dynamic fields the search starts from "
                          "(default: the built-in start point)")
    fit.add_argument("--json", action="store_true", help="print one JSON object")
    fit.set_defaults(func=run_fit_dynamics)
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
    table5 = None if args.no_table5 else _table5(profile)
    if args.json:
        data = report.to_dict()
        if table5 is not None:
            data["table5"] = {name: [r.to_dict() for r in rows] for name, rows in table5.items()}
        print_json(data)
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
    if table5 is not None:
        _print_table5(table5)
    return 0


def _table5(profile):
    """Table 5 of ``profile``'s twin.

    PID and FFvI declare the profile itself (its shipped feed-forward model, else the
    default one).
    """
    from pneutrunk.modules.calibration.feedforward import default_model_path, load_default_model
    from pneutrunk.modules.experiments.common import Setup
    from pneutrunk.modules.experiments.table5 import measure_table5

    model_name = profile.name if default_model_path(profile.name).exists() else "pneutrunk"
    return measure_table5(Setup(profile=profile, ff_model=load_default_model(model_name)))


def _print_table5(table5) -> None:
    def fmt(value):
        return "-" if value is None else f"{value:.2f}"

    for name, rows in table5.items():
        print(f"\nTable 5, {name.upper()} (twin / paper)")
        print(format_table(
            ("transition", "rise [s]", "paper", "settling 5% [s]", "paper", "first max [s]",
             "paper", "overshoot [%]", "paper"),
            [(r.transition, fmt(r.rise_s), fmt(r.rise_paper_s), fmt(r.settling_s),
              (">" if r.settling_paper_is_lower_bound else "") + fmt(r.settling_paper_s),
              fmt(r.first_max_s), fmt(r.first_max_paper_s), fmt(r.overshoot_pct),
              fmt(r.overshoot_paper_pct)) for r in rows]))
        within = sum(r.settling_within(0.3) for r in rows)
        print(f"settling within +-30 % of the paper's: {within} of {len(rows)}")


def run_fit_dynamics(args: argparse.Namespace) -> int:
    """Run ``cascade twin fit-dynamics``; writes the profile only after a finished fit."""
    from pathlib import Path

    import yaml

    from pneutrunk.modules.errors import InvalidInputError
    from pneutrunk.modules.experiments.common import Setup
    from pneutrunk.modules.experiments.table5 import (
        dynamic_values,
        fit_dynamics,
        measure_table5,
        with_dynamics,
    )
    from pneutrunk.modules.profile.parameters import get_profile
    from pneutrunk.modules.profile.yaml_io import load_profile

    if args.max_evaluations < 7:
        raise InvalidInputError("--max-evaluations", "needs at least 7 simulations")
    profile = load_profile(args.profile_file) if args.profile_file else get_profile(args.profile)
    output = Path(args.output)
    name = args.name or output.stem
    setup = Setup()  # the controller side: the nominal module and its shipped model
    bar = progress_bar(args.max_evaluations, "fitting Table 5", enabled=not args.json)

    def progress(evaluations: int, best: float) -> None:
        bar.n = evaluations
        bar.set_postfix(cost=f"{best:.3f}")
        bar.refresh()

    start = None
    if args.start_file:
        start = dynamic_values(load_profile(args.start_file))
    fit = fit_dynamics(profile, setup, args.max_evaluations, start=start, progress=progress)
    bar.close()
    fitted = with_dynamics(profile, fit.values, name=name)
    ffvi = measure_table5(Setup(plant=fitted), ("ffvi",))["ffvi"]
    within = sum(r.settling_within(0.3) for r in fit.pid)
    overrides: dict = {"base": args.profile if not args.profile_file else profile.name,
                       "name": name}
    for path, value in fit.values.items():
        group, _, field = path.rpartition(".")
        target = overrides.setdefault(group, {}) if group else overrides
        target[field] = float(value)
    header = (f"# Fitted by 'cascade twin fit-dynamics' to the paper's Table 5 PID column "
              f"(Table 4 gains): cost {fit.cost:.3f} (start {fit.start_cost:.3f}) after "
              f"{fit.evaluations} simulations; PID settling within +-30 % in {within} of 4\n")
    output.parent.mkdir(parents=True, exist_ok=True)
    output.write_text(header + yaml.safe_dump(overrides, sort_keys=False))
    if args.json:
        print_json({"output": str(output), "profile": name, "values": fit.values,
                    "start_values": fit.start_values, "cost": fit.cost,
                    "start_cost": fit.start_cost, "evaluations": fit.evaluations,
                    "pid_settling_within_30pct": within,
                    "table5": {"pid": [r.to_dict() for r in fit.pid],
                               "ffvi": [r.to_dict() for r in ffvi]}})
        return 0
    print(format_table(("parameter", "start", "fitted"),
                       [(k, f"{fit.start_values[k]:.4g}", f"{v:.4g}")
                        for k, v in fit.values.items()]))
    print(f"cost {fit.cost:.3f} (start {fit.start_cost:.3f}), {fit.evaluations} simulations")
    _print_table5({"pid": fit.pid, "ffvi": ffvi})
    print(f"\nwrote {output}")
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
