"""Seeded fuzz of the resolver: random goals of every family, every limit, every status.

The larger run (20,000 goals per chain size, with times) is ``benchmarks/bench_resolver_fuzz.py``.
"""

from __future__ import annotations

import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st

from pneutrunk.cascade.resolver.fuzz import FAMILIES, fuzz_goal
from pneutrunk.cascade.resolver.limits import check_targets
from pneutrunk.cascade.resolver.solver import STATUSES

SEEDED = settings(max_examples=12, deadline=None, derandomize=True)
SIZES = [1, 3, 6, 10]
BUDGET_S = 5e-3


@pytest.mark.parametrize("n", SIZES)
@SEEDED
@given(seed=st.integers(0, 2**32 - 1), family=st.sampled_from(FAMILIES))
def test_every_fuzzed_goal_under_a_budget_gives_feasible_finite_targets(resolver_for, n,
                                                                         seed, family):
    r = resolver_for(n)
    fuzzed = fuzz_goal(r, np.random.default_rng(seed), family)
    res = r.solve(fuzzed.goal, budget_s=BUDGET_S)
    assert res.status in STATUSES
    check = check_targets(r, res.tilts_rad, res.stiffness_bar)
    assert check.ok(), check
    values = np.r_[res.tilts_rad.ravel(), res.stiffness_bar, res.pressures_bar.ravel(),
                   res.position_error_m]
    assert np.all(np.isfinite(values))
    if res.status in ("reached", "clamped"):
        assert res.position_error_mm <= r.settings.position_tolerance_mm
    if res.out_of_reach:     # a provable verdict is never wrong, and searched for no longer
        assert res.status in ("unreachable", "timed_out") and res.restarts == 0


@pytest.mark.parametrize("n", SIZES)
@SEEDED
@given(seed=st.integers(0, 2**32 - 1))
def test_every_reachable_fuzzed_goal_is_reached(resolver_for, n, seed):
    """Tool poses (position, pose or axis) of random feasible targets, with or without a
    stiffness request: reached within the tolerances, never found out of reach."""
    r = resolver_for(n)
    fuzzed = fuzz_goal(r, np.random.default_rng(seed), "reachable")
    res = r.solve(fuzzed.goal)
    assert not res.out_of_reach
    assert res.status in ("reached", "clamped"), (res.status, res.position_error_mm)
    assert res.position_error_mm <= r.settings.position_tolerance_mm
    assert check_targets(r, res.tilts_rad, res.stiffness_bar).ok()
