"""A single bellows on the bench: one end fixed, the other a free end mass (paper Fig. 5).

Used to measure the twin against the paper's bellows facts (step rise, slow passive return,
free-length hysteresis). Same force law as the module kernels
(:mod:`pneutrunk.modules.physics.bellows`).
"""

from __future__ import annotations

import numpy as np

from pneutrunk.modules.physics import bellows
from pneutrunk.modules.physics.regulator import RegulatorBank
from pneutrunk.modules.profile.parameters import BellowsParams, RegulatorParams


class FreeBellows:
    """One bellows with its regulator, standing free (no module, no gravity load).

    Args:
        bellows_params: Bellows parameters.
        regulator_params: Regulator parameters.
        dt_s: Integration step [s].
    """

    def __init__(self, bellows_params: BellowsParams, regulator_params: RegulatorParams,
                 dt_s: float = 1e-3) -> None:
        self.params = bellows_params
        self.dt_s = dt_s
        self.regulator = RegulatorBank([regulator_params])
        z0 = float(bellows.free_length_m(bellows_params, 0.0))
        self.height_m = z0
        self.velocity_m_s = 0.0
        self.slider_m = z0
        self.creep_m = z0
        self.external_force_n = 0.0
        self._setpoint = np.zeros((1, 3))
        self._record = bellows.bellows_records([bellows_params]).view(np.recarray)[0]
        self._creep_relaxation = bellows.creep_relaxation(dt_s, bellows_params.creep_time_s)

    @property
    def pressure_bar(self) -> float:
        """Actual pressure [bar]."""
        return float(self.regulator.pressure_bar[0, 0])

    def set_pressure(self, pressure_bar: float) -> None:
        """Command the regulator [bar]."""
        self._setpoint[:] = pressure_bar

    def step(self, steps: int = 1) -> None:
        """Advance ``steps`` integration steps."""
        record, mass = self._record, self.params.end_mass_kg
        dt = self.dt_s
        for _ in range(steps):
            pressure = self.regulator.step(self._setpoint, dt)[0, 0]
            z = self.height_m
            self.slider_m = float(bellows.play_update(self.slider_m, z,
                                                      record.play_half_width_m))
            self.creep_m = bellows.creep_update(self.creep_m, z, self._creep_relaxation)
            force = bellows.axial_force(record, pressure, z, self.velocity_m_s, self.slider_m,
                                        self.creep_m)
            force = float(force) + self.external_force_n
            self.velocity_m_s += dt * force / mass
            self.height_m += dt * self.velocity_m_s

    def run(self, duration_s: float, record: bool = False) -> np.ndarray | None:
        """Advance ``duration_s``; with ``record`` return heights per step [m]."""
        steps = int(round(duration_s / self.dt_s))
        if not record:
            self.step(steps)
            return None
        out = np.empty(steps)
        for i in range(steps):
            self.step()
            out[i] = self.height_m
        return out
