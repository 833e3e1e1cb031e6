"""Perturbed plants: seeded, within the documented spread, never the nominal profile."""

import dataclasses

import numpy as np
import pytest

from pneutrunk.modules.errors import InvalidInputError
from pneutrunk.modules.profile.parameters import PNEUTRUNK
from pneutrunk.modules.twin.plant import PLANT_SPREAD, PlantSpread, plant_profiles

_RELATIVE = {
    ("bellows", "free_length_scale"): PLANT_SPREAD.free_length_scale,
    ("bellows", "effective_area_m2"): PLANT_SPREAD.effective_area_m2,
    ("bellows", "tube_volume_m3"): PLANT_SPREAD.tube_volume_m3,
    ("bellows", "damping_n_s_per_m"): PLANT_SPREAD.damping_n_s_per_m,
    ("bellows", "friction_force_n"): PLANT_SPREAD.friction_force_n,
    ("regulator", "fill_time_constant_s"): PLANT_SPREAD.fill_time_constant_s,
    ("regulator", "exhaust_time_constant_s"): PLANT_SPREAD.exhaust_time_constant_s,
    (None, "bending_stiffness_nm_per_rad"): PLANT_SPREAD.bending_stiffness_nm_per_rad,
    (None, "joint_damping_nm_s_per_rad"): PLANT_SPREAD.joint_damping_nm_s_per_rad,
    (None, "plate_mass_kg"): PLANT_SPREAD.plate_mass_kg,
}


def _value(profile, group, name):
    return getattr(profile if group is None else getattr(profile, group), name)


def test_same_seed_same_plant_other_seed_other_plant():
    a = plant_profiles([PNEUTRUNK] * 3, seed=4)
    assert a == plant_profiles([PNEUTRUNK] * 3, seed=4)
    assert a != plant_profiles([PNEUTRUNK] * 3, seed=5)
    assert a[0] != a[1]  # each module is its own plant


@pytest.mark.parametrize("seed", range(8))
def test_every_parameter_moves_within_its_spread(seed):
    plant = plant_profiles([PNEUTRUNK], seed)[0]
    assert plant != PNEUTRUNK and plant.name == "pneutrunk~plant"
    for (group, name), width in _RELATIVE.items():
        ratio = _value(plant, group, name) / _value(PNEUTRUNK, group, name)
        assert 1 - width <= ratio <= 1 + width and ratio != 1.0, name
    shift_mm = (plant.bellows.free_length_coeffs_01mm[3]
                - PNEUTRUNK.bellows.free_length_coeffs_01mm[3]) / 10.0
    assert abs(shift_mm) <= PLANT_SPREAD.free_length_offset_mm
    # Geometry is what the controller's kinematics use: it is not perturbed.
    assert plant.base_radius_m == PNEUTRUNK.base_radius_m


def test_draws_cover_the_spread():
    ratios = np.array([p.bellows.effective_area_m2 / PNEUTRUNK.bellows.effective_area_m2
                       for p in plant_profiles([PNEUTRUNK] * 200, seed=1)])
    width = PLANT_SPREAD.effective_area_m2
    assert ratios.min() < 1 - 0.8 * width and ratios.max() > 1 + 0.8 * width


def test_zero_spread_gives_the_nominal_physics():
    zero = PlantSpread(**{f.name: 0.0 for f in dataclasses.fields(PlantSpread)})
    plant = plant_profiles([PNEUTRUNK], 3, zero)[0]
    assert dataclasses.replace(plant, name=PNEUTRUNK.name) == PNEUTRUNK


def test_bad_seed_and_spread_are_refused():
    with pytest.raises(InvalidInputError, match="plant_seed"):
        plant_profiles([PNEUTRUNK], -1)
    with pytest.raises(InvalidInputError, match="spread.tube_volume_m3"):
        PlantSpread(tube_volume_m3=1.5)


_DYNAMICS = {"regulator.dead_time_s": 0.03, "bending_creep_stiffness_nm_per_rad": 300.0,
             "bending_creep_time_s": 3.0, "joint_friction_nm": 0.5}


@pytest.mark.parametrize("seed", range(4))
def test_fitted_dynamics_move_within_their_spread_and_leave_the_other_draws(seed):
    from pneutrunk.modules.experiments.table5 import dynamic_values, with_dynamics

    fitted = with_dynamics(PNEUTRUNK, _DYNAMICS)
    plant = plant_profiles([fitted], seed)[0]
    drawn = dynamic_values(plant)
    for path, nominal in _DYNAMICS.items():
        width = getattr(PLANT_SPREAD, path.rpartition(".")[2])
        assert 1 - width <= drawn[path] / nominal <= 1 + width and drawn[path] != nominal
    # The other parameters are the draws the same seed gives a module without them.
    plain = plant_profiles([PNEUTRUNK], seed)[0]
    nominal = dynamic_values(PNEUTRUNK)
    assert with_dynamics(plant, nominal) == with_dynamics(plain, nominal)
