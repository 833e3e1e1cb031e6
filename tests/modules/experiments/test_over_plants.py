"""Median and worst of the headline figures over plants."""

from __future__ import annotations

import math

import pytest

from pneutrunk.modules.experiments.over_plants import (
    all_figures,
    headline_figures,
    robustness_rows,
)


def _step_section(ffvi_settling: list[float | None], pid_settling: float) -> dict:
    def transitions(settling: list[float | None]) -> list[dict]:
        ends = [("x", -8.0, 8.0), ("y", 10.0, -10.0), ("x", 8.0, -8.0), ("y", -10.0, 10.0)]
        return [{"axis": a, "from_deg": f, "to_deg": t, "settling_s": s, "overshoot_deg": 0.5,
                 "iae": 2.0} for (a, f, t), s in zip(ends, settling, strict=True)]
    return {"ffvi": transitions(ffvi_settling), "pid": transitions([pid_settling] * 4)}


def test_median_and_worst_per_controller_with_never_settled_as_inf() -> None:
    sections = [_step_section([0.5, 0.6, 0.7, 0.8], 1.0),
                _step_section([0.7, 0.6, None, 0.8], 2.0),
                _step_section([0.6, 0.6, 0.9, 0.8], 3.0)]
    rows = {(r.figure, r.controller): r for r in robustness_rows("step", sections)}
    first = rows["settling x -8 -> 8 [s]", "FFvI"]
    assert (first.median, first.worst, first.plants) == (0.6, 0.7, 3)
    assert rows["settling x 8 -> -8 [s]", "FFvI"].worst == math.inf
    assert rows["settling x 8 -> -8 [s]", "FFvI"].median == pytest.approx(0.9)
    assert rows["settling y 10 -> -10 [s]", "PID"].median == 2.0
    assert rows["sum of IAE [deg s]", "PID"].worst == pytest.approx(8.0)


def test_every_experiment_has_its_headline_figures() -> None:
    sine = {c: {"rms_deg": 1.0, "max_err_deg": 2.0, "lag_s": 0.1} for c in ("ffvi", "pid")}
    load = {"mean_i_on_deg": 0.5, "mean_i_off_deg": 2.0}
    assert len(headline_figures("sine", [sine])) == 6
    assert set(headline_figures("load", [load])) == {
        ("mean worst e_t under the moving load [deg]", "FFvI (I on)"),
        ("mean worst e_t under the moving load [deg]", "FF only (I off)")}


def test_all_figures_keeps_only_what_every_plant_has() -> None:
    figures = all_figures([{"a": 1.0, "b": [2.0, None]}, {"a": 3.0, "b": [4.0, 5.0]}])
    assert figures == {"a": {"median": 2.0, "min": 1.0, "max": 3.0},
                       "b[0]": {"median": 3.0, "min": 2.0, "max": 4.0}}
