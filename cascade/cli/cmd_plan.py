"""``cascade plan CONFIG --path PATH.yaml``: time a path and check it before the robot moves.

Also the path half of ``cascade run CONFIG --path PATH.yaml`` (:func:`run_path`): the path is
planned and checked first; a path that is refused writes no command (its run log, with
``--log``, holds the header, a ``path_refused`` record and the end record, no sample); a
feasible one is followed in closed loop after the point-to-point move to its start.
"""

from __future__ import annotations

import argparse
import math
import sys
from pathlib import Path

from pneutrunk.cascade.cli import EXIT_FAILURE, EXIT_OK, Subcommands
from pneutrunk.cascade.cli.output import format_table, print_json


def register(subparsers: Subcommands) -> None:
    """Add ``plan``."""
    parser = subparsers.add_parser(
        "plan", help="time a tip path under its limits and check it before anything moves",
        description="Plan PATH.yaml on the chain of CONFIG from its home pose: time it "
                    "(ruckig, under the tip speed, acceleration and jerk, the tilt rate and "
                    "the P_agr rates of the path's limits), resolve every task-period sample "
                    "warm-started from the previous one, and report the duration, the peak "
                    "rates and whether every sample is reachable. Exit code 0 when the path "
                    "is feasible, 1 when it is refused (the first sample out of reach is "
                    "named with its waypoint and residual), 2 on an invalid config or path.")
    parser.add_argument("config", type=Path,
                        help="chain YAML, or 'default' for the built-in 3 modules")
    parser.add_argument("--path", type=Path, required=True, metavar="PATH.yaml",
                        help="the path file (see examples/paths/)")
    parser.add_argument("--json", action="store_true", help="print one JSON object")
    parser.set_defaults(func=plan_command)


def plan_dict(planned) -> dict:  # noqa: ANN001 - a pneutrunk.planners.plan.Plan
    """The JSON view of a plan (mm, degrees at the edge)."""
    peaks, limits = planned.peaks, planned.limits
    refused = planned.infeasible
    return {
        "path": planned.spec.name,
        "feasible": planned.feasible,
        "duration_s": round(planned.duration_s, 4),
        "samples": int(planned.samples.time_s.size),
        "planning_ms": round(planned.planning_time_s * 1e3, 2),
        "retimes": planned.retimes,
        "approach_mm": None if planned.approach is None
        else [round(v * 1e3, 4) for v in planned.approach.position_m],
        "peak_tip_speed_mm_s": round(peaks.tip_speed_m_s * 1e3, 4),
        "peak_tilt_rate_deg_s": [round(math.degrees(v), 4) for v in peaks.tilt_rate_rad_s],
        "peak_p_agr_rise_bar_s": [round(float(v), 4) for v in peaks.p_agr_rise_bar_s],
        "peak_p_agr_fall_bar_s": [round(float(v), 4) for v in peaks.p_agr_fall_bar_s],
        "limits": {"speed_mm_s": limits.tip_speed_m_s * 1e3,
                   "acceleration_mm_s2": limits.tip_acceleration_m_s2 * 1e3,
                   "jerk_mm_s3": limits.tip_jerk_m_s3 * 1e3,
                   "tilt_rate_deg_s": math.degrees(limits.tilt_rate_rad_s),
                   "p_agr_rise_bar_s": limits.p_agr_rise_rate_bar_s,
                   "p_agr_fall_bar_s": limits.p_agr_fall_rate_bar_s},
        "infeasible": None if refused is None else {
            "time_s": round(refused.time_s, 4), "waypoint_index": refused.waypoint_index,
            "waypoint": refused.waypoint, "status": refused.status,
            "position_residual_mm": round(refused.position_residual_mm, 4),
            "orientation_residual_deg": None if refused.orientation_residual_deg is None
            else round(refused.orientation_residual_deg, 4),
            "detail": refused.detail},
    }


def _print_plan(planned) -> None:  # noqa: ANN001 - a Plan
    out = plan_dict(planned)
    verdict = "feasible" if planned.feasible else f"refused: {planned.infeasible.detail}"
    print(f"path {out['path']}: {verdict}")
    print(f"duration {out['duration_s']:.2f} s, {out['samples']} samples resolved in "
          f"{out['planning_ms']:.0f} ms; peak tip speed {out['peak_tip_speed_mm_s']:.2f} mm/s "
          f"(limit {out['limits']['speed_mm_s']:.1f})")
    print(format_table(
        ("module", "peak tilt rate [deg/s]", "peak P_agr rise [bar/s]", "peak P_agr fall [bar/s]"),
        [(k + 1, rate, rise, fall) for k, (rate, rise, fall) in enumerate(zip(
            out["peak_tilt_rate_deg_s"], out["peak_p_agr_rise_bar_s"],
            out["peak_p_agr_fall_bar_s"], strict=True))]))


def _plan(chain, spec):  # noqa: ANN001, ANN202 - a Chain and a PathSpec -> Plan
    from pneutrunk.planners.plan import plan

    return plan(spec, chain.resolver, chain.reference_tilts_rad, chain.stiffness_target_bar,
                chain.task_every * chain.control_period_s)


