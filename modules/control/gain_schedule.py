"""Gain schedules ``K_i(e_t)`` of the variable-gain I-controller (paper eq. 12-14).

A schedule maps the total tilt error ``e_t = sqrt(e_x^2 + e_y^2)`` [deg] (eq. 13) to the
integral gain [bar/(m s)] applied to the bellows-length error (see
:mod:`pneutrunk.modules.control.ffvi` for the units). The paper fixes two anchor points from its
experiments: ``K_i = 350`` works well below 1 deg, ``K_i = 75`` causes no significant
overshoot below 5 deg; its eq. 14 is the straight line through them. It names exponential
and logarithmic shapes as future work: all shapes here go through the same two anchors and
are clamped to ``[min(K), max(K)]`` of the anchors, so they differ only in how the gain falls
between 1 and 5 deg.

Every schedule is a frozen dataclass with ``__call__(e_t_deg) -> gain`` and works on
scalars and arrays.
"""

from __future__ import annotations

import math
from dataclasses import dataclass
from typing import Protocol, runtime_checkable

import numpy as np

from pneutrunk.modules.errors import InvalidInputError

#: The paper's anchors: (error [deg], gain [bar/(m s)]).
PAPER_ANCHORS: tuple[tuple[float, float], tuple[float, float]] = ((1.0, 350.0), (5.0, 75.0))


@runtime_checkable
class GainSchedule(Protocol):
    """Anything that maps the total tilt error [deg] to an integral gain [bar/(m s)]."""

    def __call__(self, e_t_deg: float | np.ndarray) -> float | np.ndarray:
        """Gain [bar/(m s)] at the total tilt error ``e_t_deg`` [deg] (scalar or array)."""
        ...  # pragma: no cover

    @property
    def bounds(self) -> tuple[float, float]:
        """``(min, max)`` of the gain over all errors [bar/(m s)]."""
        ...  # pragma: no cover


def _check_anchors(anchors: tuple[tuple[float, float], tuple[float, float]]) -> None:
    (e1, k1), (e2, k2) = anchors
    if not all(math.isfinite(v) for v in (e1, k1, e2, k2)):
        raise InvalidInputError("anchors", "must be finite")
    if not 0.0 <= e1 < e2:
        raise InvalidInputError("anchors", f"need 0 <= e1 < e2 [deg], got {e1}, {e2}")
    if not (k1 > 0 and k2 > 0):
        raise InvalidInputError("anchors", f"gains must be > 0, got {k1}, {k2}")


def _as_output(value: np.ndarray, like: float | np.ndarray) -> float | np.ndarray:
    return float(value) if np.ndim(like) == 0 else value


def _error(e_t_deg: float | np.ndarray) -> np.ndarray:
    e = np.abs(np.asarray(e_t_deg, dtype=float))
    # A non-finite error (e.g. a lost sensor) must not produce a non-finite gain: treat it
    # as a large error, which selects the cautious end of the schedule.
    return np.where(np.isfinite(e), e, np.inf)


@dataclass(frozen=True)
class ConstantGain:
    """A fixed integral gain (the paper's constant-gain comparison: 350 or 75).

    Attributes:
        gain: Integral gain [bar/(m s)].
    """

    gain: float

    def __post_init__(self) -> None:
        if not (math.isfinite(self.gain) and self.gain >= 0):
            raise InvalidInputError("gain", f"must be finite and >= 0, got {self.gain}")

    def __call__(self, e_t_deg: float | np.ndarray) -> float | np.ndarray:
        """Gain [bar/(m s)] at the total tilt error ``e_t_deg`` [deg] (scalar or array)."""
        return _as_output(np.full(np.shape(e_t_deg), self.gain), e_t_deg)

    @property
    def bounds(self) -> tuple[float, float]:
        """``(min, max)`` of the gain [bar/(m s)]."""
        return (self.gain, self.gain)


@dataclass(frozen=True)
class _TwoAnchorGain:
    """A schedule through two anchors ``((e1, K1), (e2, K2))``, clamped between their gains.

    Attributes:
        anchors: ``((e1, K1), (e2, K2))`` with ``e1 < e2`` [deg], [bar/(m s)].
    """

    anchors: tuple[tuple[float, float], tuple[float, float]] = PAPER_ANCHORS

    def __post_init__(self) -> None:
        _check_anchors(self.anchors)

    @property
    def bounds(self) -> tuple[float, float]:
        """``(min, max)`` of the gain [bar/(m s)]."""
        (_, k1), (_, k2) = self.anchors
        return (min(k1, k2), max(k1, k2))


