"""Load feed-forward, sway damping and stability stiffness of loaded modules."""

from __future__ import annotations

import numpy as np
import pinocchio as pin
import pytest

from pneutrunk.cascade.errors import CascadeError
from pneutrunk.cascade.runtime.load_compensation import (
    CannotStandError,
    CompensatedFeedForward,
    LoadCompensation,
    NominalModules,
    check_can_stand,
    integral_gain_scale,
    stability_stiffness_bar,
)
from pneutrunk.modules.calibration.feedforward import load_default_model
from pneutrunk.modules.control.base import FeedForward
from pneutrunk.modules.physics.dynamics import BellowsForceModel
from pneutrunk.modules.physics.multibody import ChainModel
from pneutrunk.modules.profile.parameters import PNEUTRUNK


@pytest.fixture(scope="module")
def ff() -> FeedForward:
    return FeedForward(load_default_model("pneutrunk"))


def test_fast_feedforward_equals_the_controllers(ff: FeedForward) -> None:
    fast = CompensatedFeedForward(ff)
    rng = np.random.default_rng(0)
    for _ in range(200):  # inside and outside the calibrated P_agr range
        ref, s = rng.uniform(-15.0, 15.0, 2), rng.uniform(1.0, 16.0)
        np.testing.assert_allclose(fast(ref, s), ff(ref, s), atol=1e-12)
    fast.offset_bar = np.array([0.1, -0.2, 0.1])
    np.testing.assert_allclose(fast(ref, s), ff(ref, s) + fast.offset_bar, atol=1e-12)
    levels = np.linspace(0.0, 15.0, 31)
    np.testing.assert_allclose(fast.pressures_at_levels(ref, levels),
                               ff.pressures_at_levels(ref, levels) + fast.offset_bar,
                               atol=1e-12)


def _gravity(chain: ChainModel, tilts: np.ndarray) -> np.ndarray:
    return pin.computeGeneralizedGravity(chain.model, chain.model.createData(),
                                         chain.tilts_to_q(tilts))[chain.tilt_q_index]


def test_offsets_carry_the_load_from_the_nominal_model_alone(ff: FeedForward) -> None:
    # Judged on the twin's force model, which the compensation never evaluates: what is left
    # is the feed-forward model's own error on a module alone (the integrators' job).
    chain = ChainModel([PNEUTRUNK] * 4)
    comp = LoadCompensation(NominalModules.of(chain, [ff] * 4))
    tilts = np.radians([[3.0, -2.0], [2.0, 1.0], [-1.0, 2.0], [1.0, 1.0]])
    p = np.array([ff(np.degrees(t), 12.0) for t in tilts])
    dp = comp.offsets_bar(tilts, p)
    np.testing.assert_allclose(dp.sum(axis=1), 0.0, atol=1e-9)
    forces = BellowsForceModel(chain)
    gravity = _gravity(chain, tilts)
    alone = ChainModel([PNEUTRUNK])
    ff_error = np.array([BellowsForceModel(alone).static_torques(t[None], pk[None])[0]
                         - _gravity(alone, t[None])[0] for t, pk in zip(tilts, p, strict=True)])
    load = np.abs(forces.static_torques(tilts, p) - gravity - ff_error)
    left = np.abs(forces.static_torques(tilts, p + dp) - gravity - ff_error)
    assert load[0].max() > 1.0                        # the base module carries three others
    assert np.all(left.max(axis=1) < 0.05 * load.max(axis=1) + 1e-3)


def test_nominal_modules_need_one_model_per_module(ff: FeedForward) -> None:
    with pytest.raises(CascadeError, match="2 feed-forward models for 3 modules"):
        NominalModules.of(ChainModel([PNEUTRUNK] * 3), [ff] * 2)


def test_tilt_stiffness_from_the_feedforward_slope_matches_the_twin(ff: FeedForward) -> None:
    # The bellows' stiffness the controller infers from its calibrated model and declared
    # force per bar agrees with the twin's physics within 2 % (the model's fit error).
    chain = ChainModel([PNEUTRUNK] * 5)
    comp = LoadCompensation(NominalModules.of(chain, [ff] * 5))
    tilts = np.radians([[4.0, -3.0], [2.0, 1.0], [-1.0, 2.0], [1.0, 1.0], [0.0, 0.0]])
    p = np.array([ff(np.degrees(t), 9.0) for t in tilts])
    forces = BellowsForceModel(chain)
    b0 = forces.static_torques(tilts, p)
    twin = np.zeros(5)
    for axis in range(2):
        ti = tilts.copy()
        ti[:, axis] += 1e-3
        twin += -(forces.static_torques(ti, p) - b0)[:, axis] / 1e-3 / 2.0
    _, bellows = comp.tilt_stiffness(tilts, p)
    np.testing.assert_allclose(bellows, twin, rtol=0.02)


