"""Perturbed plants: a module profile with each physical parameter drawn within its spread.

The controller side (resolver, FFvI, load compensation) works with the nominal profile it
declares and the calibrated feed-forward model; the plant it runs on in experiments and chain
tests is a different module (DESIGN 3.3a). :func:`plant_profile` draws one: every parameter of
:data:`PLANT_SPREAD` is scaled by a factor drawn uniformly in ``1 +- spread`` (the free length
at 0 bar is shifted by up to ``+-free_length_offset_mm`` instead), independently per module and
parameter, from a seeded generator, so ``--plant-seed K`` always gives the same plant.

The spread is a stated assumption, not yet an identified one: the three measured clouds
(data1..3) reach x -27..27, -29..28 and -21..18 deg and rest at 0 bar at (0, -5), (0, -4) and
(-2, -1) deg, so the tilt gain per bar and the 0 bar free lengths differ between real modules
by more than the +-10 % and +-2 mm used here; the dynamic parameters (regulator time constants,
damping, friction) get +-25 %. Replace them by the spread of per-module identifications once
those exist (issue 12, static identification).
"""

from __future__ import annotations

import dataclasses
from collections.abc import Sequence
from dataclasses import dataclass

import numpy as np

from pneutrunk.modules.errors import InvalidInputError
from pneutrunk.modules.profile.parameters import ModuleProfile


@dataclass(frozen=True)
class PlantSpread:
    """Relative half-widths of the uniform draws (``0.1``: +-10 %).

    Attributes:
        free_length_scale: Gain of the pressure-dependent free length (tilt per bar).
        free_length_offset_mm: Shift of the 0 bar free length, per module [mm] (absolute).
        effective_area_m2: Effective area (stiffness and force per bar).
        tube_volume_m3: Dead volume (air-spring stiffness).
        damping_n_s_per_m: Axial bellows damping.
        friction_force_n: Coulomb level of the hysteresis.
        bending_stiffness_nm_per_rad: Bending stiffness of the bellows.
        joint_damping_nm_s_per_rad: Damping of the universal joint.
        plate_mass_kg: Top-plate mass.
        fill_time_constant_s: Regulator fill time constant.
        exhaust_time_constant_s: Regulator exhaust time constant.
        dead_time_s: Regulator dead time (fitted to Table 5, not yet spread-identified).
        bending_creep_stiffness_nm_per_rad: Stiffness of the bent bellows' creep arm.
        bending_creep_time_s: Relaxation time of that arm.
        joint_friction_nm: Coulomb friction of the universal joint.
    """

    free_length_scale: float = 0.10
    free_length_offset_mm: float = 2.0
    effective_area_m2: float = 0.05
    tube_volume_m3: float = 0.25
    damping_n_s_per_m: float = 0.25
    friction_force_n: float = 0.25
    bending_stiffness_nm_per_rad: float = 0.25
    joint_damping_nm_s_per_rad: float = 0.25
    plate_mass_kg: float = 0.10
    fill_time_constant_s: float = 0.25
    exhaust_time_constant_s: float = 0.25
    dead_time_s: float = 0.25
    bending_creep_stiffness_nm_per_rad: float = 0.25
    bending_creep_time_s: float = 0.25
    joint_friction_nm: float = 0.25

    def __post_init__(self) -> None:
        for f in dataclasses.fields(self):
            value = getattr(self, f.name)
            limit = 10.0 if f.name == "free_length_offset_mm" else 0.9
            if not (np.isfinite(value) and 0.0 <= value <= limit):
                raise InvalidInputError(f"spread.{f.name}", f"must be in [0, {limit}], got {value}")


#: The documented spread of the plants ``--plant-seed`` draws.
PLANT_SPREAD = PlantSpread()

_BELLOWS_FIELDS = ("effective_area_m2", "tube_volume_m3", "damping_n_s_per_m", "friction_force_n")
_MODULE_FIELDS = ("bending_stiffness_nm_per_rad", "joint_damping_nm_s_per_rad", "plate_mass_kg")
_REGULATOR_FIELDS = ("fill_time_constant_s", "exhaust_time_constant_s")
#: The dynamics fitted to Table 5 (issue 12) are drawn from a stream of their own, so every
#: plant a seed drew before they existed keeps its other parameters.
_DYNAMIC_REGULATOR_FIELDS = ("dead_time_s",)
_DYNAMIC_MODULE_FIELDS = ("bending_creep_stiffness_nm_per_rad", "bending_creep_time_s",
                          "joint_friction_nm")


def plant_profile(profile: ModuleProfile, rng: np.random.Generator,
                  spread: PlantSpread = PLANT_SPREAD,
                  dynamics_rng: np.random.Generator | None = None) -> ModuleProfile:
    """One plant drawn around ``profile`` (its name gets a ``~plant`` suffix).

    Args:
        profile: The nominal profile (what the controller side declares).
        rng: Generator the draws come from (in the order of the fields).
        spread: Half-widths of the draws.
        dynamics_rng: Generator of the Table 5 dynamics' draws (``None``: kept nominal).
    """
    def factor(name: str, source: np.random.Generator = rng) -> float:
        width = getattr(spread, name)
        return float(1.0 + source.uniform(-width, width))

    b = profile.bellows
    coeffs = list(b.free_length_coeffs_01mm)
    coeffs[3] += rng.uniform(-spread.free_length_offset_mm, spread.free_length_offset_mm) * 10.0
    bellows = dataclasses.replace(
        b, free_length_coeffs_01mm=tuple(coeffs),
        free_length_scale=b.free_length_scale * factor("free_length_scale"),
        **{name: getattr(b, name) * factor(name) for name in _BELLOWS_FIELDS})
    regulator = {name: getattr(profile.regulator, name) * factor(name)
                 for name in _REGULATOR_FIELDS}
    module = {name: getattr(profile, name) * factor(name) for name in _MODULE_FIELDS}
    if dynamics_rng is not None:
        regulator.update({name: getattr(profile.regulator, name) * factor(name, dynamics_rng)
                          for name in _DYNAMIC_REGULATOR_FIELDS})
        module.update({name: getattr(profile, name) * factor(name, dynamics_rng)
                       for name in _DYNAMIC_MODULE_FIELDS})
    return dataclasses.replace(
        profile, name=f"{profile.name}~plant", bellows=bellows,
        regulator=dataclasses.replace(profile.regulator, **regulator), **module)


def plant_profiles(profiles: Sequence[ModuleProfile], seed: int,
                   spread: PlantSpread = PLANT_SPREAD) -> tuple[ModuleProfile, ...]:
    """The plant of every module of a chain, base to tip, drawn from ``seed``.

    Raises:
        InvalidInputError: If ``seed`` is negative.
    """
    if int(seed) < 0:
        raise InvalidInputError("plant_seed", f"must be an integer >= 0, got {seed}")
    rng = np.random.default_rng([int(seed), 0x9E3779B9])
    dynamics_rng = np.random.default_rng([int(seed), 0x9E3779B9, 1])
    return tuple(plant_profile(p, rng, spread, dynamics_rng) for p in profiles)
