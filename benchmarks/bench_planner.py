"""Planner benchmark: plan + feasibility of a 10-waypoint path, and the reference's cost per tick.

- **Planning** (:func:`pneutrunk.planners.plan.plan`) of a 10-waypoint path (a zigzag of 15.5 mm
  legs with 3 mm blends, 3 mm below the home tip, after a point-to-point start) on an N-module
  chain (default 6): segments, the Jacobian check, ruckig timing and the resolved check of every
  task-period sample, median and p95 over ``--runs`` runs, and against the path's own
  duration. Peer, in the same process: resolving the same task-period samples in a plain
  loop (warm-started, nothing else), so the ratio is what planning adds to the resolves it
  cannot do without.
- **Reference per tick**: one call of the timed reference as the runtime makes it (on the
  task-period grid ``plan()`` stored), and off that grid (computed), median over every tick of
  the path; peer: the runtime's default single-goal reference
  (:class:`~pneutrunk.planners.path.MinimumJerkPath`) on the same ticks.

Planning and its peer are timed on the wall clock and on this thread's CPU clock
(``time.thread_time``): on a machine shared with other work the CPU figures say what the
computation costs, the wall figures what a user waits.

Usage: ``python benchmarks/bench_planner.py [--modules 6] [--runs 7]``; prints one JSON object.
Targets (issue 10): planning <= 100 ms, reference <= 20 us per tick.
"""

from __future__ import annotations

import argparse
import json
import time

import numpy as np

from pneutrunk.cascade.config import ChainConfig
from pneutrunk.cascade.model import build_chain
from pneutrunk.cascade.resolver.solver import Resolver
from pneutrunk.planners.limits import MotionLimits
from pneutrunk.planners.path import MinimumJerkPath
from pneutrunk.planners.plan import plan
from pneutrunk.planners.waypoints import PathSpec, Waypoint

PERIOD_S = 0.02
DEPTH_M = -0.003


def ten_waypoints() -> PathSpec:
    """A zigzag of ten 15.5 mm legs in the plane 3 mm below the home tip, corners blended."""
    corners = [(-0.02 + 0.004 * k, 0.0075 if k % 2 else -0.0075, DEPTH_M) for k in range(1, 11)]
    items = tuple(Waypoint(c, blend_m=0.003 if k < 9 else 0.0) for k, c in enumerate(corners))
    return PathSpec(items, start=Waypoint((-0.02, -0.0075, DEPTH_M)),
                    limits=MotionLimits(tip_speed_m_s=0.02))


def _stats(values_s: list[float]) -> dict:
    v = np.asarray(values_s)
    return {"median_ms": float(np.median(v) * 1e3), "p95_ms": float(np.percentile(v, 95) * 1e3)}


def _per_call_us(call, times: np.ndarray, repeats: int = 5) -> float:  # noqa: ANN001
    """Median over ``repeats`` rounds of the mean cost of ``call(t)`` over ``times`` [us]."""
    rounds = []
    for _ in range(repeats):
        start = time.perf_counter()
        for t in times:
            call(float(t))
        rounds.append((time.perf_counter() - start) / len(times))
    return float(np.median(rounds) * 1e6)


def main() -> None:
    """Run the benchmark and print the JSON result."""
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--modules", type=int, default=6)
    parser.add_argument("--runs", type=int, default=7)
    args = parser.parse_args()
    n = args.modules
    resolver = Resolver(build_chain(ChainConfig(name=f"bench_{n}", module_count=n)))
    spec = ten_waypoints()
    zeros, stiffness = np.zeros((n, 2)), np.full(n, 9.0)
    approached = plan(spec, resolver, zeros, stiffness, PERIOD_S)   # also warms Numba up
    tilts0 = approached.start_tilts_rad
    planning, peer, planning_cpu, peer_cpu, planned = [], [], [], [], None
    for _ in range(args.runs):
        start, start_cpu = time.perf_counter(), time.thread_time()
        planned = plan(approached.spec, resolver, tilts0, stiffness, PERIOD_S)
        planning.append(time.perf_counter() - start)
        planning_cpu.append(time.thread_time() - start_cpu)
        goals = planned.timed.grid_goals
        start, start_cpu = time.perf_counter(), time.thread_time()
        tilts, s = tilts0, stiffness
        for goal in goals:                      # the peer: the resolves alone
            result = resolver.solve(goal, initial_tilts_rad=tilts, initial_stiffness_bar=s)
            tilts, s = result.tilts_rad, result.stiffness_bar
        peer.append(time.perf_counter() - start)
        peer_cpu.append(time.thread_time() - start_cpu)
    reference = planned.reference
    grid = np.arange(len(reference.grid_goals)) * PERIOD_S
    off_grid = grid[:-1] + 0.5 * PERIOD_S
    single = MinimumJerkPath(resolver.chain.model.tip_pose(tilts0), reference.grid_goals[-1],
                             reference.duration_s)
    on_us = _per_call_us(reference, grid)
    out = {
        "modules": n, "waypoints": len(spec.items), "feasible": planned.feasible,
        "path_duration_s": planned.duration_s,
        "samples": int(planned.samples.time_s.size), "runs": args.runs,
        "planning": _stats(planning),
        "planning_over_path_duration": float(np.median(planning) / planned.duration_s),
        "peer_resolves_only": _stats(peer),
        "planning_over_peer": float(np.median(planning) / np.median(peer)),
        "planning_cpu": _stats(planning_cpu),
        "planning_cpu_over_path_duration": float(np.median(planning_cpu) / planned.duration_s),
        "peer_resolves_only_cpu": _stats(peer_cpu),
        "planning_over_peer_cpu": float(np.median(planning_cpu) / np.median(peer_cpu)),
        "resolve_cpu_per_sample_ms": float(np.median(peer_cpu) / len(planned.timed.grid_goals)
                                           * 1e3),
        "reference_on_grid_us": on_us,
        "reference_off_grid_us": _per_call_us(reference, off_grid),
        "peer_minimum_jerk_us": _per_call_us(single, off_grid),
        "targets": {"planning_ms": 100.0, "reference_us": 20.0},
    }
    print(json.dumps(out, indent=2))


if __name__ == "__main__":
    main()
