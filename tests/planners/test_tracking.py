"""Following planned paths in closed loop on the twin: follow(), streaming, the lag."""

from __future__ import annotations

from pathlib import Path

import numpy as np
import pytest

from pneutrunk.cascade.config import ChainConfig
from pneutrunk.cascade.goals import PositionGoal
from pneutrunk.cascade.runtime.runtime import Chain, ChainRuntimeError, RuntimeOptions
from pneutrunk.planners.path_file import load_path
from pneutrunk.planners.plan import Plan, plan
from pneutrunk.planners.tracking import stream, tracking_lag_s

CIRCLE = Path(__file__).resolve().parents[2] / "examples" / "paths" / "circle_30mm.yaml"


def _at_start(chain: Chain) -> Plan:
    """Plan the circle, move to its start, plan it again from there."""
    period = chain.task_every * chain.control_period_s
    first = plan(load_path(CIRCLE), chain.resolver, chain.reference_tilts_rad,
                 chain.stiffness_target_bar, period)
    chain.move_to(first.approach)
    return plan(first.spec, chain.resolver, chain.reference_tilts_rad,
                chain.stiffness_target_bar, period)


@pytest.fixture(scope="module")
def followed():
    with Chain(ChainConfig(name="c3", module_count=3)) as chain:
        chain.home()
        planned = _at_start(chain)
        return planned, chain.follow(planned.reference)


def test_follow_tracks_the_circle_and_ends_on_it(followed) -> None:
    planned, outcome = followed
    assert outcome.status == "followed" and outcome.settled and outcome.faults == ()
    assert outcome.duration_s == pytest.approx(planned.duration_s)
    # The trace is the reference's positions at every control cycle, and its errors.
    assert outcome.time_s.size == pytest.approx(planned.duration_s / 0.01, abs=1)
    errors = np.linalg.norm(outcome.tip_position_m - outcome.reference_position_m, axis=1)
    assert outcome.tracking_rms_mm == pytest.approx(np.sqrt(np.mean(errors ** 2)) * 1e3)
    from_start = np.linalg.norm(outcome.tip_position_m - outcome.reference_position_m[0], axis=1)
    assert from_start.max() > 0.025 and from_start[-1] < 0.005   # across the circle and back
    assert outcome.final_position_err_mm <= 2.0
    assert 0.0 <= outcome.pressure_range_bar[0] and outcome.pressure_range_bar[1] <= 5.0


def test_follow_meets_the_tracking_targets_on_the_circle(followed) -> None:
    _, outcome = followed
    assert outcome.tracking_rms_mm <= 2.0 and outcome.tracking_max_mm <= 5.0


def test_without_a_lead_the_tip_lags_by_about_the_declared_lead(followed) -> None:
    _, led = followed
    with Chain(ChainConfig(name="c3", module_count=3),
               options=RuntimeOptions(reference_lead_s=0.0)) as chain:
        chain.home()
        plain = chain.follow(_at_start(chain).reference)
    with Chain(ChainConfig(name="c3", module_count=3)) as chain:
        declared = chain.reference_lead.lead_s
    # One task period of rounding plus the estimator's 5 ms step.
    assert abs(tracking_lag_s(plain) - declared) <= 0.05
    assert abs(tracking_lag_s(led)) < abs(tracking_lag_s(plain)) / 3
    assert led.tracking_rms_mm < plain.tracking_rms_mm / 2


def test_streaming_poses_at_the_task_rate_tracks_like_follow(followed) -> None:
    _, outcome = followed
    with Chain(ChainConfig(name="c3", module_count=3)) as chain:
        chain.home()
        rms_mm, max_mm = stream(chain, _at_start(chain).reference)
    assert rms_mm <= 1.5 * outcome.tracking_rms_mm
    assert max_mm <= 1.5 * outcome.tracking_max_mm


def test_follow_refuses_a_reference_that_starts_elsewhere() -> None:
    with Chain(ChainConfig(name="c3", module_count=3)) as chain:
        chain.home()
        planned = _at_start(chain)
        chain.move_to(PositionGoal((0.0, 0.01, 0.477)))
        with pytest.raises(ChainRuntimeError, match="starts .* mm from the chain"):
            chain.follow(planned.reference)
