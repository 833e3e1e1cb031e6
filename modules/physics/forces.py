"""Compiled per-step kernels of the bellows physics (the twin's hot path).

The twin steps at 1 kHz and must run far faster than real time; a handful of NumPy calls
on 3-element arrays already costs tens of microseconds, so the per-bellows arithmetic
(eq. 1 lengths and Jacobian, eq. 4 free length, eq. 8 stiffness, play and creep elements,
virtual-work torques, regulator lag) is written here once, compiled with Numba, and used
by both the dynamics and the statics. The closed forms mirror
:func:`pneutrunk.modules.kinematics.bellows_kinematics_arrays` and
:mod:`pneutrunk.modules.physics.bellows`; tests check the kernels against those references.

Parameter layout: one row per module of :data:`PARAM_COLUMNS`.
"""

from __future__ import annotations

import math

import numpy as np
from numba import njit

ATMOSPHERE_PA = 101_325.0

PARAM_COLUMNS = (
    "h1_m", "h2_m", "fitting_m", "c3", "c2", "c1", "c0", "free_length_scale", "area_m2",
    "area_slope", "tube_volume_m3", "polytropic_n", "material_k", "damping", "presliding_k",
    "play_half_width_m", "creep_k", "bending_k", "joint_damping", "stop_k", "stop_x_lo",
    "stop_x_hi", "stop_y_lo", "stop_y_hi",
)
COL = {name: i for i, name in enumerate(PARAM_COLUMNS)}


@njit(cache=True)
def bellows_row(prm, top, base, m, i, sx, cx, sy, cy):  # pragma: no cover - compiled
    """Height ``z`` [m] and ``dz/d(alpha_x, alpha_y)`` [m/rad] of bellows ``i`` of module ``m``.

    ``sx, cx, sy, cy`` are the sines and cosines of the module's tilts; ``prm``, ``top`` and
    ``base`` as in :func:`bellows_torques`. The one compiled copy of eq. 1 and its Jacobian
    (the resolver's kernels call it too).
    """
    h1 = prm[m, 0]
    h2 = prm[m, 1]
    bx = top[m, i, 0]
    by = top[m, i, 1]
    rx_y = cx * by - sx * h2
    rx_z = sx * by + cx * h2
    dx = cy * bx + sy * rx_z - base[m, i, 0]
    dy = rx_y - base[m, i, 1]
    dz = h1 - sy * bx + cy * rx_z - base[m, i, 2]
    length = math.sqrt(dx * dx + dy * dy + dz * dz)
    jx = (dx * sy * rx_y - dy * rx_z + dz * cy * rx_y) / length
    jy = (dx * (-sy * bx + cy * rx_z) + dz * (-cy * bx - sy * rx_z)) / length
    return length - prm[m, 2], jx, jy


