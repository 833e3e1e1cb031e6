"""Experiment 3 (DESIGN 3.7, paper Fig. 10): changing the stiffness while holding a tilt.

FFvI holds (10, 5) deg while the aggregate-pressure request goes 3 -> 6 -> 9 -> 12 -> 15
bar, once in sharp steps and once along minimum-jerk ramps of ``RAMP_S``. Each change is
scored by the maximum tilt error from the change until the next one (paper: at most 1.3 deg
in x and 1.65 deg in y, at 12 -> 15 bar, with sharp steps).

Reachability. On the twin not every level can hold (10, 5): with 0-5 bar per bellows the
tilt needs pressure differences that fix the aggregate pressure within a band (and 15 bar
means all three bellows at 5 bar, i.e. zero tilt, on any module). The band is computed
from the twin's statics and reported; the experiment is repeated with five levels spread
over that band (``twin_feasible``), which isolates the effect the paper discusses (the
bellows not changing pressure in sync) from unreachable requests.
"""

from __future__ import annotations

from pathlib import Path

import numpy as np
from scipy.optimize import least_squares

from pneutrunk.modules.experiments.closed_loop import LoopRecord
from pneutrunk.modules.experiments.common import Progress, Setup, scaled
from pneutrunk.modules.experiments.report import (
    not_reproduced,
    pyplot,
    save_figure,
    update_summary,
    write_table,
)
from pneutrunk.modules.twin.module_twin import ModuleTwin

NAME = "stiffness"
TILT_DEG = (10.0, 5.0)
LEVELS_BAR = (3.0, 6.0, 9.0, 12.0, 15.0)
RAMP_S = 3.0
PAPER_MAX_ERR_DEG = {(12.0, 15.0): (1.3, 1.65)}
#: The paper's claim behind each check (Fig. 10, section 5).
CLAIMS = {
    "paper_ramp_halves_step": "ramping the stiffness at least halves the sharp steps' worst "
                              "tilt error (paper schedule)",
    "twin_feasible_ramp_halves_step": "ramping the stiffness at least halves the sharp steps' "
                                      "worst tilt error (levels the twin can hold)",
}


def reachable(twin: ModuleTwin, tilt_deg: tuple[float, float], stiffness_bar: float,
              tolerance_deg: float = 0.1) -> bool:
    """Whether some pressures in ``[0, p_max]`` summing to ``stiffness_bar`` hold the tilt.

    Solved on the twin's statics (two free pressures, the third fixed by the sum).
    """
    p_max = twin.profile.pressure_max_bar
    target = np.asarray(tilt_deg, float)

    def residual(x: np.ndarray) -> np.ndarray:
        p = np.array([x[0], x[1], stiffness_bar - x[0] - x[1]])
        inside = np.clip(p, 0.0, p_max)
        return np.r_[twin.static_tilts_deg(inside) - target, 20.0 * (p - inside)]

    s = stiffness_bar
    best = min((least_squares(residual, x0, diff_step=1e-3, max_nfev=60)
                for x0 in ((s / 3, s / 3), (s / 2, s / 4), (s / 4, s / 2), (0.6 * s, 0.3 * s))),
               key=lambda r: r.cost)
    return bool(np.max(np.abs(residual(best.x))) <= tolerance_deg)


def reachable_band(twin: ModuleTwin, tilt_deg: tuple[float, float],
                   step_bar: float = 0.25) -> tuple[float, float] | None:
    """Smallest and largest reachable aggregate pressure at the tilt (grid ``step_bar``)."""
    grid = np.arange(step_bar, 3 * twin.profile.pressure_max_bar + 1e-9, step_bar)
    ok = [s for s in grid if reachable(twin, tilt_deg, float(s))]
    return (float(min(ok)), float(max(ok))) if ok else None


