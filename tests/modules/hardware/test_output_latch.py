"""The one I/O timing model: a command written in cycle k is applied from cycle k + 1."""

from __future__ import annotations

import numpy as np
import pytest

from pneutrunk.modules.errors import InvalidInputError
from pneutrunk.modules.hardware.output_latch import OutputLatch


def test_a_write_is_applied_at_the_next_boundary() -> None:
    latch = OutputLatch(np.zeros(3), 0.01)
    latch.write(0.0, np.array([1.0, 2.0, 3.0]))
    assert latch.due_s == pytest.approx(0.01)
    np.testing.assert_allclose(latch.update(0.0099), 0.0)
    np.testing.assert_allclose(latch.update(0.01), [1.0, 2.0, 3.0])
    assert latch.due_s is None


def test_cycle_k_applies_the_command_of_cycle_k_minus_1() -> None:
    latch = OutputLatch(np.full(3, -1.0), 0.01)
    applied = []
    for k in range(5):
        t = k * 0.01 + 1e-12 * k   # physics time only meets k T to rounding
        latch.write(t, np.full(3, float(k)))
        applied.append(latch.update(t)[0])
    assert applied == [-1.0, 0.0, 1.0, 2.0, 3.0]


def test_rows_written_in_one_cycle_share_the_boundary() -> None:
    latch = OutputLatch(np.zeros((2, 3)), 0.01)
    latch.write(0.02, np.ones(3), row=0)
    latch.write(0.025, np.full(3, 2.0), row=1)
    assert latch.due_s == pytest.approx(0.03)
    np.testing.assert_allclose(latch.update(0.03), [[1.0] * 3, [2.0] * 3])


def test_steps_until_due_and_force() -> None:
    latch = OutputLatch(np.zeros(3), 0.01)
    assert latch.steps_until_due(0.0, 0.001) is None
    latch.write(0.0, np.ones(3))
    assert latch.steps_until_due(0.0, 0.001) == 10
    assert latch.steps_until_due(0.0035, 0.001) == 7
    latch.force(np.zeros(3))   # the hardware's own exhaust acts at once
    np.testing.assert_allclose(latch.applied_bar, 0.0)
    np.testing.assert_allclose(latch.update(0.01), 0.0)


@pytest.mark.parametrize("period", [0.0, -1.0, float("nan")])
def test_period_must_be_positive(period: float) -> None:
    with pytest.raises(InvalidInputError):
        OutputLatch(np.zeros(3), period)
