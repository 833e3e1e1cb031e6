"""``cascade calibrate``: point cloud -> feed-forward model (paper 4.1), with an accuracy report."""

from __future__ import annotations

import argparse
import dataclasses
import json
import sys
from pathlib import Path

from pneutrunk.cascade.cli import Subcommands
from pneutrunk.cascade.cli.output import format_table, print_json, progress_bar

PAPER_COLUMNS = "alpha_x_deg,alpha_y_deg,p1_bar,p2_bar,p3_bar"


def register(subparsers: Subcommands) -> None:
    """Add ``calibrate``."""
    from pneutrunk.modules.calibration.algorithm1 import Algorithm1Params

    d = Algorithm1Params()
    d_region = _RegionDefaults()
    parser = subparsers.add_parser(
        "calibrate", help="fit a feed-forward model to a measured point cloud",
        description="Algorithm 1 over a reference grid at each aggregate level, a 2nd-order "
                    "surface per level and bellows, 7th-order polynomials of P_agr.")
    parser.add_argument("cloud", help="point cloud (.csv or .xlsx)")
    parser.add_argument("-o", "--output", required=True, help="model JSON to write")
    parser.add_argument("--columns", default=PAPER_COLUMNS,
                        help="the file's columns in order, from alpha_x_deg, alpha_y_deg, "
                             "p1_bar, p2_bar, p3_bar and skip (default: %(default)s); the lab's"
                             " files: p1_bar,p2_bar,p3_bar,alpha_x_deg,alpha_y_deg,skip")
    header = parser.add_mutually_exclusive_group()
    header.add_argument("--header", dest="header", action="store_const", const=True,
                        help="the first row is a header (default: detected)")
    header.add_argument("--no-header", dest="header", action="store_const", const=False,
                        help="the first row is data")
    parser.add_argument("--sheet", default="0", help="XLSX sheet name or 0-based number")
    parser.add_argument("--drop-invalid", action="store_true",
                        help="drop invalid rows (each is reported) instead of failing")
    parser.add_argument("--levels", default="3.6:15:0.6",
                        help="aggregate levels [bar]: START:STOP:STEP or a comma list "
                             "(default %(default)s; levels above the cloud are left out)")
    parser.add_argument("--grid-limit-deg", type=float, default=10.0,
                        help="reference grid spans +-this on both axes [deg]")
    parser.add_argument("--grid-step-deg", type=float, default=0.05,
                        help="reference grid step [deg]")
    parser.add_argument("--an-t-deg", type=float, default=d.an_t_deg, help="Algorithm 1 anT")
    parser.add_argument("--aggr-t-bar", type=float, default=d.aggr_t_bar,
                        help="Algorithm 1 aggrT")
    parser.add_argument("--increment-angle-deg", type=float, default=d.increment_angle_deg,
                        help="Algorithm 1 incrementAngle")
    parser.add_argument("--increment-pressure-bar", type=float,
                        default=d.increment_pressure_bar, help="Algorithm 1 incrementPressure")
    parser.add_argument("--acceptable-tol-deg", type=float, default=d.acceptable_tol_deg,
                        help="Algorithm 1 acceptableTol")
    parser.add_argument("--region-margin-deg", type=float, default=d_region.margin_deg,
                        help="shrink of each level's hull of the measured tilts, the validity "
                             "region [deg] (default %(default)s: half the lab's 1-deg sensor "
                             "step)")
    parser.add_argument("--region-window-bar", type=float, default=d_region.window_bar,
                        help="half width of the P_agr window of each level's hull [bar] "
                             "(default %(default)s: half the paper's level step)")
    parser.add_argument("--runs", choices=("consistent", "all"), default="consistent",
                        help="consistent: where the file holds several sweeps (a set point "
                             "measured again starts a new run) whose tilts disagree on the set "
                             "points they share, keep the later one and drop the earlier, each "
                             "dropped run reported; all: fit every row")
    parser.add_argument("--run-agreement-deg", type=float, default=d_region.agreement_deg,
                        help="largest RMS tilt difference per axis of two runs that agree "
                             "[deg] (default %(default)s: the lab's sensor step)")
    parser.add_argument("--report", help="write the accuracy report (JSON) here")
    parser.add_argument("--plots", help="directory for the PNG plots: Algorithm 1 vs model, and "
                                        "the validity region of each level over the cloud")
    parser.add_argument("--no-anfis", action="store_true",
                        help="leave the ANFIS baseline out of the report")
    parser.add_argument("--json", action="store_true", help="print a JSON summary")
    parser.set_defaults(func=run_calibrate)


