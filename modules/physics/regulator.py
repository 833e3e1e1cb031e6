"""Electropneumatic regulator model (SMC ITV1050): rate-limited first-order lag."""

from __future__ import annotations

from collections.abc import Sequence

import numpy as np

from pneutrunk.modules.physics.forces import regulator_records, regulator_step
from pneutrunk.modules.profile.parameters import RegulatorParams


class RegulatorBank:
    """Pressure dynamics of the regulators of one or more modules (three per module).

    Filling and exhausting have their own time constant and rate limit; setpoints are
    clamped to ``[0, working_max_bar]`` (a regulator cannot make vacuum and its span is set
    to the working range).

    Args:
        params: One parameter set per module.
    """

    def __init__(self, params: Sequence[RegulatorParams]) -> None:
        self.params = tuple(params)
        self.max_bar = np.array([p.working_max_bar for p in self.params])
        self.pressure_bar = np.zeros((len(self.params), 3))
        self._dt_cached: float | None = None
        self._per_step = regulator_records(self.params, 1e-3)

    def _factors(self, dt_s: float) -> None:
        if self._dt_cached != dt_s:
            self._per_step = regulator_records(self.params, dt_s)
            self._dt_cached = dt_s

    def step(self, setpoint_bar: np.ndarray, dt_s: float) -> np.ndarray:
        """Advance the pressures one step towards the (clamped) setpoints.

        Args:
            setpoint_bar: Commanded pressures, shape ``(N, 3)`` [bar].
            dt_s: Step [s].

        Returns:
            The new pressures ``(N, 3)`` [bar] (the internal array; do not modify).
        """
        self._factors(dt_s)
        regulator_step(setpoint_bar, self.pressure_bar, self._per_step)
        return self.pressure_bar
