"""Closed-loop harness: timing, I/O delay, events, disturbances, records."""

from __future__ import annotations

import numpy as np
import pytest

from pneutrunk.modules.calibration.feedforward import load_default_model
from pneutrunk.modules.control import FFvIController
from pneutrunk.modules.errors import InvalidInputError
from pneutrunk.modules.experiments.closed_loop import ClosedLoop, LoopConfig
from pneutrunk.modules.physics.dynamics import ExternalWrench
from pneutrunk.modules.profile.parameters import PNEUTRUNK
from pneutrunk.modules.twin.module_twin import ModuleTwin


@pytest.fixture(scope="module")
def model():
    return load_default_model("pneutrunk")


@pytest.fixture
def loop(model) -> ClosedLoop:
    return ClosedLoop(ModuleTwin(PNEUTRUNK, seed=7), FFvIController(model, PNEUTRUNK, 9.0))


def test_records_one_row_per_control_period(loop):
    record = loop.run(1.0, lambda t: (2.0, 1.0))
    assert loop.period_s == pytest.approx(0.01) and loop.substeps == 10
    assert record.time_s.shape == (100,)
    np.testing.assert_allclose(np.diff(record.time_s), 0.01)
    assert record.tilt_deg.shape == (100, 2) and record.command_bar.shape == (100, 3)
    assert loop.twin.time_s == pytest.approx(1.0)
    np.testing.assert_allclose(record.reference_deg, np.tile([2.0, 1.0], (100, 1)))


def test_commands_reach_the_regulators_one_period_late(loop):
    record = loop.run(0.3, lambda t: (3.0, -2.0))
    np.testing.assert_allclose(loop.twin.dynamics.setpoint_bar[0], record.command_bar[-2])


def test_the_delay_carries_over_between_runs(loop):
    first = loop.run(0.2, lambda t: (3.0, -2.0))
    loop.run(0.01, lambda t: (3.0, -2.0))  # one cycle: it applies the first run's last command
    np.testing.assert_allclose(loop.twin.dynamics.setpoint_bar[0], first.command_bar[-1])


def test_measurements_are_noisy_true_tilts_are_not(loop):
    record = loop.run(2.0, lambda t: (0.0, 0.0))
    noise = record.measured_deg - record.tilt_deg
    assert 0.01 < np.std(noise) < 0.2


def test_ffvi_reaches_and_holds_a_reference(loop):
    record = loop.run(4.0, lambda t: (6.0, -4.0))
    late = record.window(3.0, 4.0)
    assert np.max(late.total_error_deg) < 0.3


def test_events_fire_once_at_their_time(loop):
    calls = []

    def change(t, ctrl):
        calls.append(t)
        ctrl.set_stiffness(10.0)

    record = loop.run(1.0, lambda t: (0.0, 0.0), events=[(0.5, change)])
    assert calls == [pytest.approx(0.5)]
    assert np.all(record.stiffness_bar[record.time_s < 0.5 - 1e-9] == 9.0)
    assert np.all(record.stiffness_bar[record.time_s >= 0.5 - 1e-9] == 10.0)


def test_disturbance_is_applied_and_recorded(model):
    def push(t, tilts_rad):
        return [ExternalWrench("m1_top", (0.0, 0.0, 0.0), (0.0, 4.0, 0.0))]

    free = ClosedLoop(ModuleTwin(PNEUTRUNK, seed=1),
                      FFvIController.feedforward_only(model, PNEUTRUNK, 9.0))
    pushed = ClosedLoop(ModuleTwin(PNEUTRUNK, seed=1),
                        FFvIController.feedforward_only(model, PNEUTRUNK, 9.0))
    a = free.run(2.0, lambda t: (0.0, 0.0))
    b = pushed.run(2.0, lambda t: (0.0, 0.0), disturbance=push)
    assert abs(b.tilt_deg[-1, 1] - a.tilt_deg[-1, 1]) > 1.0  # 4 N m about y tilts about y
    assert np.allclose(b.disturbance_torque_nm[5:], [0.0, 4.0])


@pytest.mark.parametrize("hold, calls", [(1, 200), (5, 40), (10, 20), (25, 20)])
def test_a_disturbance_is_evaluated_every_hold_steps_within_the_period(model, hold, calls):
    times = []

    def push(t, tilts_rad):
        times.append(t)
        return [ExternalWrench("m1_top", (0.0, 0.0, 0.0), (0.0, 4.0 * t, 0.0))]

    loop = ClosedLoop(ModuleTwin(PNEUTRUNK, seed=1),
                      FFvIController.feedforward_only(model, PNEUTRUNK, 9.0),
                      LoopConfig(disturbance_hold_steps=hold))
    loop.run(0.2, lambda t: (0.0, 0.0), disturbance=push)
    assert len(times) == calls           # never held across a control period (10 steps)
    assert times[:3] == pytest.approx([0.0, min(hold, 10) * 1e-3, 2 * min(hold, 10) * 1e-3])


@pytest.mark.parametrize("hold", [0, 2.5])
def test_invalid_hold_rejected(hold):
    with pytest.raises(InvalidInputError, match="disturbance_hold_steps"):
        LoopConfig(disturbance_hold_steps=hold)


def test_progress_reaches_one(loop):
    seen = []
    loop.run(2.5, lambda t: (0.0, 0.0), progress=seen.append)
    assert seen[-1] == 1.0 and all(0.0 <= f <= 1.0 for f in seen)


def test_window_selects_rows(loop):
    record = loop.run(1.0, lambda t: (0.0, 0.0))
    w = record.window(0.2, 0.5)
    assert w.time_s[0] == pytest.approx(0.2) and w.time_s[-1] == pytest.approx(0.49)


@pytest.mark.parametrize("rate", [0.0, -5.0, float("nan")])
def test_invalid_rate_rejected(rate):
    with pytest.raises(InvalidInputError):
        LoopConfig(control_rate_hz=rate)


def test_rate_must_divide_the_physics_rate(model):
    with pytest.raises(InvalidInputError, match="divide"):
        ClosedLoop(ModuleTwin(PNEUTRUNK), FFvIController(model, PNEUTRUNK),
                   LoopConfig(control_rate_hz=300.0))
