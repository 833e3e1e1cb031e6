"""Motion limits: P_agr rates from the regulators, checks of bad limits."""

from __future__ import annotations

import math

import numpy as np
import pytest

from pneutrunk.modules.profile.parameters import get_profile
from pneutrunk.planners.errors import PathError
from pneutrunk.planners.limits import (
    BELLOWS_PER_MODULE,
    REGULATOR_SHARE,
    MotionLimits,
    regulator_p_agr_rates,
)


def test_p_agr_rates_are_three_regulators_at_their_share_of_the_rate_limits() -> None:
    profile = get_profile("pneutrunk")
    rise, fall = regulator_p_agr_rates([profile, profile])
    reg = profile.regulator
    assert rise == pytest.approx(BELLOWS_PER_MODULE * REGULATOR_SHARE
                                 * reg.fill_rate_limit_bar_per_s)
    assert fall == pytest.approx(BELLOWS_PER_MODULE * REGULATOR_SHARE
                                 * reg.exhaust_rate_limit_bar_per_s)
    limits = MotionLimits().with_regulator_rates([profile])
    np.testing.assert_allclose(limits.p_agr_rate_bar_s(np.array([True, False])), [rise, fall])
    kept = MotionLimits(p_agr_rise_rate_bar_s=1.0).with_regulator_rates([profile])
    assert kept.p_agr_rise_rate_bar_s == 1.0 and kept.p_agr_fall_rate_bar_s == fall


@pytest.mark.parametrize("name", ["tip_speed_m_s", "tilt_rate_rad_s", "p_agr_fall_rate_bar_s"])
@pytest.mark.parametrize("value", [0.0, -1.0, math.inf, math.nan])
def test_bad_limits_are_refused(name: str, value: float) -> None:
    with pytest.raises(PathError, match=name):
        MotionLimits(**{name: value})
