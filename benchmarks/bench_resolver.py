"""Resolver vs mink and pin-pink (logic in :mod:`pneutrunk.cascade.bench`, shared with
``cascade bench``).

Usage: ``python benchmarks/bench_resolver.py [--goals K] [--sizes 3 10 20]``; prints the
JSON table ``{"resolver": [...]}`` with median and p95 times and accuracies of every solver.
``--tune-mink`` instead times mink over its settings grid on other goals (seed 1) and prints
them fastest first (the benchmark uses the fastest, ``pneutrunk.cascade.bench.MINK_SETTINGS``).
"""

from __future__ import annotations

import argparse
import json

from pneutrunk.cascade.bench import run, tune_mink


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__)
    parser.add_argument("--goals", type=int, default=40)
    parser.add_argument("--sizes", type=int, nargs="+", default=[3, 10, 20])
    parser.add_argument("--seed", type=int, default=0)
    parser.add_argument("--order", choices=("blocks", "interleaved"), default="blocks")
    parser.add_argument("--tune-mink", action="store_true")
    args = parser.parse_args()
    if args.tune_mink:
        print(json.dumps({"mink_settings": tune_mink()}, indent=2))
        return
    rows = run(args.sizes, args.goals, args.seed, order=args.order)
    print(json.dumps({"resolver": rows}, indent=2))


if __name__ == "__main__":
    main()
