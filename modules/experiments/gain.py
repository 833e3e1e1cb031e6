"""Experiment 5 (DESIGN 3.7, paper Fig. 7): constant gain 350, constant gain 75, variable gain.

The feed-forward plus integral controller with ``K_i = 350``, ``K_i = 75`` and the paper's
linear schedule (eq. 14), in three cases:

- ``large_step``: (-8, 10) -> (8, -10) deg, where the feed-forward is close (paper case a);
- ``small_step``: (0, 0) -> (2, -2) deg, small change and small residual (case b);
- ``large_residual``: (0, 0) -> (3, -3) deg on a module whose bellows extend 30 % less per
  bar than the calibrated one's (``free_length_scale`` x 0.7), so the feed-forward leaves
  about 2.5 deg of residual (case c: small change, large residual).

All gains share everything but the schedule (the integrand against the expected
feed-forward response, anti-windup, zero-sum). ``variable`` is the default FFvI: eq. 11
read literally, ``K_i(e) int e dt``, with ``e`` the error the integrator sees for both the
gain and the integral. Two variants are measured for comparison, not checked:
``variable_incremental`` (``int K_i(e) e dt``, same error) and ``variable_raw_gain``
(incremental, gain from the raw reference error: the default before).

Figures per case and gain: the largest overshoot of the two axes [deg] and the later
settling time of the two axes [s], with the band 5 % of the step but at least
``MIN_BAND_DEG`` (below that the band is inside the sensor noise and the bellows' creep).

Comparisons are exact, with no tie allowance: both figures come from the true tilt (not the
potentiometers' ADC steps), and a settling time is a sample instant of the control period,
so two settling times one period apart are resolved (the later one truly settled later).
The session before allowed 0.05 deg and 0.01 s as ties; the variable gain then "passed" on a
0.49 vs 0.48 s settling tie, which the metric does resolve.

Where the paper's claim is not reproduced, the report says so (:func:`claim_notes`; session 3
measured the variable gain overshooting more than the constant 350 in all three cases, the
opposite of Fig. 7).
"""

from __future__ import annotations

import dataclasses
from pathlib import Path

from pneutrunk.modules.control import FFvIConfig, FFvIController
from pneutrunk.modules.control.gain_schedule import ConstantGain, LinearGain
from pneutrunk.modules.experiments.closed_loop import LoopRecord
from pneutrunk.modules.experiments.common import Progress, Setup, scaled
from pneutrunk.modules.experiments.metrics import step_metrics
from pneutrunk.modules.experiments.report import (
    not_reproduced,
    pyplot,
    save_figure,
    update_summary,
    write_table,
)
from pneutrunk.modules.profile.parameters import ModuleProfile

NAME = "gain"
STIFFNESS_BAR = 9.0
MIN_BAND_DEG = 0.2
OVERSHOOT_LIMIT_DEG = 2.0
RESIDUAL_BELLOWS_SCALE = 0.7
#: name -> FFvIConfig fields beyond the defaults; the first three are checked.
GAINS: dict[str, dict] = {
    "ki350": {"gain_schedule": ConstantGain(350.0)},
    "ki75": {"gain_schedule": ConstantGain(75.0)},
    "variable": {"gain_schedule": LinearGain()},
    "variable_incremental": {"gain_schedule": LinearGain(), "integral_form": "incremental"},
    "variable_raw_gain": {"gain_schedule": LinearGain(), "integral_form": "incremental",
                          "gain_error": "reference"},
}
#: The paper's claim behind each check (Fig. 7).
CLAIMS = {
    "variable_no_worse_than_better_constant":
        "the variable gain is no worse than the better constant gain in any case, within "
        f"{OVERSHOOT_LIMIT_DEG:g} deg overshoot",
    "variable_strictly_better_than_each_somewhere":
        "the variable gain beats each constant gain in some case",
}
CASES = {
    "large_step": ((-8.0, 10.0), (8.0, -10.0), False),
    "small_step": ((0.0, 0.0), (2.0, -2.0), False),
    "large_residual": ((0.0, 0.0), (3.0, -3.0), True),
}


