"""``cascade sweep``: the paper's calibration sweep on the module twin -> point-cloud CSV."""

from __future__ import annotations

import argparse

from pneutrunk.cascade.cli import Subcommands
from pneutrunk.cascade.cli.output import print_json, progress_bar


def register(subparsers: Subcommands) -> None:
    """Add ``sweep``."""
    parser = subparsers.add_parser(
        "sweep", help="sweep the twin over the pressure grid and write a point cloud")
    parser.add_argument("--profile", default="pneutrunk", help="module profile name")
    parser.add_argument("--step-bar", type=float, default=0.2,
                        help="pressure step per bellows over 0..5 bar [bar] (default 0.2)")
    parser.add_argument("--seed", type=int, default=0, help="seed of the sensor noise")
    parser.add_argument("-o", "--output", required=True,
                        help="point-cloud CSV (columns alpha_x_deg,alpha_y_deg,p1_bar,p2_bar,"
                             "p3_bar)")
    parser.add_argument("--json", action="store_true", help="print a JSON summary")
    parser.set_defaults(func=run_sweep)


def run_sweep(args: argparse.Namespace) -> int:
    """Run ``cascade sweep``."""
    from pneutrunk.modules.calibration.sweep import pressure_grid, sweep_twin
    from pneutrunk.modules.profile.parameters import get_profile

    profile = get_profile(args.profile)
    total = pressure_grid(args.step_bar, profile.pressure_max_bar).shape[0]
    bar = progress_bar(total, "sweep", enabled=not args.json)

    def progress(done: int, total: int) -> None:
        bar.n = done
        bar.refresh()

    result = sweep_twin(profile, args.step_bar, args.seed, progress)
    bar.close()
    result.cloud.save_csv(args.output)
    summary = {"output": args.output, "points": result.cloud.size, "profile": profile.name,
               "step_bar": result.step_bar, "seed": result.seed,
               "max_residual_nm": result.max_residual_nm}
    if args.json:
        print_json(summary)
    else:
        print(f"wrote {result.cloud.size} points of profile '{profile.name}' "
              f"(step {result.step_bar:g} bar) to {args.output}")
    return 0
