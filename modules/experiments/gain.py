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

Comparisons resolve what the experiment can resolve: overshoot to the potentiometers' ADC
step (``OVERSHOOT_RESOLUTION_DEG``, 0.05 deg: the lab measures the response with them),
settling to one control period (``SETTLING_RESOLUTION_S``, 0.01 s: the response is sampled
at the control rate). Differences below these are ties, in both directions.
"""

from __future__ import annotations

import dataclasses
from pathlib import Path

from pneutrunk.modules.control import FFvIConfig, FFvIController
from pneutrunk.modules.control.gain_schedule import ConstantGain, LinearGain
from pneutrunk.modules.experiments.closed_loop import LoopRecord
from pneutrunk.modules.experiments.common import Progress, Setup, scaled
from pneutrunk.modules.experiments.metrics import step_metrics
from pneutrunk.modules.experiments.report import pyplot, save_figure, update_summary, write_table
from pneutrunk.modules.profile.parameters import ModuleProfile

NAME = "gain"
STIFFNESS_BAR = 9.0
MIN_BAND_DEG = 0.2
OVERSHOOT_LIMIT_DEG = 2.0
#: Resolution of the overshoot comparison: the tilt sensors' ADC step [deg].
OVERSHOOT_RESOLUTION_DEG = 0.05
#: Resolution of the settling comparison: one control period at 100 Hz [s].
SETTLING_RESOLUTION_S = 0.01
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
             f"Checks (ties within {OVERSHOOT_RESOLUTION_DEG:g} deg overshoot, the sensors' ADC "
             f"step, and {SETTLING_RESOLUTION_S:g} s settling, one control period): {checks}. "
             "variable_incremental and variable_raw_gain are shown for comparison, not checked."]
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
    """``a`` is not resolvably worse than ``b`` in overshoot nor in settling."""
    return (a["overshoot_deg"] <= b["overshoot_deg"] + OVERSHOOT_RESOLUTION_DEG
            and a["settling_s"] <= b["settling_s"] + SETTLING_RESOLUTION_S)


def _resolvably_better(a: dict, b: dict) -> bool:
    """``a`` is not resolvably worse than ``b`` and resolvably better in one figure."""
    return _not_worse(a, b) and (
        a["overshoot_deg"] < b["overshoot_deg"] - OVERSHOOT_RESOLUTION_DEG
        or a["settling_s"] < b["settling_s"] - SETTLING_RESOLUTION_S)


def better_constant(by_gain: dict[str, dict]) -> str:
    """The better constant gain of a case: within the overshoot limit, faster settling."""
    def key(name: str) -> tuple[bool, float, float]:
        r = by_gain[name]
        return (r["overshoot_deg"] > OVERSHOOT_LIMIT_DEG, r["settling_s"], r["overshoot_deg"])
    return min(("ki350", "ki75"), key=key)


def evaluate_checks(section: dict) -> dict[str, bool]:
    """The issue's acceptance checks on a ``gain`` summary section.

    No worse: in each case the variable gain stays within the overshoot limit and is not
    resolvably worse than the better constant gain in overshoot or settling (resolutions
    in the module docstring). Strictly better than each constant gain: for each, some case
    where the variable gain is not resolvably worse in either figure and resolvably
    better in one.
    """
    no_worse = all(
        by_gain["variable"]["overshoot_deg"] <= OVERSHOOT_LIMIT_DEG
        and _not_worse(by_gain["variable"], by_gain[better_constant(by_gain)])
        for by_gain in section.values())
    strictly = {g: any(_resolvably_better(b["variable"], b[g]) for b in section.values())
                for g in ("ki350", "ki75")}
    return {"variable_no_worse_than_better_constant": bool(no_worse),
            "variable_strictly_better_than_each_somewhere": all(strictly.values())}
