"""Benchmark: one full cascade control cycle, physics excluded.

A cycle is what the run loop computes every control period: the resolver update of the
task-space path (warm-started OSQP, every cycle here, i.e. task rate = control rate), then
for every module its safety-checked adapter read, its FFvI update and its adapter write,
plus the load feed-forward and sway damping. The twin's physics runs between the timed
cycles and is not timed. The chain moves through a sequence of reachable goals so the
resolver always has a moving target.

Run: ``python benchmarks/bench_cycle.py [--modules 3 7] [--cycles 3000] [--json]``.
Prints median, p99 and max per cycle [ms], for cycles with the resolver update and for
control-only cycles (task rate below the control rate), each in wall time and in the
process's CPU time (``*_cpu``: what the cycle costs, whatever else the machine runs), and
the resolver solve alone.

The chain is the default module's (``pneutrunk`` profile, its shipped feed-forward model).
The default sizes are 3 (``cascade demo``) and 7 (the PneuTrunk's module count). N = 10, the
size of the issue's figure, is not a chain this module can build: from 8 modules on, the
base would need more ``P_agr`` than its feed-forward model covers to carry the rest
(``CannotStandError`` at load), and a lighter module would need its own profile and its own
calibrated model, which the project does not ship. ``--modules 10`` prints that refusal.
"""

from __future__ import annotations

import argparse
import json
import time

import numpy as np


def _goals(chain, count: int, seed: int):
    from pneutrunk.cascade.goals import PoseGoal

    rng = np.random.default_rng(seed)
    n = chain.module_count
    scale = min(1.0, 3.0 / n)
    return [PoseGoal.from_se3(chain.built.model.tip_pose(
        np.radians(rng.uniform(-5.0, 5.0, (n, 2)) * scale))) for _ in range(count)]


def _stats(samples_s: list[float]) -> dict:
    t = np.asarray(samples_s) * 1e3
    return {"count": int(t.size), "median_ms": round(float(np.median(t)), 4),
            "p99_ms": round(float(np.percentile(t, 99)), 4),
            "max_ms": round(float(t.max()), 4)}


def bench(modules: int, cycles: int, seed: int = 0) -> dict:
    """Time ``cycles`` control cycles of an ``modules``-module chain."""
    from pneutrunk.cascade.config import ChainConfig
    from pneutrunk.cascade.runtime.runtime import Chain

    config = ChainConfig(name=f"bench_{modules}", module_count=modules)
    chain = Chain(config, seed=seed)
    chain.start()
    chain.home(timeout_s=2.0)
    goals = _goals(chain, 50, seed)
    results = {}
    for label, task_every in (("with_resolver", 1), ("control_only", 1_000_000)):
        chain.task_every = task_every
        times: list[float] = []
        cpu: list[float] = []
        g = 0
        chain.command_pose(goals[g])
        chain.task_every = 1 if task_every == 1 else task_every
        for _ in range(cycles):
            if task_every == 1 and not chain.in_motion:
                g = (g + 1) % len(goals)
                chain.command_pose(goals[g], motion_time_s=1.0)
            c0 = time.process_time()  # every thread: the resolver runs in a worker
            times.append(chain.cycle())
            cpu.append(time.process_time() - c0)
            chain.sim.advance(chain.control_period_s)  # physics, not timed
            chain.time_s += chain.control_period_s
        results[label] = _stats(times)
        results[f"{label}_cpu"] = _stats(cpu)
    # The resolver alone, warm-started along the same kind of path.
    solve_times = []
    for k in range(min(cycles, 500)):
        goal = goals[k % len(goals)]
        t0 = time.perf_counter()
        chain.resolver.solve(goal, initial_tilts_rad=chain.reference_tilts_rad,
                             initial_stiffness_bar=chain.stiffness_target_bar)
        solve_times.append(time.perf_counter() - t0)
    results["resolver_cold_goal"] = _stats(solve_times)
    chain.close()
    return {"modules": modules, "cycles": cycles, **results}


def main() -> None:
    """Command-line entry."""
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--modules", type=int, nargs="+", default=[3, 7])
    parser.add_argument("--cycles", type=int, default=3000)
    parser.add_argument("--json", action="store_true")
    args = parser.parse_args()
    from pneutrunk.cascade.runtime.load_compensation import CannotStandError

    rows, refused = [], []
    for n in args.modules:
        try:
            rows.append(bench(n, args.cycles))
        except CannotStandError as exc:  # a chain that cannot hold itself up: say so
            refused.append({"modules": n, "refused": str(exc)})
    if args.json:
        print(json.dumps({"cycle": rows, "refused": refused}, indent=2))
        return
    for r in refused:
        print(f"{r['modules']} modules: refused at load: {r['refused']}")
    print("modules  kind                median [ms]  p99 [ms]  max [ms]  count")
    for r in rows:
        for kind in ("with_resolver", "with_resolver_cpu", "control_only", "control_only_cpu",
                     "resolver_cold_goal"):
            s = r[kind]
            print(f"{r['modules']:7d}  {kind:18s}  {s['median_ms']:11.3f}  {s['p99_ms']:8.3f}  "
                  f"{s['max_ms']:8.3f}  {s['count']:5d}")


if __name__ == "__main__":
    main()
