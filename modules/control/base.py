"""What every per-module tilt controller shares: its output type, interface and error signal.

The error signal of the lab's controllers (DESIGN 3.5) is per bellows: the bellows-length
error ``e_l = l(alpha_ref) - l(alpha_measured)`` [m] from the inverse kinematics (eq. 1), so
that each bellows has its own scalar loop. A positive error means the bellows must get
longer, i.e. its pressure must rise, so all gains are positive.
"""

from __future__ import annotations

import math
from dataclasses import dataclass
from typing import Protocol, runtime_checkable

import numpy as np

from pneutrunk.modules.calibration.feedforward import FeedForwardModel, level_pressures
from pneutrunk.modules.errors import InvalidInputError
from pneutrunk.modules.kinematics import ModuleGeometry


@dataclass(frozen=True)
class ControllerOutput:
    """One control step of one module.

    Attributes:
        pressures_bar: Commanded pressures of bellows 1, 2, 3, each in ``[0, p_max]`` [bar].
        feedforward_bar: Feed-forward part (zero for a controller without one) [bar].
        correction_bar: Feedback part after saturation, ``pressures - feedforward`` [bar].
        integral_m_s: Running integral of the bellows-length error [m s].
        gain: Integral gain used in this step [bar/(m s)].
        length_error_m: Bellows-length error ``l_ref - l_measured`` [m].
        tilt_error_deg: ``(e_x, e_y)`` = reference minus measured tilt [deg].
        total_error_deg: ``e_t = sqrt(e_x^2 + e_y^2)`` (eq. 13) [deg].
        stiffness_bar: Aggregate-pressure reference used in this step [bar].
        saturated: Per bellows, whether the unsaturated command left ``[0, p_max]``.
    """

    pressures_bar: np.ndarray
    feedforward_bar: np.ndarray
    correction_bar: np.ndarray
    integral_m_s: np.ndarray
    gain: float
    length_error_m: np.ndarray
    tilt_error_deg: np.ndarray
    total_error_deg: float
    stiffness_bar: float
    saturated: np.ndarray


@runtime_checkable
class TiltController(Protocol):
    """The interface the closed-loop harness and the cascade runtime call."""

    @property
    def stiffness_bar(self) -> float:
        """Current aggregate-pressure reference [bar]."""
        ...  # pragma: no cover

    def update(self, reference_deg: np.ndarray, measured_deg: np.ndarray,
               dt_s: float) -> ControllerOutput:
        """One control step from the tilt reference and measurement [deg], period [s]."""
        ...  # pragma: no cover

    def set_stiffness(self, stiffness_bar: float, ramp_s: float = 0.0) -> None:
        """Request a new aggregate pressure [bar], sharply or over ``ramp_s`` [s]."""
        ...  # pragma: no cover

    def reset(self) -> None:
        """Clear every dynamic state (integrators, filters, ramps in progress)."""
        ...  # pragma: no cover


def check_tilt(name: str, value: np.ndarray | tuple[float, float]) -> np.ndarray:
    """A finite ``(2,)`` tilt array [deg], or :class:`InvalidInputError`."""
    arr = np.asarray(value, dtype=float)
    if arr.shape != (2,):
        raise InvalidInputError(name, f"expected (alpha_x, alpha_y), got shape {arr.shape}")
    if not np.all(np.isfinite(arr)):
        raise InvalidInputError(name, f"tilts must be finite, got {arr.tolist()}")
    return arr


def check_period(dt_s: float) -> float:
    """A finite positive control period [s], or :class:`InvalidInputError`."""
    if not (math.isfinite(dt_s) and dt_s > 0):
        raise InvalidInputError("dt_s", f"control period must be finite and > 0, got {dt_s}")
    return float(dt_s)


class LengthError:
    """Bellows-length error from the inverse kinematics of a module profile.

    Args:
        geometry: The module geometry.
    """

    def __init__(self, geometry: ModuleGeometry) -> None:
        self.geometry = geometry

    def __call__(self, reference_deg: np.ndarray, measured_deg: np.ndarray) -> np.ndarray:
        """``l(reference) - l(measured)``, shape ``(3,)`` [m]."""
        lengths = self.lengths_m(np.stack([reference_deg, measured_deg]))
        return lengths[0] - lengths[1]

    def lengths_m(self, tilts_deg: np.ndarray) -> np.ndarray:
        """Bellows lengths at tilts ``(..., 2)`` [deg], shape ``(..., 3)`` [m] (one call)."""
        rad = np.radians(np.asarray(tilts_deg, dtype=float))
        return self.geometry.bellows_lengths(rad[..., 0], rad[..., 1])


