"""Experiment 1 (DESIGN 3.7, paper Table 5): the step sequence between (8, -10) and (-8, 10).

Each controller first holds (-8, 10) deg (warm-up, not scored), then the reference steps
to (8, -10) and back, each held ``hold_s``. The four transitions (x -8->8, y 10->-10,
x 8->-8, y -10->10) are scored on the true tilt with the paper's figures: rise time
(10-90 %), settling time (5 % of the step), time of the first maximum, overshoot, and the
error integrals IAE, ISE, ITAE over the hold.
"""

from __future__ import annotations

from pathlib import Path

from pneutrunk.modules.experiments.closed_loop import LoopRecord
from pneutrunk.modules.experiments.common import LABELS, Progress, Setup, scaled
from pneutrunk.modules.experiments.metrics import step_metrics
from pneutrunk.modules.experiments.report import (
    not_reproduced,
    pyplot,
    save_figure,
    update_summary,
    write_table,
)

NAME = "step"
A = (-8.0, 10.0)
B = (8.0, -10.0)
STIFFNESS_BAR = 9.0
CONTROLLERS = ("ffvi", "pid")
#: Paper Table 5: (axis, from, to) -> controller -> (rise, settling, first max, overshoot %).
PAPER = {
    ("x", -8.0, 8.0): {"ffvi": (0.42, 2.03, 0.54, 21.1), "pid": (0.4, 5.42, 2.15, 10.3)},
    ("y", 10.0, -10.0): {"ffvi": (2.74, 3.43, 0.65, 3.0), "pid": (4.13, 4.5, 7.45, 3.0)},
    ("x", 8.0, -8.0): {"ffvi": (0.5, 4.46, 0.57, 8.0), "pid": (1.23, None, 3.4, 21.3)},
    ("y", -10.0, 10.0): {"ffvi": (0.53, 2.73, 0.64, 5.0), "pid": (3.0, 8.04, 7.5, 9.6)},
}


#: The paper's claim behind each check (Table 5, section 5).
CLAIMS = {
    "ffvi_settles_faster": "FFvI settles faster than PID on every transition (Table 5)",
    "overshoot_le_2deg": "neither controller overshoots by more than 2 deg",
    "ffvi_iae_40pct_lower": "FFvI's error integral is at least 40 % below PID's",
}


def _reference(hold_s: float):
    def reference(t: float) -> tuple[float, float]:
        return B if t < hold_s else A
    return reference


def run_controller(setup: Setup, name: str, warmup_s: float, hold_s: float, run_index: int,
                   progress: Progress | None = None) -> tuple[LoopRecord, list[dict]]:
    """Warm up at A, then step A->B->A; returns the scored record and the four transitions."""
    loop = setup.loop_for(setup.controller(name, STIFFNESS_BAR), run_index)
    loop.run(warmup_s, lambda t: A, progress=scaled(progress, 0.0, 0.3))
    record = loop.run(2 * hold_s, _reference(hold_s), progress=scaled(progress, 0.3, 0.7))
    transitions = []
    for segment, (start, end) in enumerate(((A, B), (B, A))):
        window = record.window(segment * hold_s, (segment + 1) * hold_s)
        for axis in (0, 1):
            m = step_metrics(window.time_s, window.tilt_deg[:, axis], start[axis], end[axis])
            transitions.append({"axis": "xy"[axis], "from_deg": start[axis],
                                "to_deg": end[axis], **m.to_dict()})
    return record, transitions


