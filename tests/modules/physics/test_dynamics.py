"""Chain dynamics on Pinocchio: symmetry, settling, limits, coupling, wrenches, bad input."""

import dataclasses

import numpy as np
import pytest
from hypothesis import HealthCheck, given, settings
from hypothesis import strategies as st

from pneutrunk.modules.errors import InvalidInputError
from pneutrunk.modules.physics.dynamics import ChainDynamics, ExternalWrench
from pneutrunk.modules.physics.multibody import ChainModel, Payload
from pneutrunk.modules.physics.statics import StaticSolver
from pneutrunk.modules.profile.parameters import PNEUTRUNK


@pytest.fixture(scope="module")
def single() -> ChainModel:
    return ChainModel([PNEUTRUNK])


@pytest.fixture(scope="module")
def statics(single) -> StaticSolver:
    return StaticSolver(single)


@pytest.mark.parametrize("level_bar", [0.0, 1.0, 2.5, 5.0])
def test_equal_pressures_give_near_zero_tilt(statics, level_bar):
    eq = statics.solve(np.full((1, 3), level_bar))
    assert np.degrees(np.abs(eq.tilts_rad)).max() < 0.05


@pytest.mark.parametrize("pressures", [(4.0, 1.0, 0.5), (0.3, 2.7, 4.4), (5.0, 0.0, 2.0)])
def test_mirrored_pressures_give_mirrored_tilt(statics, pressures):
    # Bellows 2 and 3 are mirror images through the x-z plane: swapping them negates alpha_y.
    p1, p2, p3 = pressures
    a = np.degrees(statics.solve(np.array([[p1, p2, p3]])).tilts_rad[0])
    b = np.degrees(statics.solve(np.array([[p1, p3, p2]])).tilts_rad[0])
    np.testing.assert_allclose(b, [a[0], -a[1]], atol=1e-6)


def test_dynamics_settle_to_the_static_equilibrium(single, statics):
    dyn = ChainDynamics(single)
    pressures = np.array([[3.5, 1.0, 2.0]])
    dyn.set_setpoints(pressures)
    dyn.run(40.0)  # creep relaxes over seconds
    assert np.abs(dyn.tilt_rates_rad_s).max() < 1e-4
    # With the hysteresis memory the dynamics left behind, statics lands on the same tilt.
    eq = statics.solve(pressures, slider_m=dyn.slider_m)
    np.testing.assert_allclose(np.degrees(dyn.tilts_rad), np.degrees(eq.tilts_rad), atol=0.02)
    # Without it (relaxed bellows) the tilt differs by the hysteresis band, under a degree.
    relaxed = statics.solve(pressures)
    assert np.degrees(np.abs(dyn.tilts_rad - relaxed.tilts_rad)).max() < 1.0


@settings(max_examples=15, deadline=None, suppress_health_check=[HealthCheck.too_slow])
@given(st.lists(st.tuples(*[st.floats(-2.0, 8.0)] * 3), min_size=1, max_size=5))
def test_random_pressure_sequences_stay_finite_and_inside_the_stops(pressure_sequence):
    chain = ChainModel([PNEUTRUNK])
    dyn = ChainDynamics(chain)
    # The stops are compliant (2000 N m/rad): full pressure presses about 1.5 deg into them.
    limits = PNEUTRUNK.tilt_limits_rad + np.radians(2.5) * np.array([-1.0, 1.0])
    for pressures in pressure_sequence:
        dyn.set_setpoints(np.array([pressures]))
        for _ in range(10):
            dyn.step(40)
            tilts = dyn.tilts_rad[0]
            assert np.all(np.isfinite(tilts))
            assert limits[0, 0] <= tilts[0] <= limits[0, 1]
            assert limits[1, 0] <= tilts[1] <= limits[1, 1]
    # With the last pressures held constant, the module settles.
    dyn.run(8.0)
    assert np.abs(dyn.tilt_rates_rad_s).max() < 2e-3


def test_step_is_overdamped(single):
    dyn = ChainDynamics(single)
    dyn.set_setpoints(np.array([[5.0, 0.0, 0.0]]))
    trace = []
    for _ in range(3000):
        dyn.step()
        trace.append(dyn.tilts_rad[0, 0])
    trace = np.degrees(np.array(trace))
    assert trace.max() <= trace[-1] + 0.2  # creep keeps rising; no ringing overshoot


def test_nan_setpoint_is_rejected_and_previous_kept(single):
    dyn = ChainDynamics(single)
    dyn.set_setpoints(np.array([[1.0, 2.0, 3.0]]))
    with pytest.raises(InvalidInputError, match="bellows 2"):
        dyn.set_setpoints(np.array([[1.0, np.nan, 3.0]]))
    np.testing.assert_array_equal(dyn.setpoint_bar, [[1.0, 2.0, 3.0]])
    with pytest.raises(InvalidInputError, match="shape"):
        dyn.set_setpoints(np.zeros(3))