class _RegionDefaults:
    """The region defaults, read when the parser is built (no import at module load)."""

    def __init__(self) -> None:
        from pneutrunk.modules.calibration.runs import DEFAULT_AGREEMENT_DEG
        from pneutrunk.modules.calibration.validity import DEFAULT_MARGIN_DEG, DEFAULT_WINDOW_BAR

        self.margin_deg = DEFAULT_MARGIN_DEG
        self.window_bar = DEFAULT_WINDOW_BAR
        self.agreement_deg = DEFAULT_AGREEMENT_DEG


def parse_levels(text: str) -> tuple[float, ...]:
    """``START:STOP:STEP`` or ``a,b,c`` -> levels [bar]."""
    from pneutrunk.modules.calibration.regression import level_range
    from pneutrunk.modules.errors import InvalidInputError

    try:
        if ":" in text:
            start, stop, step = (float(v) for v in text.split(":"))
            return level_range(start, stop, step)
        return tuple(float(v) for v in text.split(",") if v.strip())
    except ValueError:
        raise InvalidInputError("--levels", f"'{text}' is not START:STOP:STEP or a comma "
                                "list of numbers") from None


def _validity_summary(validity) -> dict:  # noqa: ANN001 - a calibration Validity
    region = validity.region
    out = {"p_agr_range_bar": list(validity.p_agr_range_bar),
           "tilt_x_range_deg": list(validity.tilt_x_range_deg),
           "tilt_y_range_deg": list(validity.tilt_y_range_deg)}
    if region is not None:
        out.update(region_levels=int(region.levels_bar.size), region_margin_deg=region.margin_deg,
                   region_window_bar=region.window_bar)
    return out


def _figures_line(label: str, fig) -> str:  # noqa: ANN001 - a report ValidityFigures
    trips = ", ".join(f"{lv} bar {t['rms_deg']} deg over {t['grid_points']} nodes"
                      for lv, t in fig.round_trip.items())
    return (f"{label} at P_agr {fig.p_agr_band_bar[0]:g}-{fig.p_agr_band_bar[1]:g} bar, "
            f"|alpha| <= {fig.tilt_limit_deg:g} deg: {fig.points}, {fig.inside_fraction:.1%} "
            f"inside the validity, mean |dP| {fig.mean_abs_error_bar:.3f} bar (max "
            f"{fig.max_abs_error_bar:.3f}); tilt round trip RMS (x, y) through a forward fit "
            f"of the same points: {trips}")


