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
                    "p1_bar,p2_bar,p3_bar and inside_validity (1: inside the model's "
                    "validity, 0: extrapolated) added. Every row is evaluated; --strict "
                    "refuses a table with rows outside the validity instead.")
    parser.add_argument("model", help="feed-forward model JSON (from cascade calibrate)")
    parser.add_argument("--input", required=True,
                        help="CSV with columns alpha_x_deg,alpha_y_deg,stiffness_bar")
    parser.add_argument("--output", required=True, help="CSV to write")
    parser.add_argument("--strict", action="store_true",
                        help="refuse (exit 2, naming the rows) if a reference lies outside the "
                             "model's validity")
    parser.add_argument("--allow-extrapolation", action="store_true",
                        help="accepted for old scripts: every row is evaluated by default")
    parser.add_argument("--json", action="store_true", help="print a JSON summary")
    parser.set_defaults(func=run_ff)


def run_ff(args: argparse.Namespace) -> int:
    """Run ``cascade ff``."""
    from pneutrunk.modules.calibration.feedforward import FeedForwardModel
    from pneutrunk.modules.calibration.pointcloud import DataFileError, load_reference_table

    model = FeedForwardModel.load(args.model)
    refs = load_reference_table(args.input)
    inside = model.validity.contains(refs.alpha_x_deg, refs.alpha_y_deg, refs.stiffness_bar)
    if args.strict and not inside.all():
        bad = refs.rows[~inside]
        listed = ", ".join(str(r) for r in bad[:10]) + (" ..." if bad.size > 10 else "")
        raise DataFileError(
            args.input, f"{bad.size} reference(s) outside the model's validity "
            f"({model.validity.describe()}) at row(s) {listed}; drop --strict to evaluate "
            "them anyway (marked inside_validity=0)", row=int(bad[0]))
    pressures = model.pressures_bar(refs.alpha_x_deg, refs.alpha_y_deg, refs.stiffness_bar)
    table = np.c_[refs.alpha_x_deg, refs.alpha_y_deg, refs.stiffness_bar, pressures,
                  inside.astype(float)]
    with open(args.output, "w", newline="") as handle:
        handle.write("alpha_x_deg,alpha_y_deg,stiffness_bar,p1_bar,p2_bar,p3_bar,"
                     "inside_validity\n")
        np.savetxt(handle, table, delimiter=",", fmt=["%.9g"] * 6 + ["%d"])
    outside = int((~inside).sum())
    summary = {"output": args.output, "rows": int(table.shape[0]),
               "inside_validity": int(inside.sum()), "outside_validity": outside,
               "inside_fraction": round(float(inside.mean()), 6),
               "validity": model.validity.describe(),
               "pressure_min_bar": float(pressures.min()),
               "pressure_max_bar": float(pressures.max())}
    if args.json:
        print_json(summary)
    else:
        print(f"wrote {table.shape[0]} rows to {args.output}: {summary['inside_validity']} "
              f"inside the validity, {outside} outside (inside_validity=0, extrapolated)")
    return 0
