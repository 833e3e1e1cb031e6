"""Load feed-forward, sway damping and stability stiffness of loaded modules."""

from __future__ import annotations

import numpy as np
import pinocchio as pin
import pytest

from pneutrunk.cascade.runtime.load_compensation import (
    CannotStandError,
    CompensatedFeedForward,
    LoadCompensation,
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


def test_offsets_balance_gravity_and_keep_p_agr(ff: FeedForward) -> None:
    chain = ChainModel([PNEUTRUNK] * 4)
    comp = LoadCompensation(chain)
    tilts = np.radians([[3.0, -2.0], [2.0, 1.0], [-1.0, 2.0], [1.0, 1.0]])
    p = np.array([ff(np.degrees(t), 12.0) for t in tilts])
    dp = comp.offsets_bar(tilts, p)
    np.testing.assert_allclose(dp.sum(axis=1), 0.0, atol=1e-9)
    forces = BellowsForceModel(chain)
    gravity = pin.computeGeneralizedGravity(chain.model, chain.model.createData(),
                                            chain.tilts_to_q(tilts))[chain.tilt_q_index]
    before = np.abs(forces.static_torques(tilts, p) - gravity)
    after = np.abs(forces.static_torques(tilts, p + dp) - gravity)
    assert after[0].max() < 0.1 * before[0].max()  # the base module carries three others


def test_damping_opposes_the_rate(ff: FeedForward) -> None:
    chain = ChainModel([PNEUTRUNK] * 6)
    comp = LoadCompensation(chain)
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
    chain = ChainModel([PNEUTRUNK] * 8)
    needed = stability_stiffness_bar(chain, [ff] * 8, np.zeros(8), np.full(8, 15.0))
    with pytest.raises(CannotStandError) as caught:
        check_can_stand(chain, [ff] * 8, np.full(8, needed[0] - 0.5))
    error = caught.value
    assert error.module == 1 and error.needed_bar == pytest.approx(needed[0])
    assert "module 1" in str(error) and f"{needed[0]:.1f} bar" in str(error)
    assert "\n" not in str(error)
    # With the range it needs, the same chain is accepted.
    check_can_stand(chain, [ff] * 8, np.full(8, needed[0]))


def test_integral_gain_scale_falls_with_carried_inertia() -> None:
    scale = integral_gain_scale(ChainModel([PNEUTRUNK] * 5))
    assert scale[-1] == pytest.approx(1.0) and np.all(np.diff(scale) > 0)
    assert np.all((scale > 0) & (scale <= 1.0))