class FeedForward:
    """The calibrated feed-forward model, extended linearly outside its ``P_agr`` range.

    The model's coefficients are 7th-order polynomials of ``P_agr`` fitted over the
    calibration levels (paper: 3.6..15 bar); outside that range they diverge within a bar,
    and so does their slope at the range's ends (the paper's stiffness test starts at
    3 bar). Outside the range this evaluates the model at the nearest calibrated level
    and spreads the difference ``P_agr - level`` evenly over the three bellows: the
    tilt-making pressure differences of the nearest level are kept and the sum of the
    pressures still follows ``P_agr`` (``dP_b/dP_agr = 1/3``, the definition of the
    aggregate pressure). Tilts are used as given (the surface is only quadratic in them).

    Args:
        model: The calibrated model.
    """

    def __init__(self, model: FeedForwardModel) -> None:
        self.model = model
        self.p_agr_min_bar, self.p_agr_max_bar = (float(v) for v in model.validity.p_agr_range_bar)
        self._level: float | None = None
        self._surface = np.zeros((3, 6))
        self._stiffness_key: float | None = None
        self._surface_for = self._surface

    def surface_at(self, level_bar: float) -> np.ndarray:
        """Surface coefficients ``(3, 6)`` at a calibrated level ``P_agr`` [bar] (cached).

        The coefficients depend on ``P_agr`` only, which changes only during stiffness
        transitions: the 7th-order polynomials are evaluated once per level. The returned
        array is the cache; do not modify it.
        """
        if level_bar != self._level:
            self._surface = np.ascontiguousarray(self.model.surface_coefficients(level_bar))
            self._level = level_bar
        return self._surface

    def level_and_spread(self, stiffness_bar: float) -> tuple[float, float]:
        """The calibrated level used for ``stiffness_bar`` and the spread per bellows [bar]."""
        requested = float(stiffness_bar)
        level = min(max(requested, self.p_agr_min_bar), self.p_agr_max_bar)
        return level, ((requested - level) / 3.0 if level != requested else 0.0)

    def surface_for(self, stiffness_bar: float) -> np.ndarray:
        """Surface coefficients ``(3, 6)`` for a requested ``P_agr`` [bar] (cached).

        Those of the nearest calibrated level, with the spread outside the range added to
        every bellows' constant term. The returned array is the cache; do not modify it.
        """
        if stiffness_bar != self._stiffness_key:
            level, spread = self.level_and_spread(stiffness_bar)
            surface = self.surface_at(level)
            if spread != 0.0:
                surface = surface.copy()
                surface[:, 0] += spread
            self._surface_for, self._stiffness_key = surface, stiffness_bar
        return self._surface_for

    def __call__(self, reference_deg: np.ndarray, stiffness_bar: float) -> np.ndarray:
        """Feed-forward pressures ``(3,)`` [bar] (not yet clamped to the regulator range)."""
        p = np.empty(3)
        level_pressures(self.surface_for(stiffness_bar), float(reference_deg[0]),
                        float(reference_deg[1]), p)
        return p

    def pressures_at_levels(self, reference_deg: np.ndarray,
                            levels_bar: np.ndarray) -> np.ndarray:
        """Feed-forward pressures ``(L, 3)`` [bar] at one tilt for many ``P_agr`` levels."""
        levels = np.asarray(levels_bar, dtype=float)
        clamped = np.clip(levels, self.p_agr_min_bar, self.p_agr_max_bar)
        p = self.model.pressures_bar(float(reference_deg[0]), float(reference_deg[1]), clamped)
        return p + ((levels - clamped) / 3.0)[:, None]


class StiffnessGovernor:
    """Limits the aggregate-pressure request to what the module can hold at a tilt.

    A module's stiffness range depends on its tilt: far from zero one bellows must be near
    its limit and another near zero, so few aggregate pressures remain (at ``3 p_max``
    only zero tilt is possible). The feed-forward model knows this: where it asks for a
    pressure outside ``[margin, p_max - margin]`` the request cannot be met at this tilt.
    Then the governor uses the nearest level (0.1 bar grid) the model can meet, so the
    tilt reference keeps priority and the integrator is not asked to absorb an
    infeasible feed-forward. Without any feasible level (a tilt outside the workspace)
    it uses the level of smallest violation.

    Args:
        pressure_max_bar: Regulator span [bar].
        margin_bar: Headroom left to the integrator at both ends [bar].
        resolution_bar: Grid step of the search [bar].
    """

    def __init__(self, pressure_max_bar: float, margin_bar: float = 0.1,
                 resolution_bar: float = 0.1) -> None:
        self.pressure_max_bar = float(pressure_max_bar)
        self.margin_bar = float(margin_bar)
        count = int(round(3.0 * pressure_max_bar / resolution_bar)) + 1
        self.levels_bar = np.linspace(0.0, 3.0 * pressure_max_bar, count)
        self._cache_key: tuple[int, float, float, float] | None = None
        self._cache_value = 0.0

    def _violation(self, pressures_bar: np.ndarray) -> np.ndarray:
        lo, hi = self.margin_bar, self.pressure_max_bar - self.margin_bar
        return np.max(np.maximum(lo - pressures_bar, 0.0) + np.maximum(pressures_bar - hi, 0.0),
                      axis=-1)

    def feasible(self, pressures_bar: np.ndarray) -> bool:
        """Whether feed-forward pressures ``(3,)`` [bar] keep the margins at both ends."""
        lo, hi = self.margin_bar, self.pressure_max_bar - self.margin_bar
        return all(lo <= p <= hi for p in pressures_bar.tolist())

    def __call__(self, feedforward: FeedForward, reference_deg: np.ndarray,
                 stiffness_bar: float) -> float:
        """The aggregate pressure [bar] to use at this tilt [deg] for the request [bar].

        Args:
            feedforward: The controller's feed-forward evaluator (passed per call, so a
                runtime may wrap or replace it).
            reference_deg: Tilt reference [deg].
            stiffness_bar: Requested aggregate pressure [bar].
        """
        if self._violation(feedforward(reference_deg, stiffness_bar)) == 0.0:
            return float(stiffness_bar)
        key = (id(feedforward), float(reference_deg[0]), float(reference_deg[1]),
               float(stiffness_bar))
        if key != self._cache_key:
            violation = self._violation(
                feedforward.pressures_at_levels(reference_deg, self.levels_bar))
            feasible = np.nonzero(violation == 0.0)[0]
            if feasible.size:
                best = feasible[np.argmin(np.abs(self.levels_bar[feasible] - stiffness_bar))]
            else:
                best = int(np.argmin(violation))
            self._cache_key, self._cache_value = key, float(self.levels_bar[best])
        return self._cache_value