def run_calibrate(args: argparse.Namespace) -> int:
    """Run ``cascade calibrate``."""
    from pneutrunk.modules.calibration.algorithm1 import Algorithm1Params
    from pneutrunk.modules.calibration.pointcloud import load_point_cloud
    from pneutrunk.modules.calibration.regression import (
        CalibrationSettings,
        ReferenceGrid,
        calibrate,
    )
    from pneutrunk.modules.calibration.report import (
        build_report,
        plot_algorithm1_vs_model,
        plot_validity_regions,
    )
    from pneutrunk.modules.calibration.runs import select_consistent_runs

    sheet: str | int = int(args.sheet) if args.sheet.isdigit() else args.sheet
    cloud = load_point_cloud(args.cloud, args.columns, header=args.header,
                             drop_invalid=args.drop_invalid, sheet=sheet)
    for dropped in cloud.dropped:
        print(f"cascade calibrate: dropped {args.cloud} {dropped}", file=sys.stderr)
    all_rows = cloud
    runs = select_consistent_runs(cloud, args.run_agreement_deg)
    if args.runs == "consistent":
        cloud = runs.cloud
        for line in runs.messages():
            print(f"cascade calibrate: {args.cloud} {line} (--runs all keeps every row)",
                  file=sys.stderr)
    settings = CalibrationSettings(
        levels_bar=parse_levels(args.levels),
        grid=ReferenceGrid(-args.grid_limit_deg, args.grid_limit_deg, args.grid_step_deg),
        algorithm1=Algorithm1Params(args.an_t_deg, args.aggr_t_bar, args.increment_angle_deg,
                                    args.increment_pressure_bar, args.acceptable_tol_deg),
        region_margin_deg=args.region_margin_deg, region_window_bar=args.region_window_bar)
    bar = progress_bar(len(settings.levels_bar), "calibrate", enabled=not args.json)

    def progress(done: int, total: int) -> None:
        bar.total = total
        bar.n = done
        bar.refresh()

    result = calibrate(cloud, settings, progress)
    bar.close()
    model = dataclasses.replace(result.model, provenance={
        **result.model.provenance,
        "runs": {**runs.to_dict(), "selection": args.runs,
                 "rows_used": cloud.size, "rows_in_file": all_rows.size}})
    Path(args.output).parent.mkdir(parents=True, exist_ok=True)
    model.save(args.output)
    summary = {"output": args.output, "points": cloud.size, "dropped_rows": len(cloud.dropped),
               "runs_dropped": [r.to_dict() for r in runs.runs if r.number in runs.dropped]
               if args.runs == "consistent" else [],
               "validity": _validity_summary(model.validity),
               "levels_dropped_bar": list(result.dropped_levels_bar),
               "algorithm1_s": round(result.algorithm1_s, 3),
               "fitting_s": round(result.fitting_s, 3)}
    report = None
    if args.report:
        from pneutrunk.modules.calibration.anfis import AnfisSettings

        report = build_report(model, cloud, settings,
                              anfis=None if args.no_anfis else AnfisSettings(),
                              plot_dir=args.plots,
                              all_rows=all_rows if all_rows.size != cloud.size else None)
        Path(args.report).parent.mkdir(parents=True, exist_ok=True)
        Path(args.report).write_text(json.dumps(report.to_dict(), indent=1) + "\n")
        summary["report"] = args.report
        summary["plot"] = report.plot
    elif args.plots:
        summary["plot"] = str(plot_algorithm1_vs_model(
            model, cloud, Path(args.plots) / "algorithm1_vs_model.png", settings))
    if args.plots:
        summary["region_plot"] = str(plot_validity_regions(
            model, cloud, Path(args.plots) / "validity_regions.png"))
    if args.json:
        print_json(summary)
        return 0
    v = model.validity
    print(f"wrote {args.output}: {cloud.size} points, valid for P_agr "
          f"{v.p_agr_range_bar[0]:g}-{v.p_agr_range_bar[1]:g} bar, tilts inside the measured "
          f"region of each level (hull - {v.region.margin_deg:g} deg) within "
          f"{v.tilt_x_range_deg[0]:g}..{v.tilt_x_range_deg[1]:g} deg "
          f"(Algorithm 1 {result.algorithm1_s:.1f} s, fits {result.fitting_s:.2f} s)")
    if result.dropped_levels_bar:
        print("levels above the cloud's aggregate range, left out: "
              + ", ".join(f"{v:g}" for v in result.dropped_levels_bar))
    if report is not None:
        rows = []
        for b in report.bands:
            for name, err in (("feed-forward", b.ff), ("held out", b.ff_heldout),
                              ("ANFIS", b.anfis), ("ANFIS + P_agr", b.anfis_with_stiffness)):
                if err is None:
                    continue
                for k in range(3):
                    rows.append((f"{b.centre_bar:g} +- {b.half_width_bar:g}", name, k + 1,
                                 err.points, err.max_abs_bar[k], err.mean_abs_bar[k]))
        print(format_table(("P_agr [bar]", "model", "bellows", "points", "max |e| [bar]",
                            "mean |e| [bar]"), rows))
        for label, fig in (("rows calibrated on", report.validity_figures),
                           ("every row of the file", report.validity_figures_all_rows)):
            if fig is not None:
                print(_figures_line(label, fig))
        print(f"report written to {args.report}")
    if summary.get("plot"):
        print(f"plot written to {summary['plot']}")
    if summary.get("region_plot"):
        print(f"validity regions plotted in {summary['region_plot']}")
    return 0
