"""Module profiles: the frozen, validated description of one bellows tilt module.

A profile holds everything the physics, the kinematics and the controllers need to know
about one module type: plate geometry, universal-joint offsets, mechanical tilt limits,
bellows, regulator and tilt-sensor parameters, and inertias. Units are in every name.

Frames: the base frame has z up along the module axis; bellows ``i`` sits at angle
``bellows_angles_deg[i]`` measured from +x about +z, on both plates.
"""

from __future__ import annotations

import math
from dataclasses import dataclass, field, fields
from pathlib import Path

import numpy as np

from pneutrunk.modules.errors import ProfileError, UnknownProfileError


def _require(condition: bool, field_path: str, value: object, reason: str) -> None:
    if not condition:
        raise ProfileError(field_path, value, reason)


def _finite(value: object) -> bool:
    return bool(np.all(np.isfinite(np.asarray(value, dtype=float))))


def _validate_all_finite(obj: object, prefix: str) -> None:
    for f in fields(obj):  # type: ignore[arg-type]
        value = getattr(obj, f.name)
        if isinstance(value, (int, float, tuple)) and not isinstance(value, bool):
            try:
                ok = _finite(value)
            except (TypeError, ValueError):
                continue
            _require(ok, f"{prefix}{f.name}", value, "must be finite")


@dataclass(frozen=True)
class BellowsParams:
    """One bellows as a pneumatic spring with pressure-dependent free length (paper eq. 2-8).

    The axial force pushing the plates apart is
    ``F = k(P) (z_e(P) - z) - c dz/dt + F_hysteresis + F_creep`` with ``z`` the bellows
    height (attachment distance minus ``fitting_length_m``).

    Attributes:
        free_length_coeffs_01mm: Cubic ``z_e(P) = c3 P^3 + c2 P^2 + c1 P + c0`` in 0.1 mm
            with ``P`` in bar (paper eq. 4: 0.45, 5.6, 23, 1200 gives 120-151 mm over 0-5 bar).
        free_length_scale: Dimensionless gain on the pressure-dependent part of eq. 4
            (1 = the paper's bench bellows; a module's bellows bend as well as extend).
        effective_area_m2: Effective area ``A`` [m^2].
        area_slope_m2_per_m: ``dA/dz`` [m^2/m] (negative: the area shrinks on extension).
        tube_volume_m3: Dead volume of the tube and fittings [m^3].
        polytropic_index: ``n`` of ``P V^n = const`` (paper: 1).
        material_stiffness_n_per_m: Rubber stiffness in parallel with the air spring [N/m].
        damping_n_s_per_m: Axial viscous damping [N s/m].
        fitting_length_m: Attachment distance minus bellows height [m].
        friction_force_n: Coulomb force of the hysteresis (play) element [N]; it shifts the
            free length by ``friction_force_n / k(P)``, about +-2 mm at 0 bar.
        friction_presliding_n_per_m: Pre-sliding stiffness of the play element [N/m].
        creep_stiffness_n_per_m: Stiffness of the viscoelastic (Maxwell) arm [N/m].
        creep_time_s: Relaxation time of the viscoelastic arm [s].
        end_mass_kg: Moving end mass of a free bellows (bench step test) [kg].
    """

    free_length_coeffs_01mm: tuple[float, float, float, float] = (0.45, 5.6, 23.0, 1200.0)
    free_length_scale: float = 1.0
    effective_area_m2: float = 3.0e-3
    area_slope_m2_per_m: float = -2.0e-4
    tube_volume_m3: float = 4.0e-5
    polytropic_index: float = 1.0
    material_stiffness_n_per_m: float = 9.0
    damping_n_s_per_m: float = 60.0
    fitting_length_m: float = 0.0
    friction_force_n: float = 4.6
    friction_presliding_n_per_m: float = 4000.0
    creep_stiffness_n_per_m: float = 150.0
    creep_time_s: float = 4.0
    end_mass_kg: float = 0.1

    def __post_init__(self) -> None:
        _validate_all_finite(self, "bellows.")
        p = "bellows."
        _require(self.free_length_scale > 0, p + "free_length_scale", self.free_length_scale,
                 "must be > 0")
        _require(self.effective_area_m2 > 0, p + "effective_area_m2", self.effective_area_m2,
                 "must be > 0")
        _require(self.tube_volume_m3 >= 0, p + "tube_volume_m3", self.tube_volume_m3,
                 "must be >= 0")
        _require(self.polytropic_index >= 1.0, p + "polytropic_index", self.polytropic_index,
                 "must be >= 1 (1 isothermal, 1.4 adiabatic)")
        for name in ("material_stiffness_n_per_m", "damping_n_s_per_m", "friction_force_n",
                     "creep_stiffness_n_per_m"):
            _require(getattr(self, name) >= 0, p + name, getattr(self, name), "must be >= 0")
        for name in ("friction_presliding_n_per_m", "creep_time_s", "end_mass_kg"):
            _require(getattr(self, name) > 0, p + name, getattr(self, name), "must be > 0")
        _require(self.fitting_length_m >= 0, p + "fitting_length_m", self.fitting_length_m,
                 "must be >= 0")
        z0 = self.free_length_coeffs_01mm[3] * 1e-4
        _require(z0 > 0, p + "free_length_coeffs_01mm", self.free_length_coeffs_01mm,
                 "free length at 0 bar (c0) must be positive")


