"""Resolver fuzz: solve times, bound violations, NaN and misses over random goals.

For each chain size N, ``--goals`` random goals of :mod:`pneutrunk.cascade.resolver.fuzz`
(half of them reachable by construction, a quarter moved just off a reachable pose, a
quarter anywhere) are solved cold (from zero tilt) with ``--budget-ms`` per solve. Reported
per N: median / p99 / p99.9 / max wall time per solve [ms], goals that ended ``timed_out``,
bound violations and NaN (every result checked against every limit with
:func:`~pneutrunk.cascade.resolver.limits.check_targets`), and the reachable goals reported
``unreachable`` or ``timed_out``.

The machine may be loaded by other work, and a process that waits for a CPU shows it in its
wall times: every figure is given as wall time (``solve_ms_*``) and as the solving thread's
CPU time (``cpu_ms_*``), and ``--clock cpu`` runs the budget itself on the thread's CPU time
(``Resolver(clock=time.thread_time)``), so the budget's cuts do not depend on the load
either. Compare runs made at the same time.

Tracking (``--track``): the tip streamed along a horizontal circle of 20 mm radius, 1 mm
per sample, centred on the workspace boundary (the tip with every module at the largest
equal ``alpha_x`` every limit allows, the load rule included), so its outer half is out of
reach; every solve warm-started from the last
result, as the run loop does. The reachable half is what a cold solve without budget
(restarts and all) reaches, point by point. Reported per N: median and p99 time per solve,
the worst position error on the reachable half and how many of its samples the tracking
did not meet, the worst residual on the rest.

Usage: ``python benchmarks/bench_resolver_fuzz.py [--goals 20000] [--sizes 1 3 6 10]
[--budget-ms 5] [--seed 0] [--track [--track-sizes 3 10] [--laps 5]]``; prints one JSON
object.
"""

from __future__ import annotations

import argparse
import json
import sys
import time

import numpy as np

from pneutrunk.cascade.config import ChainConfig
from pneutrunk.cascade.goals import PositionGoal
from pneutrunk.cascade.model import build_chain
from pneutrunk.cascade.resolver.fuzz import fuzz_goal
from pneutrunk.cascade.resolver.limits import check_targets, sample_feasible_targets
from pneutrunk.cascade.resolver.solver import Resolver

CLOCKS = {"wall": time.perf_counter, "cpu": time.thread_time}


def _percentiles(prefix: str, values_ms: np.ndarray) -> dict:
    return {f"{prefix}_median": float(np.median(values_ms)),
            f"{prefix}_p99": float(np.percentile(values_ms, 99)),
            f"{prefix}_p999": float(np.percentile(values_ms, 99.9)),
            f"{prefix}_max": float(values_ms.max())}


def fuzz_size(n: int, goals: int, budget_ms: float | None, seed: int,
              clock: str = "wall") -> dict:
    """Fuzz one chain size; the figures as a JSON-ready dictionary."""
    resolver = Resolver(build_chain(ChainConfig(name=f"fuzz_{n}", module_count=n)),
                        clock=CLOCKS[clock])
    rng = np.random.default_rng(seed)
    budget_s = None if budget_ms is None else budget_ms * 1e-3
    # First-call costs are not the solver's: dispatch, OSQP set-up, and each compiled
    # kernel's load from Numba's cache on the first goal that takes its path (10-20 ms
    # each; the first 5 goals left two of them in the timed goals).
    for _ in range(100):
        resolver.solve(fuzz_goal(resolver, rng).goal, budget_s=budget_s)
    times_ms, cpu_ms, families, statuses = [], [], [], []
    violations = nans = 0
    slowest: list[tuple[float, str, str]] = []
    for _ in range(goals):
        fuzzed = fuzz_goal(resolver, rng)
        t0, c0 = time.perf_counter(), time.thread_time()
        result = resolver.solve(fuzzed.goal, budget_s=budget_s)
        elapsed_ms = (time.perf_counter() - t0) * 1e3
        cpu_ms.append((time.thread_time() - c0) * 1e3)
        times_ms.append(elapsed_ms)
        families.append(fuzzed.family)
        statuses.append(result.status)
        check = check_targets(resolver, result.tilts_rad, result.stiffness_bar)
        values = np.r_[result.tilts_rad.ravel(), result.stiffness_bar,
                       result.pressures_bar.ravel(), result.position_error_m]
        nans += int(not np.all(np.isfinite(values)))
        violations += int(not check.ok())
        slowest = sorted([*slowest, (elapsed_ms, fuzzed.family, result.status)])[-5:]
    t, c = np.asarray(times_ms), np.asarray(cpu_ms)
    fam, st = np.asarray(families), np.asarray(statuses)
    reachable = fam == "reachable"
    used = t if clock == "wall" else c
    return {
        "modules": n, "goals": goals, "budget_ms": budget_ms, "clock": clock,
        **_percentiles("solve_ms", t), **_percentiles("cpu_ms", c),
        "over_budget_plus_1ms": int(np.sum(used > budget_ms + 1.0)) if budget_ms else None,
        "bound_violations": violations, "nan_results": nans,
        "reachable_goals": int(reachable.sum()),
        "reachable_unreachable": int(np.sum(reachable & (st == "unreachable"))),
        "reachable_timed_out": int(np.sum(reachable & (st == "timed_out"))),
        "timed_out": int(np.sum(st == "timed_out")),
        "statuses": {s: int(np.sum(st == s)) for s in sorted(set(statuses))},
        "slowest": [{"ms": round(ms, 3), "family": f, "status": s} for ms, f, s in slowest],
    }


