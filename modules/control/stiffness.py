"""Aggregate-pressure (stiffness) transitions: a sharp step or a smooth ramp.

The paper changed ``P_agr`` in sharp steps and saw up to 1.3 / 1.65 deg of tilt error,
which it attributed to the bellows not changing pressure in sync; it suggested smooth
transitions. A ramp here is a time profile ``s(tau)`` from 0 to 1 over ``duration_s``:

- ``minimum_jerk``: ``10 tau^3 - 15 tau^4 + 6 tau^5`` (zero rate and acceleration at both
  ends: the regulators, which are rate limited and fill faster than they exhaust, are asked
  for no pressure-rate jump);
- ``cosine``: ``(1 - cos(pi tau)) / 2`` (zero rate at both ends);
- ``linear``: constant rate.

A zero duration is a sharp step.
"""

from __future__ import annotations

import math
from dataclasses import dataclass

from pneutrunk.modules.errors import InvalidInputError

RAMP_SHAPES: tuple[str, ...] = ("minimum_jerk", "cosine", "linear")


def ramp_fraction(tau: float, shape: str) -> float:
    """Progress ``s`` in [0, 1] of a ramp at normalised time ``tau`` (clamped to [0, 1])."""
    t = min(max(tau, 0.0), 1.0)
    if shape == "minimum_jerk":
        return t * t * t * (10.0 + t * (-15.0 + 6.0 * t))
    if shape == "cosine":
        return 0.5 * (1.0 - math.cos(math.pi * t))
    if shape == "linear":
        return t
    raise InvalidInputError("shape", f"unknown ramp shape '{shape}'; valid: "
                            f"{', '.join(RAMP_SHAPES)}")


@dataclass(frozen=True)
class StiffnessRamp:
    """One transition of the aggregate pressure.

    Attributes:
        start_bar: ``P_agr`` at the start [bar].
        target_bar: ``P_agr`` at the end [bar].
        duration_s: Length of the transition (0: sharp step) [s].
        shape: One of :data:`RAMP_SHAPES`.
    """

    start_bar: float
    target_bar: float
    duration_s: float = 0.0
    shape: str = "minimum_jerk"

    def __post_init__(self) -> None:
        if not (math.isfinite(self.duration_s) and self.duration_s >= 0):
            raise InvalidInputError("ramp_s", f"must be finite and >= 0, got {self.duration_s}")
        if self.shape not in RAMP_SHAPES:
            raise InvalidInputError("shape", f"unknown ramp shape '{self.shape}'; valid: "
                                    f"{', '.join(RAMP_SHAPES)}")

    def value_bar(self, elapsed_s: float) -> float:
        """``P_agr`` after ``elapsed_s`` of the transition [bar]."""
        if self.duration_s <= 0.0 or elapsed_s >= self.duration_s:
            return self.target_bar
        s = ramp_fraction(elapsed_s / self.duration_s, self.shape)
        return self.start_bar + (self.target_bar - self.start_bar) * s


class StiffnessSetpoint:
    """The controller-side ``P_agr`` reference: holds a value, follows ramps online.

    A new request starts from the current (possibly mid-ramp) value, so requests can be
    changed at any time without a jump.

    Args:
        stiffness_bar: Initial aggregate pressure [bar].
        max_bar: Largest allowed aggregate pressure (three times the regulator span) [bar].
    """

    def __init__(self, stiffness_bar: float, max_bar: float) -> None:
        self.max_bar = float(max_bar)
        self._ramp = StiffnessRamp(self._check(stiffness_bar), self._check(stiffness_bar))
        self._elapsed_s = 0.0
        self._value = self._ramp.target_bar

    def _check(self, stiffness_bar: float) -> float:
        value = float(stiffness_bar)
        if not (math.isfinite(value) and 0.0 <= value <= self.max_bar):
            raise InvalidInputError(
                "stiffness_bar", f"aggregate pressure must be within 0..{self.max_bar:g} bar, "
                f"got {stiffness_bar}")
        return value

    @property
    def value_bar(self) -> float:
        """Current ``P_agr`` reference [bar]."""
        return self._value

    @property
    def target_bar(self) -> float:
        """Where the current transition ends [bar]."""
        return self._ramp.target_bar

    @property
    def progress(self) -> float:
        """Fraction of the current transition done, 0..1 (1 when holding)."""
        span = self._ramp.target_bar - self._ramp.start_bar
        if span == 0.0 or not self.ramping:
            return 1.0
        return (self._value - self._ramp.start_bar) / span

    @property
    def ramping(self) -> bool:
        """Whether a transition is still in progress."""
        return self._value != self._ramp.target_bar

    def request(self, stiffness_bar: float, ramp_s: float = 0.0,
                shape: str = "minimum_jerk") -> None:
        """Start a transition to ``stiffness_bar`` [bar] over ``ramp_s`` [s] (0: step)."""
        self._ramp = StiffnessRamp(self._value, self._check(stiffness_bar), ramp_s, shape)
        self._elapsed_s = 0.0
        if ramp_s <= 0.0:
            self._value = self._ramp.target_bar

    def advance(self, dt_s: float) -> float:
        """Advance the transition by ``dt_s`` [s]; returns the new ``P_agr`` [bar]."""
        if self._value != self._ramp.target_bar:
            self._elapsed_s += dt_s
            self._value = self._ramp.value_bar(self._elapsed_s)
        return self._value

    def reset(self, stiffness_bar: float | None = None) -> None:
        """Drop any transition and hold ``stiffness_bar`` (default: the current target)."""
        value = self._ramp.target_bar if stiffness_bar is None else self._check(stiffness_bar)
        self._ramp = StiffnessRamp(value, value)
        self._elapsed_s = 0.0
        self._value = value
