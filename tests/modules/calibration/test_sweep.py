"""The twin sweep: grid order, determinism, sensor effects and hysteresis in the cloud."""

from __future__ import annotations

import numpy as np
import pytest

from pneutrunk.modules.calibration.sweep import pressure_grid, sweep_twin
from pneutrunk.modules.errors import InvalidInputError
from pneutrunk.modules.physics.multibody import ChainModel
from pneutrunk.modules.physics.statics import StaticSolver
from pneutrunk.modules.profile.parameters import PNEUTRUNK


@pytest.fixture(scope="module")
def coarse_sweep():
    return sweep_twin(PNEUTRUNK, step_bar=1.0, seed=3)


def test_grid_is_every_triple_with_p1_fastest():
    grid = pressure_grid(0.2, 5.0)
    assert grid.shape == (26 ** 3, 3)
    np.testing.assert_allclose(grid[:3], [[0, 0, 0], [0.2, 0, 0], [0.4, 0, 0]])
    np.testing.assert_allclose(grid[26], [0, 0.2, 0])
    np.testing.assert_allclose(grid[26 * 26], [0, 0, 0.2])
    assert len({tuple(r) for r in grid}) == grid.shape[0]


@pytest.mark.parametrize("step", [0.0, -0.2, 0.3, float("nan"), 0.001])
def test_bad_steps_are_rejected(step):
    with pytest.raises(InvalidInputError):
        pressure_grid(step, 5.0)


def test_sweep_is_deterministic_for_a_seed(coarse_sweep):
    again = sweep_twin(PNEUTRUNK, step_bar=1.0, seed=3)
    np.testing.assert_array_equal(again.cloud.tilts_deg, coarse_sweep.cloud.tilts_deg)
    assert again.cloud.sha256 == coarse_sweep.cloud.sha256
    other = sweep_twin(PNEUTRUNK, step_bar=1.0, seed=4)
    assert not np.array_equal(other.cloud.tilts_deg, coarse_sweep.cloud.tilts_deg)


def test_sweep_cloud_layout_and_sensor(coarse_sweep):
    cloud = coarse_sweep.cloud
    assert cloud.size == 216
    np.testing.assert_allclose(cloud.pressures_bar, pressure_grid(1.0, 5.0))
    assert coarse_sweep.max_residual_nm < 1e-5
    q = PNEUTRUNK.sensor.quantisation_deg
    # Readings come in ADC steps and differ from the truth by noise of the profile's size.
    np.testing.assert_allclose(cloud.tilts_deg / q, np.round(cloud.tilts_deg / q), atol=1e-6)
    error = cloud.tilts_deg - coarse_sweep.true_tilts_deg
    assert 0.2 * PNEUTRUNK.sensor.noise_std_deg < error.std() < 3 * PNEUTRUNK.sensor.noise_std_deg


def test_hysteresis_shows_in_the_sweep_order(coarse_sweep):
    """The same triple reached along the rig's path differs from the relaxed equilibrium."""
    solver = StaticSolver(ChainModel([PNEUTRUNK]))
    relaxed = np.array([np.degrees(solver.solve(p.reshape(1, 3)).tilts_rad[0])
                        for p in coarse_sweep.cloud.pressures_bar[:60]])
    gap = np.abs(relaxed - coarse_sweep.true_tilts_deg[:60]).max(axis=1)
    assert gap.max() > 0.5  # degrees: far above the sensor noise
