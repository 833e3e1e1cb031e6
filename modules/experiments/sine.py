"""Experiment 2 (DESIGN 3.7, paper Table 6): tracking a sine on both axes.

``alpha_x = 10 sin(t)``, ``alpha_y = 10 sin(t + pi/2)`` [deg] (amplitude 10 deg, period
2 pi s, phases 0 and pi/2, bias 0). Each controller first holds the starting point
``(0, 10)`` (warm-up), then tracks; the first half period is not scored. Figures: RMS and
maximum of the total error, the lag that best explains the response, and the overshoot
of the response's extremes beyond the reference's (paper: PID lags about 0.7 s, FFvI
overshoots at the extremes but under 2 deg).
"""

from __future__ import annotations

import math
from pathlib import Path

from pneutrunk.modules.experiments.closed_loop import LoopRecord
from pneutrunk.modules.experiments.common import LABELS, Progress, Setup, scaled
from pneutrunk.modules.experiments.metrics import tracking_metrics
from pneutrunk.modules.experiments.report import (
    not_reproduced,
    pyplot,
    save_figure,
    update_summary,
    write_table,
)

NAME = "sine"
AMPLITUDE_DEG = 10.0
OMEGA_RAD_S = 1.0  # period 2 pi s
PHASES_RAD = (0.0, math.pi / 2)
STIFFNESS_BAR = 9.0
CONTROLLERS = ("ffvi", "pid")
PAPER_LAG_S = {"ffvi": None, "pid": 0.7}


#: The paper's claim behind each check (Table 6, Fig. 9).
CLAIMS = {
    "ffvi_rms_le_half_pid": "FFvI tracks the sine with at most half PID's RMS error",
    "ffvi_lag_le_0.2s": "FFvI follows the sine without PID's lag (at most 0.2 s)",
}


def reference(t: float) -> tuple[float, float]:
    """The Table 6 reference at time ``t`` [s] -> tilts [deg]."""
    return (AMPLITUDE_DEG * math.sin(OMEGA_RAD_S * t + PHASES_RAD[0]),
            AMPLITUDE_DEG * math.sin(OMEGA_RAD_S * t + PHASES_RAD[1]))


def run_controller(setup: Setup, name: str, warmup_s: float, periods: float, run_index: int,
                   progress: Progress | None = None) -> tuple[LoopRecord, dict]:
    """Warm up at the start point, track ``periods`` periods; returns record and figures."""
    loop = setup.loop_for(setup.controller(name, STIFFNESS_BAR), run_index)
    loop.run(warmup_s, lambda t: reference(0.0), progress=scaled(progress, 0.0, 0.2))
    period_s = 2 * math.pi / OMEGA_RAD_S
    record = loop.run(periods * period_s, reference, progress=scaled(progress, 0.2, 0.8))
    scored = record.window(0.5 * period_s, periods * period_s + 1.0)
    m = tracking_metrics(scored.time_s, scored.reference_deg, scored.tilt_deg)
    return record, {"rms_deg": m.rms_deg, "max_err_deg": m.max_err_deg, "lag_s": m.lag_s,
                    "rms_axis_deg": list(m.rms_axis_deg),
                    "peak_overshoot_deg": list(m.peak_overshoot_deg)}


def run(out_dir: Path, quick: bool = False, setup: Setup | None = None,
        progress: Progress | None = None) -> dict:
    """Run the experiment, write ``sine.md/.csv/.png`` and the ``sine`` summary section."""
    setup = setup or Setup()
    warmup_s, periods = (3.0, 1.5) if quick else (8.0, 3.0)
    records, results = {}, {}
    for i, name in enumerate(CONTROLLERS):
        records[name], results[name] = run_controller(
            setup, name, warmup_s, periods, 10 + i,
            scaled(progress, i / len(CONTROLLERS), 1 / len(CONTROLLERS)))
    rows = [[LABELS[n], r["rms_deg"], r["rms_axis_deg"][0], r["rms_axis_deg"][1],
             r["max_err_deg"], r["lag_s"], PAPER_LAG_S[n], r["peak_overshoot_deg"][0],
             r["peak_overshoot_deg"][1]] for n, r in results.items()]
    ratio = results["ffvi"]["rms_deg"] / results["pid"]["rms_deg"]
    notes = [f"Twin, P_agr {STIFFNESS_BAR:g} bar, {periods:g} periods scored after the "
             "first half period, true tilt. Paper (Table 6, Fig. 9): PID lags about 0.7 s; "
             "FFvI overshoots at the extremes, under 2 deg; no RMS figures are printed.",
             f"FFvI RMS / PID RMS = {ratio:.2f}.",
             *not_reproduced(evaluate_checks(results), CLAIMS)]
    write_table(out_dir, NAME, "Sine tracking (10 deg, period 2 pi s, phases 0 / pi/2)",
                ["controller", "RMS e_t [deg]", "RMS x [deg]", "RMS y [deg]",
                 "max e_t [deg]", "lag [s]", "paper lag [s]", "peak overshoot x [deg]",
                 "peak overshoot y [deg]"], rows, notes)
    _plot(out_dir / f"{NAME}.png", records)
    section = {name: results[name] for name in CONTROLLERS}
    update_summary(out_dir, NAME, section)
    return section


def _plot(path: Path, records: dict[str, LoopRecord]) -> None:
    plt = pyplot()
    fig, axes = plt.subplots(3, 1, figsize=(8, 8), sharex=True)
    first = next(iter(records.values()))
    for axis in (0, 1):
        axes[axis].plot(first.time_s, first.reference_deg[:, axis], "k--", label="reference")
        for name, rec in records.items():
            axes[axis].plot(rec.time_s, rec.tilt_deg[:, axis], label=LABELS[name])
        axes[axis].set_ylabel(f"alpha_{'xy'[axis]} [deg]")
        axes[axis].legend(loc="best", fontsize=8)
        axes[axis].grid(True, alpha=0.3)
    for name, rec in records.items():
        axes[2].plot(rec.time_s, rec.total_error_deg, label=LABELS[name])
    axes[2].set_ylabel("e_t [deg]")
    axes[2].set_xlabel("time [s]")
    axes[2].legend(loc="best", fontsize=8)
    axes[2].grid(True, alpha=0.3)
    fig.suptitle("Sine tracking, FFvI vs PID (twin)")
    save_figure(fig, path)


def evaluate_checks(section: dict) -> dict[str, bool]:
    """The issue's acceptance checks on a ``sine`` summary section."""
    ffvi, pid = section["ffvi"], section["pid"]
    return {"ffvi_rms_le_half_pid": bool(ffvi["rms_deg"] <= 0.5 * pid["rms_deg"]),
            "ffvi_lag_le_0.2s": bool(abs(ffvi["lag_s"]) <= 0.2)}


__all__ = ["evaluate_checks", "reference", "run"]
