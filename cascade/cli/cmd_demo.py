"""``cascade demo``: the main job on an embedded default chain, in closed loop on the twin."""

from __future__ import annotations

import argparse
import contextlib
import sys
from pathlib import Path

from pneutrunk.cascade.cli import Subcommands
from pneutrunk.cascade.cli.output import format_table, print_json, progress_bar


def register(subparsers: Subcommands) -> None:
    """Add ``demo``."""
    parser = subparsers.add_parser(
        "demo", help="drive a simulated chain through scripted end-effector goals",
        description="Resolve a scripted sequence of end-effector goals (one unreachable, one "
                    "a stiffness change), drive the simulated chain to each in closed loop, "
                    "and report the reached errors. Default chain: 3 simulated modules. Exit "
                    "code 0 when every goal ends as expected, 1 when one does not, 2 on "
                    "invalid input, 3 when a safety fault ended the run (as cascade run).")
    parser.add_argument("--config", type=Path, metavar="FILE.yaml",
                        help="chain YAML (default: built-in 3 modules)")
    parser.add_argument("--no-viz", action="store_true", help="do not start MeshCat")
    parser.add_argument("--exit", action="store_true",
                        help="end when the goals are done (default with the viewer: keep "
                             "serving the final scene until Ctrl-C)")
    parser.add_argument("--record", type=Path, metavar="FILE.html",
                        help="save the run as a static HTML animation (rendered headless, "
                             "as fast as the machine runs: no live viewer)")
    parser.add_argument("--log", type=Path, metavar="FILE.jsonl",
                        help="write the run log (JSON lines, flushed as written)")
    parser.add_argument("--seed", type=int, default=0,
                        help="seed of the sensor noise (an integer >= 0) [1]")
    parser.add_argument("--json", action="store_true", help="print one JSON object")
    parser.add_argument("--plant-seed", type=int, metavar="SEED",
                        help="simulate a plant drawn with this seed around the chain's "
                             "profiles (each parameter within its documented spread, "
                             "pneutrunk.modules.twin.plant); the controllers keep the nominal "
                             "profiles (default: the twin is the nominal profiles)")
    parser.add_argument("--adapter", choices=("sim", "opcua", "udp"), default="sim",
                        help="drive the twin in this process (sim), or through a simulated "
                             "PLC in a child process over OPC UA or the UDP link")
    parser.set_defaults(func=run_demo_command)


def open_viewer(chain_model, show: bool, record: Path | None, quiet: bool):
    """Start a MeshCat viewer if asked; prints the URL the server actually bound."""
    if not show and record is None:
        return None
    from pneutrunk.cascade.viewer import ChainViewer

    viewer = ChainViewer(chain_model, record=record is not None)
    if show:
        print(f"MeshCat: {viewer.url}", file=sys.stderr if quiet else sys.stdout, flush=True)
    return viewer


def exit_on_sigterm() -> None:
    """Turn SIGTERM into ``SystemExit(143)`` so the log is closed and MeshCat is stopped.

    Python's default SIGTERM action ends the process without unwinding, which would leave
    the meshcat server (a child in its own session) running.
    """
    import signal
    import threading

    if threading.current_thread() is not threading.main_thread():
        return

    def handler(signum: int, frame: object) -> None:
        raise SystemExit(128 + signum)

    signal.signal(signal.SIGTERM, handler)


def load_chain_config(path: Path | None):
    """The config at ``path`` (a YAML file or ``default``), or the built-in default."""
    from pneutrunk.cascade.config import config_from_argument, default_config

    return default_config() if path is None else config_from_argument(path)