@dataclass(frozen=True)
class RegulatorParams:
    """Electropneumatic pressure regulator (SMC ITV1050): rate-limited first-order lag.

    Attributes:
        fill_time_constant_s: Lag time constant while filling [s].
        exhaust_time_constant_s: Lag time constant while exhausting [s] (slower).
        fill_rate_limit_bar_per_s: Maximum rise rate [bar/s].
        exhaust_rate_limit_bar_per_s: Maximum fall rate [bar/s].
        working_max_bar: Upper end of the working range the setpoint is clamped to [bar].
        absolute_max_bar: Maximum rating of the bellows [bar].
        readback_noise_bar: Standard deviation of the pressure monitor output [bar].
        dead_time_s: Transport delay from the setpoint to the regulated pressure (the
            regulator's own loop and the tube to the bellows) [s]; rounded to whole
            physics steps.
    """

    fill_time_constant_s: float = 0.06
    exhaust_time_constant_s: float = 0.25
    fill_rate_limit_bar_per_s: float = 15.0
    exhaust_rate_limit_bar_per_s: float = 10.0
    working_max_bar: float = 5.0
    absolute_max_bar: float = 7.0
    readback_noise_bar: float = 0.005
    dead_time_s: float = 0.0

    def __post_init__(self) -> None:
        _validate_all_finite(self, "regulator.")
        p = "regulator."
        for name in ("fill_time_constant_s", "exhaust_time_constant_s",
                     "fill_rate_limit_bar_per_s", "exhaust_rate_limit_bar_per_s"):
            _require(getattr(self, name) > 0, p + name, getattr(self, name), "must be > 0")
        _require(0 < self.working_max_bar <= self.absolute_max_bar, p + "working_max_bar",
                 self.working_max_bar, f"must be in (0, absolute_max_bar={self.absolute_max_bar}]")
        _require(self.readback_noise_bar >= 0, p + "readback_noise_bar",
                 self.readback_noise_bar, "must be >= 0")
        _require(0 <= self.dead_time_s <= 1.0, p + "dead_time_s", self.dead_time_s,
                 "must be within 0-1 s")


