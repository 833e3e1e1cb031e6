"""Motion limits a planned path respects: tip speed, acceleration and jerk, tilt and P_agr rates.

The ``P_agr`` rate limits come from the bellows regulators (SMC ITV1050, modelled in
:mod:`pneutrunk.modules.physics.regulator`): ``P_agr = P_1 + P_2 + P_3`` rises at most as fast
as three regulators fill and falls at most as fast as they exhaust, at their rate limits of
the module profile (``RegulatorParams.fill_rate_limit_bar_per_s`` and
``exhaust_rate_limit_bar_per_s``). Half of that is planned for the stiffness change
(:data:`REGULATOR_SHARE`): the other half stays for the tilt control, which uses the same
regulators at the same time.
"""

from __future__ import annotations

import math
from collections.abc import Sequence
from dataclasses import dataclass

import numpy as np

from pneutrunk.modules.profile.parameters import ModuleProfile
from pneutrunk.planners.errors import PathError

#: Share of the regulators' rate limits a stiffness change may use [1].
REGULATOR_SHARE = 0.5
BELLOWS_PER_MODULE = 3


@dataclass(frozen=True)
class MotionLimits:
    """Limits of a planned motion (SI units inside; the YAML file uses mm and degrees).

    Attributes:
        tip_speed_m_s: Largest tip speed [m/s].
        tip_acceleration_m_s2: Largest tip acceleration, tangential and centripetal
            together [m/s^2].
        tip_jerk_m_s3: Largest rate of change of the path acceleration [m/s^3].
        tilt_rate_rad_s: Largest tilt rate of any module, the norm of its
            ``(d alpha_x/dt, d alpha_y/dt)`` [rad/s].
        p_agr_rise_rate_bar_s: Largest rise rate of any module's ``P_agr`` [bar/s]
            (``None``: from the regulators, :func:`regulator_p_agr_rates`).
        p_agr_fall_rate_bar_s: Largest fall rate of any module's ``P_agr`` [bar/s]
            (``None``: from the regulators).

    Raises:
        PathError: If a limit is not finite and positive.
    """

    tip_speed_m_s: float = 0.02
    tip_acceleration_m_s2: float = 0.05
    tip_jerk_m_s3: float = 0.5
    tilt_rate_rad_s: float = math.radians(15.0)
    p_agr_rise_rate_bar_s: float | None = None
    p_agr_fall_rate_bar_s: float | None = None

    def __post_init__(self) -> None:
        for name in ("tip_speed_m_s", "tip_acceleration_m_s2", "tip_jerk_m_s3",
                     "tilt_rate_rad_s", "p_agr_rise_rate_bar_s", "p_agr_fall_rate_bar_s"):
            value = getattr(self, name)
            if value is not None and not (math.isfinite(value) and value > 0.0):
                raise PathError(f"limit {name} must be finite and > 0, got {value}")

    def with_regulator_rates(self, profiles: Sequence[ModuleProfile]) -> MotionLimits:
        """These limits with unset ``P_agr`` rates filled from the modules' regulators."""
        rise, fall = regulator_p_agr_rates(profiles)
        return MotionLimits(
            self.tip_speed_m_s, self.tip_acceleration_m_s2, self.tip_jerk_m_s3,
            self.tilt_rate_rad_s,
            rise if self.p_agr_rise_rate_bar_s is None else self.p_agr_rise_rate_bar_s,
            fall if self.p_agr_fall_rate_bar_s is None else self.p_agr_fall_rate_bar_s)

    def p_agr_rate_bar_s(self, rising: np.ndarray) -> np.ndarray:
        """Rate limit per module for a ``P_agr`` change that rises where ``rising`` [bar/s].

        Raises:
            PathError: If the rates are unset (call :meth:`with_regulator_rates` first).
        """
        if self.p_agr_rise_rate_bar_s is None or self.p_agr_fall_rate_bar_s is None:
            raise PathError("P_agr rate limits are unset: fill them from the regulators "
                            "with MotionLimits.with_regulator_rates(profiles)")
        return np.where(rising, self.p_agr_rise_rate_bar_s, self.p_agr_fall_rate_bar_s)


def regulator_p_agr_rates(profiles: Sequence[ModuleProfile]) -> tuple[float, float]:
    """``(rise, fall)`` ``P_agr`` rate limits the slowest module's regulators allow [bar/s].

    Three regulators per module at their fill (exhaust) rate limit, times
    :data:`REGULATOR_SHARE`.
    """
    if not profiles:
        raise PathError("no module profiles to take the regulator rates from")
    rise = min(p.regulator.fill_rate_limit_bar_per_s for p in profiles)
    fall = min(p.regulator.exhaust_rate_limit_bar_per_s for p in profiles)
    return (BELLOWS_PER_MODULE * REGULATOR_SHARE * rise,
            BELLOWS_PER_MODULE * REGULATOR_SHARE * fall)


__all__ = ["BELLOWS_PER_MODULE", "REGULATOR_SHARE", "MotionLimits", "regulator_p_agr_rates"]
