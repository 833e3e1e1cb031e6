"""Static identification: fit a module profile's static parameters to a measured point cloud.

The twin's static map (pressures -> tilts) is its own equilibrium solver
(:class:`~pneutrunk.modules.physics.statics.StaticSolver`, hysteresis relaxed) plus the tilt
sensors' scale and zero errors. :func:`identify_static` fits, with ``scipy.optimize.least_squares``
(trust-region reflective, bounded, soft-L1 loss so the clouds' repeat runs do not dominate),
the parameters that shape that map:

- the free-length curve ``z_e(P)``: its cubic, quadratic and linear coefficients (eq. 4),
- the effective area, its slope ``dA/dz`` and the dead volume of the tubes (the bellows'
  force per bar and how their stiffness grows with pressure, eq. 8: the clouds' tilt per bar
  changes with P_agr in a way the area alone does not give),
- the bending stiffness of the bellows,
- which pressure column drives which bellows (the profile's ``bellows_order``, chosen
  among the 6 permutations before the fit) and a rotation of the bellows pattern about z
  (the geometry offset between the plate's bellows and the sensors' axes),
- the angles of bellows 2 and 3 relative to bellows 1 (the real plates' bellows are not at
  exactly 120 deg: at equal pressures the clouds' tilt per bar of each bellows points
  23-27, 150-153 and 268-271 deg),
- the two sensor zero errors and the y potentiometer's scale relative to the x one's
  (``sensor.scale_y``: the linkage from the joint to each shaft sets the reading's scale;
  the x scale stays 1, since an overall scale is the free-length slope's),

Fitted on the cloud's points with ``|alpha| <= fit_tilt_limit_deg`` and ``P_agr`` in
``fit_p_agr_bar`` (where the feed-forward model is used), a subsample of at most
``max_fit_points`` of them. The hysteresis level is not identified (the relaxed equilibrium
is fitted; the clouds' repeat runs at the same pressures set its size, it stays the base
profile's).

What this structure misses, measured (session 5, on the rows the run selection of
``cascade calibrate`` keeps, floor and twin on the same points). With every parameter free,
the bellows angles and the y sensor's scale took the RMS from 2.04 to 1.44 times the floor on
data3 (data1 and data2 keep only rows that are byte-identical to data3's rows 1332-4914:
1.47x), but those fits have a tilt stiffness of 3-6 N m/rad at 1.2-4 bar, against 135-490
for the session-4 fits: a static cloud pins the ratio of force per bar to stiffness and
hardly the scale (only the plate's weight sees it), so they were not shipped; ``held`` keeps
the area, its slope and the dead volume at the base's values. Still missing:

- The enclosed air's compression stiffness (eq. 8's first term, ``P_abs n A^2 / V``). The
  fits end at the dead-volume bound (1e-3 m^3) with the area cut about 10x, both of which
  shrink that term: the clouds' bellows do not stiffen with absolute pressure as a closed
  chamber does. Physically, at rest the regulators hold the pressure, so the closed-chamber
  stiffness should not act in the static map; the twin applies it at every time scale (its
  regulator sets the pressure, flow and volume are not coupled). Letting the term vanish
  (area or dead volume unbounded, a vectorised copy of this map in an exploration script)
  reaches 1.31-1.34x on data3, not 1.25x; making it relax with the regulator is a change of
  the twin's dynamics, not done.
- Earlier measurement (session 4, before the angles and the scale): a cubic correction in
  the tilt and P_agr together reached 1.04-1.07x the floor; per-bellows offsets/gains and
  the sweep direction did not. Per-bellows free-length gains on top of the angles and the
  scale gain under 1 % (exploration script); a per-axis bending stiffness instead of the
  sensor scale fits slightly worse (1.35x against 1.31x).

The figure to judge it by is the black-box floor (:func:`polynomial_floor_deg`): the RMS of
a 5th-order polynomial from the three pressures to the two tilts fitted to the same points,
which no static map of the same data does much better than.
"""

from __future__ import annotations

import dataclasses
import itertools
import math
from dataclasses import dataclass

import numpy as np
from scipy.optimize import least_squares

from pneutrunk.modules.errors import InvalidInputError, ModuleError
from pneutrunk.modules.physics.multibody import ChainModel
from pneutrunk.modules.physics.statics import StaticSolver
from pneutrunk.modules.profile.parameters import ModuleProfile