def run(out_dir: Path, quick: bool = False, setup: Setup | None = None,
        progress: Progress | None = None) -> dict:
    """Run the experiment, write ``step.md/.csv/.png`` and the ``step`` summary section."""
    setup = setup or Setup()
    warmup_s, hold_s = (4.0, 5.0) if quick else (10.0, 12.0)
    records, results = {}, {}
    for i, name in enumerate(CONTROLLERS):
        records[name], results[name] = run_controller(
            setup, name, warmup_s, hold_s, i, scaled(progress, i / len(CONTROLLERS),
                                                     1 / len(CONTROLLERS)))
    rows = []
    for k, key in enumerate(PAPER):
        for name in CONTROLLERS:
            ours = results[name][k]
            paper = PAPER[key][name]
            rows.append([f"{key[0]} {key[1]:g} -> {key[2]:g}", LABELS[name],
                         ours["rise_s"], paper[0], ours["settling_s"], paper[1],
                         ours["first_max_s"], paper[2], ours["overshoot_pct"], paper[3],
                         ours["overshoot_deg"], ours["iae"], ours["ise"], ours["itae"]])
    iae = {n: sum(t["iae"] for t in results[n]) for n in CONTROLLERS}
    notes = [f"Twin, hold {hold_s:g} s per step, P_agr {STIFFNESS_BAR:g} bar, control "
             f"{setup.loop.control_rate_hz:g} Hz; metrics on the true tilt; settling band 5 % "
             "of the step; 'paper' = Table 5 (PID x 8->-8 settling printed as '5<').",
             f"Sum of IAE over the four transitions: FFvI {iae['ffvi']:.2f}, "
             f"PID {iae['pid']:.2f} deg s (FFvI {100 * (1 - iae['ffvi'] / iae['pid']):.0f} % "
             "lower).", *not_reproduced(evaluate_checks({n: results[n] for n in CONTROLLERS}),
                                        CLAIMS)]
    write_table(out_dir, NAME, "Step sequence (-8, 10) <-> (8, -10) deg: FFvI vs PID",
                ["transition", "controller", "rise [s]", "paper", "settling 5% [s]", "paper",
                 "first max [s]", "paper", "overshoot [%]", "paper", "overshoot [deg]",
                 "IAE [deg s]", "ISE [deg2 s]", "ITAE [deg s2]"], rows, notes)
    _plot(out_dir / f"{NAME}.png", records)
    section = {name: results[name] for name in CONTROLLERS}
    update_summary(out_dir, NAME, section)
    return section


def _plot(path: Path, records: dict[str, LoopRecord]) -> None:
    plt = pyplot()
    fig, axes = plt.subplots(3, 1, figsize=(8, 8), sharex=True)
    for name, rec in records.items():
        for axis in (0, 1):
            axes[axis].plot(rec.time_s, rec.tilt_deg[:, axis], label=LABELS[name])
        axes[2].plot(rec.time_s, rec.command_bar, label=[f"{LABELS[name]} P{i + 1}"
                                                          for i in range(3)])
    first = next(iter(records.values()))
    for axis in (0, 1):
        axes[axis].plot(first.time_s, first.reference_deg[:, axis], "k--", label="reference")
        axes[axis].set_ylabel(f"alpha_{'xy'[axis]} [deg]")
        axes[axis].legend(loc="best", fontsize=8)
        axes[axis].grid(True, alpha=0.3)
    axes[2].set_ylabel("command [bar]")
    axes[2].set_xlabel("time [s]")
    axes[2].legend(loc="best", fontsize=7, ncol=2)
    axes[2].grid(True, alpha=0.3)
    fig.suptitle("Step response, FFvI vs PID (twin)")
    save_figure(fig, path)


def evaluate_checks(section: dict) -> dict[str, bool]:
    """The issue's acceptance checks on a ``step`` summary section."""
    ffvi, pid = section["ffvi"], section["pid"]
    faster = all(f["settling_s"] is not None and (p["settling_s"] is None
                                                  or f["settling_s"] < p["settling_s"])
                 for f, p in zip(ffvi, pid, strict=True))
    overshoot = all(t["overshoot_deg"] <= 2.0 for t in ffvi + pid)
    iae = sum(t["iae"] for t in ffvi) <= 0.6 * sum(t["iae"] for t in pid)
    return {"ffvi_settles_faster": faster, "overshoot_le_2deg": overshoot,
            "ffvi_iae_40pct_lower": bool(iae)}
