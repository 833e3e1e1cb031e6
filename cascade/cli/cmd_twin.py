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
