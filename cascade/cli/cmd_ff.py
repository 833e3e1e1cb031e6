"""``cascade ff``: batch evaluation of a feed-forward model (tables for a PLC)."""

from __future__ import annotations

import argparse

import numpy as np

from pneutrunk.cascade.cli import Subcommands
from pneutrunk.cascade.cli.output import print_json


def register(subparsers: Subcommands) -> None:
    """Add ``ff``."""
    parser = subparsers.add_parser(
        "ff", help="evaluate a feed-forward model on a table of references",
        description="Reads alpha_x_deg,alpha_y_deg,stiffness_bar rows; writes them with "
                    "p1_bar,p2_bar,p3_bar added.")
    parser.add_argument("model", help="feed-forward model JSON (from cascade calibrate)")
    parser.add_argument("--input", required=True,
                        help="CSV with columns alpha_x_deg,alpha_y_deg,stiffness_bar")
    parser.add_argument("--output", required=True, help="CSV to write")
    parser.add_argument("--allow-extrapolation", action="store_true",
                        help="evaluate references outside the model's validity too")
    parser.add_argument("--json", action="store_true", help="print a JSON summary")
    parser.set_defaults(func=run_ff)


def run_ff(args: argparse.Namespace) -> int:
    """Run ``cascade ff``."""
    from pneutrunk.modules.calibration.feedforward import FeedForwardModel
    from pneutrunk.modules.calibration.pointcloud import DataFileError, load_reference_table

    model = FeedForwardModel.load(args.model)
    refs = load_reference_table(args.input)
    inside = model.validity.contains(refs.alpha_x_deg, refs.alpha_y_deg, refs.stiffness_bar)
    if not args.allow_extrapolation and not inside.all():
        bad = refs.rows[~inside]
        v = model.validity
        listed = ", ".join(str(r) for r in bad[:10]) + (" ..." if bad.size > 10 else "")
        raise DataFileError(
            args.input, f"{bad.size} reference(s) outside the model's validity (P_agr "
            f"{v.p_agr_range_bar[0]:g}-{v.p_agr_range_bar[1]:g} bar, alpha_x "
            f"{v.tilt_x_range_deg[0]:g}..{v.tilt_x_range_deg[1]:g} deg, alpha_y "
            f"{v.tilt_y_range_deg[0]:g}..{v.tilt_y_range_deg[1]:g} deg) at row(s) {listed}; "
            "pass --allow-extrapolation to evaluate them anyway", row=int(bad[0]))
    pressures = model.pressures_bar(refs.alpha_x_deg, refs.alpha_y_deg, refs.stiffness_bar)
    table = np.c_[refs.alpha_x_deg, refs.alpha_y_deg, refs.stiffness_bar, pressures]
    with open(args.output, "w", newline="") as handle:
        handle.write("alpha_x_deg,alpha_y_deg,stiffness_bar,p1_bar,p2_bar,p3_bar\n")
        np.savetxt(handle, table, delimiter=",", fmt="%.9g")
    summary = {"output": args.output, "rows": int(table.shape[0]),
               "outside_validity": int((~inside).sum()),
               "pressure_min_bar": float(pressures.min()),
               "pressure_max_bar": float(pressures.max())}
    if args.json:
        print_json(summary)
    else:
        note = f" ({summary['outside_validity']} outside the validity)" \
            if summary["outside_validity"] else ""
        print(f"wrote {table.shape[0]} rows to {args.output}{note}")
    return 0