@dataclass(frozen=True)
class LinearGain(_TwoAnchorGain):
    """Eq. 12/14: ``K_i = a e_t + b`` through two anchors, clamped between their gains.

    The defaults give the paper's ``K_i = -68.75 e_t + 418.75`` clamped to [75, 350].

    Attributes:
        anchors: ``((e1, K1), (e2, K2))`` with ``e1 < e2`` [deg], [bar/(m s)].
    """

    @property
    def slope(self) -> float:
        """``a`` of eq. 12 [bar/(m s deg)]."""
        (e1, k1), (e2, k2) = self.anchors
        return (k2 - k1) / (e2 - e1)

    @property
    def intercept(self) -> float:
        """``b`` of eq. 12 [bar/(m s)]."""
        (e1, k1), _ = self.anchors
        return k1 - self.slope * e1

    def __call__(self, e_t_deg: float | np.ndarray) -> float | np.ndarray:
        """Gain [bar/(m s)] at the total tilt error ``e_t_deg`` [deg] (scalar or array)."""
        lo, hi = self.bounds
        if isinstance(e_t_deg, float):  # the controller's per-step call: no numpy overhead
            e = abs(e_t_deg) if math.isfinite(e_t_deg) else 1e6
            return min(max(self.slope * min(e, 1e6) + self.intercept, lo), hi)
        e = _error(e_t_deg)
        k = np.clip(self.slope * np.minimum(e, 1e6) + self.intercept, lo, hi)
        return _as_output(k, e_t_deg)


@dataclass(frozen=True)
class ExponentialGain(_TwoAnchorGain):
    """``K_i = K1 (K2/K1)^((e_t - e1)/(e2 - e1))``: geometric fall between the anchors.

    The gain drops fastest just above ``e1`` (relative to the linear schedule it is lower
    in between), clamped between the anchor gains.

    Attributes:
        anchors: ``((e1, K1), (e2, K2))`` [deg], [bar/(m s)].
    """

    def __call__(self, e_t_deg: float | np.ndarray) -> float | np.ndarray:
        """Gain [bar/(m s)] at the total tilt error ``e_t_deg`` [deg] (scalar or array)."""
        (e1, k1), (e2, k2) = self.anchors
        s = np.clip((_error(e_t_deg) - e1) / (e2 - e1), 0.0, 1.0)
        return _as_output(k1 * (k2 / k1) ** s, e_t_deg)


@dataclass(frozen=True)
class LogarithmicGain(_TwoAnchorGain):
    """``K_i = K1 + (K2 - K1) ln(e_t/e1) / ln(e2/e1)``: linear in ``log e_t``.

    The gain changes fastest just above ``e1`` in absolute error but evenly per decade;
    clamped between the anchor gains. Needs ``e1 > 0``.

    Attributes:
        anchors: ``((e1, K1), (e2, K2))`` with ``0 < e1 < e2`` [deg], [bar/(m s)].
    """

    def __post_init__(self) -> None:
        super().__post_init__()
        if self.anchors[0][0] <= 0:
            raise InvalidInputError("anchors", "a logarithmic schedule needs e1 > 0")

    def __call__(self, e_t_deg: float | np.ndarray) -> float | np.ndarray:
        """Gain [bar/(m s)] at the total tilt error ``e_t_deg`` [deg] (scalar or array)."""
        (e1, k1), (e2, k2) = self.anchors
        e = np.clip(_error(e_t_deg), e1, e2)
        return _as_output(k1 + (k2 - k1) * np.log(e / e1) / math.log(e2 / e1), e_t_deg)


SCHEDULES: dict[str, type] = {
    "linear": LinearGain,
    "exponential": ExponentialGain,
    "logarithmic": LogarithmicGain,
}


def make_schedule(shape: str,
                  anchors: tuple[tuple[float, float], tuple[float, float]] = PAPER_ANCHORS
                  ) -> GainSchedule:
    """A gain schedule by shape name through the given anchors.

    Args:
        shape: ``linear``, ``exponential`` or ``logarithmic``.
        anchors: ``((e1, K1), (e2, K2))`` [deg], [bar/(m s)].

    Raises:
        InvalidInputError: On an unknown shape (the message lists the valid ones).
    """
    try:
        cls = SCHEDULES[shape]
    except KeyError:
        raise InvalidInputError(
            "shape", f"unknown gain schedule '{shape}'; valid: {', '.join(SCHEDULES)}") from None
    return cls(anchors)
