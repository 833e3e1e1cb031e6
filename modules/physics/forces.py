"""Compiled per-step kernels of the chain twin (its 1 kHz hot path).

The twin steps at 1 kHz and must run far faster than real time; a handful of NumPy calls
on 3-element arrays already costs tens of microseconds, so the per-module loop (eq. 1
lengths and Jacobian, the bellows force of :mod:`pneutrunk.modules.physics.bellows`,
virtual-work torques, joint elements, regulator lag) is compiled with Numba. The kernels
hold no equation of their own: they call
:func:`~pneutrunk.modules.kinematics.bellows_length_and_jacobian` and the bellows functions,
the only copies.

Parameters and states are structured arrays with named fields (:data:`JOINT_DTYPE`,
:data:`MOTION_DTYPE`, :data:`BELLOWS_STATE_DTYPE`, :data:`REGULATOR_DTYPE`, and the geometry
and bellows records of :mod:`pneutrunk.modules.kinematics` and
:mod:`pneutrunk.modules.physics.bellows`): one argument per structure, as cheap to pass as a
plain array.
"""

from __future__ import annotations

import math
from collections.abc import Sequence

import numpy as np
from numba import njit
from numba.extending import register_jitable

from pneutrunk.modules.kinematics import bellows_length_and_jacobian, geometry_records
from pneutrunk.modules.physics.bellows import (
    axial_force,
    bellows_records,
    creep_relaxation,
    creep_update,
    play_update,
)
from pneutrunk.modules.profile.parameters import ModuleProfile, RegulatorParams

#: The module's joint elements: bending stiffness [N m/rad], joint damping [N m s/rad],
#: stop stiffness [N m/rad], the tilt limits ``[[x_lo, x_hi], [y_lo, y_hi]]`` [rad], and the
#: joint friction's pre-sliding stiffness [N m/rad] and play half width (Coulomb torque over
#: that stiffness) [rad], and the stiffness of the bending's viscoelastic arm [N m/rad].
JOINT_DTYPE = np.dtype([
    ("bending_stiffness_nm_per_rad", np.float64),
    ("joint_damping_nm_s_per_rad", np.float64),
    ("stop_stiffness_nm_per_rad", np.float64),
    ("tilt_limits_rad", np.float64, (2, 2)),
    ("friction_presliding_nm_per_rad", np.float64),
    ("friction_half_width_rad", np.float64),
    ("bending_creep_stiffness_nm_per_rad", np.float64),
], align=True)
#: Per module: tilts ``(alpha_x, alpha_y)`` [rad] and rates [rad/s] in, torques [N m] out,
#: and per axis the joint friction's play-element memory and the bending creep's dashpot
#: position [rad] (states kept between steps).
MOTION_DTYPE = np.dtype([
    ("tilt_rad", np.float64, (2,)),
    ("rate_rad_s", np.float64, (2,)),
    ("torque_nm", np.float64, (2,)),
    ("friction_slider_rad", np.float64, (2,)),
    ("bending_creep_rad", np.float64, (2,)),
], align=True)
#: Per module and step: implicit-Euler relaxation ``(dt/T)/(1 + dt/T)`` of the bellows'
#: creep arm and of the bending's creep arm (1: fully relaxed, statics).
RELAXATION_DTYPE = np.dtype([
    ("bellows", np.float64),
    ("bending", np.float64),
], align=True)
#: Per bellows: play-operator slider [m], creep dashpot position [m], last axial force [N].
BELLOWS_STATE_DTYPE = np.dtype([
    ("slider_m", np.float64),
    ("creep_m", np.float64),
    ("force_n", np.float64),
], align=True)
#: Per module and step: fill and exhaust factors ``1 - exp(-dt/T)``, largest rise and fall
#: per step [bar] (both positive), working maximum [bar].
REGULATOR_DTYPE = np.dtype([
    ("fill_factor", np.float64),
    ("exhaust_factor", np.float64),
    ("max_rise_bar", np.float64),
    ("max_fall_bar", np.float64),
    ("working_max_bar", np.float64),
], align=True)
#: Damping inside a mechanical stop, as a multiple of the joint damping (a stop is stiff:
#: without it the tilt would ring against the stop). Bounded by the explicit integration:
#: ``c dt / I`` must stay well below 2 for the lightest mode of a chain (about 1.3e-3 kg m^2,
#: the smallest eigenvalue of a 10-module chain's mass matrix), so 3 x 0.3 N m s/rad at 1 kHz
#: (20 x diverged as soon as the stops were reached).
STOP_DAMPING_FACTOR = 3.0