def residual_profile(profile: ModuleProfile) -> ModuleProfile:
    """The profile with bellows that extend less per bar than the calibrated ones."""
    bellows = dataclasses.replace(
        profile.bellows, free_length_scale=profile.bellows.free_length_scale
        * RESIDUAL_BELLOWS_SCALE)
    return dataclasses.replace(profile, bellows=bellows, name=f"{profile.name}-weaker-bellows")


def run_case(setup: Setup, gain: str, case: str, warmup_s: float, hold_s: float,
             run_index: int, progress: Progress | None = None) -> tuple[LoopRecord, dict]:
    """One gain in one case; returns the step's record and its figures."""
    start, end, mismatched = CASES[case]
    ctrl = FFvIController(setup.model(), setup.profile, STIFFNESS_BAR, FFvIConfig(**GAINS[gain]))
    plant = residual_profile(setup.plant_profile) if mismatched else setup.plant_profile
    loop = setup.loop_for(ctrl, run_index, profile=plant)
    loop.run(warmup_s, lambda t: start, progress=scaled(progress, 0.0, 0.4))
    record = loop.run(hold_s, lambda t: end, progress=scaled(progress, 0.4, 0.6))
    metrics = [step_metrics(record.time_s, record.tilt_deg[:, i], start[i], end[i],
                            min_band_deg=MIN_BAND_DEG) for i in (0, 1)]
    return record, {"overshoot_deg": max(m.overshoot_deg for m in metrics),
                    "settling_s": max(m.settling_s for m in metrics),
                    "iae": sum(m.iae for m in metrics)}


def run(out_dir: Path, quick: bool = False, setup: Setup | None = None,
        progress: Progress | None = None) -> dict:
    """Run the three cases for the three gains; write ``gain.md/.csv/.png`` and summary."""
    setup = setup or Setup()
    warmup_s, hold_s = (3.0, 4.0) if quick else (8.0, 12.0)
    section: dict[str, dict[str, dict]] = {}
    records: dict[tuple[str, str], LoopRecord] = {}
    total = len(CASES) * len(GAINS)
    for i, (case, gain) in enumerate((c, g) for c in CASES for g in GAINS):
        records[case, gain], section.setdefault(case, {})[gain] = run_case(
            setup, gain, case, warmup_s, hold_s, 60 + i, scaled(progress, i / total, 1 / total))
    rows = [[case, gain, r["overshoot_deg"], r["settling_s"], r["iae"]]
            for case, by_gain in section.items() for gain, r in by_gain.items()]
    checks = evaluate_checks(section)
    notes = [f"FF + I on the twin, P_agr {STIFFNESS_BAR:g} bar, true tilt; settling band 5 % "
             f"of the step, at least {MIN_BAND_DEG:g} deg; hold {hold_s:g} s. large_residual: "
             f"bellows free-length gain x {RESIDUAL_BELLOWS_SCALE:g} against the calibrated model.",
             "Paper (Fig. 7): 350 overshoots in a) and b); 75 never overshoots but is slow, best "
             "in b); neither is satisfactory in c); the variable gain is satisfactory in all.",
             f"Checks (exact comparisons, no tie allowance): {checks}. variable_incremental and "
             "variable_raw_gain are shown for comparison, not checked.",
             *claim_notes(section)]
    write_table(out_dir, NAME, "Constant vs variable integral gain",
                ["case", "gain", "overshoot [deg]", "settling [s]", "IAE [deg s]"], rows, notes)
    _plot(out_dir / f"{NAME}.png", records)
    update_summary(out_dir, NAME, section)
    return section


