"""Bellows physics: pressure-dependent free length and stiffness (paper eq. 2-8).

A bellows is a pneumatic spring whose equilibrium height ``z_e(P)`` grows with pressure
(eq. 4) and whose stiffness follows polytropic compression of the enclosed air plus the
change of effective area (eq. 8): ``k_p = P_abs n A^2 / V + P_gauge dA/dz``, with the
rubber's own stiffness in parallel. Hysteresis is a play (Prandtl) element, slow creep a
Maxwell arm.

Each equation is written once here, as a function of one bellows record
(:data:`BELLOWS_DTYPE`) that runs both in Python on NumPy arrays (the functions broadcast over
pressures and heights) and inside the compiled kernels (``register_jitable``): the twin's
force kernel (:mod:`pneutrunk.modules.physics.forces`), the free bellows and the resolver's
load rule call the same lines.
"""

from __future__ import annotations

from collections.abc import Sequence
from functools import lru_cache

import numpy as np
from numba.extending import register_jitable

from pneutrunk.modules.profile.parameters import BellowsParams

ATMOSPHERE_PA = 101_325.0
PA_PER_BAR = 1e5
#: Smallest height that sets the enclosed volume [m] (a fully compressed bellows).
MIN_VOLUME_HEIGHT_M = 1e-3

#: One bellows type's parameters (the fields of :class:`BellowsParams` the physics reads, and
#: the play half width ``F_c / k_presliding`` [m]).
BELLOWS_DTYPE = np.dtype([
    ("free_length_coeffs_01mm", np.float64, (4,)),
    ("free_length_scale", np.float64),
    ("effective_area_m2", np.float64),
    ("area_slope_m2_per_m", np.float64),
    ("tube_volume_m3", np.float64),
    ("polytropic_index", np.float64),
    ("material_stiffness_n_per_m", np.float64),
    ("damping_n_s_per_m", np.float64),
    ("fitting_length_m", np.float64),
    ("friction_presliding_n_per_m", np.float64),
    ("play_half_width_m", np.float64),
    ("creep_stiffness_n_per_m", np.float64),
    ("creep_time_s", np.float64),
], align=True)


def bellows_records(params: Sequence[BellowsParams]) -> np.ndarray:
    """The :data:`BELLOWS_DTYPE` records ``(N,)`` of a sequence of bellows parameter sets."""
    out = np.zeros(len(params), dtype=BELLOWS_DTYPE)
    for m, b in enumerate(params):
        row = out[m]
        for name in BELLOWS_DTYPE.names:
            if name != "play_half_width_m":
                row[name] = getattr(b, name)
        row["play_half_width_m"] = b.friction_force_n / b.friction_presliding_n_per_m
    return out


@lru_cache(maxsize=64)
def _record(params: BellowsParams) -> np.record:
    """One parameter set as a record with attribute access (what the equations read)."""
    return bellows_records([params]).view(np.recarray)[0]


@register_jitable
def free_length(bellows, pressure_bar):
    """Eq. 4: equilibrium (free) height ``z_e(P)`` [m] at gauge pressure [bar]."""
    c = bellows.free_length_coeffs_01mm
    rise = ((c[0] * pressure_bar + c[1]) * pressure_bar + c[2]) * pressure_bar
    return (c[3] + bellows.free_length_scale * rise) * 1e-4


@register_jitable
def axial_stiffness(bellows, pressure_bar, height_m):
    """Eq. 8 plus the rubber in parallel: axial stiffness [N/m].

    Args:
        bellows: One :data:`BELLOWS_DTYPE` record.
        pressure_bar: Gauge pressure [bar].
        height_m: Bellows height ``z`` (sets the enclosed volume) [m].
    """
    p_gauge = pressure_bar * PA_PER_BAR
    area = bellows.effective_area_m2
    volume = bellows.tube_volume_m3 + area * np.maximum(height_m, MIN_VOLUME_HEIGHT_M)
    air = (p_gauge + ATMOSPHERE_PA) * bellows.polytropic_index * area * area / volume
    return air + p_gauge * bellows.area_slope_m2_per_m + bellows.material_stiffness_n_per_m