#: Names of the identified parameters, in the order of the fit vector.
PARAMETERS: tuple[str, ...] = ("free_length_linear_01mm_per_bar",
                               "free_length_quadratic_01mm_per_bar2",
                               "free_length_cubic_01mm_per_bar3", "effective_area_m2",
                               "bending_stiffness_nm_per_rad", "pattern_rotation_deg",
                               "bias_x_deg", "bias_y_deg", "area_slope_m2_per_m",
                               "tube_volume_m3", "bellows2_angle_offset_deg",
                               "bellows3_angle_offset_deg", "sensor_scale_y")


class IdentificationError(ModuleError, ValueError):
    """A cloud cannot support the fit (too few points, too narrow a range, no convergence)."""

    def __init__(self, source: str, reason: str) -> None:
        self.source = source
        self.reason = reason
        super().__init__(f"{source}: {reason}")


@dataclass(frozen=True)
class IdentifySettings:
    """What the fit uses.

    Attributes:
        fit_tilt_limit_deg: Largest ``|alpha_x|``, ``|alpha_y|`` of a point in the fit [deg].
        fit_p_agr_bar: ``(min, max)`` aggregate pressure of a point in the fit [bar].
        max_fit_points: Subsample size (evenly spaced through the selection, every point
            is kept in the reported RMS).
        min_points: Fewest points a cloud must have in the selection.
        min_pressure_span_bar: Smallest span every bellows' pressure must cover [bar].
        max_evaluations: Budget of the optimiser (function evaluations).
        held: Names of :data:`PARAMETERS` kept at the base profile's values (e.g. the
            effective area and the dead volume, which set the stiffness scale a static cloud
            hardly sees: only the plate's weight does).
    """

    fit_tilt_limit_deg: float = 10.0
    fit_p_agr_bar: tuple[float, float] = (3.6, 12.0)
    max_fit_points: int = 400
    min_points: int = 60
    min_pressure_span_bar: float = 2.0
    max_evaluations: int = 60
    held: tuple[str, ...] = ()

    def __post_init__(self) -> None:
        unknown = sorted(set(self.held) - set(PARAMETERS))
        if unknown:
            raise InvalidInputError("held", f"unknown parameters {', '.join(unknown)}; valid: "
                                    f"{', '.join(PARAMETERS)}")


@dataclass(frozen=True)
class StaticIdentification:
    """An identified profile and how well its static map fits.

    Attributes:
        profile: The identified profile.
        parameters: The fitted values by :data:`PARAMETERS` name.
        points: Points of the evaluation selection.
        fit_points: Points the optimiser used.
        rms_deg: RMS tilt error of the twin's static map on the selection, both axes [deg].
        floor_rms_deg: The 5th-order polynomial's RMS on the same points [deg].
        base_rms_deg: RMS of the base profile before the fit [deg].
        evaluations: Function evaluations of the optimiser.
    """

    profile: ModuleProfile
    parameters: dict[str, float]
    points: int
    fit_points: int
    rms_deg: float
    floor_rms_deg: float
    base_rms_deg: float
    evaluations: int

    @property
    def ratio_to_floor(self) -> float:
        """``rms_deg / floor_rms_deg``."""
        return self.rms_deg / self.floor_rms_deg


def static_map_deg(profile: ModuleProfile, pressures_bar: np.ndarray) -> np.ndarray:
    """Tilts ``(M, 2)`` the twin's sensors report at rest at each pressure triple [deg].

    Pressures are in the geometry's bellows order (apply ``bellows_order`` to file columns).

    Each equilibrium starts from the previous one (a sweep in file order converges fast).

    Raises:
        InvalidInputError: If the pressures are not ``(M, 3)`` finite values.
    """
    p = np.asarray(pressures_bar, dtype=float)
    if p.ndim != 2 or p.shape[1] != 3 or not np.all(np.isfinite(p)):
        raise InvalidInputError("pressures_bar", f"need finite values of shape (M, 3), "
                                f"got {p.shape}")
    solver = StaticSolver(ChainModel([profile]))
    out = np.empty((p.shape[0], 2))
    start = None
    for k, row in enumerate(p):
        eq = solver.solve(row.reshape(1, 3), initial_tilts_rad=start)
        start = eq.tilts_rad if eq.residual_nm < 1e-3 else None
        out[k] = np.degrees(eq.tilts_rad[0])
    sensor = profile.sensor
    return out * np.array([sensor.scale_x, sensor.scale_y]) + np.array([sensor.bias_x_deg,
                                                                          sensor.bias_y_deg])


