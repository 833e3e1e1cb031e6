"""Benchmark: the PLC link of a 7-module chain at 100 Hz, over OPC UA, over UDP and in process.

For each adapter (``sim``: the twin's in-process adapters, the peer; ``opcua``: a simulated
PLC in a child process over OPC UA on loopback, Basic256Sha256 SignAndEncrypt with a user
and password, as ``cascade demo --adapter opcua`` runs it; ``udp``: the lab's UDP text link
to a simulated PLC child) the loop runs at 100 Hz on the wall clock for ``--duration-s``:
every cycle reads all seven modules and writes all seven (a constant 3 bar per bellows, so
the twin stands still), then sleeps to the next period.

``opcua`` uses the node map's default layout (``arrays``: three array nodes read, one written
per cycle); ``opcua-elements`` the same server with one node per value (35 read, 21 written).

Reported per adapter: the round trip (the cycle's reads and writes) median / p99 / max [ms],
missed deadlines (cycles whose reads and writes ended after the cycle's period), the cycle
jitter (start time minus its schedule: median / p99 / max [ms]), and the CPU time per cycle
[ms] of this process (all its threads) and of the simulated PLC (Linux ``/proc``; its
twin's physics included), which, unlike the times, does not depend much on what else the
machine runs. The loop's CPU time is what a user pays on the PC with a real PLC (which answers
in C); the simulated PLC's is this machine's extra load. For ``sim`` the twin's physics of
the cycle runs in the loop too but is not part of the round trip.

With the round trip pipelined (the link sends the next cycle's Read with each Write), a cycle
waits only for what the previous cycle's requests have not yet brought back; a cycle late by
more than a period is a missed deadline, and the cycles after it start late too (the loop
does not skip cycles) until it has caught up.

``--realtime-priority N`` runs the loop and the simulated PLC (every thread of both) under
``SCHED_FIFO`` priority N, as a real-time controller runs on Linux (ros2_control's drivers
ask for it too): the figures then say what the software needs, not what the rest of a shared
machine leaves it. It needs the privilege (root or ``CAP_SYS_NICE``); without it the run
stops with one line. Off by default.

Run: ``python benchmarks/bench_link.py [--duration-s 60] [--adapters sim opcua udp]
[--realtime-priority N] [--json]``.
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


def _children() -> list[int]:
    """Process ids of this process's live children (Linux ``/proc``)."""
    me, found = os.getpid(), []
    for entry in os.listdir("/proc"):
        if not entry.isdigit():
            continue
        try:
            with open(f"/proc/{entry}/stat") as stat:
                fields = stat.read().rsplit(")", 1)[1].split()
        except OSError:
            continue
        if int(fields[1]) == me:
            found.append(int(entry))
    return found


def _child_cpu_s() -> float | None:
    """CPU time [s] used so far by this process's live children (the simulated PLC).

    From ``/proc`` (Linux); ``None`` elsewhere.
    """
    if not os.path.isdir("/proc"):
        return None
    ticks = 0
    for pid in _children():
        try:
            with open(f"/proc/{pid}/stat") as stat:
                fields = stat.read().rsplit(")", 1)[1].split()
        except OSError:
            continue
        ticks += int(fields[11]) + int(fields[12])   # utime, stime
    return ticks / os.sysconf("SC_CLK_TCK")


def _set_policy(pids: list[int], priority: int | None) -> None:
    """Every thread of ``pids`` to ``SCHED_FIFO`` at ``priority``, or back to the default."""
    policy = os.SCHED_OTHER if priority is None else os.SCHED_FIFO
    param = os.sched_param(0 if priority is None else priority)
    for pid in pids:
        for tid in os.listdir(f"/proc/{pid}/task"):
            try:
                os.sched_setscheduler(int(tid), policy, param)
            except ProcessLookupError:
                pass   # a thread that just ended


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
    cpu_start_s, child_start_s = time.process_time(), _child_cpu_s()
    try:
        for k in range(cycles):
            due = start + k * PERIOD_S
            delay = due - time.perf_counter()
            if delay > 0:
                time.sleep(delay)
            t0 = time.perf_counter()
            failed: list[Exception] = []
            # As the safety layer does: a read without answer does not stop the writes.
            for call in [a.read for a in adapters] + [lambda a=a: a.write(setpoint)
                                                      for a in adapters]:
                try:
                    call()
                except Exception as exc:   # noqa: BLE001 - counted: the benchmark never stops
                    failed.append(exc)
            t1 = time.perf_counter()
            if failed:
                errors += 1
                kind = str(failed[0]).split(": ", 1)[-1][:90]
                kinds[kind] = kinds.get(kind, 0) + 1
            round_trip[k] = t1 - t0
            jitter[k] = t0 - due
            missed += int(t1 > due + PERIOD_S)
            if after_cycle is not None:
                after_cycle()
        cpu_s, child_end_s = time.process_time() - cpu_start_s, _child_cpu_s()
    finally:
        for a in adapters:
            a.deactivate()
            close = getattr(a, "close", None)
            if close is not None:
                close()
    child_ms = (None if child_start_s is None or child_end_s is None or child_end_s == 0.0
                else round((child_end_s - child_start_s) / cycles * 1e3, 3))
    return {"cycles": cycles, "round_trip": _stats_ms(round_trip),
            "missed_deadlines": missed, "errors": errors, "jitter": _stats_ms(jitter),
            "cpu_ms_per_cycle": {"loop_process": round(cpu_s / cycles * 1e3, 3),
                                 "plc_child": child_ms},
            "error_kinds": dict(sorted(kinds.items(), key=lambda kv: -kv[1])[:3])}


