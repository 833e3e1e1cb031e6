"""Compiled control step of one FFvI module (the per-cycle hot path of every chain).

A chain of 10 modules calls :meth:`~pneutrunk.modules.control.ffvi.FFvIController.update` ten
times per 10 ms cycle. Written with NumPy on 2- and 3-element arrays, the step costs about
65 us (tens of small temporaries: the inverse kinematics of three tilts, the surface
evaluation, the masks of the anti-windup); the arithmetic itself is a few hundred flops.
This kernel does it in scalar code, compiled with Numba, with no temporaries: the caller
passes its state and one preallocated output block.

The arithmetic mirrors the readable NumPy formulation operation for operation (same
association order), so results are equal to the last bit except the feed-forward surface
sum, which is summed left to right here and in
:class:`~pneutrunk.modules.control.base.FeedForward` alike (BLAS sums in a CPU-dependent order).
``tests/modules/control/test_ffvi.py`` checks the kernel against a straightforward NumPy
reference of the controller.

Layouts (float64 arrays):

- ``geometry`` (:data:`GEOMETRY_SIZE`): top-plate points ``bx[3], by[3]``, base points
  ``ax[3], ay[3], az[3]`` [m], joint height ``h1`` and top offset ``h2`` [m];
- ``config`` (:data:`CONFIG_SIZE`): the :data:`CFG` flags and limits;
- ``state`` (:data:`STATE_SIZE`): integral [m s] ``[0:3]``, correction [bar] ``[3:6]``,
  expected tilt [deg] ``[6:8]``, expected-tilt-valid flag ``[8]``;
- ``out`` (:data:`OUT_SIZE`): pressures ``[0:3]``, feed-forward ``[3:6]``, correction
  ``[6:9]`` [bar], integral ``[9:12]`` [m s], length error ``[12:15]`` [m], tilt error
  ``[15:17]`` [deg].
"""

from __future__ import annotations

import math

import numpy as np
from numba import njit

GEOMETRY_SIZE = 17
STATE_SIZE = 9
OUT_SIZE = 17
#: Indices into the ``config`` array.
CFG = {"p_max": 0, "margin_lo": 1, "margin_hi": 2, "integral_enabled": 3, "zero_sum": 4,
       "product": 5, "filtered": 6, "check_feasible": 7}
CONFIG_SIZE = len(CFG)
#: Return codes of :func:`ffvi_step`.
DONE, INFEASIBLE = 0, 1


def geometry_array(top_points_m: np.ndarray, base_points_m: np.ndarray, h1_m: float,
                   h2_m: float) -> np.ndarray:
    """The ``geometry`` layout from a module's attachment points ``(3, 3)`` and heights [m]."""
    return np.concatenate([top_points_m[:, 0], top_points_m[:, 1], base_points_m[:, 0],
                           base_points_m[:, 1], base_points_m[:, 2],
                           [float(h1_m), float(h2_m)]]).astype(float)


@njit(cache=True, inline="always")
def _length(geo, b, cx, sx, cy, sy):  # pragma: no cover - compiled
    # Eq. 1 for bellows b: R = Ry(ay) Rx(ax) applied to (bx, by, h2), then Tz(h1); the same
    # association as ModuleGeometry.top_points_in_base and bellows_lengths.
    bx, by = geo[b], geo[3 + b]
    h1, h2 = geo[15], geo[16]
    px = cy * bx + sy * sx * by + sy * cx * h2
    py = cx * by - sx * h2
    pz = h1 - sy * bx + cy * sx * by + cy * cx * h2
    dx, dy, dz = px - geo[6 + b], py - geo[9 + b], pz - geo[12 + b]
    # Summed as NumPy's einsum sums the 3-vector (x with z, then y): equally accurate, and
    # equal to the last bit to ModuleGeometry.bellows_lengths on this machine.
    return math.sqrt(dx * dx + dz * dz + dy * dy)


@njit(cache=True, inline="always")
def _trig(alpha_deg):  # pragma: no cover - compiled
    # np.radians multiplies by pi/180 (one rounding), as math.radians does.
    a = alpha_deg * (math.pi / 180.0)
    return math.cos(a), math.sin(a)


@njit(cache=True)
def feedforward_surface(surface, ax, ay, extra, out):  # pragma: no cover - compiled
    """Eq. 10 per bellows ``c0 + c1 ax + c2 ay + c3 ax^2 + c4 ax ay + c5 ay^2`` [bar].

    Args:
        surface: ``(3, 6)`` surface coefficients at the level.
        ax: Tilt reference about x [deg].
        ay: Tilt reference about y [deg].
        extra: Added to every bellows (the spread of a level outside the calibration) [bar].
        out: ``(3,)`` output [bar].
    """
    b3, b4, b5 = ax * ax, ax * ay, ay * ay
    for b in range(3):
        p = (surface[b, 0] + surface[b, 1] * ax + surface[b, 2] * ay + surface[b, 3] * b3
             + surface[b, 4] * b4 + surface[b, 5] * b5)
        out[b] = p + extra