def run_schedule(setup: Setup, levels_bar: tuple[float, ...], ramp_s: float, warmup_s: float,
                 hold_s: float, run_index: int,
                 progress: Progress | None = None) -> tuple[LoopRecord, list[dict]]:
    """Hold the tilt through the level changes; returns the record and per-change errors."""
    loop = setup.loop_for(setup.controller("ffvi", levels_bar[0]), run_index)
    loop.run(warmup_s, lambda t: TILT_DEG, progress=scaled(progress, 0.0, 0.3))

    def change(level: float):
        return lambda t, ctrl: ctrl.set_stiffness(level, ramp_s)

    events = [((i + 1) * hold_s, change(level)) for i, level in enumerate(levels_bar[1:])]
    record = loop.run(len(levels_bar) * hold_s, lambda t: TILT_DEG, events,
                      progress=scaled(progress, 0.3, 0.7))
    changes = []
    for i in range(1, len(levels_bar)):
        w = record.window(i * hold_s, (i + 1) * hold_s)
        err = np.abs(w.error_deg)
        changes.append({"from_bar": levels_bar[i - 1], "to_bar": levels_bar[i],
                        "max_err_deg": float(np.max(w.total_error_deg)),
                        "max_err_x_deg": float(err[:, 0].max()),
                        "max_err_y_deg": float(err[:, 1].max()),
                        "used_bar": float(w.stiffness_bar[-1]),
                        "pressure_sum_bar": float(w.pressure_bar[-1].sum())})
    return record, changes


def run(out_dir: Path, quick: bool = False, setup: Setup | None = None,
        progress: Progress | None = None) -> dict:
    """Run the experiment, write ``stiffness.md/.csv/.png`` and the summary section."""
    setup = setup or Setup()
    warmup_s, hold_s = (4.0, 4.0) if quick else (10.0, 6.0)
    ramp_s = min(RAMP_S, 0.5 * hold_s)
    probe = ModuleTwin(setup.plant_profile)
    band = reachable_band(probe, TILT_DEG, 2.5 if quick else 0.25)
    if progress:
        progress(0.1)
    schedules = {"paper": LEVELS_BAR}
    if band is not None and band[1] - band[0] > 1.0:
        lo, hi = band[0] + 0.25, band[1] - 0.25
        schedules["twin_feasible"] = tuple(float(v) for v in np.round(np.linspace(lo, hi, 5), 2))
    records: dict[tuple[str, str], LoopRecord] = {}
    results: dict[str, dict[str, list[dict]]] = {}
    runs = [(s, mode) for s in schedules for mode in ("step", "ramp")]
    for i, (schedule, mode) in enumerate(runs):
        records[schedule, mode], changes = run_schedule(
            setup, schedules[schedule], ramp_s if mode == "ramp" else 0.0, warmup_s, hold_s,
            20 + i, scaled(progress, 0.1 + 0.9 * i / len(runs), 0.9 / len(runs)))
        for c in changes:
            c["reachable_on_twin"] = band is not None and band[0] <= c["to_bar"] <= band[1]
        results.setdefault(schedule, {})[mode] = changes
    rows = []
    for schedule, modes in results.items():
        for mode, changes in modes.items():
            for c in changes:
                paper = PAPER_MAX_ERR_DEG.get((c["from_bar"], c["to_bar"]), (None, None)) \
                    if schedule == "paper" and mode == "step" else (None, None)
                rows.append([schedule, mode, f"{c['from_bar']:g} -> {c['to_bar']:g}",
                             c["used_bar"], c["pressure_sum_bar"],
                             "yes" if c["reachable_on_twin"] else "no", c["max_err_deg"],
                             c["max_err_x_deg"], paper[0], c["max_err_y_deg"], paper[1]])
    section: dict = {"tilt_deg": list(TILT_DEG), "levels_bar": list(LEVELS_BAR),
                     "ramp_s": ramp_s, "reachable_band_bar": list(band) if band else None,
                     "step": results["paper"]["step"], "ramp": results["paper"]["ramp"]}
    if "twin_feasible" in results:
        section["twin_feasible"] = {"levels_bar": list(schedules["twin_feasible"]),
                                    **results["twin_feasible"]}
    band_text = "none" if band is None else f"{band[0]:g}..{band[1]:g} bar"
    notes = [f"FFvI holding {TILT_DEG} deg on the twin, hold {hold_s:g} s per level, ramp = "
             f"minimum jerk over {ramp_s:g} s; errors on the true tilt.",
             f"Aggregate pressures at which the twin can hold {TILT_DEG} deg (statics, "
             f"0-5 bar per bellows): {band_text}. 'used' is the level the controller's "
             "stiffness governor applied (nearest level the feed-forward model can hold).",
             "Paper (Fig. 10): sharp steps, worst 1.3 deg (x) / 1.65 deg (y) at 12 -> 15 bar.",
             *not_reproduced(evaluate_checks(section), CLAIMS)]
    unreachable = [f"{c['from_bar']:g} -> {c['to_bar']:g}" for c in results["paper"]["step"]
                   if not c["reachable_on_twin"]]
    if unreachable:
        notes.append(f"NOT REPRODUCED: the paper's change(s) {', '.join(unreachable)} bar: the "
                     f"twin cannot hold {TILT_DEG} deg at the target level, so that error is "
                     "not comparable with Fig. 10.")
    write_table(out_dir, NAME, f"Stiffness change at {TILT_DEG} deg: sharp steps vs ramps",
                ["schedule", "mode", "change [bar]", "used [bar]", "sum of pressures [bar]",
                 "target reachable", "max e_t [deg]", "max e_x [deg]", "paper", "max e_y [deg]",
                 "paper"], rows, notes)
    _plot(out_dir / f"{NAME}.png", records)
    update_summary(out_dir, NAME, section)
    return section


