"""Regulator bank: dead time (transport delay), then the rate-limited fill/exhaust lag."""

import dataclasses

import numpy as np
import pytest

from pneutrunk.modules.errors import ProfileError
from pneutrunk.modules.physics.regulator import RegulatorBank
from pneutrunk.modules.profile.parameters import PNEUTRUNK


def _bank(dead_time_s: float) -> RegulatorBank:
    return RegulatorBank([dataclasses.replace(PNEUTRUNK.regulator, dead_time_s=dead_time_s)])


@pytest.mark.parametrize("dead_time_s", [0.0, 0.005, 0.05])
def test_a_setpoint_acts_after_the_dead_time(dead_time_s):
    bank = _bank(dead_time_s)
    setpoint = np.full((1, 3), 4.0)
    steps_before = round(dead_time_s / 1e-3)
    for _ in range(steps_before):
        assert np.all(bank.step(setpoint, 1e-3) == 0.0)
    assert np.all(bank.step(setpoint, 1e-3) > 0.0)


def test_the_delay_line_starts_at_the_reset_pressure():
    bank = _bank(0.02)
    bank.reset(np.full((1, 3), 2.0))
    # Commands sent after the reset arrive 20 ms later; until then the bank holds 2 bar.
    for _ in range(20):
        np.testing.assert_allclose(bank.step(np.zeros((1, 3)), 1e-3), 2.0)
    assert np.all(bank.step(np.zeros((1, 3)), 1e-3) < 2.0)


def test_exhaust_is_slower_than_fill():
    fill, exhaust = _bank(0.0), _bank(0.0)
    exhaust.reset(np.full((1, 3), 5.0))
    for _ in range(100):
        fill.step(np.full((1, 3), 5.0), 1e-3)
        exhaust.step(np.zeros((1, 3)), 1e-3)
    assert 5.0 - exhaust.pressure_bar[0, 0] < fill.pressure_bar[0, 0]


@pytest.mark.parametrize("value", [-0.01, 1.5, float("nan")])
def test_an_impossible_dead_time_is_refused_naming_the_field(value):
    with pytest.raises(ProfileError, match="regulator.dead_time_s"):
        dataclasses.replace(PNEUTRUNK.regulator, dead_time_s=value)
