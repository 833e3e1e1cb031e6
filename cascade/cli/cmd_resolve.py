"""``cascade resolve CONFIG --pose X Y Z [--rpy-deg R P Y | --axis X Y Z]``: per-module targets."""

from __future__ import annotations

import argparse
import math

from pneutrunk.cascade.cli import EXIT_FAILURE, EXIT_OK, Subcommands
from pneutrunk.cascade.cli.goal_args import add_goal_arguments, goal_from_args


def register(subparsers: Subcommands) -> None:
    """Add ``resolve``."""
    parser = subparsers.add_parser(
        "resolve", help="split an end-effector goal into per-module targets (OSQP resolver)",
        description="Resolve one tip goal into tilt and aggregate-pressure targets per module, "
                    "with the bellows pressures the feed-forward models predict. With no "
                    "--rpy-deg or --axis the goal is position only. Exit code 0 when the "
                    "goal is met (reached, clamped), 1 when it is not (unreachable, "
                    "timed_out) or when a module cannot carry its load there (overloaded), "
                    "2 on invalid input.")
    parser.add_argument("config", help="chain YAML, or 'default' for the built-in 3 modules")
    add_goal_arguments(parser)
    parser.add_argument("--stiffness-bar", type=float, nargs="+", metavar="BAR",
                        help="requested P_agr per module (default: the config's) [bar]")
    parser.add_argument("--budget-ms", type=float, default=None, metavar="MS",
                        help="time budget of the solve [ms] (default: none); a goal not met "
                             "by then ends 'timed_out' with the best targets found")
    parser.add_argument("--json", action="store_true", help="print one JSON object")
    parser.set_defaults(func=run_resolve)


def result_dict(result) -> dict:  # noqa: ANN001 - a ResolverResult
    """The JSON view of a resolver result (degrees at the edge)."""
    ori = result.orientation_error_deg
    return {
        "status": result.status,
        "position_err_mm": result.position_error_mm,
        "orientation_err_deg": ori,
        "iterations": result.iterations,
        "restarts": result.restarts,
        "out_of_reach": result.out_of_reach,
        "overloaded_modules": [k + 1 for k in result.overloaded_modules],
        "solve_ms": result.solve_time_s * 1e3,
        "modules": [{"alpha_x_deg": m.alpha_x_deg, "alpha_y_deg": m.alpha_y_deg,
                     "stiffness_bar": m.stiffness_bar,
                     "pressures_bar": list(m.pressures_bar),
                     "min_stiffness_bar": m.min_stiffness_bar
                     if math.isfinite(m.min_stiffness_bar) else None}
                    for m in result.modules],
    }


def run_resolve(args: argparse.Namespace) -> int:
    """Run ``cascade resolve``."""
    from pneutrunk.cascade.cli.output import format_table, print_json
    from pneutrunk.cascade.config import config_from_argument
    from pneutrunk.cascade.model import build_chain
    from pneutrunk.cascade.resolver.solver import Resolver
    from pneutrunk.modules.errors import InvalidInputError

    budget = args.budget_ms
    if budget is not None and not (math.isfinite(budget) and budget > 0.0):
        raise InvalidInputError("--budget-ms", f"must be a positive number of ms, got {budget}")
    resolver = Resolver(build_chain(config_from_argument(args.config)))
    result = resolver.solve(goal_from_args(args),
                            budget_s=None if budget is None else budget * 1e-3)
    out = result_dict(result)
    code = EXIT_OK if result.status in ("reached", "clamped") else EXIT_FAILURE
    if args.json:
        print_json(out)
        return code
    ori = "-" if result.orientation_error_deg is None else \
        f"{result.orientation_error_deg:.4f} deg"
    reach = "; provably out of reach" if result.out_of_reach else ""
    print(f"status: {result.status}{reach}; residual {result.position_error_mm:.4f} mm, {ori}; "
          f"{result.iterations} iterations, {result.solve_time_s * 1e3:.2f} ms")
    if result.status == "overloaded":
        modules = ", ".join(str(k + 1) for k in result.overloaded_modules)
        print(f"overloaded: no P_agr in the model's range carries the load of module(s) "
              f"{modules} within the {resolver.load.max_sag_rad * 180.0 / math.pi:g} deg sag "
              "limit at these tilts (held at the top of the range; the closed loop may sag)")
    print(format_table(
        ("module", "alpha_x [deg]", "alpha_y [deg]", "P_agr [bar]", "min P_agr [bar]",
         "pressures [bar]"),
        [(k + 1, m["alpha_x_deg"], m["alpha_y_deg"], m["stiffness_bar"],
          "-" if m["min_stiffness_bar"] is None else m["min_stiffness_bar"],
          " ".join(f"{p:.3f}" for p in m["pressures_bar"]))
         for k, m in enumerate(out["modules"])]))
    return code
