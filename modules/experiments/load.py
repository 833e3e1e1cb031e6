"""Experiment 4 (DESIGN 3.7, paper section 6, Table 8): holding (0, 0) under a moving load.

The two-axis load rig (:mod:`pneutrunk.modules.experiments.load_rig`) moves its masses across the
top plate at 10, 30, 50 and 70 mm/s while FFvI holds (0, 0) deg at an aggregate pressure of
6, 9, 12 and 15 bar, once with the I part on (FFvI) and once off (feed-forward alone).
Each of the 16 cases is scored by the maximum total tilt error ``e_t`` during one full
motion (centre -> end -> other end -> centre), after a warm-up with the rig at the centre.
"""

from __future__ import annotations

from pathlib import Path

import numpy as np

from pneutrunk.modules.experiments.closed_loop import LoopRecord
from pneutrunk.modules.experiments.common import Progress, Setup, scaled
from pneutrunk.modules.experiments.load_rig import LoadRig
from pneutrunk.modules.experiments.report import (
    not_reproduced,
    pyplot,
    save_figure,
    update_summary,
    write_table,
)

NAME = "load"
SPEEDS_MM_S = (10.0, 30.0, 50.0, 70.0)
STIFFNESS_BAR = (6.0, 9.0, 12.0, 15.0)
#: Paper Table 8: (speed, stiffness) -> (I on, I off) maximum total error [deg].
PAPER = {
    (10.0, 6.0): (0.93, 3.57), (30.0, 6.0): (0.66, 4.29), (50.0, 6.0): (1.52, 3.48),
    (70.0, 6.0): (1.51, 6.18), (10.0, 9.0): (0.31, 3.84), (30.0, 9.0): (0.62, 3.75),
    (50.0, 9.0): (1.02, 3.66), (70.0, 9.0): (1.05, 6.82), (10.0, 12.0): (0.28, 2.78),
    (30.0, 12.0): (0.60, 2.58), (50.0, 12.0): (0.88, 3.17), (70.0, 12.0): (1.15, 5.42),
    (10.0, 15.0): (0.52, 2.74), (30.0, 15.0): (0.63, 2.68), (50.0, 15.0): (0.87, 3.24),
    (70.0, 15.0): (1.14, 3.44),
}
PAPER_MEAN = (0.86, 3.85)
#: The paper's claim behind each check (Table 8).
CLAIMS = {"mean_i_on_le_0.3_i_off": "the I part cuts the mean worst error under the moving "
                                    "load to at most 0.3 of the feed-forward alone's"}


def run_case(setup: Setup, controller: str, speed_mm_s: float, stiffness_bar: float,
             warmup_s: float, max_motion_s: float | None, run_index: int,
             progress: Progress | None = None) -> tuple[LoopRecord, float]:
    """One case; returns the motion's record and its maximum total error [deg]."""
    rig = LoadRig(speed_m_s=speed_mm_s / 1000.0)
    loop = setup.loop_for(setup.controller(controller, stiffness_bar), run_index)
    hold = lambda t: (0.0, 0.0)  # noqa: E731
    loop.run(warmup_s, hold, disturbance=rig.disturbance(start_s=float("inf")),
             progress=scaled(progress, 0.0, 0.2))
    duration = rig.duration_s + 0.5
    if max_motion_s is not None:
        duration = min(duration, max_motion_s)
    record = loop.run(duration, hold, disturbance=rig.disturbance(0.0),
                      progress=scaled(progress, 0.2, 0.8))
    return record, float(np.max(record.total_error_deg))


