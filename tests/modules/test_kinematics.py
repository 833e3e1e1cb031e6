"""Inverse kinematics (eq. 1) against Pinocchio and its Jacobian against finite differences."""

import numpy as np
import pinocchio as pin
import pytest

from pneutrunk.modules.errors import InvalidInputError
from pneutrunk.modules.kinematics import ModuleGeometry
from pneutrunk.modules.physics.multibody import ChainModel
from pneutrunk.modules.profile.parameters import PNEUTRUNK


@pytest.fixture(scope="module")
def geometry() -> ModuleGeometry:
    return ModuleGeometry(PNEUTRUNK)


def test_nominal_length_is_twice_the_joint_offset(geometry):
    # Same radius on both plates: at zero tilt every bellows spans h1 + h2.
    np.testing.assert_allclose(geometry.nominal_lengths_m, 0.16, atol=1e-12)


@pytest.mark.parametrize("module_count", [1, 3])
def test_lengths_match_pinocchio_attachment_points(geometry, module_count):
    chain = ChainModel([PNEUTRUNK] * module_count)
    rng = np.random.default_rng(1)
    for _ in range(20):
        tilts = rng.uniform(-0.4, 0.4, size=(module_count, 2))
        pin.framesForwardKinematics(chain.model, chain.data, chain.tilts_to_q(tilts))
        for k in range(module_count):
            T_world_top = chain.data.oMf[chain.top_frame_ids[k]]
            T_world_base = (pin.SE3.Identity() if k == 0
                            else chain.data.oMf[chain.top_frame_ids[k - 1]])
            tops = np.array([T_world_top.act(b) for b in geometry.top_points_m])
            bases = np.array([T_world_base.act(a) for a in geometry.base_points_m])
            expected = np.linalg.norm(tops - bases, axis=1)
            got = geometry.bellows_lengths(tilts[k, 0], tilts[k, 1])
            np.testing.assert_allclose(got, expected, atol=1e-12)


def test_jacobian_matches_finite_differences(geometry):
    rng = np.random.default_rng(2)
    tilts = rng.uniform(-0.5, 0.5, size=(50, 2))
    kin = geometry.kinematics(tilts[:, 0], tilts[:, 1])
    h = 1e-6
    for axis in range(2):
        step = np.zeros(2)
        step[axis] = h
        plus = geometry.bellows_lengths(*(tilts + step).T)
        minus = geometry.bellows_lengths(*(tilts - step).T)
        np.testing.assert_allclose(kin.jacobian_m_per_rad[..., axis], (plus - minus) / (2 * h),
                                   atol=1e-9)


def test_batch_shapes(geometry):
    ax = np.zeros((4, 5))
    kin = geometry.kinematics(ax, ax)
    assert kin.lengths_m.shape == (4, 5, 3)
    assert kin.jacobian_m_per_rad.shape == (4, 5, 3, 2)


def test_tilt_directions_follow_the_bellows(geometry):
    # Bellows 1 sits on +y: tilting about +x lengthens it, and two bellows get shorter.
    kin = geometry.kinematics(0.0, 0.0)
    assert kin.jacobian_m_per_rad[0, 0] > 0
    assert np.all(kin.jacobian_m_per_rad[1:, 0] < 0)
    assert abs(kin.jacobian_m_per_rad[0, 1]) < 1e-12


@pytest.mark.parametrize("bad", [np.nan, np.inf])
def test_non_finite_tilt_is_rejected(geometry, bad):
    with pytest.raises(InvalidInputError, match="alpha"):
        geometry.kinematics(bad, 0.0)
