"""Tilt sensors: the scale and zero errors an identified profile carries."""

import numpy as np
import pytest

from pneutrunk.modules.errors import ProfileError
from pneutrunk.modules.physics.sensors import TiltSensor
from pneutrunk.modules.profile.parameters import TiltSensorParams


def test_scale_and_zero_errors_act_per_axis():
    params = TiltSensorParams(noise_std_deg=0.0, quantisation_deg=0.0, bias_x_deg=0.5,
                              scale_y=0.9)
    measured = TiltSensor(params).measure_deg(np.array([[10.0, -10.0], [0.0, 20.0]]))
    np.testing.assert_allclose(measured, [[10.5, -9.0], [0.5, 18.0]], atol=1e-9)


def test_the_nominal_sensor_reports_the_true_tilt():
    params = TiltSensorParams(noise_std_deg=0.0, quantisation_deg=0.0)
    tilt = np.array([3.25, -7.5])
    np.testing.assert_allclose(TiltSensor(params).measure_deg(tilt), tilt, atol=1e-9)


@pytest.mark.parametrize("field", ["scale_x", "scale_y"])
def test_a_scale_outside_half_to_double_is_refused(field):
    with pytest.raises(ProfileError, match=f"sensor.{field}"):
        TiltSensorParams(**{field: 2.5})