@njit(cache=True)
def ffvi_step(rx, ry, mx, my, dt, gain, drop_bar, surface, extra, ff_given,
              geometry, config, state, out, saturated):  # pragma: no cover - compiled
    """One FFvI step of one module (see :meth:`FFvIController.update` for the method).

    Args:
        rx: Tilt reference about x [deg].
        ry: Tilt reference about y [deg].
        mx: Measured tilt about x [deg].
        my: Measured tilt about y [deg].
        dt: Control period [s].
        gain: Integral gain of this step [bar/(m s)].
        drop_bar: Common mode to remove from the correction in this step [bar].
        surface: ``(3, 6)`` feed-forward surface at the level, or unused if ``ff_given``.
        extra: Spread added to the surface's pressures [bar] (unused if ``ff_given``).
        ff_given: ``True``: ``out[3:6]`` already holds the feed-forward pressures.
        geometry: Module geometry (module docstring layout).
        config: Flags and limits (:data:`CFG`).
        state: Controller state, updated in place.
        out: Output block, written.
        saturated: ``(3,)`` bool, written: the unsaturated command left ``[0, p_max]``.

    Returns:
        :data:`DONE`, or :data:`INFEASIBLE` (state untouched) if ``config`` asks for the
        feasibility check and the feed-forward leaves the governor's margins.
    """
    p_max = config[0]
    if not ff_given:
        feedforward_surface(surface, rx, ry, extra, out[3:6])
    if config[7] != 0.0:
        lo, hi = config[1], config[2]
        for b in range(3):
            if not lo <= out[3 + b] <= hi:  # a NaN is infeasible too
                return INFEASIBLE
    integral_on, zero_sum, product, filtered = (config[3] != 0.0, config[4] != 0.0,
                                                config[5] != 0.0, config[6] != 0.0)
    # Inverse kinematics at the reference and the measurement (and the expected response).
    crx, srx = _trig(rx)
    cry, sry = _trig(ry)
    cmx, smx = _trig(mx)
    cmy, smy = _trig(my)
    if filtered:  # the expected response, advanced by the caller
        cex, sex = _trig(state[6])
        cey, sey = _trig(state[7])
    step0 = step1 = step2 = 0.0
    for b in range(3):
        l_ref = _length(geometry, b, crx, srx, cry, sry)
        l_meas = _length(geometry, b, cmx, smx, cmy, smy)
        out[12 + b] = l_ref - l_meas
        if filtered:
            e_int = _length(geometry, b, cex, sex, cey, sey) - l_meas
        else:
            e_int = l_ref - l_meas
        if b == 0:
            step0 = e_int * dt
        elif b == 1:
            step1 = e_int * dt
        else:
            step2 = e_int * dt
    out[15] = rx - mx
    out[16] = ry - my

    if drop_bar != 0.0:
        if not product:
            for b in range(3):
                state[3 + b] -= drop_bar
        elif gain > 0:
            for b in range(3):
                state[b] -= drop_bar / gain
    if integral_on:
        if zero_sum:
            mean = (step0 + step1 + step2) / 3.0
            step0, step1, step2 = step0 - mean, step1 - mean, step2 - mean
        for b in range(3):
            step = step0 if b == 0 else (step1 if b == 1 else step2)
            # Conditional integration: no increment that pushes a bellows whose command
            # is already at a limit further out.
            previous = out[3 + b] + state[3 + b]
            if (previous >= p_max and step > 0) or (previous <= 0.0 and step < 0):
                step = 0.0
            state[b] += step
            if not product:
                state[3 + b] += gain * step
            else:
                state[3 + b] = gain * state[b]
    any_saturated = False
    for b in range(3):
        raw = out[3 + b] + state[3 + b]
        # np.clip's order: max with 0, then min with p_max; a NaN passes through.
        p = raw
        if raw == raw:
            p = raw if raw > 0.0 else 0.0
            p = p if p < p_max else p_max
        out[b] = p
        saturated[b] = raw != p
        any_saturated = any_saturated or saturated[b]
    for b in range(3):
        if integral_on and any_saturated:
            # Back-calculation: the stored correction becomes what was actually applied.
            state[3 + b] = out[b] - out[3 + b]
            if product and gain > 0:
                state[b] = state[3 + b] / gain
    for b in range(3):
        out[6 + b] = out[b] - out[3 + b]
        out[9 + b] = state[b]
    return DONE
