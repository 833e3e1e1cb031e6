"""ANFIS baseline: trains on its band, fits a smooth map, reports clear errors."""

from __future__ import annotations

import numpy as np
import pytest

from pneutrunk.modules.calibration.anfis import AnfisSettings, band_mask, train_anfis
from pneutrunk.modules.calibration.pointcloud import PointCloud
from pneutrunk.modules.errors import InvalidInputError


@pytest.fixture(scope="module")
def band_cloud():
    rng = np.random.default_rng(0)
    t = rng.uniform(-10, 10, (900, 2))
    agr = np.full(900, 9.0)
    p1 = 3 + 0.1 * t[:, 1] + 0.002 * t[:, 0] * t[:, 1]
    p2 = 3 - 0.09 * t[:, 0] - 0.05 * t[:, 1]
    return PointCloud.from_arrays(t, np.c_[p1, p2, agr - p1 - p2])


def test_trains_on_the_band_and_fits(band_cloud):
    net = train_anfis(band_cloud, AnfisSettings(n_mfs=4, epochs=1))
    assert net.training_points == 900
    assert np.all(net.training_rmse_bar < 0.01)
    pred = net.pressures_bar([0.0, 5.0], [0.0, -5.0])
    np.testing.assert_allclose(pred[0], [3, 3, 3], atol=0.02)
    np.testing.assert_allclose(pred[1], [2.45, 3 - 0.45 + 0.25, 9 - 2.45 - 2.8], atol=0.03)


def test_band_selection():
    cloud = PointCloud.from_arrays(np.zeros((4, 2)), [[3, 3, 3], [3, 3, 4.6], [1, 1, 1],
                                                      [3, 3, 4.4]])
    np.testing.assert_array_equal(band_mask(cloud, 9.0, 1.5, (-10, 10)),
                                  [True, False, False, True])


def test_too_few_points_and_missing_stiffness(band_cloud):
    with pytest.raises(InvalidInputError, match="need >= 100"):
        train_anfis(band_cloud.subset(np.arange(50)), AnfisSettings(n_mfs=10, epochs=1))
    net = train_anfis(band_cloud, AnfisSettings(n_mfs=2, epochs=1, include_aggregate=True))
    with pytest.raises(InvalidInputError, match="P_agr"):
        net.pressures_bar([0.0], [0.0])
    assert net.pressures_bar([0.0], [0.0], 9.0).shape == (1, 3)


def test_bad_settings():
    with pytest.raises(InvalidInputError):
        AnfisSettings(n_mfs=1)
    with pytest.raises(InvalidInputError):
        AnfisSettings(epochs=0)
