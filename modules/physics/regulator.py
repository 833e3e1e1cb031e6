"""Electropneumatic regulator model (SMC ITV1050): dead time, then a rate-limited lag."""

from __future__ import annotations

from collections.abc import Sequence

import numpy as np

from pneutrunk.modules.physics.forces import regulator_records, regulator_step
from pneutrunk.modules.profile.parameters import RegulatorParams


class RegulatorBank:
    """Pressure dynamics of the regulators of one or more modules (three per module).

    A setpoint acts after the regulator's dead time (transport delay, whole physics steps);
    filling and exhausting then have their own time constant and rate limit; setpoints are
    clamped to ``[0, working_max_bar]`` (a regulator cannot make vacuum and its span is set
    to the working range).

    Args:
        params: One parameter set per module.
    """

    def __init__(self, params: Sequence[RegulatorParams]) -> None:
        self.params = tuple(params)
        self.max_bar = np.array([p.working_max_bar for p in self.params])
        self.pressure_bar = np.zeros((len(self.params), 3))
        self._dead_time_s = np.array([p.dead_time_s for p in self.params])
        self._dt_cached: float | None = None
        self._per_step = regulator_records(self.params, 1e-3)
        # Setpoints in flight, one row per physics step of the longest dead time, a ring
        # buffer (a delay line is all a pure transport delay is).
        self._delay_steps = np.zeros(len(self.params), dtype=int)
        self._in_flight = np.zeros((1, len(self.params), 3))
        self._head = 0
        self._delayed = np.zeros((len(self.params), 3))

    def _factors(self, dt_s: float) -> None:
        if self._dt_cached != dt_s:
            self._per_step = regulator_records(self.params, dt_s)
            self._delay_steps = np.rint(self._dead_time_s / dt_s).astype(int)
            held = self._in_flight[self._head].copy()
            self._in_flight = np.repeat(held[None], int(self._delay_steps.max()) + 1, axis=0)
            self._head = 0
            self._dt_cached = dt_s

    def reset(self, pressure_bar: np.ndarray) -> None:
        """Regulators at rest: pressures and every setpoint in flight at ``pressure_bar``."""
        self.pressure_bar[:] = pressure_bar
        self._in_flight[:] = pressure_bar

    def step(self, setpoint_bar: np.ndarray, dt_s: float) -> np.ndarray:
        """Advance the pressures one step towards the (delayed, clamped) setpoints.

        Args:
            setpoint_bar: Commanded pressures, shape ``(N, 3)`` [bar].
            dt_s: Step [s].

        Returns:
            The new pressures ``(N, 3)`` [bar] (the internal array; do not modify).
        """
        regulator_step(self.acting_setpoint(setpoint_bar, dt_s), self.pressure_bar,
                       self._per_step)
        return self.pressure_bar

    def acting_setpoint(self, setpoint_bar: np.ndarray, dt_s: float) -> np.ndarray:
        """Feed this step's setpoints into the dead time; the ones that act now ``(N, 3)``.

        For a caller that runs the lag itself (the chain twin's compiled step, on
        :attr:`per_step` records): exactly one call per step, as :meth:`step` makes.

        Args:
            setpoint_bar: Commanded pressures, shape ``(N, 3)`` [bar].
            dt_s: Step [s].

        Returns:
            ``setpoint_bar`` itself without dead time, else the delayed setpoints (the
            internal array; do not modify).
        """
        self._factors(dt_s)
        if len(self._in_flight) == 1:
            return setpoint_bar
        depth = len(self._in_flight)
        self._in_flight[self._head] = setpoint_bar
        rows = (self._head - self._delay_steps) % depth
        for m, row in enumerate(rows):
            self._delayed[m] = self._in_flight[row, m]
        self._head = (self._head + 1) % depth
        return self._delayed

    @property
    def has_dead_time(self) -> bool:
        """Whether any regulator delays its setpoints by a step or more (at the last step)."""
        return len(self._in_flight) > 1

    def per_step(self, dt_s: float) -> np.ndarray:
        """The lag's records at step ``dt_s`` [s] (the array it reads; do not modify).

        One :data:`~pneutrunk.modules.physics.forces.REGULATOR_DTYPE` record per module.
        """
        self._factors(dt_s)
        return self._per_step