@dataclass(frozen=True)
class TiltSensorParams:
    """Potentiometric tilt sensor (one per axis): gain, offset, saturation, noise, ADC steps.

    ``reading = gain * tilt_deg + offset`` clipped to ``[reading_min, reading_max]``; the
    reported tilt is the reading mapped back through the nominal calibration. The default
    gain/offset/saturation come from ``potentiometer_calibration.xlsx`` (readings saturate
    at -130, i.e. about -44 deg of tilt).

    Attributes:
        gain: Reading units per degree.
        offset: Reading at zero tilt.
        reading_min: Lower saturation of the reading.
        reading_max: Upper saturation of the reading.
        noise_std_deg: White noise on the tilt [deg].
        quantisation_deg: ADC step in tilt [deg].
        bias_x_deg: Zero error of the x potentiometer, what it reports at zero true tilt
            beyond its calibration [deg] (identified from a cloud's zero-pressure rest).
        bias_y_deg: The same for y [deg].
        scale_x: Reported tilt per true tilt of the x potentiometer beyond its calibration
            [deg/deg]: the linkage from the joint to the shaft sets it, the potentiometer's
            own calibration does not (identified from a cloud; 1 is the nominal sensor).
        scale_y: The same for y [deg/deg].
    """

    gain: float = 0.98
    offset: float = -86.5
    reading_min: float = -130.0
    reading_max: float = 130.0
    noise_std_deg: float = 0.05
    quantisation_deg: float = 0.05
    bias_x_deg: float = 0.0
    bias_y_deg: float = 0.0
    scale_x: float = 1.0
    scale_y: float = 1.0

    def __post_init__(self) -> None:
        _validate_all_finite(self, "sensor.")
        _require(self.gain != 0, "sensor.gain", self.gain, "must be non-zero")
        for name in ("scale_x", "scale_y"):
            _require(0.5 <= getattr(self, name) <= 2.0, f"sensor.{name}", getattr(self, name),
                     "must be within 0.5-2 (a scale error of the tilt reading)")
        _require(self.reading_min < self.reading_max, "sensor.reading_min", self.reading_min,
                 f"must be below reading_max={self.reading_max}")
        _require(self.noise_std_deg >= 0, "sensor.noise_std_deg", self.noise_std_deg,
                 "must be >= 0")
        _require(self.quantisation_deg >= 0, "sensor.quantisation_deg", self.quantisation_deg,
                 "must be >= 0")