def run_demo_command(args: argparse.Namespace) -> int:
    """Run ``cascade demo``."""
    from pneutrunk.cascade.cli.cmd_run import report_fault
    from pneutrunk.cascade.demo import demo_goals, run_demo
    from pneutrunk.cascade.model import build_chain
    from pneutrunk.cascade.runtime.fault_policy import ChainFaultError
    from pneutrunk.cascade.runtime.runtime import Chain, RuntimeOptions

    exit_on_sigterm()
    config = load_chain_config(args.config)
    # A recording is rendered headless; only a live view runs on the wall clock.
    show = not args.no_viz and args.record is None
    viewer = None
    if show or args.record is not None:
        viewer = open_viewer(build_chain(config).model, show, args.record, args.json)
    plc = contextlib.ExitStack()   # the simulated PLC's child process, stopped in finally
    if args.adapter != "sim":
        from pneutrunk.cascade.cli.plc_child import simulated_plc

        config = plc.enter_context(simulated_plc(str(args.config or "default"), config,
                                                 args.adapter))
    try:
        chain = Chain(config, seed=args.seed, log_path=args.log, viewer=viewer,
                      realtime=show, options=RuntimeOptions(plant_seed=args.plant_seed))
    except BaseException:
        plc.close()
        raise
    for warning in chain.warnings:
        print(f"cascade demo: warning: {warning}", file=sys.stderr)
    bar = None
    try:
        with chain:
            goals = demo_goals(chain)
            bar = progress_bar(len(goals), "goals", enabled=not args.json)

            def progress(i: int, total: int, goal) -> None:
                bar.n = i
                bar.set_postfix_str(goal.label)
                bar.refresh()

            result = run_demo(chain, goals=goals, progress=progress)
            bar.n = len(goals)
            bar.refresh()
            bar.close()
            if args.record is not None:
                viewer.save_html(args.record)
            timing = chain.timing()
            chain.viewer = None  # the viewer outlives the chain: it serves the final scene
        code = print_demo_result(args, chain, config, result, timing)
        if show and not args.exit:
            serve_until_interrupted(viewer.url, sys.stderr if args.json else sys.stdout)
        return code
    except ChainFaultError as fault:
        return report_fault("demo", fault, args.json)
    finally:
        plc.close()
        if bar is not None:
            bar.close()
        if viewer is not None:
            viewer.close()


def serve_until_interrupted(url: str, stream) -> None:  # noqa: ANN001 - a text stream
    """Say that the viewer stays, then wait for Ctrl-C (KeyboardInterrupt, exit code 130)."""
    import time

    print(f"goals done; MeshCat keeps showing the final scene at {url} until Ctrl-C "
          "(--exit ends at once)", file=stream, flush=True)
    while True:
        time.sleep(3600.0)


def print_demo_result(args: argparse.Namespace, chain, config, result,  # noqa: ANN001
                      timing) -> int:  # noqa: ANN001
    """Print the demo's table (or JSON); returns the exit code."""
    from pneutrunk.cascade.demo import outcome_dict

    if args.json:
        print_json({"modules": chain.module_count,
                    "goals": [outcome_dict(g, o) for g, o in zip(result.goals, result.outcomes,
                                                                 strict=True)],
                    "timing": {"cycles": timing.cycles, "median_ms": round(timing.median_ms, 4),
                               "p99_ms": round(timing.p99_ms, 4), "overruns": timing.overruns},
                    "ok": result.ok})
    else:
        rows = []
        for g, o in zip(result.goals, result.outcomes, strict=True):
            ori = "-" if o.orientation_err_deg is None else f"{o.orientation_err_deg:.3f}"
            rows.append((g.label, type(g.goal).__name__.replace("Goal", "").lower(),
                         o.position_err_mm, ori, o.status,
                         " / ".join(f"{s:.1f}" for s in o.stiffness_bar)))
        print(f"Demo on {chain.module_count} simulated modules "
              f"({config.name}), errors measured on the twin after settling")
        print(format_table(("goal", "type", "error [mm]", "error [deg]", "status",
                            "P_agr per module [bar]"), rows))
        print(f"control cycle (resolver, FFvI, adapters): median {timing.median_ms:.3f} ms, "
              f"p99 {timing.p99_ms:.3f} ms, {timing.overruns} overruns of "
              f"{timing.period_ms:.1f} ms in {timing.cycles} cycles")
        if args.record is not None:
            print(f"recorded animation: {args.record}")
        if not result.ok:
            print("some goals did not end as expected", file=sys.stderr)
    return 0 if result.ok else 1
