"""Resolver vs pin-pink benchmark (logic in :mod:`pneutrunk.cascade.bench`, shared with ``cascade
bench``).

Usage: ``python benchmarks/bench_resolver.py [--goals K] [--sizes 3 10 20]``; prints the
JSON table ``{"resolver": [...]}`` with median and p95 times and accuracies of both solvers.
"""

from __future__ import annotations

import argparse
import json

from pneutrunk.cascade.bench import run


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__)
    parser.add_argument("--goals", type=int, default=40)
    parser.add_argument("--sizes", type=int, nargs="+", default=[3, 10, 20])
    parser.add_argument("--seed", type=int, default=0)
    parser.add_argument("--order", choices=("blocks", "interleaved"), default="blocks")
    args = parser.parse_args()
    rows = run(args.sizes, args.goals, args.seed, order=args.order)
    print(json.dumps({"resolver": rows}, indent=2))


if __name__ == "__main__":
    main()