def track_size(n: int, laps: int, budget_ms: float | None, clock: str = "wall",
               radius_m: float = 0.02, step_m: float = 0.001) -> dict:
    """Warm tracking along the half-reachable circle (see the module docstring)."""
    resolver = Resolver(build_chain(ChainConfig(name=f"track_{n}", module_count=n)),
                        clock=CLOCKS[clock])
    budget_s = None if budget_ms is None else budget_ms * 1e-3
    along_x = np.zeros((n, 2))
    along_x[:, 0] = 1.0
    edge, _ = sample_feasible_targets(resolver, fractions=along_x)
    centre = resolver.chain.model.tip_pose(edge).translation
    outward = np.array([centre[0], centre[1], 0.0])
    outward /= np.linalg.norm(outward)
    along = np.cross([0.0, 0.0, 1.0], outward)
    samples = int(round(2.0 * np.pi * radius_m / step_m))
    angles = 2.0 * np.pi * np.arange(samples) / samples
    circle = [centre + radius_m * (np.cos(a) * outward + np.sin(a) * along) for a in angles]
    reachable = np.array([resolver.solve(PositionGoal(tuple(p))).status in ("reached", "clamped")
                          for p in circle])
    result = resolver.solve(PositionGoal(tuple(circle[0])))
    times_ms, cpu_ms, errors_mm, met = [], [], [], []
    for lap in range(laps + 1):          # the first lap is a warm-up
        for point in circle:
            t0, c0 = time.perf_counter(), time.thread_time()
            result = resolver.solve(PositionGoal(tuple(point)),
                                    initial_tilts_rad=result.tilts_rad,
                                    initial_stiffness_bar=result.stiffness_bar,
                                    budget_s=budget_s)
            elapsed_ms = (time.perf_counter() - t0) * 1e3
            if lap:
                cpu_ms.append((time.thread_time() - c0) * 1e3)
                times_ms.append(elapsed_ms)
                errors_mm.append(result.position_error_mm)
                met.append(result.status in ("reached", "clamped"))
    t, e, ok = np.asarray(times_ms), np.asarray(errors_mm), np.asarray(met)
    inner = np.tile(reachable, laps)
    c = np.asarray(cpu_ms)
    return {"modules": n, "samples": int(t.size), "budget_ms": budget_ms, "clock": clock,
            "reachable_fraction": float(reachable.mean()),
            "solve_ms_median": float(np.median(t)), "solve_ms_p99": float(np.percentile(t, 99)),
            "solve_ms_max": float(t.max()), "cpu_ms_median": float(np.median(c)),
            "cpu_ms_p99": float(np.percentile(c, 99)),
            "reachable_worst_error_mm": float(e[inner].max()) if inner.any() else None,
            "reachable_not_met": int(np.sum(~ok[inner])),
            "unreachable_worst_residual_mm": float(e[~inner].max()) if (~inner).any() else None,
            "unreachable_met": int(np.sum(ok[~inner]))}


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__,
                                     formatter_class=argparse.RawDescriptionHelpFormatter)
    parser.add_argument("--goals", type=int, default=20_000)
    parser.add_argument("--sizes", type=int, nargs="+", default=[1, 3, 6, 10])
    parser.add_argument("--budget-ms", type=float, default=5.0,
                        help="time budget per solve [ms] (0: none)")
    parser.add_argument("--seed", type=int, default=0)
    parser.add_argument("--clock", choices=sorted(CLOCKS), default="wall",
                        help="clock of the budget: wall time, or the thread's CPU time")
    parser.add_argument("--track", action="store_true", help="run the tracking benchmark")
    parser.add_argument("--track-sizes", type=int, nargs="+", default=[3, 10])
    parser.add_argument("--laps", type=int, default=5)
    args = parser.parse_args()
    budget = args.budget_ms if args.budget_ms > 0 else None
    if args.track:
        rows = [track_size(n, args.laps, budget, args.clock) for n in args.track_sizes]
        print(json.dumps({"tracking": rows}, indent=2))
        return
    rows = []
    for n in args.sizes:
        rows.append(fuzz_size(n, args.goals, budget, args.seed, args.clock))
        print(json.dumps(rows[-1]), file=sys.stderr)
    print(json.dumps({"fuzz": rows}, indent=2))


if __name__ == "__main__":
    main()
