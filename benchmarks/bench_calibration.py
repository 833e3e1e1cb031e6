"""Benchmark: the calibration pipeline on the twin, and Algorithm 1 vectorised vs loop.

1. Whole pipeline on the default profile: ``sweep`` (17,576 quasi-static equilibria at
   0.2 bar) and ``calibrate`` (Algorithm 1 on the paper's full grid, 401 x 401 references
   x 20 levels, both regressions), timed separately and together, ``--runs`` times.
2. Algorithm 1 on a subset of references at three levels: the vectorised KD-tree version
   against the plain per-reference loop of the same algorithm, in the same process; the
   ratio of medians is the figure (machines are noisy). Results are checked equal.

3. With ``--regions CHAIN_YAML``: the resolver on a chain of calibrated models with and
   without their validity regions (the cost of keeping targets inside them).

Run: ``python benchmarks/bench_calibration.py [--runs 3] [--subset 20000] [--json]``
(the loop costs about 140 us per query, so large subsets take a while: 20,000 x 3 levels
about 8 s per repeat). Small batches favour the loop: per-epoch tree builds dominate
(2,000 references: about x5; 20,000: about x23; the full grid runs at about 6 us/query).
"""

from __future__ import annotations

import argparse
import json
import os
import time

import numpy as np


def _stats(samples_s: list[float]) -> dict:
    t = np.asarray(samples_s)
    return {"runs": int(t.size), "median_s": round(float(np.median(t)), 3),
            "p95_s": round(float(np.percentile(t, 95)), 3), "min_s": round(float(t.min()), 3)}


def bench_pipeline(runs: int) -> dict:
    """Sweep + calibrate the default profile ``runs`` times."""
    from pneutrunk.modules.calibration.regression import calibrate
    from pneutrunk.modules.calibration.sweep import sweep_twin
    from pneutrunk.modules.profile.parameters import get_profile

    profile = get_profile("pneutrunk")
    sweep_s, calib_s, alg_s, total_s, total_cpu_s, sweep_cpu_s = [], [], [], [], [], []
    validity = None
    for _ in range(runs):
        c0 = time.process_time()  # one process: what the pipeline costs on an idle machine
        t0 = time.perf_counter()
        sweep = sweep_twin(profile, step_bar=0.2, seed=0)
        t1 = time.perf_counter()
        sweep_cpu_s.append(time.process_time() - c0)
        result = calibrate(sweep.cloud)
        t2 = time.perf_counter()
        sweep_s.append(t1 - t0)
        calib_s.append(t2 - t1)
        alg_s.append(result.algorithm1_s)
        total_s.append(t2 - t0)
        total_cpu_s.append(time.process_time() - c0)
        validity = result.model.validity.p_agr_range_bar
    return {"points": sweep.cloud.size, "references_per_level": 401 * 401,
            "levels": len(result.levels), "sweep": _stats(sweep_s), "calibrate": _stats(calib_s),
            "algorithm1_inside_calibrate": _stats(alg_s), "sweep_plus_calibrate": _stats(total_s),
            "sweep_plus_calibrate_cpu": _stats(total_cpu_s), "sweep_cpu": _stats(sweep_cpu_s),
            "validity_p_agr_bar": list(validity)}


def bench_algorithm1(subset: int, repeats: int) -> dict:
    """Vectorised vs loop Algorithm 1 on ``subset`` random references at 3 levels."""
    from pneutrunk.modules.calibration.algorithm1 import extract_pressures, extract_pressures_loop
    from pneutrunk.modules.calibration.sweep import sweep_twin
    from pneutrunk.modules.profile.parameters import get_profile

    cloud = sweep_twin(get_profile("pneutrunk"), step_bar=0.2, seed=0).cloud
    rng = np.random.default_rng(0)
    rx, ry = rng.uniform(-10, 10, (2, subset))
    levels = (6.0, 9.0, 12.0)
    fast_s, loop_s = [], []
    for _ in range(repeats):
        t0 = time.perf_counter()
        fast = [extract_pressures(cloud, rx, ry, p) for p in levels]
        t1 = time.perf_counter()
        slow = [extract_pressures_loop(cloud, rx, ry, p) for p in levels]
        t2 = time.perf_counter()
        fast_s.append(t1 - t0)
        loop_s.append(t2 - t1)
        for a, b in zip(fast, slow, strict=True):
            if not np.allclose(a.pressures_bar, b.pressures_bar, rtol=0, atol=1e-12):
                raise RuntimeError("vectorised and loop Algorithm 1 disagree")
    queries = subset * len(levels)
    return {"queries": queries, "vectorised": _stats(fast_s), "loop": _stats(loop_s),
            "vectorised_us_per_query": round(float(np.median(fast_s)) / queries * 1e6, 2),
            "loop_us_per_query": round(float(np.median(loop_s)) / queries * 1e6, 2),
            "speedup_median": round(float(np.median(loop_s) / np.median(fast_s)), 1)}