def plan_command(args: argparse.Namespace) -> int:
    """Run ``cascade plan``."""
    from pneutrunk.cascade.cli.cmd_demo import load_chain_config
    from pneutrunk.cascade.runtime.runtime import Chain
    from pneutrunk.planners.path_file import load_path

    config = load_chain_config(args.config)
    spec = load_path(args.path)
    chain = Chain(config)   # never started: nothing is sent to any module
    try:
        planned = _plan(chain, spec)
    finally:
        chain.close("planned only")
    if args.json:
        print_json(plan_dict(planned))
    else:
        _print_plan(planned)
    return EXIT_OK if planned.feasible else EXIT_FAILURE


def _refuse(chain, planned, as_json: bool) -> int:  # noqa: ANN001 - a Chain and a Plan
    """Log the refusal (no command was written), close the chain, report; exit code 1."""
    if chain.log is not None:
        refused = dict(plan_dict(planned)["infeasible"])
        refused["sample_time_s"] = refused.pop("time_s")
        chain.log.event("path_refused", chain.time_s, **refused)
    chain.close(f"refused: {planned.infeasible.detail}")
    if as_json:
        print_json({"status": "refused", "plan": plan_dict(planned)})
    else:
        print(f"cascade run: path refused before any command: {planned.infeasible.detail}",
              file=sys.stderr)
    return EXIT_FAILURE


def run_path(args: argparse.Namespace, config) -> int:  # noqa: ANN001 - a ChainConfig
    """``cascade run CONFIG --path PATH.yaml``: plan, check, approach, follow, report.

    Returns:
        0 when the chain followed the path and settled on its end within 2 mm (1 deg), 1
        when the path was refused (nothing moved) or the closed loop missed it.
    """
    from pneutrunk.cascade.cli.cmd_demo import open_viewer
    from pneutrunk.cascade.model import build_chain
    from pneutrunk.cascade.runtime.runtime import Chain, RuntimeOptions
    from pneutrunk.modules.errors import InvalidInputError
    from pneutrunk.planners.path_file import load_path

    spec = load_path(args.path)
    viewer = None
    if args.viz or args.record is not None:
        viewer = open_viewer(build_chain(config).model, args.viz, args.record, args.json)
    if args.lead_s is not None and not (math.isfinite(args.lead_s) and 0.0 <= args.lead_s <= 2.0):
        raise InvalidInputError("--lead-s", "must be a number of seconds in [0, 2]")
    chain = Chain(config, log_path=args.log, viewer=viewer, realtime=args.viz,
                  options=RuntimeOptions(reference_lead_s=args.lead_s))
    for warning in chain.warnings:
        print(f"cascade run: warning: {warning}", file=sys.stderr)
    planned = _plan(chain, spec)          # from home, before anything is started
    if not planned.feasible:
        return _refuse(chain, planned, args.json)
    with chain:
        chain.home()
        approach = None
        if planned.approach is not None:
            approach = chain.move_to(planned.approach, timeout_s=args.timeout_s,
                                     label="approach")
            if approach.status not in ("reached", "clamped"):
                print(f"cascade run: the approach to the path's start ended "
                      f"{approach.status} ({approach.position_err_mm:.2f} mm)", file=sys.stderr)
                return EXIT_FAILURE
            planned = _plan(chain, planned.spec)   # from where the approach ended
            if not planned.feasible:
                print(f"cascade run: path refused after the approach: "
                      f"{planned.infeasible.detail}", file=sys.stderr)
                return EXIT_FAILURE
        outcome = chain.follow(planned.reference, label=spec.name,
                               settle_timeout_s=args.timeout_s)
        if args.record is not None:
            viewer.save_html(args.record)
    result = {"status": outcome.status, "path": spec.name, "lead_s": chain.reference_lead.lead_s,
              "duration_s": round(outcome.duration_s, 4),
              "tracking_rms_mm": round(outcome.tracking_rms_mm, 4),
              "tracking_max_mm": round(outcome.tracking_max_mm, 4),
              "orientation_max_deg": None if outcome.orientation_max_deg is None
              else round(outcome.orientation_max_deg, 4),
              "final_position_err_mm": round(outcome.final_position_err_mm, 4),
              "settled": outcome.settled,
              "peak_tip_speed_mm_s": round(outcome.peak_tip_speed_mm_s, 3),
              "pressure_min_bar": round(outcome.pressure_range_bar[0], 4),
              "pressure_max_bar": round(outcome.pressure_range_bar[1], 4),
              "faults": list(outcome.faults),
              "approach_err_mm": None if approach is None
              else round(approach.position_err_mm, 4),
              "plan": plan_dict(planned)}
    if args.json:
        print_json(result)
    else:
        print(f"status: {outcome.status}; tracking RMS {outcome.tracking_rms_mm:.2f} mm, max "
              f"{outcome.tracking_max_mm:.2f} mm over {outcome.duration_s:.2f} s; end error "
              f"{outcome.final_position_err_mm:.3f} mm; settled: {outcome.settled}")
    return EXIT_OK if outcome.status == "followed" else EXIT_FAILURE