def run(out_dir: Path, quick: bool = False, setup: Setup | None = None,
        progress: Progress | None = None) -> dict:
    """Run all 16 cases with I on and off; write ``load.md/.csv/.png`` and the summary."""
    setup = setup or Setup()
    warmup_s, max_motion_s = (1.0, 1.0) if quick else (6.0, None)
    cases, records = [], {}
    total = len(SPEEDS_MM_S) * len(STIFFNESS_BAR) * 2
    done = 0
    for stiffness in STIFFNESS_BAR:
        for speed in SPEEDS_MM_S:
            result = {"speed_mm_s": speed, "stiffness_bar": stiffness}
            for controller, key in (("ffvi", "i_on_max_deg"), ("ff", "i_off_max_deg")):
                record, worst = run_case(setup, controller, speed, stiffness, warmup_s,
                                         max_motion_s, 40 + done,
                                         scaled(progress, done / total, 1 / total))
                result[key] = worst
                records[controller, speed, stiffness] = record
                done += 1
            cases.append(result)
    mean_on = float(np.mean([c["i_on_max_deg"] for c in cases]))
    mean_off = float(np.mean([c["i_off_max_deg"] for c in cases]))
    rows = [[f"{c['speed_mm_s']:g}", f"{c['stiffness_bar']:g}", c["i_on_max_deg"],
             PAPER[c["speed_mm_s"], c["stiffness_bar"]][0], c["i_off_max_deg"],
             PAPER[c["speed_mm_s"], c["stiffness_bar"]][1]] for c in cases]
    rows.append(["mean", "", mean_on, PAPER_MEAN[0], mean_off, PAPER_MEAN[1]])
    rig = LoadRig()
    truncated = f" (quick mode: motion truncated to {max_motion_s:g} s)" if quick else ""
    notes = [f"Twin holding (0, 0) deg; rig: moving axis {rig.axis_mass_kg * 1000:g} g, load "
             f"{rig.load_mass_kg * 1000:g} g, travel +-{rig.half_travel_m * 1000:g} mm, "
             f"acceleration {rig.accel_m_s2:g} m/s^2, CoM heights {rig.axis_height_m:g} / "
             f"{rig.load_height_m:g} m (assumed); maximum of the true total error over one "
             f"full motion{truncated}.",
             f"mean I on / mean I off = {mean_on / mean_off:.2f} (paper "
             f"{PAPER_MEAN[0] / PAPER_MEAN[1]:.2f}).",
             *not_reproduced(evaluate_checks({"mean_i_on_deg": mean_on,
                                              "mean_i_off_deg": mean_off}), CLAIMS)]
    write_table(out_dir, NAME, "Maximum total error under the moving load [deg]",
                ["speed [mm/s]", "P_agr [bar]", "I on", "paper", "I off", "paper"], rows, notes)
    _plot(out_dir / f"{NAME}.png", records)
    section = {"cases": cases, "mean_i_on_deg": mean_on, "mean_i_off_deg": mean_off}
    update_summary(out_dir, NAME, section)
    return section


def _plot(path: Path, records: dict[tuple[str, float, float], LoopRecord]) -> None:
    plt = pyplot()
    fig, axes = plt.subplots(3, 2, figsize=(10, 9))
    slow, fast = SPEEDS_MM_S[0], SPEEDS_MM_S[-1]
    for col, speed in enumerate((slow, fast)):
        rec = records["ffvi", speed, STIFFNESS_BAR[0]]
        axes[0, col].plot(rec.time_s, rec.disturbance_torque_nm[:, 0], label="about x")
        axes[0, col].plot(rec.time_s, rec.disturbance_torque_nm[:, 1], label="about y")
        axes[0, col].set_title(f"disturbance torque, {speed:g} mm/s")
        axes[0, col].set_ylabel("torque [N m]")
        axes[0, col].legend(fontsize=8)
    for row, stiffness in enumerate((STIFFNESS_BAR[0], STIFFNESS_BAR[-1]), start=1):
        for col, speed in enumerate((slow, fast)):
            ax = axes[row, col]
            for controller, label in (("ffvi", "I on"), ("ff", "I off")):
                rec = records[controller, speed, stiffness]
                ax.plot(rec.time_s, rec.total_error_deg, label=label)
            ax.set_title(f"{speed:g} mm/s, {stiffness:g} bar")
            ax.set_ylabel("e_t [deg]")
            ax.legend(fontsize=8)
    for ax in axes.flat:
        ax.grid(True, alpha=0.3)
        ax.set_xlabel("time [s]")
    fig.suptitle("Holding (0, 0) under the moving load: I part on vs off (twin)")
    save_figure(fig, path)


def evaluate_checks(section: dict) -> dict[str, bool]:
    """``mean_i_on_deg <= 0.3 mean_i_off_deg``."""
    return {"mean_i_on_le_0.3_i_off":
            bool(section["mean_i_on_deg"] <= 0.3 * section["mean_i_off_deg"])}
