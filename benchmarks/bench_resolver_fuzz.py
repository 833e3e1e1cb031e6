"""Resolver fuzz: solve times, bound violations, NaN and misses over random goals.

For each chain size N, ``--goals`` random goals of :mod:`pneutrunk.cascade.resolver.fuzz`
(half of them reachable by construction, a quarter moved just off a reachable pose, a
quarter anywhere) are solved cold (from zero tilt) with ``--budget-ms`` per solve. Reported
per N: median / p99 / p99.9 / max wall time per solve [ms], goals that ended ``timed_out``,
bound violations and NaN (every result checked against every limit with
:func:`~pneutrunk.cascade.resolver.limits.check_targets`), and the reachable goals reported
``unreachable`` or ``timed_out``.

The machine may be loaded by other work: the times are wall times of this process; compare
runs made at the same time.

Usage: ``python benchmarks/bench_resolver_fuzz.py [--goals 20000] [--sizes 1 3 6 10]
[--budget-ms 5] [--seed 0]``; prints one JSON object.
"""

from __future__ import annotations

import argparse
import json
import sys
import time

import numpy as np

from pneutrunk.cascade.config import ChainConfig
from pneutrunk.cascade.model import build_chain
from pneutrunk.cascade.resolver.fuzz import fuzz_goal
from pneutrunk.cascade.resolver.limits import check_targets
from pneutrunk.cascade.resolver.solver import Resolver


def fuzz_size(n: int, goals: int, budget_ms: float | None, seed: int) -> dict:
    """Fuzz one chain size; the figures as a JSON-ready dictionary."""
    resolver = Resolver(build_chain(ChainConfig(name=f"fuzz_{n}", module_count=n)))
    rng = np.random.default_rng(seed)
    budget_s = None if budget_ms is None else budget_ms * 1e-3
    for _ in range(5):    # first-call costs (dispatch, OSQP set-up) are not the solver's
        resolver.solve(fuzz_goal(resolver, rng).goal, budget_s=budget_s)
    times_ms, families, statuses = [], [], []
    violations = nans = 0
    slowest: list[tuple[float, str, str]] = []
    for _ in range(goals):
        fuzzed = fuzz_goal(resolver, rng)
        t0 = time.perf_counter()
        result = resolver.solve(fuzzed.goal, budget_s=budget_s)
        elapsed_ms = (time.perf_counter() - t0) * 1e3
        times_ms.append(elapsed_ms)
        families.append(fuzzed.family)
        statuses.append(result.status)
        check = check_targets(resolver, result.tilts_rad, result.stiffness_bar)
        values = np.r_[result.tilts_rad.ravel(), result.stiffness_bar,
                       result.pressures_bar.ravel(), result.position_error_m]
        nans += int(not np.all(np.isfinite(values)))
        violations += int(not check.ok())
        slowest = sorted([*slowest, (elapsed_ms, fuzzed.family, result.status)])[-5:]
    t = np.asarray(times_ms)
    fam, st = np.asarray(families), np.asarray(statuses)
    reachable = fam == "reachable"
    return {
        "modules": n, "goals": goals, "budget_ms": budget_ms,
        "solve_ms_median": float(np.median(t)), "solve_ms_p99": float(np.percentile(t, 99)),
        "solve_ms_p999": float(np.percentile(t, 99.9)), "solve_ms_max": float(t.max()),
        "over_budget_plus_1ms": int(np.sum(t > budget_ms + 1.0)) if budget_ms else None,
        "bound_violations": violations, "nan_results": nans,
        "reachable_goals": int(reachable.sum()),
        "reachable_unreachable": int(np.sum(reachable & (st == "unreachable"))),
        "reachable_timed_out": int(np.sum(reachable & (st == "timed_out"))),
        "timed_out": int(np.sum(st == "timed_out")),
        "statuses": {s: int(np.sum(st == s)) for s in sorted(set(statuses))},
        "slowest": [{"ms": round(ms, 3), "family": f, "status": s} for ms, f, s in slowest],
    }


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__,
                                     formatter_class=argparse.RawDescriptionHelpFormatter)
    parser.add_argument("--goals", type=int, default=20_000)
    parser.add_argument("--sizes", type=int, nargs="+", default=[1, 3, 6, 10])
    parser.add_argument("--budget-ms", type=float, default=5.0,
                        help="time budget per solve [ms] (0: none)")
    parser.add_argument("--seed", type=int, default=0)
    args = parser.parse_args()
    budget = args.budget_ms if args.budget_ms > 0 else None
    rows = []
    for n in args.sizes:
        rows.append(fuzz_size(n, args.goals, budget, args.seed))
        print(json.dumps(rows[-1]), file=sys.stderr)
    print(json.dumps({"fuzz": rows}, indent=2))


if __name__ == "__main__":
    main()