def bench_region_guard(config_path: str, goals: int) -> dict:
    """Resolver solve time on a chain of calibrated models with and without their regions.

    Same goals (random reachable ones, seeded), the two resolvers alternating goal by goal in
    this process; the ratio of medians is the cost of keeping targets inside the regions.
    """
    import dataclasses

    from pneutrunk.cascade.config import load_config
    from pneutrunk.cascade.goals import PositionGoal
    from pneutrunk.cascade.model import build_chain
    from pneutrunk.cascade.resolver.limits import sample_feasible_targets
    from pneutrunk.cascade.resolver.solver import Resolver

    chain = build_chain(load_config(config_path))
    boxed = dataclasses.replace(chain, tilt_regions=())
    with_regions, box_only = Resolver(chain), Resolver(boxed)
    rng = np.random.default_rng(11)
    targets = [sample_feasible_targets(with_regions, rng)[0] for _ in range(goals)]
    times: dict[str, list[float]] = {"regions": [], "box_only": []}
    unmet = {"regions": 0, "box_only": 0}
    for tilts in targets:
        goal = PositionGoal(tuple(chain.model.tip_pose(tilts).translation))
        for name, resolver in (("regions", with_regions), ("box_only", box_only)):
            t0 = time.perf_counter()
            result = resolver.solve(goal)
            times[name].append(time.perf_counter() - t0)
            unmet[name] += result.status == "unreachable"
    out = {name: {"median_ms": round(float(np.median(t)) * 1e3, 3),
                  "p95_ms": round(float(np.percentile(t, 95)) * 1e3, 3),
                  "unreachable": unmet[name]} for name, t in times.items()}
    out["goals"] = goals
    out["ratio_median"] = round(float(np.median(times["regions"]) / np.median(times["box_only"])),
                                3)
    return out


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--runs", type=int, default=3, help="pipeline repetitions")
    parser.add_argument("--subset", type=int, default=20000,
                        help="references per level of the Algorithm 1 comparison")
    parser.add_argument("--repeats", type=int, default=2, help="Algorithm 1 repetitions")
    parser.add_argument("--regions", metavar="CHAIN_YAML",
                        help="only time the resolver on this chain of calibrated models with "
                             "and without their validity regions (e.g. "
                             "examples/chain_calibrated.yaml once its models are written)")
    parser.add_argument("--goals", type=int, default=200, help="goals of --regions")
    parser.add_argument("--json", action="store_true")
    args = parser.parse_args()
    if args.regions:
        print(json.dumps({"cpus": os.cpu_count(),
                          "load_average_1min": round(os.getloadavg()[0], 2),
                          "region_guard": bench_region_guard(args.regions, args.goals)},
                         indent=1))
        return
    result = {"cpus": os.cpu_count(), "load_average_1min": round(os.getloadavg()[0], 2),
              "pipeline": bench_pipeline(args.runs),
              "algorithm1": bench_algorithm1(args.subset, args.repeats)}
    result["load_average_1min_after"] = round(os.getloadavg()[0], 2)
    if args.json:
        print(json.dumps(result, indent=1))
        return
    p, a = result["pipeline"], result["algorithm1"]
    print(f"machine: {result['cpus']} CPUs, 1-min load {result['load_average_1min']} -> "
          f"{result['load_average_1min_after']}")
    print(f"pipeline on {p['points']} points, {p['references_per_level']} refs x "
          f"{p['levels']} levels ({p['sweep']['runs']} runs): sweep median "
          f"{p['sweep']['median_s']} s, calibrate median {p['calibrate']['median_s']} s "
          f"(Algorithm 1 {p['algorithm1_inside_calibrate']['median_s']} s), total median "
          f"{p['sweep_plus_calibrate']['median_s']} s, p95 {p['sweep_plus_calibrate']['p95_s']} s"
          f" (CPU median {p['sweep_plus_calibrate_cpu']['median_s']} s, of which the sweep "
          f"{p['sweep_cpu']['median_s']} s)")
    print(f"Algorithm 1 on {a['queries']} queries: vectorised {a['vectorised_us_per_query']} us/"
          f"query, loop {a['loop_us_per_query']} us/query, speedup x{a['speedup_median']}")


if __name__ == "__main__":
    main()
