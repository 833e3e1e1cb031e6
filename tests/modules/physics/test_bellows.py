"""Bellows physics (eq. 4, eq. 8), the regulator lag, the sensors, and the compiled kernels."""

import numpy as np
import pytest

from pneutrunk.modules.kinematics import ModuleGeometry
from pneutrunk.modules.physics import bellows
from pneutrunk.modules.physics.dynamics import BellowsForceModel
from pneutrunk.modules.physics.multibody import ChainModel
from pneutrunk.modules.physics.regulator import RegulatorBank
from pneutrunk.modules.physics.sensors import TiltSensor
from pneutrunk.modules.profile.parameters import (
    PNEUTRUNK,
    BellowsParams,
    RegulatorParams,
    TiltSensorParams,
)


def test_free_length_is_equation_4():
    paper = BellowsParams()  # the class defaults are the bench bellows of eq. 4
    np.testing.assert_allclose(bellows.free_length_m(paper, [0.0, 5.0]), [0.1200, 0.151125])


def test_free_length_slope_matches_finite_differences():
    p = np.linspace(0, 5, 11)
    h = 1e-6
    fd = (bellows.free_length_m(PNEUTRUNK.bellows, p + h)
          - bellows.free_length_m(PNEUTRUNK.bellows, p - h)) / (2 * h)
    np.testing.assert_allclose(bellows.free_length_slope_m_per_bar(PNEUTRUNK.bellows, p), fd,
                               rtol=1e-6)


def test_stiffness_grows_with_pressure():
    # Polytropic air spring: the pressurised bellows is several times stiffer (Table 1 asymmetry).
    k = bellows.stiffness_n_per_m(PNEUTRUNK.bellows, np.array([0.0, 2.5, 5.0]), 0.15)
    assert np.all(np.diff(k) > 0)
    assert k[2] / k[0] > 4


def test_play_operator_keeps_memory():
    slider = bellows.play_update(np.array([0.0]), np.array([0.01]), 0.002)
    assert slider[0] == pytest.approx(0.008)
    back = bellows.play_update(slider, np.array([0.009]), 0.002)
    assert back[0] == pytest.approx(0.008)  # inside the band: no motion


def test_kernel_forces_match_the_reference_formulas():
    chain = ChainModel([PNEUTRUNK])
    forces = BellowsForceModel(chain)
    geometry = ModuleGeometry(PNEUTRUNK)
    rng = np.random.default_rng(3)
    for _ in range(10):
        tilts = rng.uniform(-0.25, 0.25, size=(1, 2))  # inside the stops (no stop torque)
        pressure = rng.uniform(0, 5, size=(1, 3))
        tau = forces.static_torques(tilts, pressure)
        kin = geometry.kinematics(tilts[0, 0], tilts[0, 1])
        z = kin.lengths_m - PNEUTRUNK.bellows.fitting_length_m
        f = bellows.spring_force_n(PNEUTRUNK.bellows, pressure[0], z)
        expected = kin.jacobian_m_per_rad.T @ f - PNEUTRUNK.bending_stiffness_nm_per_rad * tilts[0]
        np.testing.assert_allclose(tau[0], expected, rtol=1e-10, atol=1e-10)


def test_regulator_fills_faster_than_it_exhausts_and_clamps():
    params = RegulatorParams()
    bank = RegulatorBank([params])
    dt = 1e-3
    for _ in range(600):
        bank.step(np.full((1, 3), 9.0), dt)  # beyond the working range: clamped
    assert bank.pressure_bar.max() <= params.working_max_bar + 1e-12
    assert bank.pressure_bar.min() > 0.95 * params.working_max_bar
    for _ in range(300):
        bank.step(np.full((1, 3), -3.0), dt)  # no vacuum
    assert bank.pressure_bar.min() >= 0.0
    assert bank.pressure_bar.max() > 0.05 * params.working_max_bar  # exhaust is slower


def test_regulator_rate_limit():
    params = RegulatorParams()
    bank = RegulatorBank([params])
    bank.step(np.full((1, 3), 5.0), 1e-3)
    assert bank.pressure_bar[0, 0] <= params.fill_rate_limit_bar_per_s * 1e-3 + 1e-12


def test_sensor_saturates_and_quantises():
    sensor = TiltSensor(TiltSensorParams(noise_std_deg=0.0, quantisation_deg=0.1),
                        np.random.default_rng(0))
    out = sensor.measure_deg(np.array([0.123, -80.0]))
    assert out[0] == pytest.approx(0.1)
    # Reading saturates at -130: about -44 deg of tilt (potentiometer_calibration.xlsx).
    assert out[1] == pytest.approx((-130 + 86.5) / 0.98, abs=0.1)


def test_sensor_noise_has_the_configured_spread():
    sensor = TiltSensor(TiltSensorParams(noise_std_deg=0.2, quantisation_deg=0.0),
                        np.random.default_rng(0))
    samples = sensor.measure_deg(np.zeros(20000))
    assert np.std(samples) == pytest.approx(0.2, rel=0.05)


def test_stiffness_matches_the_numpy_reference_of_equation_8():
    b = PNEUTRUNK.bellows
    p = np.linspace(0.0, 5.0, 6)
    z = np.linspace(0.0005, 0.2, 6)
    # Reference: k = P_abs n A^2 / V + P_gauge dA/dz + k_rubber, V = V_tube + A max(z, 1 mm).
    p_pa = p * 1e5
    volume = b.tube_volume_m3 + b.effective_area_m2 * np.maximum(z, 1e-3)
    expected = ((p_pa + 101_325.0) * b.polytropic_index * b.effective_area_m2 ** 2 / volume
                + p_pa * b.area_slope_m2_per_m + b.material_stiffness_n_per_m)
    np.testing.assert_allclose(bellows.stiffness_n_per_m(b, p, z), expected, rtol=1e-13)


def test_free_length_matches_the_numpy_reference_of_equation_4():
    b = PNEUTRUNK.bellows
    p = np.linspace(0.0, 5.0, 6)
    c3, c2, c1, c0 = b.free_length_coeffs_01mm
    expected = (c0 + b.free_length_scale * (c3 * p**3 + c2 * p**2 + c1 * p)) * 1e-4
    np.testing.assert_allclose(bellows.free_length_m(b, p), expected, rtol=1e-13)
