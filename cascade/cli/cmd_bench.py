"""``cascade bench [--json]``: resolver speed and accuracy against mink and pin-pink."""

from __future__ import annotations

import argparse

from pneutrunk.cascade.cli import Subcommands


def register(subparsers: Subcommands) -> None:
    """Add ``bench``."""
    parser = subparsers.add_parser(
        "bench", help="benchmark the resolver against mink and pin-pink on the same goals",
        description="Solve the same random reachable poses of the last moving body from zero "
                    "tilt with the OSQP resolver (every constraint, and once without the "
                    "bellows band), mink (MuJoCo + daqp, the chain's own URDF) and pin-pink "
                    "(tilt limits only), in the same run; report median and p95 time per "
                    "goal and the worst residual. Needs pin-pink, mink, mujoco and daqp.")
    parser.add_argument("--sizes", type=int, nargs="+", default=[3, 10, 20], metavar="N",
                        help="chain sizes [modules]")
    parser.add_argument("--goals", type=int, default=40, help="goals per size [goals]")
    parser.add_argument("--seed", type=int, default=0, help="seed of the random goals")
    parser.add_argument("--order", choices=("blocks", "interleaved"), default="blocks",
                        help="time each solver on all goals in blocks (twice, swapped order, "
                             "faster run per goal) or alternate goal by goal")
    parser.add_argument("--json", action="store_true", help="print one JSON object")
    parser.set_defaults(func=run_bench)


def run_bench(args: argparse.Namespace) -> int:
    """Run ``cascade bench``."""
    from pneutrunk.cascade.bench import run
    from pneutrunk.cascade.cli.output import format_table, print_json, progress_bar
    from pneutrunk.modules.errors import InvalidInputError

    if not 1 <= args.goals <= 10_000:
        raise InvalidInputError("--goals", "must be within 1..10000")
    if any(not 1 <= n <= 200 for n in args.sizes):
        raise InvalidInputError("--sizes", "module counts must be within 1..200")
    bar = progress_bar(len(args.sizes), "bench", enabled=not args.json)

    def progress(done: int, total: int) -> None:
        bar.n = done
        bar.refresh()

    rows = run(args.sizes, args.goals, args.seed, progress=progress, order=args.order)
    bar.close()
    if args.json:
        print_json({"resolver": rows})
        return 0
    print(format_table(
        ("modules", "ours median [ms]", "ours p95 [ms]", "ours max err [mm]", "converged",
         "no band median [ms]", "mink median [ms]", "mink max err [mm]", "mink converged",
         "pink median [ms]", "pink converged", "mink / ours", "pink / ours"),
        [(r["modules"], r["solve_ms_median"], r["solve_ms_p95"], r["position_err_mm"],
          r["converged"], r["nopress_solve_ms_median"], r["mink_solve_ms_median"],
          r["mink_position_err_mm"], r["mink_converged"], r["pink_solve_ms_median"],
          r["pink_converged"], r["mink_speedup_median"], r["speedup_median"])
         for r in rows]))
    return 0