def joint_records(profiles: Sequence[ModuleProfile]) -> np.ndarray:
    """The :data:`JOINT_DTYPE` records ``(N,)`` of a sequence of profiles."""
    out = np.zeros(len(profiles), dtype=JOINT_DTYPE)
    for m, p in enumerate(profiles):
        out[m]["bending_stiffness_nm_per_rad"] = p.bending_stiffness_nm_per_rad
        out[m]["joint_damping_nm_s_per_rad"] = p.joint_damping_nm_s_per_rad
        out[m]["stop_stiffness_nm_per_rad"] = p.stop_stiffness_nm_per_rad
        out[m]["tilt_limits_rad"] = p.tilt_limits_rad
        out[m]["friction_presliding_nm_per_rad"] = p.joint_friction_presliding_nm_per_rad
        out[m]["friction_half_width_rad"] = (p.joint_friction_nm
                                             / p.joint_friction_presliding_nm_per_rad)
        out[m]["bending_creep_stiffness_nm_per_rad"] = p.bending_creep_stiffness_nm_per_rad
    return out


def relaxation_records(profiles: Sequence[ModuleProfile], dt_s: float) -> np.ndarray:
    """The :data:`RELAXATION_DTYPE` records ``(N,)`` of the creep arms at step ``dt_s`` [s]."""
    out = np.zeros(len(profiles), dtype=RELAXATION_DTYPE)
    for m, p in enumerate(profiles):
        out[m]["bellows"] = creep_relaxation(dt_s, p.bellows.creep_time_s)
        out[m]["bending"] = creep_relaxation(dt_s, p.bending_creep_time_s)
    return out


def chain_records(profiles: Sequence[ModuleProfile]) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """Geometry, bellows and joint records ``(N,)`` each of a sequence of profiles."""
    return (geometry_records(profiles), bellows_records([p.bellows for p in profiles]),
            joint_records(profiles))


def regulator_records(params: Sequence[RegulatorParams], dt_s: float) -> np.ndarray:
    """The :data:`REGULATOR_DTYPE` records ``(N,)`` of the regulators at step ``dt_s`` [s]."""
    out = np.zeros(len(params), dtype=REGULATOR_DTYPE)
    for m, r in enumerate(params):
        out[m]["fill_factor"] = 1.0 - math.exp(-dt_s / r.fill_time_constant_s)
        out[m]["exhaust_factor"] = 1.0 - math.exp(-dt_s / r.exhaust_time_constant_s)
        out[m]["max_rise_bar"] = r.fill_rate_limit_bar_per_s * dt_s
        out[m]["max_fall_bar"] = r.exhaust_rate_limit_bar_per_s * dt_s
        out[m]["working_max_bar"] = r.working_max_bar
    return out


