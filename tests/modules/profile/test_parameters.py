"""Module profiles reject physically or geometrically invalid values, naming the field."""

import dataclasses

import pytest

from pneutrunk.modules.errors import ProfileError, UnknownProfileError
from pneutrunk.modules.profile.parameters import PNEUTRUNK, available_profiles, get_profile
from pneutrunk.modules.profile.yaml_io import load_profile


@pytest.mark.parametrize(
    ("changes", "field"),
    [
        ({"bellows_angles_deg": (0.0, 180.0, 360.0)}, "bellows_angles_deg"),
        ({"bellows_angles_deg": (0.0, 10.0, 20.0)}, "bellows_angles_deg"),
        ({"base_radius_m": 0.0}, "base_radius_m"),
        ({"joint_height_m": -0.08}, "joint_height_m"),
        ({"tilt_limits_x_deg": (20.0, -20.0)}, "tilt_limits_x_deg"),
        ({"tilt_limits_y_deg": (-10.0, -5.0)}, "tilt_limits_y_deg"),
        ({"plate_mass_kg": float("nan")}, "plate_mass_kg"),
        ({"bellows_order": (0, 0, 1)}, "bellows_order"),
    ],
)
def test_invalid_profile_names_the_field(changes, field):
    with pytest.raises(ProfileError) as info:
        dataclasses.replace(PNEUTRUNK, **changes)
    assert info.value.field == field
    assert field in str(info.value)


@pytest.mark.parametrize(
    ("changes", "field"),
    [
        ({"effective_area_m2": 0.0}, "bellows.effective_area_m2"),
        ({"creep_time_s": 0.0}, "bellows.creep_time_s"),
        ({"free_length_coeffs_01mm": (0.45, 5.6, 23.0, -1.0)}, "bellows.free_length_coeffs_01mm"),
    ],
)
def test_invalid_bellows_names_the_field(changes, field):
    with pytest.raises(ProfileError) as info:
        dataclasses.replace(PNEUTRUNK.bellows, **changes)
    assert info.value.field == field


def test_fitting_longer_than_module_is_rejected():
    long_fitting = dataclasses.replace(PNEUTRUNK.bellows, fitting_length_m=0.2)
    with pytest.raises(ProfileError, match="bellows.fitting_length_m"):
        dataclasses.replace(PNEUTRUNK, bellows=long_fitting)


def test_registry_lists_valid_names():
    assert "pneutrunk" in available_profiles()
    assert get_profile("pneutrunk") is PNEUTRUNK
    with pytest.raises(UnknownProfileError, match="available: pneutrunk"):
        get_profile("nope")


def test_yaml_overrides(tmp_path):
    path = tmp_path / "p.yaml"
    path.write_text("name: mine\nbase_radius_m: 0.1\nbellows:\n  friction_force_n: 1\n")
    profile = load_profile(path)
    assert profile.name == "mine"
    assert profile.base_radius_m == 0.1
    assert profile.bellows.friction_force_n == 1.0
    assert profile.bellows.effective_area_m2 == PNEUTRUNK.bellows.effective_area_m2


@pytest.mark.parametrize(
    ("text", "field"),
    [
        ("bellows:\n  area: 3\n", "bellows.area"),
        ("base_radius_m: -1\n", "base_radius_m"),
        ("tilt_limits_x_deg: [1, 2, 3]\n", "tilt_limits_x_deg"),
        ("plate_mass_kg: heavy\n", "plate_mass_kg"),
    ],
)
def test_yaml_errors_name_file_and_field(tmp_path, text, field):
    path = tmp_path / "bad.yaml"
    path.write_text(text)
    with pytest.raises(ProfileError) as info:
        load_profile(path)
    assert str(path) in str(info.value)
    assert field in str(info.value)
