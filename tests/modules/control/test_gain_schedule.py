"""Gain schedules K_i(e_t): the paper's eq. 14, the other shapes, bounds and validation."""

from __future__ import annotations

import numpy as np
import pytest
from hypothesis import given
from hypothesis import strategies as st

from pneutrunk.modules.control.gain_schedule import (
    PAPER_ANCHORS,
    ConstantGain,
    ExponentialGain,
    GainSchedule,
    LinearGain,
    LogarithmicGain,
    make_schedule,
)
from pneutrunk.modules.errors import InvalidInputError

SHAPES = [LinearGain(), ExponentialGain(), LogarithmicGain()]


def test_linear_default_is_eq_14():
    schedule = LinearGain()
    assert schedule.slope == pytest.approx(-68.75)
    assert schedule.intercept == pytest.approx(418.75)
    for e in (1.5, 2.0, 3.7, 4.9):
        assert schedule(e) == pytest.approx(-68.75 * e + 418.75)


@pytest.mark.parametrize("schedule", SHAPES, ids=lambda s: type(s).__name__)
def test_shapes_pass_through_the_paper_anchors(schedule: GainSchedule):
    for e, k in PAPER_ANCHORS:
        assert schedule(e) == pytest.approx(k)
    assert schedule.bounds == (75.0, 350.0)


@pytest.mark.parametrize("schedule", SHAPES, ids=lambda s: type(s).__name__)
def test_clamped_outside_the_anchors(schedule: GainSchedule):
    assert schedule(0.0) == pytest.approx(350.0)
    assert schedule(40.0) == pytest.approx(75.0)
    assert schedule(float("inf")) == pytest.approx(75.0)
    # A lost sensor (NaN error) selects the cautious end, never a NaN gain.
    assert schedule(float("nan")) == pytest.approx(75.0)


@pytest.mark.parametrize("schedule", SHAPES, ids=lambda s: type(s).__name__)
@given(e=st.floats(min_value=-1e6, max_value=1e6, allow_nan=False))
def test_gain_stays_in_bounds(schedule: GainSchedule, e: float):
    lo, hi = schedule.bounds
    assert lo - 1e-9 <= schedule(e) <= hi + 1e-9


@pytest.mark.parametrize("schedule", SHAPES, ids=lambda s: type(s).__name__)
def test_monotone_non_increasing(schedule: GainSchedule):
    k = schedule(np.linspace(0.0, 8.0, 400))
    assert np.all(np.diff(k) <= 1e-9)


def test_shapes_differ_between_anchors():
    e = 3.0
    assert ExponentialGain()(e) < LinearGain()(e)
    assert LogarithmicGain()(e) < LinearGain()(e)


def test_arrays_in_arrays_out_scalars_out_scalars():
    k = LinearGain()(np.array([0.5, 2.0, 9.0]))
    assert isinstance(k, np.ndarray) and k.shape == (3,)
    assert isinstance(LinearGain()(2.0), float)
    assert isinstance(ConstantGain(350.0)(2.0), float)


def test_constant_gain():
    assert ConstantGain(75.0)(np.array([0.0, 3.0, 100.0])).tolist() == [75.0, 75.0, 75.0]
    assert ConstantGain(350.0).bounds == (350.0, 350.0)


@pytest.mark.parametrize("anchors", [((5.0, 75.0), (1.0, 350.0)), ((1.0, -1.0), (5.0, 75.0)),
                                     ((1.0, float("nan")), (5.0, 75.0))])
def test_invalid_anchors_rejected(anchors):
    with pytest.raises(InvalidInputError):
        LinearGain(anchors)


def test_logarithmic_needs_positive_first_anchor():
    with pytest.raises(InvalidInputError):
        LogarithmicGain(((0.0, 350.0), (5.0, 75.0)))


def test_make_schedule_by_name_and_unknown_name():
    assert isinstance(make_schedule("exponential"), ExponentialGain)
    with pytest.raises(InvalidInputError, match="linear"):
        make_schedule("cubic")


def test_negative_constant_gain_rejected():
    with pytest.raises(InvalidInputError):
        ConstantGain(-1.0)
