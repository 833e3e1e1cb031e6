"""Real-time factor of the chain twin at a 1 kHz step, and its cost relative to bare ``aba``.

Run: ``python benchmarks/bench_twin.py [--repeats 30] [--steps 2000] [--json]``.

For N = 1 and N = 10 modules: the median and p95 over ``repeats`` runs of ``steps`` physics
steps each (regulators, bellows forces, Pinocchio ``aba``, integration), the real-time factor
``dt / time_per_step``, and the ratio of one twin step to one bare ``pinocchio.aba`` call on
the same model, timed in the same process (the floor any Pinocchio-based twin pays); the
same in the thread's CPU time (``time.thread_time``), which other processes on a shared
machine do not inflate as much as the wall clock.
"""

from __future__ import annotations

import argparse
import json
import time

import numpy as np
import pinocchio as pin

from pneutrunk.modules.physics.dynamics import ChainDynamics
from pneutrunk.modules.physics.multibody import ChainModel
from pneutrunk.modules.profile.parameters import PNEUTRUNK


def _per_call_s(fn, calls: int, repeats: int) -> tuple[np.ndarray, np.ndarray]:
    """Wall-clock and thread-CPU time per call [s], one sample per repeat."""
    wall, cpu = np.empty(repeats), np.empty(repeats)
    for r in range(repeats):
        start, start_cpu = time.perf_counter(), time.thread_time()
        fn(calls)
        wall[r] = (time.perf_counter() - start) / calls
        cpu[r] = (time.thread_time() - start_cpu) / calls
    return wall, cpu


def measure(module_count: int, repeats: int, steps: int) -> dict:
    """Figures for one chain length."""
    chain = ChainModel([PNEUTRUNK] * module_count)
    dyn = ChainDynamics(chain, dt_s=1e-3)
    rng = np.random.default_rng(0)
    dyn.set_setpoints(rng.uniform(0.5, 4.5, size=(module_count, 3)))
    dyn.step(100)  # compile and leave the initial transient

    model, data = chain.model, chain.model.createData()
    q, v, tau = dyn.q.copy(), dyn.v.copy(), np.zeros(model.nv)

    def bare_aba(calls: int) -> None:
        for _ in range(calls):
            pin.aba(model, data, q, v, tau)

    twin, twin_cpu = _per_call_s(dyn.step, steps, repeats)
    aba, aba_cpu = _per_call_s(bare_aba, steps, repeats)
    return {
        "modules": module_count,
        "step_us_median": float(np.median(twin) * 1e6),
        "step_us_p95": float(np.percentile(twin, 95) * 1e6),
        "real_time_factor_median": float(dyn.dt_s / np.median(twin)),
        "real_time_factor_p5": float(dyn.dt_s / np.percentile(twin, 95)),
        "aba_us_median": float(np.median(aba) * 1e6),
        "step_over_aba": float(np.median(twin) / np.median(aba)),
        # The thread's CPU time: what the step costs, whatever else the machine runs.
        "step_cpu_us_median": float(np.median(twin_cpu) * 1e6),
        "real_time_factor_cpu_median": float(dyn.dt_s / np.median(twin_cpu)),
        "aba_cpu_us_median": float(np.median(aba_cpu) * 1e6),
    }


def main() -> None:
    """Print the table (or JSON)."""
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--repeats", type=int, default=30)
    parser.add_argument("--steps", type=int, default=2000)
    parser.add_argument("--json", action="store_true")
    args = parser.parse_args()
    rows = [measure(n, args.repeats, args.steps) for n in (1, 10)]
    if args.json:
        print(json.dumps({"twin": rows}, indent=2))
        return
    print(f"{'N':>3} {'step us (median)':>17} {'p95':>8} {'RTF median':>11} {'RTF p5':>8} "
          f"{'aba us':>7} {'step/aba':>9} {'CPU step us':>12} {'CPU RTF':>8} {'CPU aba us':>11}")
    for r in rows:
        print(f"{r['modules']:>3} {r['step_us_median']:>17.2f} {r['step_us_p95']:>8.2f} "
              f"{r['real_time_factor_median']:>11.1f} {r['real_time_factor_p5']:>8.1f} "
              f"{r['aba_us_median']:>7.2f} {r['step_over_aba']:>9.2f} "
              f"{r['step_cpu_us_median']:>12.2f} {r['real_time_factor_cpu_median']:>8.1f} "
              f"{r['aba_cpu_us_median']:>11.2f}")


if __name__ == "__main__":
    main()