@register_jitable
def module_torques(geometry, bellows, joints, motion, pressure_bar, state, creep_relaxation,
                   update_state):  # pragma: no cover - compiled
    """Joint torques of every module from its bellows and joint elements.

    Args:
        geometry: ``(N,)`` geometry records (:data:`~pneutrunk.modules.kinematics.GEOMETRY_DTYPE`).
        bellows: ``(N,)`` bellows records
            (:data:`~pneutrunk.modules.physics.bellows.BELLOWS_DTYPE`).
        joints: ``(N,)`` :data:`JOINT_DTYPE` records.
        motion: ``(N,)`` :data:`MOTION_DTYPE` records; ``torque_nm`` is written [N m], the
            joint friction and bending creep states only when ``update_state``.
        pressure_bar: ``(N, 3)`` bellows pressures [bar].
        state: ``(N, 3)`` :data:`BELLOWS_STATE_DTYPE` records; ``force_n`` is written, the
            slider and creep states only when ``update_state``.
        creep_relaxation: ``(N,)`` :data:`RELAXATION_DTYPE` records; 1 means fully relaxed
            (statics).
        update_state: Write the new slider, creep, joint friction and bending creep states
            back.
    """
    for m in range(motion.shape[0]):
        module = geometry[m]
        bell = bellows[m]
        joint = joints[m]
        tilt = motion[m].tilt_rad
        rate = motion[m].rate_rad_s
        sx = math.sin(tilt[0])
        cx = math.cos(tilt[0])
        sy = math.sin(tilt[1])
        cy = math.cos(tilt[1])
        tx = 0.0
        ty = 0.0
        for i in range(3):
            length, jx, jy = bellows_length_and_jacobian(module, i, sx, cx, sy, cy)
            z = length - bell.fitting_length_m
            slider = play_update(state[m, i].slider_m, z, bell.play_half_width_m)
            creep = creep_update(state[m, i].creep_m, z, creep_relaxation[m].bellows)
            force = axial_force(bell, pressure_bar[m, i], z, jx * rate[0] + jy * rate[1],
                                slider, creep)
            if update_state:
                state[m, i].slider_m = slider
                state[m, i].creep_m = creep
            state[m, i].force_n = force
            tx += jx * force
            ty += jy * force
        for a in range(2):
            angle = tilt[a]
            t = ((tx if a == 0 else ty) - joint.bending_stiffness_nm_per_rad * angle
                 - joint.joint_damping_nm_s_per_rad * rate[a])
            # Joint friction: the same play element as the bellows' hysteresis, on the tilt.
            stuck = play_update(motion[m].friction_slider_rad[a], angle,
                                joint.friction_half_width_rad)
            t -= joint.friction_presliding_nm_per_rad * (angle - stuck)
            # Bending creep: the same Maxwell arm as the bellows' creep, on the tilt.
            bent = creep_update(motion[m].bending_creep_rad[a], angle,
                                creep_relaxation[m].bending)
            t -= joint.bending_creep_stiffness_nm_per_rad * (angle - bent)
            if update_state:
                motion[m].friction_slider_rad[a] = stuck
                motion[m].bending_creep_rad[a] = bent
            lo = joint.tilt_limits_rad[a, 0]
            hi = joint.tilt_limits_rad[a, 1]
            if angle < lo or angle > hi:
                edge = lo if angle < lo else hi
                t -= (joint.stop_stiffness_nm_per_rad * (angle - edge)
                      + STOP_DAMPING_FACTOR * joint.joint_damping_nm_s_per_rad * rate[a])
            motion[m].torque_nm[a] = t


@njit(cache=True)
def bellows_torques(geometry, bellows, joints, motion, pressure_bar, state, creep_relaxation,
                    update_state):  # pragma: no cover - compiled
    """:func:`module_torques` called from Python (the statics; the twin's step has its own)."""
    module_torques(geometry, bellows, joints, motion, pressure_bar, state, creep_relaxation,
                   update_state)


@register_jitable
def regulate(setpoint_bar, pressure_bar, regulators):  # pragma: no cover - compiled
    """Rate-limited first-order lag of every regulator, in place.

    Args:
        setpoint_bar: ``(N, 3)`` commanded pressures [bar].
        pressure_bar: ``(N, 3)`` actual pressures [bar], updated.
        regulators: ``(N,)`` :data:`REGULATOR_DTYPE` records.
    """
    for m in range(pressure_bar.shape[0]):
        r = regulators[m]
        for i in range(3):
            target = min(max(setpoint_bar[m, i], 0.0), r.working_max_bar)
            error = target - pressure_bar[m, i]
            if error > 0:
                change = min(r.fill_factor * error, r.max_rise_bar)
            else:
                change = max(r.exhaust_factor * error, -r.max_fall_bar)
            pressure_bar[m, i] += change