@register_jitable
def play_update(slider_m, height_m, half_width_m):
    """Play (backlash) operator: the hysteresis slider follows the height within a band.

    The hysteresis force is ``-k_h (z - s)``; the slider ``s`` only moves when the force
    would exceed the Coulomb level, i.e. ``|z - s| <= half_width``. This is the rate-
    independent Prandtl element; a bellows ends up about +-``F_c/k(P)`` from its free
    length depending on whether it was last stretched or compressed.
    """
    return np.minimum(np.maximum(slider_m, height_m - half_width_m), height_m + half_width_m)


def creep_relaxation(dt_s: float, time_s: float) -> float:
    """Implicit-Euler relaxation per step ``(dt/T)/(1 + dt/T)`` of a Maxwell arm."""
    g = dt_s / time_s
    return g / (1.0 + g)


@register_jitable
def creep_update(creep_m, height_m, relaxation):
    """Maxwell arm: the dashpot position relaxes towards the height (implicit Euler).

    ``relaxation`` is ``(dt/T)/(1 + dt/T)`` per step; 1 is fully relaxed (statics).
    """
    return creep_m + relaxation * (height_m - creep_m)


@register_jitable
def axial_force(bellows, pressure_bar, height_m, rate_m_s, slider_m, creep_m):
    """Axial force of one bellows, positive pushing the plates apart [N].

    The elastic force ``k(P) (z_e(P) - z)``, viscous damping, and the play and creep
    elements at their (already updated) states ``slider_m`` and ``creep_m`` [m].
    """
    elastic = axial_stiffness(bellows, pressure_bar, height_m) * (
        free_length(bellows, pressure_bar) - height_m)
    return (elastic - bellows.damping_n_s_per_m * rate_m_s
            - bellows.friction_presliding_n_per_m * (height_m - slider_m)
            - bellows.creep_stiffness_n_per_m * (height_m - creep_m))


# -- NumPy interface on a parameter set -------------------------------------------------------


def free_length_m(params: BellowsParams, pressure_bar: np.ndarray | float) -> np.ndarray:
    """Equilibrium (free) height ``z_e(P)`` of eq. 4 [m].

    Args:
        params: Bellows parameters.
        pressure_bar: Gauge pressure [bar].
    """
    return free_length(_record(params), np.asarray(pressure_bar, dtype=float))


def free_length_slope_m_per_bar(params: BellowsParams,
                                pressure_bar: np.ndarray | float) -> np.ndarray:
    """``dz_e/dP`` [m/bar] (the derivative of eq. 4)."""
    c3, c2, c1, _ = params.free_length_coeffs_01mm
    p = np.asarray(pressure_bar, dtype=float)
    return params.free_length_scale * ((3 * c3 * p + 2 * c2) * p + c1) * 1e-4


def stiffness_n_per_m(params: BellowsParams, pressure_bar: np.ndarray | float,
                      height_m: np.ndarray | float) -> np.ndarray:
    """Axial stiffness: polytropic air spring (eq. 8) plus the rubber [N/m].

    Args:
        params: Bellows parameters.
        pressure_bar: Gauge pressure [bar].
        height_m: Current bellows height ``z`` (sets the enclosed volume) [m].
    """
    return axial_stiffness(_record(params), np.asarray(pressure_bar, dtype=float),
                           np.asarray(height_m, dtype=float))


def spring_force_n(params: BellowsParams, pressure_bar: np.ndarray | float,
                   height_m: np.ndarray | float) -> np.ndarray:
    """Elastic axial force ``k(P) (z_e(P) - z)``, positive pushing the plates apart [N]."""
    z = np.asarray(height_m, dtype=float)
    return stiffness_n_per_m(params, pressure_bar, z) * (free_length_m(params, pressure_bar) - z)
