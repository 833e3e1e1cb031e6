"""The sway damping's rate filter: less noise than differenced tilts, on a plant unknown to it."""

from __future__ import annotations

import numpy as np
import pytest

from pneutrunk.cascade.runtime.runtime import RATE_FILTER_S
from pneutrunk.cascade.runtime.sway_rate import SwayRateError, SwayRateFilter, kalman_gains

PERIOD_S = 0.01
NOISE_RAD = np.radians(np.hypot(0.05, 0.05 / np.sqrt(12.0)))   # the default tilt sensor


def _differenced(readings: np.ndarray) -> np.ndarray:
    """The rate the run loop took before: differenced readings, low-passed at RATE_FILTER_S."""
    alpha = PERIOD_S / (RATE_FILTER_S + PERIOD_S)
    out, rate = np.zeros_like(readings), 0.0
    for k in range(1, readings.size):
        rate += alpha * ((readings[k] - readings[k - 1]) / PERIOD_S - rate)
        out[k] = rate
    return out


@pytest.mark.parametrize("amplitude_deg", [0.05, 0.2, 1.0])
@pytest.mark.parametrize("plant_omega_ratio", [0.9, 1.1])
def test_the_rate_of_a_noisy_sway_is_closer_than_differenced_readings(
        amplitude_deg: float, plant_omega_ratio: float) -> None:
    """A 1 Hz sway read with the default sensor's noise, its frequency 10 % off the model's."""
    model_omega = 6.3   # the base of the 7-module chain [rad/s]
    omega = plant_omega_ratio * model_omega
    t = np.arange(0.0, 20.0, PERIOD_S)
    tilt = np.radians(amplitude_deg) * np.exp(-0.05 * t) * np.sin(omega * t)
    true_rate = np.radians(amplitude_deg) * np.exp(-0.05 * t) * (
        omega * np.cos(omega * t) - 0.05 * np.sin(omega * t))
    readings = tilt + np.random.default_rng(3).normal(0.0, NOISE_RAD, t.size)
    rate_filter = SwayRateFilter(PERIOD_S, np.array([NOISE_RAD]))
    rate_filter.set_model(np.array([model_omega]), np.array([0.9]))
    estimated = np.array([rate_filter.update(np.array([[y, -y]]))[0] for y in readings])
    np.testing.assert_allclose(estimated[:, 1], -estimated[:, 0])   # axes apart, alike
    settled = slice(200, None)   # after the first 2 s

    def rms(x: np.ndarray) -> float:
        return float(np.sqrt(np.mean(x[settled] ** 2)))

    kalman = rms(estimated[:, 0] - true_rate)
    differenced = rms(_differenced(readings) - true_rate)
    assert kalman < 0.75 * differenced


@pytest.mark.parametrize(("omega", "noise", "bandwidth"),
                         [(-1.0, NOISE_RAD, 20.0), (6.0, 0.0, 20.0), (6.0, NOISE_RAD, np.nan)])
def test_bad_parameters_are_refused(omega: float, noise: float, bandwidth: float) -> None:
    with pytest.raises(SwayRateError, match="sway rate filter"):
        kalman_gains(omega, 0.9, PERIOD_S, noise, bandwidth)
