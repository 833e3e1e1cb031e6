"""Digital twin of one bellows module: the chain dynamics with N = 1, plus its sensors."""

from __future__ import annotations

from collections.abc import Sequence

import numpy as np

from pneutrunk.modules.physics.dynamics import ChainDynamics, ExternalWrench
from pneutrunk.modules.physics.multibody import ChainModel, Payload
from pneutrunk.modules.physics.sensors import TiltSensor
from pneutrunk.modules.physics.statics import StaticSolver
from pneutrunk.modules.profile.parameters import ModuleProfile


class ModuleTwin:
    """A simulated module: three regulated bellows, a universal joint, two potentiometers.

    Args:
        profile: Module profile.
        dt_s: Physics step [s] (1 kHz default).
        seed: Seed of the sensor noise (``None``: fresh entropy).
        payload: Optional payload on the top plate.
    """

    def __init__(self, profile: ModuleProfile, dt_s: float = 1e-3, seed: int | None = 0,
                 payload: Payload | None = None) -> None:
        self.profile = profile
        self.chain = ChainModel([profile], payload=payload)
        self.dynamics = ChainDynamics(self.chain, dt_s=dt_s)
        self.rng = np.random.default_rng(seed)
        self.sensor = TiltSensor(profile.sensor, self.rng)
        self._statics: StaticSolver | None = None

    @property
    def dt_s(self) -> float:
        """Physics step [s]."""
        return self.dynamics.dt_s

    @property
    def time_s(self) -> float:
        """Simulated time [s]."""
        return self.dynamics.time_s

    @property
    def tilts_deg(self) -> np.ndarray:
        """True tilts ``(alpha_x, alpha_y)`` [deg]."""
        return np.degrees(self.dynamics.tilts_rad[0])

    @property
    def pressures_bar(self) -> np.ndarray:
        """True bellows pressures (geometric order) [bar]."""
        return self.dynamics.pressure_bar[0].copy()

    def measure_tilts_deg(self) -> np.ndarray:
        """Tilts as the potentiometers report them (noise, ADC steps, saturation) [deg]."""
        return self.sensor.measure_deg(self.tilts_deg)

    def read_pressures_bar(self) -> np.ndarray:
        """Regulator monitor outputs (with readback noise) [bar]."""
        noise = self.profile.regulator.readback_noise_bar
        return self.pressures_bar + self.rng.normal(0.0, noise, 3) if noise > 0 else \
            self.pressures_bar

    def set_pressures(self, pressures_bar: Sequence[float]) -> None:
        """Command the three regulators (geometric bellows order) [bar]."""
        self.dynamics.set_setpoints(np.asarray(pressures_bar, dtype=float).reshape(1, 3))

    def set_external_wrenches(self, wrenches: Sequence[ExternalWrench]) -> None:
        """External wrenches (frames ``m1_top`` or ``tip``)."""
        self.dynamics.set_external_wrenches(wrenches)

    def step(self, steps: int = 1) -> None:
        """Advance ``steps`` physics steps."""
        self.dynamics.step(steps)

    def run(self, duration_s: float) -> None:
        """Advance ``duration_s`` [s]."""
        self.dynamics.run(duration_s)

    def reset(self, tilts_deg: Sequence[float] = (0.0, 0.0),
              pressures_bar: Sequence[float] = (0.0, 0.0, 0.0)) -> None:
        """Put the module at rest at the given tilts and pressures (relaxed bellows)."""
        self.dynamics.reset(np.radians(np.asarray(tilts_deg, float)).reshape(1, 2),
                            np.asarray(pressures_bar, float).reshape(1, 3))

    def settle_at(self, pressures_bar: Sequence[float]) -> np.ndarray:
        """Reset to the static equilibrium of ``pressures_bar``; returns its tilts [deg]."""
        tilts = self.static_tilts_deg(pressures_bar)
        self.reset(tilts, pressures_bar)
        return tilts

    def static_tilts_deg(self, pressures_bar: Sequence[float]) -> np.ndarray:
        """Static equilibrium tilt for constant pressures, hysteresis relaxed [deg]."""
        if self._statics is None:
            self._statics = StaticSolver(self.chain)
        eq = self._statics.solve(np.asarray(pressures_bar, dtype=float).reshape(1, 3))
        return np.degrees(eq.tilts_rad[0])
