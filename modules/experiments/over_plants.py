"""Figures of the experiments over many plants: median and worst of the headline figures.

``cascade experiment NAME --plants N`` runs every experiment on ``N`` drawn plants (seeds
0..N-1, :mod:`pneutrunk.modules.twin.plant`) with the controllers on the nominal profile and
the shipped model. This module turns the per-plant summary sections into

- :func:`headline_figures`: per experiment, the figures the paper compares (FFvI against its
  baseline), one list of values per (figure, controller);
- :func:`robustness_rows`: their median and worst over the plants (every headline figure is
  an error, a time or an overshoot: worst is the largest; a response that never settled
  counts as ``inf``);
- :func:`all_figures`: median, min and max of every finite number of the sections.
"""

from __future__ import annotations

import math
from collections.abc import Sequence
from dataclasses import dataclass

import numpy as np


@dataclass(frozen=True)
class RobustnessRow:
    """One headline figure of one controller over the plants.

    Attributes:
        experiment: Experiment name.
        figure: What is measured, with its unit.
        controller: Which controller (or configuration).
        median: Median over the plants.
        worst: Largest value over the plants (``inf``: some plant never settled).
        plants: Number of plants.
    """

    experiment: str
    figure: str
    controller: str
    median: float
    worst: float
    plants: int


def _time(value: float | None) -> float:
    """A settling time from a summary (``None``: never settled)."""
    return math.inf if value is None else float(value)


def _step(section: dict) -> dict[tuple[str, str], float]:
    out = {}
    for name, label in (("ffvi", "FFvI"), ("pid", "PID")):
        transitions = section[name]
        for t in transitions:
            key = f"settling {t['axis']} {t['from_deg']:g} -> {t['to_deg']:g} [s]"
            out[key, label] = _time(t["settling_s"])
        out["largest overshoot [deg]", label] = max(t["overshoot_deg"] for t in transitions)
        out["sum of IAE [deg s]", label] = sum(t["iae"] for t in transitions)
    return out


def _sine(section: dict) -> dict[tuple[str, str], float]:
    out = {}
    for name, label in (("ffvi", "FFvI"), ("pid", "PID")):
        r = section[name]
        out["RMS e_t [deg]", label] = r["rms_deg"]
        out["max e_t [deg]", label] = r["max_err_deg"]
        out["lag [s]", label] = r["lag_s"]
    return out


def _stiffness(section: dict) -> dict[tuple[str, str], float]:
    out = {}
    schedules = {"paper": section}
    if section.get("twin_feasible"):
        schedules["twin_feasible"] = section["twin_feasible"]
    for schedule, sec in schedules.items():
        for mode in ("step", "ramp"):
            out[f"worst e_t, {schedule} schedule [deg]", f"FFvI {mode}"] = max(
                c["max_err_deg"] for c in sec[mode])
    return out


def _load(section: dict) -> dict[tuple[str, str], float]:
    return {("mean worst e_t under the moving load [deg]", "FFvI (I on)"):
            section["mean_i_on_deg"],
            ("mean worst e_t under the moving load [deg]", "FF only (I off)"):
            section["mean_i_off_deg"]}


def _gain(section: dict) -> dict[tuple[str, str], float]:
    out = {}
    for case, by_gain in section.items():
        for gain, label in (("variable", "variable"), ("ki350", "K=350"), ("ki75", "K=75")):
            out[f"{case} overshoot [deg]", label] = by_gain[gain]["overshoot_deg"]
            out[f"{case} settling [s]", label] = _time(by_gain[gain]["settling_s"])
    return out


_HEADLINES = {"step": _step, "sine": _sine, "stiffness": _stiffness, "load": _load,
              "gain": _gain}


def headline_figures(name: str, sections: Sequence[dict]) -> dict[tuple[str, str], list[float]]:
    """``(figure, controller) -> [value per plant]`` of one experiment's sections."""
    per_plant = [_HEADLINES[name](s) for s in sections]
    return {key: [p[key] for p in per_plant] for key in per_plant[0]}


def robustness_rows(name: str, sections: Sequence[dict]) -> list[RobustnessRow]:
    """Median and worst over the plants of every headline figure of one experiment."""
    return [RobustnessRow(name, figure, controller, float(np.median(values)),
                          float(max(values)), len(values))
            for (figure, controller), values in headline_figures(name, sections).items()]


def _numbers(value: object, prefix: str = "") -> dict[str, float]:
    """Every finite number of a (nested) summary section by its dotted path."""
    out: dict[str, float] = {}
    if isinstance(value, dict):
        for key, item in value.items():
            out.update(_numbers(item, f"{prefix}.{key}" if prefix else str(key)))
    elif isinstance(value, list | tuple):
        for i, item in enumerate(value):
            out.update(_numbers(item, f"{prefix}[{i}]"))
    elif isinstance(value, int | float) and not isinstance(value, bool) and math.isfinite(value):
        out[prefix] = float(value)
    return out


def all_figures(sections: Sequence[dict]) -> dict[str, dict[str, float]]:
    """Median, min and max of every finite figure present in every section."""
    per_plant = [_numbers(s) for s in sections]
    keys = set(per_plant[0])
    for figures in per_plant[1:]:
        keys &= set(figures)
    return {k: {"median": float(np.median([f[k] for f in per_plant])),
                "min": float(min(f[k] for f in per_plant)),
                "max": float(max(f[k] for f in per_plant))} for k in sorted(keys)}
