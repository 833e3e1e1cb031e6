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


def _reference_lengths(geometry: ModuleGeometry, ax: np.ndarray, ay: np.ndarray) -> np.ndarray:
    """NumPy reference of eq. 1: ``|a_i - Tz(h1) Ry Rx Tz(h2) b_i|``, matrix by matrix."""
    out = np.empty(ax.shape + (3,))
    for k in np.ndindex(ax.shape):
        sx, cx, sy, cy = np.sin(ax[k]), np.cos(ax[k]), np.sin(ay[k]), np.cos(ay[k])
        rx = np.array([[1, 0, 0], [0, cx, -sx], [0, sx, cx]])
        ry = np.array([[cy, 0, sy], [0, 1, 0], [-sy, 0, cy]])
        for i in range(3):
            b = geometry.top_points_m[i] + [0, 0, geometry.top_offset_m]
            top = ry @ rx @ b + [0, 0, geometry.joint_height_m]
            out[k + (i,)] = np.linalg.norm(top - geometry.base_points_m[i])
    return out


def test_compiled_lengths_match_the_numpy_reference(geometry):
    rng = np.random.default_rng(4)
    ax, ay = rng.uniform(-0.6, 0.6, size=(2, 7, 3))
    np.testing.assert_allclose(geometry.bellows_lengths(ax, ay),
                               _reference_lengths(geometry, ax, ay), atol=1e-14)


def test_chain_kinematics_evaluates_each_module_at_its_own_tilt():
    from pneutrunk.modules.kinematics import chain_kinematics, geometry_records

    profiles = [PNEUTRUNK, PNEUTRUNK]
    tilts = np.array([[0.1, -0.2], [-0.3, 0.05]])
    points, lengths, jac = chain_kinematics(geometry_records(profiles), tilts)
    single = ModuleGeometry(PNEUTRUNK)
    for k in range(2):
        kin = single.kinematics(tilts[k, 0], tilts[k, 1])
        np.testing.assert_allclose(lengths[k], kin.lengths_m, atol=1e-15)
        np.testing.assert_allclose(jac[k], kin.jacobian_m_per_rad, atol=1e-15)
        np.testing.assert_allclose(points[k], single.top_points_in_base(*tilts[k]), atol=1e-15)