def test_damping_opposes_the_rate(ff: FeedForward) -> None:
    chain = ChainModel([PNEUTRUNK] * 6)
    comp = LoadCompensation(NominalModules.of(chain, [ff] * 6))
    tilts = np.zeros((6, 2))
    comp.offsets_bar(tilts, np.array([ff(np.zeros(2), 14.0)] * 6))
    rates = np.tile([[0.1, -0.05]], (6, 1))
    dp = comp.damping_offsets_bar(rates)
    forces = BellowsForceModel(chain)
    p = np.array([ff(np.zeros(2), 14.0)] * 6)
    torque = forces.static_torques(tilts, p + dp) - forces.static_torques(tilts, p)
    assert np.all(torque[:3] * rates[:3] < 0)  # the loaded base modules are damped
    np.testing.assert_allclose(dp.sum(axis=1), 0.0, atol=1e-9)


def test_long_chains_need_stiffer_bases(ff: FeedForward) -> None:
    chain = ChainModel([PNEUTRUNK] * 6)
    levels = stability_stiffness_bar(chain, [ff] * 6, np.full(6, 3.6), np.full(6, 14.4))
    assert np.all(np.diff(levels) <= 1e-9) and levels[0] > levels[-1]
    assert levels[-1] == pytest.approx(3.6)


@pytest.mark.parametrize("modules", [3, 7])
def test_chains_the_model_range_carries_are_accepted(ff: FeedForward, modules: int) -> None:
    check_can_stand(ChainModel([PNEUTRUNK] * modules), [ff] * modules,
                    np.full(modules, ff.model.validity.p_agr_range_bar[1]))


def test_a_chain_its_base_cannot_carry_is_refused_naming_module_and_p_agr(
        ff: FeedForward) -> None:
    chain = ChainModel([PNEUTRUNK] * 7)
    needed = stability_stiffness_bar(chain, [ff] * 7, np.zeros(7), np.full(7, 15.0))
    with pytest.raises(CannotStandError) as caught:
        check_can_stand(chain, [ff] * 7, np.full(7, needed[0] - 0.5))
    error = caught.value
    assert error.module == 1 and error.needed_bar == pytest.approx(needed[0])
    assert "module 1" in str(error) and f"{needed[0]:.1f} bar" in str(error)
    assert "\n" not in str(error)
    # With the range it needs, the same chain is accepted.
    check_can_stand(chain, [ff] * 7, np.full(7, needed[0]))


def test_a_chain_no_p_agr_carries_is_refused(ff: FeedForward) -> None:
    with pytest.raises(CannotStandError, match="more P_agr than its bellows can give") as caught:
        check_can_stand(ChainModel([PNEUTRUNK] * 9), [ff] * 9, np.full(9, 15.0))
    assert caught.value.module == 1 and caught.value.needed_bar == float("inf")


def test_integral_gain_scale_falls_with_carried_inertia() -> None:
    scale = integral_gain_scale(ChainModel([PNEUTRUNK] * 5))
    assert scale[-1] == pytest.approx(1.0) and np.all(np.diff(scale) > 0)
    assert np.all((scale > 0) & (scale <= 1.0))


def test_a_chain_on_a_drawn_plant_reaches_its_goal_with_the_nominal_compensation() -> None:
    from pneutrunk.cascade.config import ChainConfig
    from pneutrunk.cascade.goals import PoseGoal
    from pneutrunk.cascade.runtime.runtime import Chain, RuntimeOptions

    options = RuntimeOptions(plant_seed=3)
    with Chain(ChainConfig(name="c4", module_count=4), options=options) as chain:
        # The compensation holds the nominal chain; the twin runs a different one.
        assert chain.load_compensation.chain is chain.built.model
        assert chain.sim.chain.profiles != chain.built.profiles
        assert chain.home()
        tilts = np.radians([[3.0, -2.0], [-1.5, 2.5], [2.0, 1.5], [1.0, -1.0]])
        outcome = chain.move_to(PoseGoal.from_se3(chain.built.model.tip_pose(tilts)),
                                timeout_s=20.0)
    assert outcome.settled and outcome.position_err_mm <= 2.0
    assert outcome.orientation_err_deg <= 1.0