@dataclass(frozen=True)
class ModuleProfile:
    """Geometry, limits and physics of one bellows tilt module.

    The top plate's pose in the base frame is ``Tz(h1) Ry(alpha_y) Rx(alpha_x) Tz(h2)``
    (DESIGN 3.1) with ``h1 = joint_height_m`` and ``h2 = top_offset_m``.

    Attributes:
        name: Registry name.
        base_radius_m: Radius of the bellows centres on the base plate [m].
        top_radius_m: Radius of the bellows centres on the top plate [m].
        bellows_angles_deg: Angles of bellows 1, 2, 3 about +z from +x [deg].
        joint_height_m: Base plate to universal-joint centre, ``h1`` [m].
        top_offset_m: Universal-joint centre to top plate, ``h2`` [m].
        tilt_limits_x_deg: Mechanical stops (min, max) of ``alpha_x`` [deg].
        tilt_limits_y_deg: Mechanical stops (min, max) of ``alpha_y`` [deg].
        plate_mass_kg: Top plate mass (with sensors and fittings) [kg].
        plate_radius_m: Top plate radius (visuals and inertia) [m].
        plate_thickness_m: Top plate thickness [m].
        cross_mass_kg: Universal-joint cross mass [kg].
        bending_stiffness_nm_per_rad: Bending resistance of the bellows, per axis [N m/rad].
        joint_damping_nm_s_per_rad: Viscous damping of the universal joint [N m s/rad].
        stop_stiffness_nm_per_rad: Stiffness of the mechanical stops [N m/rad].
        joint_friction_nm: Coulomb friction torque of the universal joint, per axis [N m]
            (a play element: the joint sticks until the torque on it exceeds this).
        joint_friction_presliding_nm_per_rad: Pre-sliding stiffness of that friction
            element [N m/rad] (it sticks within ``joint_friction_nm / this`` of where it
            last slid).
        bending_creep_stiffness_nm_per_rad: Stiffness of the viscoelastic (Maxwell) arm of
            the bent bellows, per axis [N m/rad]: a tilt step first meets this stiffness on
            top of the static ones, which then relaxes (statics are unchanged).
        bending_creep_time_s: Relaxation time of that arm [s].
        bellows_order: Physical regulator channel of geometric bellows 1, 2, 3 (a
            permutation of (0, 1, 2)); the lab's PLC carries the same parameter.
        bellows: Bellows parameters.
        regulator: Regulator parameters.
        sensor: Tilt-sensor parameters.
    """

    name: str = "custom"
    base_radius_m: float = 0.107
    top_radius_m: float = 0.107
    bellows_angles_deg: tuple[float, float, float] = (90.0, 210.0, 330.0)
    joint_height_m: float = 0.08
    top_offset_m: float = 0.08
    tilt_limits_x_deg: tuple[float, float] = (-32.0, 32.0)
    tilt_limits_y_deg: tuple[float, float] = (-32.0, 32.0)
    plate_mass_kg: float = 1.2
    plate_radius_m: float = 0.125
    plate_thickness_m: float = 0.01
    cross_mass_kg: float = 0.05
    bending_stiffness_nm_per_rad: float = 1.0
    joint_damping_nm_s_per_rad: float = 0.3
    stop_stiffness_nm_per_rad: float = 300.0
    joint_friction_nm: float = 0.0
    joint_friction_presliding_nm_per_rad: float = 2000.0
    bending_creep_stiffness_nm_per_rad: float = 0.0
    bending_creep_time_s: float = 1.0
    bellows_order: tuple[int, int, int] = (0, 1, 2)
    bellows: BellowsParams = field(default_factory=BellowsParams)
    regulator: RegulatorParams = field(default_factory=RegulatorParams)
    sensor: TiltSensorParams = field(default_factory=TiltSensorParams)

    def __post_init__(self) -> None:
        _validate_all_finite(self, "")
        for name in ("base_radius_m", "top_radius_m", "joint_height_m", "top_offset_m",
                     "plate_mass_kg", "plate_radius_m", "plate_thickness_m"):
            _require(getattr(self, name) > 0, name, getattr(self, name), "must be > 0")
        for name in ("cross_mass_kg", "bending_stiffness_nm_per_rad",
                     "joint_damping_nm_s_per_rad", "stop_stiffness_nm_per_rad",
                     "joint_friction_nm", "bending_creep_stiffness_nm_per_rad"):
            _require(getattr(self, name) >= 0, name, getattr(self, name), "must be >= 0")
        _require(len(self.bellows_angles_deg) == 3, "bellows_angles_deg",
                 self.bellows_angles_deg, "needs exactly three angles")
        angles = np.radians(self.bellows_angles_deg)
        points = np.c_[np.cos(angles), np.sin(angles)]
        # Twice the triangle area of the unit-circle points: zero when collinear/coincident.
        u, w = points[1] - points[0], points[2] - points[0]
        area2 = abs(u[0] * w[1] - u[1] * w[0])
        _require(area2 > 0.2, "bellows_angles_deg", self.bellows_angles_deg,
                 "bellows are (nearly) collinear or coincident; they must span the plate")
        # The three bellows must surround the joint, or pushing cannot tilt both ways.
        sorted_angles = np.sort(angles % (2 * math.pi))
        gaps = np.diff(np.r_[sorted_angles, sorted_angles[0] + 2 * math.pi])
        _require(gaps.max() < math.pi, "bellows_angles_deg", self.bellows_angles_deg,
                 "the bellows must surround the joint (every gap between them < 180 deg)")
        for name in ("tilt_limits_x_deg", "tilt_limits_y_deg"):
            lo, hi = getattr(self, name)
            _require(lo < 0 < hi, name, (lo, hi), "must be (min, max) with min < 0 < max")
            _require(max(-lo, hi) < 80, name, (lo, hi), "must stay within +-80 deg")
        _require(self.bending_creep_time_s > 0, "bending_creep_time_s",
                 self.bending_creep_time_s, "must be > 0")
        _require(self.joint_friction_presliding_nm_per_rad > 0,
                 "joint_friction_presliding_nm_per_rad",
                 self.joint_friction_presliding_nm_per_rad, "must be > 0")
        _require(sorted(self.bellows_order) == [0, 1, 2], "bellows_order", self.bellows_order,
                 "must be a permutation of (0, 1, 2)")
        nominal_height = self.joint_height_m + self.top_offset_m - self.bellows.fitting_length_m
        _require(nominal_height > 0, "bellows.fitting_length_m", self.bellows.fitting_length_m,
                 "leaves a non-positive bellows height at zero tilt")

    @property
    def tilt_limits_rad(self) -> np.ndarray:
        """Mechanical stops as a (2, 2) array ``[[x_min, x_max], [y_min, y_max]]`` [rad]."""
        return np.radians(np.array([self.tilt_limits_x_deg, self.tilt_limits_y_deg]))

    @property
    def pressure_max_bar(self) -> float:
        """Upper end of the working pressure range [bar]."""
        return self.regulator.working_max_bar


