"""Potentiometric tilt sensors: gain, offset, saturation, white noise and ADC steps."""

from __future__ import annotations

import numpy as np

from pneutrunk.modules.profile.parameters import TiltSensorParams


class TiltSensor:
    """Measures tilts the way the module's potentiometers do.

    Args:
        params: Sensor parameters.
        rng: Random generator for the noise (seed it for reproducible runs).
    """

    def __init__(self, params: TiltSensorParams, rng: np.random.Generator | None = None) -> None:
        self.params = params
        self.rng = rng if rng is not None else np.random.default_rng()

    def measure_deg(self, tilt_deg: np.ndarray) -> np.ndarray:
        """Return the measured tilt for the true tilt ``tilt_deg`` (``(..., 2)``: x, y) [deg]."""
        p = self.params
        tilt = np.asarray(tilt_deg, dtype=float)
        if p.scale_x != 1.0 or p.scale_y != 1.0:
            tilt = tilt * np.array([p.scale_x, p.scale_y])  # last axis is (x, y)
        if p.bias_x_deg or p.bias_y_deg:
            tilt = tilt + np.array([p.bias_x_deg, p.bias_y_deg])
        if p.noise_std_deg > 0:
            tilt = tilt + self.rng.normal(0.0, p.noise_std_deg, size=tilt.shape)
        reading = np.clip(p.gain * tilt + p.offset, p.reading_min, p.reading_max)
        measured = (reading - p.offset) / p.gain
        if p.quantisation_deg > 0:
            measured = np.round(measured / p.quantisation_deg) * p.quantisation_deg
        return measured
