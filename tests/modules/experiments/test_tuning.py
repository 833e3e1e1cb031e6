"""FFvI's response time: identified on scenarios the experiments never evaluate."""

from __future__ import annotations

import numpy as np
import pytest

from pneutrunk.modules.control import FFvIConfig
from pneutrunk.modules.experiments import gain, sine, step, stiffness
from pneutrunk.modules.experiments.tuning import (
    TUNING_PLANT_SEEDS,
    TUNING_STIFFNESS_BAR,
    fit_time_constant_s,
    identify_response_time,
    tuning_steps,
)
from pneutrunk.modules.profile.parameters import PNEUTRUNK


@pytest.mark.parametrize("tau_s", [0.1, 0.25, 0.6])
def test_fit_of_a_first_order_step_with_a_residual(tau_s: float) -> None:
    t = np.arange(0.0, 3.0, 0.01)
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


def test_the_shipped_response_time_is_what_the_tuning_gives() -> None:
    fit = identify_response_time(PNEUTRUNK)
    assert len(fit.fitted_s) == 2 * len(TUNING_PLANT_SEEDS) * len(TUNING_STIFFNESS_BAR) * 4
    assert fit.low_s <= fit.response_time_s <= fit.high_s
    assert FFvIConfig().response_time_s == pytest.approx(round(fit.response_time_s, 2),
                                                         abs=1e-9)