def _plot(path: Path, records: dict[tuple[str, str], LoopRecord]) -> None:
    plt = pyplot()
    schedules = sorted({s for s, _ in records}, key=lambda s: s != "paper")
    fig, axes = plt.subplots(3, len(schedules), figsize=(6 * len(schedules), 8), squeeze=False,
                             sharex=True)
    for col, schedule in enumerate(schedules):
        for mode in ("step", "ramp"):
            rec = records[schedule, mode]
            for axis in (0, 1):
                axes[axis, col].plot(rec.time_s, rec.tilt_deg[:, axis], label=mode)
            axes[2, col].plot(rec.time_s, rec.pressure_bar.sum(axis=1), label=f"{mode}: sum P")
            axes[2, col].plot(rec.time_s, rec.stiffness_bar, "--", label=f"{mode}: used P_agr")
        for axis in (0, 1):
            axes[axis, col].axhline(TILT_DEG[axis], color="k", ls="--", lw=0.8)
            axes[axis, col].set_ylabel(f"alpha_{'xy'[axis]} [deg]")
            axes[axis, col].legend(fontsize=8)
            axes[axis, col].grid(True, alpha=0.3)
        axes[0, col].set_title(f"schedule: {schedule}")
        axes[2, col].set_ylabel("aggregate pressure [bar]")
        axes[2, col].set_xlabel("time [s]")
        axes[2, col].legend(fontsize=7)
        axes[2, col].grid(True, alpha=0.3)
    fig.suptitle("Stiffness change while holding the tilt (FFvI, twin)")
    save_figure(fig, path)


def evaluate_checks(section: dict) -> dict[str, bool]:
    """The ramp at least halves the worst error of the sharp steps (per schedule)."""
    out = {}
    for key, sec in (("paper", section), ("twin_feasible", section.get("twin_feasible"))):
        if sec is None:
            continue
        worst_step = max(c["max_err_deg"] for c in sec["step"])
        worst_ramp = max(c["max_err_deg"] for c in sec["ramp"])
        out[f"{key}_ramp_halves_step"] = bool(worst_ramp <= 0.5 * worst_step)
    return out
