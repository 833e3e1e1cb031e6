"""Benchmark: the PLC link of a 7-module chain at 100 Hz, over OPC UA, over UDP and in process.

For each adapter (``sim``: the twin's in-process adapters, the peer; ``opcua``: a simulated
PLC in a child process over OPC UA on loopback, Basic256Sha256 SignAndEncrypt with a user
and password, as ``cascade demo --adapter opcua`` runs it; ``udp``: the lab's UDP text link
to a simulated PLC child) the loop runs at 100 Hz on the wall clock for ``--duration-s``:
every cycle reads all seven modules and writes all seven (a constant 3 bar per bellows, so
the twin stands still), then sleeps to the next period.

Reported per adapter: the round trip (the cycle's reads and writes) median / p99 / max [ms],
missed deadlines (cycles whose reads and writes ended after the cycle's period), and the
cycle jitter (start time minus its schedule: median / p99 / max [ms]). For ``sim`` the
twin's physics of the cycle runs in the loop too but is not part of the round trip.

Run: ``python benchmarks/bench_link.py [--duration-s 60] [--adapters sim opcua udp] [--json]``.
"""

from __future__ import annotations

import argparse
import json
import os
import sys
import tempfile
import time
from pathlib import Path

import numpy as np

PERIOD_S = 0.01
MODULES = 7


def _stats_ms(samples_s: np.ndarray) -> dict:
    t = np.asarray(samples_s) * 1e3
    return {"median_ms": round(float(np.median(t)), 3),
            "p99_ms": round(float(np.percentile(t, 99)), 3), "max_ms": round(float(t.max()), 3)}


def _run_loop(adapters, duration_s: float, after_cycle=None) -> dict:
    """The 100 Hz loop over ``adapters``; returns its statistics."""
    setpoint = np.full(3, 3.0)
    for a in adapters:
        a.configure()
        a.activate()
    cycles = int(round(duration_s / PERIOD_S))
    round_trip = np.empty(cycles)
    jitter = np.empty(cycles)
    missed = errors = 0
    kinds: dict[str, int] = {}
    start = time.perf_counter() + PERIOD_S
    try:
        for k in range(cycles):
            due = start + k * PERIOD_S
            delay = due - time.perf_counter()
            if delay > 0:
                time.sleep(delay)
            t0 = time.perf_counter()
            try:
                for a in adapters:
                    a.read()
                for a in adapters:
                    a.write(setpoint)
            except Exception as exc:   # noqa: BLE001 - counted: the benchmark never stops
                errors += 1
                kind = str(exc).split(": ", 1)[-1][:60]
                kinds[kind] = kinds.get(kind, 0) + 1
            t1 = time.perf_counter()
            round_trip[k] = t1 - t0
            jitter[k] = t0 - due
            missed += int(t1 > due + PERIOD_S)
            if after_cycle is not None:
                after_cycle()
    finally:
        for a in adapters:
            a.deactivate()
            close = getattr(a, "close", None)
            if close is not None:
                close()
    return {"cycles": cycles, "round_trip": _stats_ms(round_trip),
            "missed_deadlines": missed, "errors": errors, "jitter": _stats_ms(jitter),
            "error_kinds": dict(sorted(kinds.items(), key=lambda kv: -kv[1])[:3])}


def bench(adapter: str, duration_s: float, config_path: Path) -> dict:
    """Run the loop over one adapter kind."""
    from pneutrunk.cascade.cli.plc_child import simulated_plc
    from pneutrunk.cascade.config import load_config
    from pneutrunk.cascade.model import build_chain
    from pneutrunk.cascade.runtime.adapters import build_hardware_adapters
    from pneutrunk.modules.hardware.sim import SimulatedChain

    config = load_config(config_path)
    built = build_chain(config)
    if adapter == "sim":
        sim = SimulatedChain(built.model, control_period_s=PERIOD_S)
        return _run_loop(sim.adapters(), duration_s, lambda: sim.advance(PERIOD_S))
    with simulated_plc(str(config_path), config, adapter) as on_plc:
        hardware = build_hardware_adapters(on_plc, built.profiles)
        return _run_loop(list(hardware.adapters), duration_s)


def main() -> None:
    """Command line."""
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--duration-s", type=float, default=60.0)
    parser.add_argument("--adapters", nargs="+", default=["sim", "opcua", "udp"],
                        choices=("sim", "opcua", "udp"))
    parser.add_argument("--json", action="store_true")
    args = parser.parse_args()
    results = {}
    with tempfile.TemporaryDirectory(prefix="bench-link-") as tmp:
        config_path = Path(tmp) / "chain_7.yaml"
        config_path.write_text(f"name: bench_link_7\nmodule_count: {MODULES}\n")
        for adapter in args.adapters:
            results[adapter] = bench(adapter, args.duration_s, config_path)
    out = {"modules": MODULES, "period_ms": PERIOD_S * 1e3, "duration_s": args.duration_s,
           "load_average_1min": round(os.getloadavg()[0], 2), "cpus": os.cpu_count(),
           "adapters": results}
    if args.json:
        json.dump(out, sys.stdout, indent=1)
        print()
        return
    print(f"{MODULES} modules at {1 / PERIOD_S:.0f} Hz for {args.duration_s:.0f} s "
          f"(load average {out['load_average_1min']} on {out['cpus']} CPUs)")
    print(f"{'adapter':8} {'rt median':>10} {'rt p99':>8} {'rt max':>8} {'missed':>7} "
          f"{'errors':>7} {'jit p99':>8} {'jit max':>8}  [ms]")
    for name, r in results.items():
        rt, jit = r["round_trip"], r["jitter"]
        print(f"{name:8} {rt['median_ms']:10.3f} {rt['p99_ms']:8.3f} {rt['max_ms']:8.3f} "
              f"{r['missed_deadlines']:7d} {r['errors']:7d} {jit['p99_ms']:8.3f} "
              f"{jit['max_ms']:8.3f}")
    for name, r in results.items():
        for kind, count in r["error_kinds"].items():
            print(f"{name}: {count} x {kind}")


if __name__ == "__main__":
    main()
