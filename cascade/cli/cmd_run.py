"""``cascade run CONFIG --pose X Y Z [...]``: one end-effector goal in closed loop.

``cascade run CONFIG --path PATH.yaml``: a planned path instead (:mod:`.cmd_plan`).
"""

from __future__ import annotations

import argparse
import math
import sys
from pathlib import Path

from pneutrunk.cascade.cli import Subcommands
from pneutrunk.cascade.cli.goal_args import add_goal_arguments, goal_from_args
from pneutrunk.cascade.cli.output import format_table, print_json

#: Exit code of a run a safety fault ended (``cascade run`` and ``cascade demo``): one line
#: on stderr says what faulted, when, and the fault policy applied to every module; the run
#: log holds every control cycle up to it and a ``fault`` record.
EXIT_FAULT = 3


def register(subparsers: Subcommands) -> None:
    """Add ``run``."""
    parser = subparsers.add_parser(
        "run", help="drive a configured chain to one end-effector goal",
        description="Resolve one goal on the chain of CONFIG and drive the simulated chain "
                    "to it in closed loop. With no --rpy-deg or --axis the goal is position "
                    "only. Exit code 0 when the goal is reached (or clamped: met with a "
                    "stiffness other than requested), 1 when it is unreachable or the closed "
                    "loop missed it, 2 on an invalid config or argument, 3 when a safety "
                    "fault ended the run (one line on stderr: what faulted, when, and the "
                    "config's fault_policy applied to every module; the run log keeps every "
                    "cycle up to the fault), 130 on Ctrl-C, 143 on SIGTERM.")
    parser.add_argument("config", type=Path,
                        help="chain YAML, or 'default' for the built-in 3 modules")
    add_goal_arguments(parser, required=False)
    parser.add_argument("--path", type=Path, metavar="PATH.yaml",
                        help="follow this planned path instead of one --pose goal: it is "
                             "checked first and refused (exit 1, nothing sent) when a sample "
                             "is out of reach")
    parser.add_argument("--lead-s", type=float, default=None, metavar="SECONDS",
                        help="with --path: resolve the reference this far ahead of the chain "
                             "time, to make up for the closed loop's lag [s]; without it, "
                             "the lag the modules' controllers and nominal profiles declare "
                             "(0 for none)")
    parser.add_argument("--timeout-s", type=float, default=15.0,
                        help="settling time allowed [s]")
    parser.add_argument("--viz", action="store_true", help="show the run in MeshCat")
    parser.add_argument("--record", type=Path, metavar="FILE.html",
                        help="save the run as a static HTML animation")
    parser.add_argument("--log", type=Path, metavar="FILE.jsonl", help="write the run log")
    parser.add_argument("--json", action="store_true", help="print one JSON object")
    parser.set_defaults(func=run_command)


def run_command(args: argparse.Namespace) -> int:
    """Run ``cascade run``."""
    import numpy as np

    from pneutrunk.cascade.cli.cmd_demo import exit_on_sigterm, load_chain_config, open_viewer
    from pneutrunk.cascade.demo import outcome_dict
    from pneutrunk.cascade.model import build_chain
    from pneutrunk.cascade.runtime.fault_policy import ChainFaultError
    from pneutrunk.cascade.runtime.runtime import Chain
    from pneutrunk.modules.errors import InvalidInputError

    if not (math.isfinite(args.timeout_s) and args.timeout_s > 0):
        raise InvalidInputError("--timeout-s", "must be a positive number of seconds")
    exit_on_sigterm()
    if (args.pose is None) == (args.path is None):
        raise InvalidInputError("--pose/--path", "give exactly one of --pose and --path")
    config = load_chain_config(args.config)
    if args.path is not None:
        from pneutrunk.cascade.cli.cmd_plan import run_path

        try:
            return run_path(args, config)
        except ChainFaultError as fault:
            return report_fault("run", fault, args.json)
    goal = goal_from_args(args)
    viewer = None
    if args.viz or args.record is not None:
        viewer = open_viewer(build_chain(config).model, args.viz, args.record, args.json)
    chain = Chain(config, log_path=args.log, viewer=viewer, realtime=args.viz)
    for warning in chain.warnings:
        print(f"cascade run: warning: {warning}", file=sys.stderr)
    try:
        with chain:
            chain.home()
            outcome = chain.move_to(goal, timeout_s=args.timeout_s, label="run")
            if args.record is not None:
                viewer.save_html(args.record)
            tilts_deg = np.degrees(chain.true_tilts_rad())
            targets_deg = np.degrees(chain.reference_tilts_rad)
    except ChainFaultError as fault:
        return report_fault("run", fault, args.json)
    finally:
        if viewer is not None:
            viewer.close()
    modules = [{"alpha_x_deg": round(float(targets_deg[k, 0]), 4),
                "alpha_y_deg": round(float(targets_deg[k, 1]), 4),
                "measured_alpha_x_deg": round(float(tilts_deg[k, 0]), 4),
                "measured_alpha_y_deg": round(float(tilts_deg[k, 1]), 4),
                "stiffness_bar": round(outcome.stiffness_bar[k], 3),
                "pressures_bar": [round(float(p), 4) for p in chain.readback_bar[k]]}
               for k in range(chain.module_count)]
    if args.json:
        print_json({**outcome_dict(None, outcome), "modules": modules})
    else:
        ori = "-" if outcome.orientation_err_deg is None else \
            f"{outcome.orientation_err_deg:.3f} deg"
        print(f"status: {outcome.status} (resolver: {outcome.resolver_status}); error "
              f"{outcome.position_err_mm:.3f} mm, {ori}; settled: {outcome.settled}")
        print(format_table(("module", "alpha_x [deg]", "alpha_y [deg]", "P_agr [bar]",
                            "pressures [bar]"),
                           [(k + 1, m["measured_alpha_x_deg"], m["measured_alpha_y_deg"],
                             m["stiffness_bar"], " ".join(f"{p:.2f}" for p in m["pressures_bar"]))
                            for k, m in enumerate(modules)]))
    return 0 if outcome.status in ("reached", "clamped") else 1


def report_fault(command: str, error, as_json: bool) -> int:
    """Say in one line on stderr (and in the JSON object) why a fault ended the run.

    Args:
        command: The subcommand's name.
        error: The :class:`~pneutrunk.cascade.runtime.fault_policy.ChainFaultError`.
        as_json: Also print the fault as one JSON object on stdout.

    Returns:
        :data:`EXIT_FAULT`.
    """
    fault = error.fault
    print(f"cascade {command}: {error}", file=sys.stderr)
    if as_json:
        print_json({"status": "fault", "reason": str(error), "t_s": round(fault.time_s, 6),
                    "fault_policy": fault.policy,
                    "faults": [{"module": f.module, "code": f.code, "message": f.message}
                               for f in fault.origin]})
    return EXIT_FAULT
