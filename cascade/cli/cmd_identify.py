"""``cascade identify``: fit a module profile's static parameters to a measured point cloud."""

from __future__ import annotations

import argparse
import sys
from pathlib import Path
from typing import TYPE_CHECKING

from pneutrunk.cascade.cli import Subcommands
from pneutrunk.cascade.cli.output import format_table, print_json

if TYPE_CHECKING:
    from pneutrunk.modules.twin.identify import StaticIdentification


def register(subparsers: Subcommands) -> None:
    """Add ``identify``."""
    parser = subparsers.add_parser(
        "identify", help="identify a module profile from a measured point cloud",
        description="Fit the twin's static parameters (free-length curve, effective area, "
                    "bending stiffness, bellows order, pattern rotation and the angles of "
                    "bellows 2 and 3, sensor zero errors and the y sensor's scale) to one "
                    "module's cloud through the twin's own equilibrium solver "
                    "(scipy.optimize.least_squares), and write a profile YAML that "
                    "--profile-file and 'profile:' accept. Uses the run selection of cascade "
                    "calibrate. Reports the RMS tilt error beside the black-box floor (a "
                    "5th-order polynomial on the same points).")
    parser.add_argument("cloud", help="point cloud (.csv or .xlsx)")
    parser.add_argument("-o", "--output", required=True, type=Path, help="profile YAML to write")
    parser.add_argument("--columns", default="alpha_x_deg,alpha_y_deg,p1_bar,p2_bar,p3_bar",
                        help="the file's columns in order; the lab's files: "
                             "p1_bar,p2_bar,p3_bar,alpha_x_deg,alpha_y_deg,skip")
    parser.add_argument("--drop-invalid", action="store_true",
                        help="drop invalid rows (each is reported) instead of failing")
    parser.add_argument("--runs", choices=("consistent", "all"), default="consistent",
                        help="consistent (as cascade calibrate): where the file holds several "
                             "sweeps whose tilts disagree on the set points they share, fit "
                             "the later one only, each dropped run reported; all: every row")
    parser.add_argument("--run-agreement-deg", type=float, default=None,
                        help="largest RMS tilt difference per axis of two runs that agree "
                             "[deg] (default: the lab's sensor step, as cascade calibrate)")
    parser.add_argument("--base", default="pneutrunk", help="built-in profile to start from")
    parser.add_argument("--name", default=None, help="name of the identified profile "
                                                     "(default: the output file's stem)")
    parser.add_argument("--fit-points", type=int, default=400,
                        help="largest subsample the optimiser uses [points]")
    parser.add_argument("--max-evaluations", type=int, default=60,
                        help="budget of the optimiser [function evaluations]")
    parser.add_argument("--hold", default="",
                        help="comma-separated fit parameters kept at the base profile's "
                             "values, e.g. effective_area_m2,tube_volume_m3 (they set the "
                             "stiffness scale, which a static cloud hardly sees)")
    parser.add_argument("--json", action="store_true", help="print one JSON object")
    parser.set_defaults(func=run_identify)


def run_identify(args: argparse.Namespace) -> int:
    """Run ``cascade identify``; writes nothing unless the fit succeeded."""
    import yaml

    from pneutrunk.modules.calibration.pointcloud import load_point_cloud
    from pneutrunk.modules.errors import InvalidInputError
    from pneutrunk.modules.profile.parameters import get_profile
    from pneutrunk.modules.twin.identify import (
        IdentifySettings,
        identify_static,
    )

    if args.fit_points < 20 or args.max_evaluations < 5:
        raise InvalidInputError("--fit-points/--max-evaluations", "need >= 20 points and >= 5 "
                                "evaluations")
    from pneutrunk.modules.calibration.runs import DEFAULT_AGREEMENT_DEG, select_consistent_runs

    cloud = load_point_cloud(args.cloud, args.columns, drop_invalid=args.drop_invalid)
    agreement = DEFAULT_AGREEMENT_DEG if args.run_agreement_deg is None else args.run_agreement_deg
    # The same run selection as the calibration: a cloud whose sweeps contradict each other
    # has no single static map, and the floor and the twin are judged on the rows kept.
    runs = select_consistent_runs(cloud, agreement)
    if args.runs == "consistent":
        cloud = runs.cloud
        for line in runs.messages():
            print(f"cascade identify: {args.cloud} {line} (--runs all keeps every row)",
                  file=sys.stderr)
    kept_rows = ("all rows" if args.runs == "all" or not runs.dropped else "rows "
                 + ", ".join(f"{r.first_row}-{r.last_row}" for r in runs.runs
                             if r.number in runs.kept))
    base = get_profile(args.base)
    name = args.name or args.output.stem
    settings = IdentifySettings(max_fit_points=args.fit_points,
                                max_evaluations=args.max_evaluations,
                                held=tuple(n for n in args.hold.split(",") if n))
    result = identify_static(cloud.pressures_bar, cloud.tilts_deg, Path(cloud.source).name,
                             base, name, settings)
    header = (f"# Identified by 'cascade identify' from {Path(cloud.source).name} "
              f"(sha256 {cloud.sha256[:16]}..., {kept_rows}): static map RMS "
              f"{result.rms_deg:.3f} deg on {result.points} points (|alpha| <= 10 deg, P_agr "
              f"3.6-12 bar), 5th-order "
              f"polynomial floor {result.floor_rms_deg:.3f} deg\n")
    args.output.parent.mkdir(parents=True, exist_ok=True)
    args.output.write_text(header + yaml.safe_dump(_written_overrides(result, args.base),
                                                   sort_keys=False))
    summary = {"output": str(args.output), "profile": name, "rows": kept_rows,
               "points": result.points,
               "fit_points": result.fit_points, "rms_deg": result.rms_deg,
               "floor_rms_deg": result.floor_rms_deg, "ratio_to_floor": result.ratio_to_floor,
               "base_rms_deg": result.base_rms_deg, "evaluations": result.evaluations,
               "parameters": result.parameters}
    if args.json:
        print_json(summary)
    else:
        rows = [(k, f"{v:.4g}") for k, v in result.parameters.items()]
        rows += [("RMS [deg]", f"{result.rms_deg:.3f}"),
                 ("polynomial floor [deg]", f"{result.floor_rms_deg:.3f}"),
                 ("ratio to floor", f"{result.ratio_to_floor:.2f}")]
        print(format_table(("parameter", "value"), rows))
        print(f"\nwrote {args.output}")
    return 0


def _written_overrides(result: StaticIdentification, base_name: str) -> dict:
    """The profile YAML's mapping, its ``base`` a built-in profile.

    A warm start from a shipped identified profile (``--base pneutrunk_m3``) must not name
    itself as the base (the file would load itself): the file's own base is written instead,
    with the shipped file's fields the fit does not set.
    """
    import yaml

    from pneutrunk.modules.profile.parameters import IDENTIFIED_DIR
    from pneutrunk.modules.twin.identify import profile_overrides

    shipped = IDENTIFIED_DIR / f"{base_name}.yaml"
    if not shipped.is_file():
        return profile_overrides(result, base_name)
    inherited = yaml.safe_load(shipped.read_text()) or {}
    root = str(inherited.pop("base", "pneutrunk"))
    inherited.pop("name", None)
    out = profile_overrides(result, root)
    for key, value in inherited.items():
        if isinstance(value, dict):
            out[key] = {**value, **out.get(key, {})}
        else:
            out.setdefault(key, value)
    return {"base": out.pop("base"), "name": out.pop("name"), **out}