def test_downstream_weight_loads_the_base_module():
    # Same pressures, tilted chain: the base module sags more when it carries the chain.
    tilt_pressures = np.array([[3.0, 1.5, 1.5]])
    one = StaticSolver(ChainModel([PNEUTRUNK], payload=Payload(0.0)))
    heavy = StaticSolver(ChainModel([PNEUTRUNK], payload=Payload(3.0, (0.0, 0.0, 0.1))))
    light_tilt = one.solve(tilt_pressures).tilts_rad[0, 0]
    heavy_tilt = heavy.solve(tilt_pressures).tilts_rad[0, 0]
    assert heavy_tilt > light_tilt  # gravity pulls the tilted top further over
    chain = ChainModel([PNEUTRUNK] * 3)
    eq = StaticSolver(chain).solve(np.tile(tilt_pressures, (3, 1)))
    assert eq.tilts_rad[0, 0] > eq.tilts_rad[2, 0]


def test_external_torque_tilts_the_plate(single):
    dyn = ChainDynamics(single)
    dyn.set_setpoints(np.full((1, 3), 2.0))
    dyn.reset(pressure_bar=np.full((1, 3), 2.0))
    dyn.set_external_wrenches([ExternalWrench("m1_top", torque_nm=(6.0, 0.0, 0.0))])
    dyn.run(1.0)
    assert np.degrees(dyn.tilts_rad[0, 0]) > 1.0
    with pytest.raises(InvalidInputError, match="valid"):
        dyn.set_external_wrenches([ExternalWrench("nowhere")])


def test_chain_of_ten_is_stable(single):
    chain = ChainModel([PNEUTRUNK] * 10)
    dyn = ChainDynamics(chain)
    rng = np.random.default_rng(4)
    dyn.set_setpoints(rng.uniform(0, 5, size=(10, 3)))
    dyn.run(2.0)
    assert np.all(np.isfinite(dyn.q))


def _module(**fields) -> ChainModel:
    return ChainModel([dataclasses.replace(PNEUTRUNK, **fields)])


def test_joint_friction_holds_a_small_change_and_yields_to_a_large_one():
    # 2 N m of Coulomb friction: 0.05 bar more on bellows 1 (about 1.6 N m) does not move
    # the joint beyond its pre-sliding band; 0.5 bar does, as on the frictionless joint.
    sticky = ChainDynamics(_module(joint_friction_nm=2.0))
    free = ChainDynamics(_module())
    moves = {}
    for name, dyn in (("sticky", sticky), ("free", free)):
        dyn.set_setpoints(np.full((1, 3), 3.0))
        dyn.run(3.0)
        start = np.degrees(dyn.tilts_rad[0, 0])
        dyn.set_setpoints(np.array([[3.05, 3.0, 3.0]]))
        dyn.run(3.0)
        small = np.degrees(dyn.tilts_rad[0, 0]) - start
        dyn.set_setpoints(np.array([[3.5, 3.0, 3.0]]))
        dyn.run(3.0)
        moves[name] = (small, np.degrees(dyn.tilts_rad[0, 0]) - start)
    pre_sliding_deg = np.degrees(2.0 / PNEUTRUNK.joint_friction_presliding_nm_per_rad)
    assert abs(moves["sticky"][0]) <= 2 * pre_sliding_deg < abs(moves["free"][0])
    assert moves["sticky"][1] == pytest.approx(moves["free"][1], abs=0.6)


def test_bending_creep_slows_a_step_but_not_where_it_ends(statics):
    creeping = ChainDynamics(_module(bending_creep_stiffness_nm_per_rad=300.0,
                                     bending_creep_time_s=2.0))
    pressures = np.array([[4.0, 2.0, 2.0]])
    final = np.degrees(statics.solve(pressures).tilts_rad[0, 0])
    creeping.set_setpoints(pressures)
    creeping.run(0.5)
    assert abs(np.degrees(creeping.tilts_rad[0, 0])) < 0.6 * abs(final)
    creeping.run(30.0)
    assert np.degrees(creeping.tilts_rad[0, 0]) == pytest.approx(final, abs=0.3)


def test_reset_relaxes_friction_and_creep_at_the_new_tilt(statics):
    dyn = ChainDynamics(_module(joint_friction_nm=2.0, bending_creep_stiffness_nm_per_rad=300.0))
    dyn.set_setpoints(np.array([[0.5, 4.0, 1.0]]))
    dyn.run(2.0)  # friction and creep now hold memories of another tilt
    pressures = np.array([[4.0, 2.0, 1.5]])
    eq = statics.solve(pressures)
    dyn.reset(eq.tilts_rad, pressures)
    dyn.run(1.0)
    # At the static equilibrium, nothing stored pulls the joint away from it.
    assert np.degrees(np.abs(dyn.tilts_rad - eq.tilts_rad)).max() < 0.05
