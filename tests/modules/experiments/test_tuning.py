"""FFvI's response time: identified on scenarios the experiments never evaluate."""

from __future__ import annotations

import json

import numpy as np
import pytest

from pneutrunk.cascade.cli import main
from pneutrunk.modules.control import FFvIConfig
from pneutrunk.modules.experiments import gain, sine, step, stiffness
from pneutrunk.modules.experiments.tuning import (
    TUNING_PLANT_SEEDS,
    TUNING_STIFFNESS_BAR,
    fit_time_constant_s,
    tuning_steps,
)


@pytest.mark.parametrize("tau_s", [0.1, 0.25, 0.6, 1.2])
def test_fit_of_a_first_order_step_with_a_residual(tau_s: float) -> None:
    t = np.arange(0.0, 3.0, 0.01)   # 1.2 s: the record ends before the response settles
    y = 2.0 + (6.5 - 2.0) * (1.0 - np.exp(-t / tau_s))  # stops short of a target at 7
    assert fit_time_constant_s(t, y, 2.0) == pytest.approx(tau_s, rel=0.02)


def test_tuning_scenarios_are_none_of_the_evaluated_ones() -> None:
    evaluated_levels = {step.STIFFNESS_BAR, sine.STIFFNESS_BAR, gain.STIFFNESS_BAR}
    assert not evaluated_levels & set(TUNING_STIFFNESS_BAR)
    assert min(TUNING_PLANT_SEEDS) >= 1000   # --plants N evaluates seeds 0..N-1
    evaluated_tilts = {step.A, step.B, stiffness.TILT_DEG, (0.0, 0.0)}
    evaluated_tilts |= {t for case in gain.CASES.values() for t in case[:2]}
    for start, end in tuning_steps():
        assert start not in evaluated_tilts and end not in evaluated_tilts
        assert np.all(np.abs(np.subtract(end, start)) >= 3.0)


def test_the_shipped_response_time_is_what_cascade_experiment_tune_gives(tmp_path) -> None:
    # --strict: exit 1 when the shipped default is not the median rounded to 0.01 s.
    assert main(["experiment", "tune", "--out", str(tmp_path), "--json", "--strict"]) == 0
    info = json.loads((tmp_path / "tuning.json").read_text())
    assert info["fits"] == 2 * len(TUNING_PLANT_SEEDS) * len(TUNING_STIFFNESS_BAR) * 4
    assert info["low_s"] <= info["response_time_s"] <= info["high_s"]
    assert info["shipped_default_s"] == FFvIConfig().response_time_s
    assert FFvIConfig().response_time_s == pytest.approx(round(info["response_time_s"], 2),
                                                         abs=1e-9)