def polynomial_floor_deg(pressures_bar: np.ndarray, tilts_deg: np.ndarray,
                         degree: int = 5) -> float:
    """RMS [deg] of a full polynomial of ``degree`` from three pressures to the two tilts.

    Least squares (``numpy.linalg.lstsq``) on the monomials of the pressures centred and
    scaled to about [-1, 1]; the RMS is over both axes of the same points it was fitted to.
    """
    p = np.asarray(pressures_bar, dtype=float)
    x = (p - 2.4) / 2.4
    columns = [np.ones(len(x))]
    for d in range(1, degree + 1):
        for combo in itertools.combinations_with_replacement(range(3), d):
            columns.append(np.prod(x[:, list(combo)], axis=1))
    basis = np.stack(columns, axis=1)
    coef, *_ = np.linalg.lstsq(basis, tilts_deg, rcond=None)
    residual = basis @ coef - tilts_deg
    return float(np.sqrt(np.mean(residual ** 2)))


def _with(base: ModuleProfile, values: np.ndarray, name: str) -> ModuleProfile:
    (c1, c2, c3, area, bending, rotation, bias_x, bias_y, slope, tube, offset2, offset3,
     scale_y) = (float(v) for v in values)
    c0 = base.bellows.free_length_coeffs_01mm[3]
    bellows = dataclasses.replace(base.bellows, free_length_coeffs_01mm=(c3, c2, c1, c0),
                                  free_length_scale=1.0, effective_area_m2=area,
                                  area_slope_m2_per_m=slope, tube_volume_m3=tube)
    sensor = dataclasses.replace(base.sensor, bias_x_deg=bias_x, bias_y_deg=bias_y,
                                 scale_y=scale_y)
    angles = tuple(a + rotation + offset for a, offset in
                   zip(base.bellows_angles_deg, (0.0, offset2, offset3), strict=True))
    return dataclasses.replace(base, name=name, bellows=bellows, sensor=sensor,
                               bending_stiffness_nm_per_rad=bending, bellows_angles_deg=angles)


def _selection(cloud: _Cloud, settings: IdentifySettings) -> np.ndarray:
    tilts, agg = cloud.tilts_deg, cloud.pressures_bar.sum(axis=1)
    lo, hi = settings.fit_p_agr_bar
    mask = (np.all(np.abs(tilts) <= settings.fit_tilt_limit_deg, axis=1)
            & (agg >= lo) & (agg <= hi))
    index = np.flatnonzero(mask)
    if index.size < settings.min_points:
        raise IdentificationError(cloud.source, f"too few points to fit: {index.size} with "
                                  f"|alpha| <= {settings.fit_tilt_limit_deg:g} deg and P_agr "
                                  f"{lo:g}-{hi:g} bar, need {settings.min_points}")
    span = np.ptp(cloud.pressures_bar[index], axis=0)
    if np.any(span < settings.min_pressure_span_bar):
        worst = int(np.argmin(span))
        raise IdentificationError(cloud.source, f"pressure range too narrow: bellows "
                                  f"{worst + 1} spans {span[worst]:.2f} bar, need "
                                  f"{settings.min_pressure_span_bar:g}")
    return index


@dataclass(frozen=True)
class _Cloud:
    pressures_bar: np.ndarray
    tilts_deg: np.ndarray
    source: str


def _bellows_order(cloud: _Cloud, sample: np.ndarray, base: ModuleProfile, x0: np.ndarray,
                   name: str) -> tuple[tuple[int, int, int], float]:
    """The column permutation and pattern rotation [deg] that start the fit best."""
    best = (math.inf, (0, 1, 2), 0.0)
    for order in itertools.permutations(range(3)):
        for rotation in (-40.0, -20.0, 0.0, 20.0, 40.0):
            trial = x0.copy()
            trial[5] = rotation
            tilts = static_map_deg(_with(base, trial, name),
                                   cloud.pressures_bar[sample][:, list(order)])
            rms = float(np.sqrt(np.mean((tilts - cloud.tilts_deg[sample]) ** 2)))
            if rms < best[0]:
                best = (rms, order, rotation)
    return best[1], best[2]


