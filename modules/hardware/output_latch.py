"""The one I/O timing model of every run loop: a command reaches the regulators one cycle late.

Model. The controllers run in a cyclic task of period ``T`` (10 ms: task class #1 of the B&R
X20CP1684 the lab's modules are wired to). In control cycle ``k`` the task reads its inputs at
``t_k = k T``, computes, and writes its outputs; the PLC transfers outputs to the I/O modules
at the end of the cycle, so a command written in cycle ``k`` reaches the pressure regulators
at the start of cycle ``k + 1`` (``t_{k+1}``) and is held there (zero-order hold) until the
next one arrives. During cycle ``k`` the regulators therefore work toward the command of
cycle ``k - 1``. This is one period of I/O delay on top of the hold.

:class:`OutputLatch` implements the model, once, for every loop that drives a twin:
:class:`~pneutrunk.modules.experiments.closed_loop.ClosedLoop` (the experiments' harness, one
module) and :class:`~pneutrunk.modules.hardware.sim.SimulatedChain` (the ``sim`` adapter under
:class:`~pneutrunk.cascade.runtime.runtime.Chain`). It is clocked by the time of the writes,
not by who calls it how often: a write at time ``t`` becomes due at the first cycle boundary
after ``t`` (``t`` itself counts as inside the cycle that starts there), so a physics advance of
any length applies it at the right physics step. Several writes in one cycle (one per module)
share the boundary; the last value per row wins.
"""

from __future__ import annotations

import math

import numpy as np

from pneutrunk.modules.errors import InvalidInputError

#: Fraction of a period within which a time counts as on a cycle boundary (physics time is a
#: sum of float steps, so ``k T`` is met only to rounding).
_BOUNDARY_TOLERANCE = 1e-6


class OutputLatch:
    """Setpoints written in control cycle ``k``, applied from the start of cycle ``k + 1``.

    Args:
        initial_bar: What the regulators hold before the first command arrives, any shape
            (``(3,)`` for a module, ``(N, 3)`` for a chain) [bar].
        cycle_s: Control period ``T`` [s].

    Attributes:
        cycle_s: Control period [s].
        written_bar: The outputs written so far in the current cycle (not yet applied) [bar].
        applied_bar: What the regulators are working toward now [bar].
    """

    def __init__(self, initial_bar: np.ndarray, cycle_s: float) -> None:
        if not (math.isfinite(cycle_s) and cycle_s > 0):
            raise InvalidInputError("cycle_s", "must be finite and > 0")
        self.cycle_s = float(cycle_s)
        self.applied_bar = np.array(initial_bar, dtype=float)
        self.written_bar = self.applied_bar.copy()
        self._due_s: float | None = None

    @property
    def due_s(self) -> float | None:
        """Time at which the written outputs reach the regulators [s] (``None``: nothing new)."""
        return self._due_s

    def next_boundary_s(self, time_s: float) -> float:
        """Start of the control cycle after the one containing ``time_s`` [s]."""
        cycles = math.floor(time_s / self.cycle_s + _BOUNDARY_TOLERANCE)
        return (cycles + 1) * self.cycle_s

    def write(self, time_s: float, values_bar: np.ndarray, row: int | None = None) -> None:
        """Write outputs at ``time_s`` [s]; they are applied at the next cycle boundary.

        Args:
            time_s: When the task writes (the time of its input read) [s].
            values_bar: New setpoints: a whole array, or one row with ``row`` [bar].
            row: Row (module) to write; ``None`` writes everything.
        """
        self.update(time_s)   # a due command is applied before this cycle's one replaces it
        if row is None:
            self.written_bar[...] = values_bar
        else:
            self.written_bar[row] = values_bar
        if self._due_s is None:
            self._due_s = self.next_boundary_s(time_s)

    def force(self, values_bar: np.ndarray, row: int | None = None) -> None:
        """Set outputs that act at once, outside the task cycle (the hardware's own exhaust)."""
        target = slice(None) if row is None else row
        self.written_bar[target] = values_bar
        self.applied_bar[target] = values_bar

    def update(self, time_s: float) -> np.ndarray:
        """Apply the written outputs if their boundary has come; returns :attr:`applied_bar`."""
        due = self._due_s
        if due is not None and time_s >= due - _BOUNDARY_TOLERANCE * self.cycle_s:
            self.applied_bar[...] = self.written_bar
            self._due_s = None
        return self.applied_bar

    def steps_until_due(self, time_s: float, step_s: float) -> int | None:
        """Physics steps of ``step_s`` [s] from ``time_s`` until the outputs are due.

        Returns ``None`` when nothing is pending, else the whole number of steps (at least 0)
        after which the physics time is at or past the boundary.
        """
        if self._due_s is None:
            return None
        remaining = (self._due_s - time_s) / step_s
        return max(0, math.ceil(remaining - _BOUNDARY_TOLERANCE * self.cycle_s / step_s))