@njit(cache=True)
def bellows_torques(tilts, rates, pressure, slider, creep, creep_gain, prm, top, base,
                    update_state, tau_out, force_out):  # pragma: no cover - compiled
    """Joint torques of every module from its bellows and joint elements.

    Args:
        tilts: ``(N, 2)`` tilts ``(alpha_x, alpha_y)`` [rad].
        rates: ``(N, 2)`` tilt rates [rad/s].
        pressure: ``(N, 3)`` bellows pressures [bar].
        slider: ``(N, 3)`` play-operator memory [m] (updated when ``update_state``).
        creep: ``(N, 3)`` viscoelastic dashpot positions [m] (updated likewise).
        creep_gain: Implicit-Euler relaxation factor ``(dt/T)/(1 + dt/T)`` per module
            ``(N,)``; 1 means fully relaxed (statics).
        prm: ``(N, len(PARAM_COLUMNS))`` parameters.
        top: ``(N, 3, 3)`` top attachment points [m].
        base: ``(N, 3, 3)`` base attachment points [m].
        update_state: Write the new slider and creep states back.
        tau_out: ``(N, 2)`` output torques [N m].
        force_out: ``(N, 3)`` output axial bellows forces [N].
    """
    n = tilts.shape[0]
    for m in range(n):
        ax = tilts[m, 0]
        ay = tilts[m, 1]
        sx = math.sin(ax)
        cx = math.cos(ax)
        sy = math.sin(ay)
        cy = math.cos(ay)
        tx = 0.0
        ty = 0.0
        for i in range(3):
            z, jx, jy = bellows_row(prm, top, base, m, i, sx, cx, sy, cy)
            z_rate = jx * rates[m, 0] + jy * rates[m, 1]
            p = pressure[m, i]
            z_free = (prm[m, 6] + prm[m, 7] * ((prm[m, 3] * p + prm[m, 4]) * p + prm[m, 5]) * p)
            z_free *= 1e-4
            p_gauge = p * 1e5
            volume = prm[m, 10] + prm[m, 8] * max(z, 1e-3)
            k = ((p_gauge + ATMOSPHERE_PA) * prm[m, 11] * prm[m, 8] * prm[m, 8] / volume
                 + p_gauge * prm[m, 9] + prm[m, 12])
            force = k * (z_free - z) - prm[m, 13] * z_rate
            hw = prm[m, 15]
            s = min(max(slider[m, i], z - hw), z + hw)
            c = creep[m, i] + creep_gain[m] * (z - creep[m, i])
            force -= prm[m, 14] * (z - s) + prm[m, 16] * (z - c)
            if update_state:
                slider[m, i] = s
                creep[m, i] = c
            force_out[m, i] = force
            tx += jx * force
            ty += jy * force
        for a in range(2):
            angle = tilts[m, a]
            rate = rates[m, a]
            t = (tx if a == 0 else ty) - prm[m, 17] * angle - prm[m, 18] * rate
            lo = prm[m, 20 + 2 * a]
            hi = prm[m, 21 + 2 * a]
            if angle < lo:
                t -= prm[m, 19] * (angle - lo) + 20.0 * prm[m, 18] * rate
            elif angle > hi:
                t -= prm[m, 19] * (angle - hi) + 20.0 * prm[m, 18] * rate
            tau_out[m, a] = t


@njit(cache=True)
def regulator_step(setpoint, pressure, fill, exhaust, rise, fall, max_bar):  # pragma: no cover
    """Rate-limited first-order lag of every regulator, in place.

    Args:
        setpoint: ``(N, 3)`` commanded pressures [bar].
        pressure: ``(N, 3)`` actual pressures [bar], updated.
        fill: ``(N,)`` per-step fill factor ``1 - exp(-dt/T_fill)``.
        exhaust: ``(N,)`` per-step exhaust factor.
        rise: ``(N,)`` largest rise per step [bar].
        fall: ``(N,)`` largest fall per step [bar] (positive).
        max_bar: ``(N,)`` working maximum [bar].
    """
    for m in range(pressure.shape[0]):
        for i in range(3):
            target = min(max(setpoint[m, i], 0.0), max_bar[m])
            error = target - pressure[m, i]
            if error > 0:
                change = min(fill[m] * error, rise[m])
            else:
                change = max(exhaust[m] * error, -fall[m])
            pressure[m, i] += change


@njit(cache=True)
def integrate(q, v, a, dt):  # pragma: no cover - compiled
    """Semi-implicit Euler for revolute joints, in place."""
    for j in range(q.shape[0]):
        v[j] += dt * a[j]
        q[j] += dt * v[j]


def pack_parameters(profiles) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """Kernel parameter rows and attachment points of a sequence of module profiles.

    Returns:
        ``(prm (N, P), top (N, 3, 3), base (N, 3, 3))``.
    """
    from pneutrunk.modules.kinematics import (
        ModuleGeometry,  # local: geometry imports nothing from here
    )

    rows = []
    tops = []
    bases = []
    for p in profiles:
        b = p.bellows
        c3, c2, c1, c0 = b.free_length_coeffs_01mm
        lim = p.tilt_limits_rad
        rows.append([
            p.joint_height_m, p.top_offset_m, b.fitting_length_m, c3, c2, c1, c0,
            b.free_length_scale, b.effective_area_m2, b.area_slope_m2_per_m, b.tube_volume_m3,
            b.polytropic_index, b.material_stiffness_n_per_m, b.damping_n_s_per_m,
            b.friction_presliding_n_per_m, b.friction_force_n / b.friction_presliding_n_per_m,
            b.creep_stiffness_n_per_m, p.bending_stiffness_nm_per_rad,
            p.joint_damping_nm_s_per_rad, p.stop_stiffness_nm_per_rad,
            lim[0, 0], lim[0, 1], lim[1, 0], lim[1, 1],
        ])
        g = ModuleGeometry(p)
        tops.append(g.top_points_m)
        bases.append(g.base_points_m)
    return np.array(rows, dtype=float), np.stack(tops), np.stack(bases)