def identify_static(pressures_bar: np.ndarray, tilts_deg: np.ndarray, source: str,
                    base: ModuleProfile, name: str,
                    settings: IdentifySettings = IdentifySettings()) -> StaticIdentification:
    """Fit the static parameters of ``base`` to a measured cloud (see the module docstring).

    Args:
        pressures_bar: ``(M, 3)`` pressures of the cloud [bar].
        tilts_deg: ``(M, 2)`` measured tilts [deg].
        source: Where the cloud came from (for messages).
        base: The profile whose other parameters the identified one keeps.
        name: Name of the identified profile.
        settings: Selection and budget of the fit.

    Raises:
        IdentificationError: If the cloud cannot support the fit or the fit does not converge.
    """
    cloud = _Cloud(np.asarray(pressures_bar, dtype=float), np.asarray(tilts_deg, dtype=float),
                   source)
    index = _selection(cloud, settings)
    step = max(1, int(math.ceil(index.size / settings.max_fit_points)))
    fit_index = index[::step]
    c3, c2, c1, _ = base.bellows.free_length_coeffs_01mm
    scale = base.bellows.free_length_scale
    x0 = np.array([c1 * scale, c2 * scale, c3 * scale, base.bellows.effective_area_m2,
                   base.bending_stiffness_nm_per_rad, 0.0, 0.0, 0.0,
                   base.bellows.area_slope_m2_per_m, base.bellows.tube_volume_m3, 0.0, 0.0,
                   base.sensor.scale_y])
    # Which file column drives which bellows of the geometry is not known beforehand (the
    # lab's PLC carries a "bellows order" of 6 permutations): try each, with the pattern
    # turned by up to +-40 deg, on a coarse subsample, and fit from the best.
    order, x0[5] = _bellows_order(cloud, index[::max(1, index.size // 80)], base, x0, name)
    base = dataclasses.replace(base, bellows_order=order)
    p_fit, t_fit = cloud.pressures_bar[fit_index][:, order], cloud.tilts_deg[fit_index]
    # Wide enough that no fit of data1..3 ends on a bound (with 20 N m/rad and -40 all
    # three did: the clouds want a stiffer, more saturating bellows than those allowed).
    lower = np.array([50.0, -200.0, -20.0, 0.05 * x0[3], 0.0, -60.0, -8.0, -8.0, -0.05, 1e-6,
                      -20.0, -20.0, 0.7])
    upper = np.array([600.0, 40.0, 20.0, 10.0 * x0[3], 300.0, 60.0, 8.0, 8.0, 0.02, 1e-3,
                      20.0, 20.0, 1.3])
    x_scale = np.array([30.0, 5.0, 0.5, 0.5 * x0[3], 1.0, 5.0, 1.0, 1.0, 1e-3, 2e-5, 2.0, 2.0,
                        0.05])

    free = np.array([n not in settings.held for n in PARAMETERS])

    def full(free_values: np.ndarray) -> np.ndarray:
        values = x0.copy()
        values[free] = free_values
        return values

    def residuals(free_values: np.ndarray) -> np.ndarray:
        return (static_map_deg(_with(base, full(free_values), name), p_fit)
                - t_fit).reshape(-1)

    fit = least_squares(residuals, np.clip(x0, lower, upper)[free],
                        bounds=(lower[free], upper[free]), x_scale=x_scale[free],
                        loss="soft_l1", f_scale=1.0, max_nfev=settings.max_evaluations,
                        diff_step=1e-3)
    if not np.all(np.isfinite(fit.x)) or fit.status < 0:
        raise IdentificationError(cloud.source, f"the fit did not converge: {fit.message}")
    values = full(fit.x)
    profile = _with(base, values, name)
    p_all, t_all = cloud.pressures_bar[index][:, order], cloud.tilts_deg[index]
    rms = float(np.sqrt(np.mean((static_map_deg(profile, p_all) - t_all) ** 2)))
    base_rms = float(np.sqrt(np.mean((static_map_deg(base, p_all) - t_all) ** 2)))
    return StaticIdentification(
        profile=profile, parameters=dict(zip(PARAMETERS, (float(v) for v in values),
                                             strict=True)),
        points=int(index.size), fit_points=int(fit_index.size), rms_deg=rms,
        floor_rms_deg=polynomial_floor_deg(p_all, t_all), base_rms_deg=base_rms,
        evaluations=int(fit.nfev))


def profile_overrides(identified: StaticIdentification, base_name: str) -> dict:
    """The YAML mapping of an identified profile: ``base`` plus the identified fields."""
    p = identified.profile
    return {
        "base": base_name,
        "name": p.name,
        "bellows_angles_deg": list(p.bellows_angles_deg),
        "bellows_order": list(p.bellows_order),
        "bending_stiffness_nm_per_rad": p.bending_stiffness_nm_per_rad,
        "bellows": {"free_length_coeffs_01mm": list(p.bellows.free_length_coeffs_01mm),
                    "free_length_scale": p.bellows.free_length_scale,
                    "effective_area_m2": p.bellows.effective_area_m2,
                    "area_slope_m2_per_m": p.bellows.area_slope_m2_per_m,
                    "tube_volume_m3": p.bellows.tube_volume_m3},
        "sensor": {"bias_x_deg": p.sensor.bias_x_deg, "bias_y_deg": p.sensor.bias_y_deg,
                   "scale_y": p.sensor.scale_y},
    }
