"""Benchmark: one FFvI control step for one module, with peers in the same run.

Timed per call with ``perf_counter_ns`` over a stream of changing inputs (the sine
reference of the paper's Table 6 and a noisy measurement lagging it), so no cache hides the
work. Peers: the bare feed-forward model evaluation (the floor: FFvI must evaluate it each
step), the FF-only configuration, the PID baseline, FFvI with the chain runtime's replaced
feed-forward evaluator (``pneutrunk.cascade.runtime.load_compensation.CompensatedFeedForward``: the
controller calls it instead of evaluating the model in its compiled step), and FFvI at an
unreachable stiffness request (the stiffness governor's slow path: a 151-level search per
new reference).

Run: ``python benchmarks/bench_ffvi.py [--steps 20000] [--json]``. Prints median and p99
per call [us] and each one's ratio to the bare model evaluation.
"""

from __future__ import annotations

import argparse
import json
import math
import time

import numpy as np


def _inputs(steps: int, seed: int) -> tuple[np.ndarray, np.ndarray]:
    t = np.arange(steps) * 0.01
    ref = np.c_[10 * np.sin(t), 10 * np.sin(t + math.pi / 2)]
    meas = np.c_[10 * np.sin(t - 0.1), 10 * np.sin(t - 0.1 + math.pi / 2)]
    meas += np.random.default_rng(seed).normal(0.0, 0.05, meas.shape)
    return ref, meas


def _time(call, ref: np.ndarray, meas: np.ndarray, warmup: int = 500) -> dict:
    for k in range(warmup):
        call(ref[k], meas[k])
    samples = np.empty(len(ref))
    clock = time.perf_counter_ns
    for k in range(len(ref)):
        start = clock()
        call(ref[k], meas[k])
        samples[k] = clock() - start
    us = samples / 1e3
    return {"median_us": round(float(np.median(us)), 2),
            "p99_us": round(float(np.percentile(us, 99)), 2)}


def bench(steps: int, seed: int = 0) -> dict:
    """Time ``steps`` calls of each peer."""
    from pneutrunk.modules.calibration.feedforward import load_default_model
    from pneutrunk.modules.control import FFvIController, PIDController
    from pneutrunk.modules.profile.parameters import PNEUTRUNK

    model = load_default_model("pneutrunk")
    ref, meas = _inputs(steps, seed)
    ffvi = FFvIController(model, PNEUTRUNK, 9.0)
    ff_only = FFvIController.feedforward_only(model, PNEUTRUNK, 9.0)
    pid = PIDController(PNEUTRUNK, 9.0)
    governed = FFvIController(model, PNEUTRUNK, 15.0)
    compensated = FFvIController(model, PNEUTRUNK, 9.0)
    from pneutrunk.cascade.runtime.load_compensation import CompensatedFeedForward

    compensated.feedforward = CompensatedFeedForward(compensated.feedforward)
    results = {
        "ff_model_eval": _time(lambda r, m: model.pressures_bar(r[0], r[1], 9.0), ref, meas),
        "ffvi_update": _time(lambda r, m: ffvi.update(r, m, 0.01), ref, meas),
        "ff_only_update": _time(lambda r, m: ff_only.update(r, m, 0.01), ref, meas),
        "pid_update": _time(lambda r, m: pid.update(r, m, 0.01), ref, meas),
        "ffvi_update_compensated_ff": _time(lambda r, m: compensated.update(r, m, 0.01), ref,
                                            meas),
        "ffvi_update_governed": _time(lambda r, m: governed.update(r, m, 0.01), ref, meas),
    }
    floor = results["ff_model_eval"]["median_us"]
    for r in results.values():
        r["ratio_to_ff_eval"] = round(r["median_us"] / floor, 2)
    return {"steps": steps, "results": results}


def main() -> None:
    """Command-line entry point."""
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--steps", type=int, default=20000)
    parser.add_argument("--json", action="store_true")
    args = parser.parse_args()
    report = bench(args.steps)
    if args.json:
        print(json.dumps(report, indent=2))
        return
    print(f"{'peer':24s} {'median [us]':>12s} {'p99 [us]':>10s} {'x FF eval':>10s}")
    for name, r in report["results"].items():
        print(f"{name:24s} {r['median_us']:12.2f} {r['p99_us']:10.2f} "
              f"{r['ratio_to_ff_eval']:10.2f}")


if __name__ == "__main__":
    main()