def bench(adapter: str, duration_s: float, config_path: Path,
          realtime_priority: int | None = None) -> dict:
    """Run the loop over one adapter kind (under ``SCHED_FIFO`` if a priority is given)."""
    from pneutrunk.cascade.cli.plc_child import simulated_plc
    from pneutrunk.cascade.config import load_config
    from pneutrunk.cascade.model import build_chain
    from pneutrunk.cascade.runtime.adapters import build_hardware_adapters
    from pneutrunk.modules.hardware.sim import SimulatedChain

    config = load_config(config_path)
    built = build_chain(config)
    if adapter == "sim":
        sim = SimulatedChain(built.model, control_period_s=PERIOD_S)
        try:
            _set_policy([os.getpid()], realtime_priority)
            return _run_loop(sim.adapters(), duration_s, lambda: sim.advance(PERIOD_S))
        finally:
            _set_policy([os.getpid()], None)
    protocol, _, layout = adapter.partition("-")
    with simulated_plc(str(config_path), config, protocol) as on_plc:
        if layout:
            on_plc = on_plc.model_copy(update={"modules": tuple(
                m.model_copy(update={"adapter": m.adapter.model_copy(update={
                    "nodes": m.adapter.nodes.model_copy(update={"layout": layout})})})
                for m in on_plc.modules)})
        hardware = build_hardware_adapters(on_plc, built.profiles)
        try:
            _set_policy([os.getpid(), *_children()], realtime_priority)
            return _run_loop(list(hardware.adapters), duration_s)
        finally:
            _set_policy([os.getpid()], None)


def main() -> None:
    """Command line."""
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--duration-s", type=float, default=60.0)
    parser.add_argument("--adapters", nargs="+", default=["sim", "opcua", "udp"],
                        choices=("sim", "opcua", "opcua-elements", "udp"))
    parser.add_argument("--realtime-priority", type=int, metavar="N",
                        help="run the loop and the simulated PLC under SCHED_FIFO priority N "
                             "(1-99; needs root or CAP_SYS_NICE)")
    parser.add_argument("--json", action="store_true")
    args = parser.parse_args()
    if args.realtime_priority is not None:
        if not 1 <= args.realtime_priority <= 99:
            parser.error(f"--realtime-priority: expected 1-99, got {args.realtime_priority}")
        try:
            _set_policy([os.getpid()], args.realtime_priority)
            _set_policy([os.getpid()], None)
        except PermissionError:
            parser.error("--realtime-priority: SCHED_FIFO is not permitted (needs root or "
                         "CAP_SYS_NICE)")
    results = {}
    with tempfile.TemporaryDirectory(prefix="bench-link-") as tmp:
        config_path = Path(tmp) / "chain_7.yaml"
        config_path.write_text(f"name: bench_link_7\nmodule_count: {MODULES}\n")
        for adapter in args.adapters:
            results[adapter] = bench(adapter, args.duration_s, config_path,
                                     args.realtime_priority)
    out = {"modules": MODULES, "period_ms": PERIOD_S * 1e3, "duration_s": args.duration_s,
           "realtime_priority": args.realtime_priority,
           "load_average_1min": round(os.getloadavg()[0], 2), "cpus": os.cpu_count(),
           "adapters": results}
    if args.json:
        json.dump(out, sys.stdout, indent=1)
        print()
        return
    policy = ("default scheduling" if args.realtime_priority is None
              else f"SCHED_FIFO priority {args.realtime_priority}")
    print(f"{MODULES} modules at {1 / PERIOD_S:.0f} Hz for {args.duration_s:.0f} s, {policy} "
          f"(load average {out['load_average_1min']} on {out['cpus']} CPUs)")
    print(f"{'adapter':14} {'rt median':>10} {'rt p99':>8} {'rt max':>8} {'missed':>7} "
          f"{'errors':>7} {'jit med':>8} {'jit p99':>8} {'jit max':>8} {'cpu loop':>9} "
          f"{'cpu plc':>8}  [ms]")
    for name, r in results.items():
        rt, jit, cpu = r["round_trip"], r["jitter"], r["cpu_ms_per_cycle"]
        plc = "-" if cpu["plc_child"] is None else f"{cpu['plc_child']:.3f}"
        print(f"{name:14} {rt['median_ms']:10.3f} {rt['p99_ms']:8.3f} {rt['max_ms']:8.3f} "
              f"{r['missed_deadlines']:7d} {r['errors']:7d} {jit['median_ms']:8.3f} "
              f"{jit['p99_ms']:8.3f} {jit['max_ms']:8.3f} {cpu['loop_process']:9.3f} "
              f"{plc:>8}")
    for name, r in results.items():
        for kind, count in r["error_kinds"].items():
            print(f"{name}: {count} x {kind}")


if __name__ == "__main__":
    main()