@njit(cache=True)
def regulator_step(setpoint_bar, pressure_bar, regulators):  # pragma: no cover - compiled
    """:func:`regulate` called from Python (a bank outside the chain twin's step)."""
    regulate(setpoint_bar, pressure_bar, regulators)


@register_jitable
def integrate(q, v, a, dt):  # pragma: no cover - compiled
    """Semi-implicit Euler for revolute joints, in place.

    A loop, not ``v += dt * a``: an array expression costs 0.9 s more of compile.
    """
    for j in range(q.shape[0]):
        v[j] += dt * a[j]
        q[j] += dt * v[j]


@njit(cache=True)
def twin_step_to_forces(plant, setpoint_bar, chain_state, dt_s, integrate_first,
                        forces):  # pragma: no cover - compiled
    """One twin step up to Pinocchio's ``aba``: all of it that is not rigid-body dynamics.

    In order: the semi-implicit Euler step of the previous step's accelerations (when
    ``integrate_first``), the regulators' lag towards ``setpoint_bar``, the tilts and rates
    read from ``q`` and ``v``, every module's joint torques (:func:`module_torques`, states
    updated) written into ``tau``. One compiled call per 1 kHz step instead of four, each
    with its NumPy glue (a 10-module step spent about 12 us of thread CPU around ``aba``
    in them, load 6).

    Args:
        plant: Tuple ``(geometry, bellows, joints, regulators, creep_relaxation)`` of the
            chain's ``(N,)`` records (:data:`~pneutrunk.modules.kinematics.GEOMETRY_DTYPE`,
            :data:`~pneutrunk.modules.physics.bellows.BELLOWS_DTYPE`, :data:`JOINT_DTYPE`,
            :data:`REGULATOR_DTYPE`, :data:`RELAXATION_DTYPE`).
        setpoint_bar: ``(N, 3)`` setpoints the regulators act on (after any dead time)
            [bar].
        chain_state: Tuple ``(q, v, acceleration, tau, tilt_index, pressure_bar, motion,
            bellows_state)``: Pinocchio's ``q``, ``v``, the last ``aba`` result and the
            torque vector ``(nv,)``; ``tilt_index`` ``(N, 2)`` int64, the ``q`` index of
            each module's ``(alpha_x, alpha_y)``; pressures ``(N, 3)`` [bar];
            :data:`MOTION_DTYPE` ``(N,)`` and :data:`BELLOWS_STATE_DTYPE` ``(N, 3)``
            records. All updated in place.
        dt_s: Integration step [s].
        integrate_first: Apply the previous step's ``acceleration`` first.
        forces: Go on after that with the regulators and the torques (``False``: the
            integration alone, to end a series of steps).
    """
    geometry, bellows, joints, regulators, creep_relaxation = plant
    q, v, acceleration, tau, tilt_index, pressure_bar, motion, bellows_state = chain_state
    if integrate_first:
        integrate(q, v, acceleration, dt_s)
    if not forces:
        return
    regulate(setpoint_bar, pressure_bar, regulators)
    for m in range(motion.shape[0]):
        for axis in range(2):
            j = tilt_index[m, axis]
            motion[m].tilt_rad[axis] = q[j]
            motion[m].rate_rad_s[axis] = v[j]
    module_torques(geometry, bellows, joints, motion, pressure_bar, bellows_state,
                   creep_relaxation, True)
    for m in range(motion.shape[0]):
        for axis in range(2):
            tau[tilt_index[m, axis]] = motion[m].torque_nm[axis]