def _plot(path: Path, records: dict[tuple[str, str], LoopRecord]) -> None:
    plt = pyplot()
    fig, axes = plt.subplots(2, len(CASES), figsize=(5 * len(CASES), 7))
    for col, case in enumerate(CASES):
        for gain in ("ki350", "ki75", "variable"):
            rec = records[case, gain]
            for axis in (0, 1):
                axes[axis, col].plot(rec.time_s, rec.tilt_deg[:, axis], label=gain)
        rec = records[case, "variable"]
        for axis in (0, 1):
            axes[axis, col].plot(rec.time_s, rec.reference_deg[:, axis], "k--", lw=0.8,
                                 label="reference")
            axes[axis, col].set_ylabel(f"alpha_{'xy'[axis]} [deg]")
            axes[axis, col].grid(True, alpha=0.3)
            axes[axis, col].legend(fontsize=8)
        axes[0, col].set_title(case)
        axes[1, col].set_xlabel("time [s]")
    fig.suptitle("Constant gain 350 / 75 vs variable gain (FF + I, twin)")
    save_figure(fig, path)


def _not_worse(a: dict, b: dict) -> bool:
    """``a`` is not worse than ``b`` in overshoot nor in settling."""
    return a["overshoot_deg"] <= b["overshoot_deg"] and a["settling_s"] <= b["settling_s"]


def _better(a: dict, b: dict) -> bool:
    """``a`` is not worse than ``b`` and better in one figure."""
    return _not_worse(a, b) and (a["overshoot_deg"] < b["overshoot_deg"]
                                 or a["settling_s"] < b["settling_s"])


def better_constant(by_gain: dict[str, dict]) -> str:
    """The better constant gain of a case: within the overshoot limit, faster settling."""
    def key(name: str) -> tuple[bool, float, float]:
        r = by_gain[name]
        return (r["overshoot_deg"] > OVERSHOOT_LIMIT_DEG, r["settling_s"], r["overshoot_deg"])
    return min(("ki350", "ki75"), key=key)


def evaluate_checks(section: dict) -> dict[str, bool]:
    """The issue's acceptance checks on a ``gain`` summary section.

    No worse: in each case the variable gain stays within the overshoot limit and is not
    worse than the better constant gain in overshoot or settling. Strictly better than each
    constant gain: for each, some case where the variable gain is not worse in either
    figure and better in one. All comparisons exact (module docstring).
    """
    no_worse = all(
        by_gain["variable"]["overshoot_deg"] <= OVERSHOOT_LIMIT_DEG
        and _not_worse(by_gain["variable"], by_gain[better_constant(by_gain)])
        for by_gain in section.values())
    strictly = {g: any(_better(b["variable"], b[g]) for b in section.values())
                for g in ("ki350", "ki75")}
    return {"variable_no_worse_than_better_constant": bool(no_worse),
            "variable_strictly_better_than_each_somewhere": all(strictly.values())}


def claim_notes(section: dict) -> list[str]:
    """Plain sentences where the twin does not reproduce the paper's Fig. 7 claims.

    The paper: 350 overshoots in a) and b); the variable gain is satisfactory in all three
    cases (less overshoot than 350, faster than 75); then every failed check's claim.
    """
    notes = []
    more = [case for case, g in section.items()
            if g["variable"]["overshoot_deg"] > g["ki350"]["overshoot_deg"]]
    if more:
        notes.append("NOT REPRODUCED: the variable gain overshoots more than K=350 in "
                     f"{', '.join(more)} ({len(more)} of {len(section)} cases); the paper has it "
                     "overshoot less.")
    slower = [case for case, g in section.items()
              if g["variable"]["settling_s"] > g["ki75"]["settling_s"]]
    if slower:
        notes.append(f"NOT REPRODUCED: the variable gain settles later than K=75 in "
                     f"{', '.join(slower)}; the paper has it faster than both constants.")
    return notes + not_reproduced(evaluate_checks(section), CLAIMS)
