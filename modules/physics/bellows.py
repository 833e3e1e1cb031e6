"""Bellows physics: pressure-dependent free length and stiffness (paper eq. 2-8).

A bellows is a pneumatic spring whose equilibrium height ``z_e(P)`` grows with pressure
(eq. 4) and whose stiffness follows polytropic compression of the enclosed air plus the
change of effective area (eq. 8): ``k_p = P_abs n A^2 / V + P_gauge dA/dz``, with the
rubber's own stiffness in parallel. All functions broadcast over arrays.
"""

from __future__ import annotations

import numpy as np

from pneutrunk.modules.profile.parameters import BellowsParams

ATMOSPHERE_PA = 101_325.0
PA_PER_BAR = 1e5


def free_length_m(params: BellowsParams, pressure_bar: np.ndarray | float) -> np.ndarray:
    """Equilibrium (free) height ``z_e(P)`` of eq. 4 [m].

    Args:
        params: Bellows parameters.
        pressure_bar: Gauge pressure [bar].
    """
    c3, c2, c1, c0 = params.free_length_coeffs_01mm
    p = np.asarray(pressure_bar, dtype=float)
    rise = ((c3 * p + c2) * p + c1) * p
    return (c0 + params.free_length_scale * rise) * 1e-4


def free_length_slope_m_per_bar(params: BellowsParams,
                                pressure_bar: np.ndarray | float) -> np.ndarray:
    """``dz_e/dP`` [m/bar]."""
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
    p_gauge = np.asarray(pressure_bar, dtype=float) * PA_PER_BAR
    area = params.effective_area_m2
    volume = params.tube_volume_m3 + area * np.maximum(np.asarray(height_m, dtype=float), 1e-3)
    air = (p_gauge + ATMOSPHERE_PA) * params.polytropic_index * area**2 / volume
    return air + p_gauge * params.area_slope_m2_per_m + params.material_stiffness_n_per_m


def spring_force_n(params: BellowsParams, pressure_bar: np.ndarray | float,
                   height_m: np.ndarray | float) -> np.ndarray:
    """Elastic axial force ``k(P) (z_e(P) - z)``, positive pushing the plates apart [N]."""
    z = np.asarray(height_m, dtype=float)
    return stiffness_n_per_m(params, pressure_bar, z) * (free_length_m(params, pressure_bar) - z)


def play_update(slider_m: np.ndarray, height_m: np.ndarray, half_width_m: float) -> np.ndarray:
    """Play (backlash) operator: the hysteresis slider follows the height within a band.

    The hysteresis force is ``-k_h (z - s)``; the slider ``s`` only moves when the force
    would exceed the Coulomb level, i.e. ``|z - s| <= half_width``. This is the rate-
    independent Prandtl element; a bellows ends up about +-``F_c/k(P)`` from its free
    length depending on whether it was last stretched or compressed.
    """
    return np.clip(slider_m, height_m - half_width_m, height_m + half_width_m)
