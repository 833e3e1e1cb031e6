"""Benchmark: how far a long chain's tip sways at rest, sway damping on the Kalman rate vs not.

The tuning scenarios of the sway damping's rate filter (``cascade/runtime/sway_rate.py``),
never the demo's goals or plants: random reachable tilt sets (seed 11, at most 5 deg per axis
scaled by ``3 / N``), alternately at the configured and a 3 bar stiffer ``P_agr``, on drawn
plants (default 21 and 22). For each goal: ``move_to`` (15 s timeout), then a 4 s hold in
which the true tip's distance from the goal is sampled every control cycle. Reported per plant
and rate estimate: median over the goals of the hold's RMS, the largest p95 and maximum, and
the errors ``move_to`` judged. The peer, in the same process and conditions: the rate the
loop took before (differenced tilts low-passed at ``RATE_FILTER_S``), with ``sway_rate`` off.

Run: ``python benchmarks/bench_chain_sway.py [--modules 7] [--plants 21 22] [--goals 4]
[--json]`` (a 7-module chain: about 15 s of CPU per plant and estimate).
"""

from __future__ import annotations

import argparse
import json
import time

import numpy as np


def run(modules: int, plant_seed: int, goals: int, kalman: bool) -> dict:
    """One chain, ``goals`` goals, the hold figures [mm] and the CPU time [s]."""
    from pneutrunk.cascade.config import ChainConfig
    from pneutrunk.cascade.goals import PositionGoal
    from pneutrunk.cascade.runtime.runtime import Chain, RuntimeOptions

    chain = Chain(ChainConfig(name=f"sway_{modules}", module_count=modules), seed=5,
                  options=RuntimeOptions(plant_seed=plant_seed))
    if not kalman:
        chain.sway_rate = None
    rng = np.random.default_rng(11)
    scale = min(1.0, 3.0 / modules)
    rms, p95, worst, judged = [], [], [], []
    t0 = time.process_time()
    with chain:
        chain.home()
        low = chain.built.stiffness_bar
        high = np.maximum(low, np.minimum(low + 3.0, chain.built.p_agr_range_bar[:, 1] - 0.5))
        for i in range(goals):
            tilts = np.radians(rng.uniform(-5.0, 5.0, (modules, 2)) * scale)
            goal = PositionGoal(tuple(chain.built.model.tip_pose(tilts).translation),
                                stiffness_bar=tuple(float(s) for s in (high if i % 2 else low)))
            outcome = chain.move_to(goal, timeout_s=15.0)
            errors = []
            for _ in range(int(round(4.0 / chain.control_period_s))):
                chain.step()
                errors.append(goal.position_error_m(chain.tip_pose()) * 1e3)
            e = np.asarray(errors)
            rms.append(float(np.sqrt(np.mean(e ** 2))))
            p95.append(float(np.percentile(e, 95)))
            worst.append(float(e.max()))
            judged.append(round(outcome.position_err_mm, 3))
    return {"modules": modules, "plant_seed": plant_seed,
            "rate": "kalman" if kalman else "differenced",
            "hold_rms_median_mm": float(np.median(rms)), "hold_p95_worst_mm": max(p95),
            "hold_max_mm": max(worst), "judged_mm": judged,
            "cpu_s": time.process_time() - t0}


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--modules", type=int, default=7)
    parser.add_argument("--plants", type=int, nargs="+", default=[21, 22])
    parser.add_argument("--goals", type=int, default=4)
    parser.add_argument("--json", action="store_true")
    args = parser.parse_args()
    rows = [run(args.modules, seed, args.goals, kalman)
            for seed in args.plants for kalman in (True, False)]
    if args.json:
        print(json.dumps(rows, indent=1))
        return
    print(f"{args.modules} modules, {args.goals} goals per plant, true tip error over 4 s holds")
    print("plant  rate         RMS median  p95 worst  max [mm]  judged by move_to [mm]  CPU [s]")
    for r in rows:
        print(f"{r['plant_seed']:5d}  {r['rate']:11s}  {r['hold_rms_median_mm']:10.3f}  "
              f"{r['hold_p95_worst_mm']:9.3f}  {r['hold_max_mm']:8.3f}  "
              f"{' '.join(f'{j:.2f}' for j in r['judged_mm']):22s}  {r['cpu_s']:6.1f}")


if __name__ == "__main__":
    main()