PNEUTRUNK = ModuleProfile(
    name="pneutrunk",
    # Bellows 1 sits on +y so that the paper's x axis is the asymmetric one (Table 1:
    # x -24.4 / 16.6, y -21.2 / 20): one bellows pushing against two soft ones on one side,
    # two against one on the other. The PLC's "0, 120, 240 deg" is this pattern rotated.
    bellows_angles_deg=(90.0, 210.0, 330.0),
    # The real modules tilt about 5-8 deg per bar of pressure difference at every P_agr
    # (data1..3: +-10 deg at 12 bar from (4.8, 3.6, 3.6) bar, +-17 deg at 3.6 bar) and
    # saturate at the same tilts over many P_agr levels (data3: x -21..18 deg at 3.6, 6
    # and 9 bar): a bellows in the module extends nearly linearly, 28 mm/bar effective
    # (it bends as well as extends; eq. 4's bench curve gives 31 mm over 0-5 bar), and
    # the joint's stops end the tilt. The stops sit where Table 1's extremes are met (the
    # stop, 2000 N m/rad, lets about 1.5 deg through at 5 bar). 0 bar: eq. 4's 120 mm.
    bellows=BellowsParams(free_length_coeffs_01mm=(0.0, 0.0, 280.0, 1200.0)),
    tilt_limits_x_deg=(-23.0, 14.8),
    tilt_limits_y_deg=(-19.8, 18.5),
    stop_stiffness_nm_per_rad=2000.0,
)

_REGISTRY: dict[str, ModuleProfile] = {PNEUTRUNK.name: PNEUTRUNK}
#: Shipped profiles identified from measured clouds (``cascade identify``), one YAML each.
IDENTIFIED_DIR = Path(__file__).parent / "data"


def available_profiles() -> tuple[str, ...]:
    """Names of the registered module profiles (built in and shipped identified ones)."""
    shipped = {f.stem for f in IDENTIFIED_DIR.glob("*.yaml")} if IDENTIFIED_DIR.is_dir() else set()
    return tuple(sorted(set(_REGISTRY) | shipped))


def get_profile(name: str) -> ModuleProfile:
    """Look a registered module profile up by name (a shipped YAML is read on first use).

    Raises:
        UnknownProfileError: If ``name`` is not registered (the message lists the valid ones).
    """
    if name not in _REGISTRY and (IDENTIFIED_DIR / f"{name}.yaml").is_file():
        from pneutrunk.modules.profile.yaml_io import load_profile  # reads this module

        _REGISTRY[name] = load_profile(IDENTIFIED_DIR / f"{name}.yaml")
    try:
        return _REGISTRY[name]
    except KeyError:
        raise UnknownProfileError(name, available_profiles()) from None
