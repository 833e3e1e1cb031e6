"""The lead the run loop resolves a motion ahead by: declared by the controllers, not the plant."""

from __future__ import annotations

import dataclasses

import numpy as np
import pytest

from pneutrunk.cascade.config import ChainConfig
from pneutrunk.cascade.goals import PositionGoal
from pneutrunk.cascade.runtime.reference_lead import module_lags_s, reference_lead
from pneutrunk.cascade.runtime.runtime import Chain, RuntimeOptions
from pneutrunk.modules.profile.parameters import ModuleProfile

CONTROL_S = 0.01
TASK_S = 0.02


def test_a_light_module_lags_by_one_cycle_and_its_controllers_response_time() -> None:
    profile = ModuleProfile()
    lags = module_lags_s([profile], [0.19], np.zeros(1), np.array([180.0]), CONTROL_S)
    assert lags[0] == pytest.approx(CONTROL_S + 0.19)


def test_a_slow_loaded_module_lags_by_its_regulators_and_its_damping_over_stiffness() -> None:
    profile = ModuleProfile()
    regulator = profile.regulator
    damping, stiffness = 27.0, 96.0
    lags = module_lags_s([profile], [0.19], np.array([damping]), np.array([stiffness]),
                         CONTROL_S)
    own = (0.5 * (regulator.fill_time_constant_s + regulator.exhaust_time_constant_s)
           + (damping + profile.joint_damping_nm_s_per_rad) / stiffness)
    assert own > 0.19 and lags[0] == pytest.approx(CONTROL_S + own)


def test_the_regulators_dead_time_adds_to_the_lag() -> None:
    profile = ModuleProfile()
    delayed = dataclasses.replace(profile, regulator=dataclasses.replace(
        profile.regulator, dead_time_s=0.05))
    plain, late = module_lags_s([profile, delayed], [0.19, 0.19], np.zeros(2),
                                np.full(2, 180.0), CONTROL_S)
    assert late - plain == pytest.approx(0.05)


def test_the_chains_lead_is_its_slowest_module_in_whole_task_periods() -> None:
    lead = reference_lead(np.array([0.2, 0.451, 0.3]), TASK_S)
    assert lead.lead_s == pytest.approx(0.46)
    assert round(lead.lead_s / TASK_S, 9) == int(round(lead.lead_s / TASK_S))


@pytest.mark.parametrize("modules", [3, 6])
def test_the_runtime_declares_its_lead_from_the_nominal_chain_never_the_plant(modules) -> None:
    config = ChainConfig(name=f"c{modules}", module_count=modules)
    nominal = Chain(config)
    drawn = Chain(config, options=RuntimeOptions(plant_seed=3))
    try:
        assert drawn.reference_lead.lead_s == nominal.reference_lead.lead_s
        np.testing.assert_array_equal(drawn.reference_lead.module_lag_s,
                                      nominal.reference_lead.module_lag_s)
        # The loaded base of the longer chain is the slow one.
        lags = nominal.reference_lead.module_lag_s
        assert lags[0] == lags.max() and nominal.reference_lead.lead_s > 0.15
        assert nominal.reference_ahead_s == pytest.approx(
            nominal.task_every * nominal.control_period_s + nominal.reference_lead.lead_s)
    finally:
        nominal.close()
        drawn.close()


def test_an_explicit_lead_replaces_the_declared_one() -> None:
    with Chain(ChainConfig(name="c3", module_count=3),
               options=RuntimeOptions(reference_lead_s=0.0)) as chain:
        assert chain.reference_lead.lead_s == 0.0
        assert chain.reference_ahead_s == pytest.approx(chain.task_every * chain.control_period_s)


class _Recorder:
    """A path planner that records the goals it is asked for (and goes straight to them)."""

    def __init__(self) -> None:
        self.goals: list[PositionGoal] = []

    def __call__(self, start, goal, duration_s):  # noqa: ANN001, ANN204
        self.goals.append(goal)

        class _Reference:
            def __init__(self) -> None:
                self.duration_s = duration_s

            def __call__(self, t_s: float):  # noqa: ANN204
                return goal

        return _Reference()


def test_a_steady_stream_is_extrapolated_by_the_lead_and_a_jump_is_not() -> None:
    recorder = _Recorder()
    with Chain(ChainConfig(name="c3", module_count=3),
               options=RuntimeOptions(path_planner=recorder)) as chain:
        chain.home()
        tip = chain.tip_pose(chain.reference_tilts_rad).translation
        lead, velocity = chain.reference_lead.lead_s, np.array([0.01, 0.0, 0.0])   # 10 mm/s
        for k in range(4):
            chain.command_pose(PositionGoal(tuple(tip + velocity * TASK_S * k)))
            chain.step(chain.task_every)
        sent = [np.asarray(g.position_m) for g in recorder.goals]
        # The first two goals set up the stream's velocity; from then on it is steady.
        np.testing.assert_allclose(sent[0], tip)
        np.testing.assert_allclose(sent[3], tip + velocity * (3 * TASK_S + lead), atol=1e-9)
        jump = tip + np.array([0.0, 0.01, 0.0])
        chain.command_pose(PositionGoal(tuple(jump)))
        np.testing.assert_allclose(recorder.goals[-1].position_m, jump)
