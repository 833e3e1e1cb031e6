"""Compiled control step of one FFvI module (the per-cycle hot path of every chain).

A chain of 10 modules calls :meth:`~pneutrunk.modules.control.ffvi.FFvIController.update` ten
times per 10 ms cycle. Written with NumPy on 2- and 3-element arrays, the step costs about
65 us (tens of small temporaries: the inverse kinematics of three tilts, the surface
evaluation, the masks of the anti-windup); the arithmetic itself is a few hundred flops.
This kernel does it in scalar code, compiled with Numba, with no temporaries: the caller
passes its state and one preallocated output block. It holds no equation of its own: eq. 1
is :func:`~pneutrunk.modules.kinematics.bellows_length_and_jacobian` and eq. 10
:func:`~pneutrunk.modules.calibration.feedforward.level_pressures`.
``tests/modules/control/test_ffvi.py`` checks the kernel against a straightforward NumPy
reference of the controller.

Structures (named fields, each one argument):

- ``config``: a ``(1,)`` :data:`CONFIG_DTYPE` record, the controller's flags and limits;
- ``state``: a ``(1,)`` :data:`STATE_DTYPE` record, updated in place;
- ``out``: the tuple of the step's output arrays (:data:`OUTPUT_FIELDS`, made by
  :func:`output_arrays`), which the kernel unpacks into named arrays.
"""

from __future__ import annotations

import math

import numpy as np
from numba import njit
from numba.extending import register_jitable

from pneutrunk.modules.calibration.feedforward import level_pressures
from pneutrunk.modules.kinematics import bellows_length_and_jacobian

#: The controller's flags and limits: regulator span and the governor's margins [bar], and
#: which parts of the method are on.
CONFIG_DTYPE = np.dtype([
    ("pressure_max_bar", np.float64),
    ("margin_lower_bar", np.float64),
    ("margin_upper_bar", np.float64),
    ("integral_enabled", np.bool_),
    ("zero_sum", np.bool_),
    ("product_form", np.bool_),
    ("filtered", np.bool_),
    ("check_feasible", np.bool_),
    ("feedforward_given", np.bool_),
], align=True)
#: The controller's dynamic state: the integral of the length errors [m s], the correction
#: [bar], and the expected response the integrator works against [deg].
STATE_DTYPE = np.dtype([
    ("integral_m_s", np.float64, (3,)),
    ("correction_bar", np.float64, (3,)),
    ("expected_tilt_deg", np.float64, (2,)),
], align=True)
#: Return codes of :func:`ffvi_step`.
DONE, INFEASIBLE = 0, 1


#: The output arrays of one step, in the order of the ``out`` tuple of :func:`ffvi_step`:
#: commanded pressures, feed-forward (read, not written, when the config says
#: ``feedforward_given``), correction after saturation [bar], integral of the length errors
#: [m s], ``l(reference) - l(measured)`` [m] (all ``(3,)``), reference minus measured tilt
#: [deg] ``(2,)``, and per bellows whether the unsaturated command left ``[0, p_max]``.
OUTPUT_FIELDS = ("pressures_bar", "feedforward_bar", "correction_bar", "integral_m_s",
                 "length_error_m", "tilt_error_deg", "saturated")


def output_arrays() -> tuple[np.ndarray, ...]:
    """Fresh output arrays of one step, in :data:`OUTPUT_FIELDS` order.

    A plain tuple, not a ``NamedTuple``: Numba's dispatcher types a plain tuple of arrays
    in C, a ``NamedTuple`` in Python (about 1 us per array and call).
    """
    block = np.empty(17)  # the six float outputs share one allocation
    return (block[0:3], block[3:6], block[6:9], block[9:12], block[12:15], block[15:17],
            np.empty(3, dtype=np.bool_))


@register_jitable
def _trig(alpha_deg):  # pragma: no cover - compiled
    a = alpha_deg * (math.pi / 180.0)
    return math.sin(a), math.cos(a)


@register_jitable
def _length(module, b, tilt_x_deg, tilt_y_deg):  # pragma: no cover - compiled
    sx, cx = _trig(tilt_x_deg)
    sy, cy = _trig(tilt_y_deg)
    length, _, _ = bellows_length_and_jacobian(module, b, sx, cx, sy, cy)
    return length


@njit(cache=True)
def ffvi_step(reference_deg, measured_deg, step, surface, geometry, config, state,
              out):  # pragma: no cover - compiled
    """One FFvI step of one module (see :meth:`FFvIController.update` for the method).

    Args:
        reference_deg: ``(alpha_x, alpha_y)`` tilt reference [deg], a tuple.
        measured_deg: ``(alpha_x, alpha_y)`` measured tilt [deg], a tuple.
        step: ``(dt_s, gain, drop_bar)``, a tuple: the control period [s], the integral
            gain of this step [bar/(m s)] and the common mode to remove from the correction
            in this step [bar].
        surface: ``(3, 6)`` eq. 10 coefficients at the level, the spread outside the
            calibrated range already in ``c0`` (unused if the config says
            ``feedforward_given``).
        geometry: ``(1,)`` geometry record (:data:`~pneutrunk.modules.kinematics.GEOMETRY_DTYPE`).
        config: ``(1,)`` :data:`CONFIG_DTYPE` record.
        state: ``(1,)`` :data:`STATE_DTYPE` record, updated in place.
        out: The :func:`output_arrays` tuple, written.

    Returns:
        :data:`DONE`, or :data:`INFEASIBLE` (state untouched) if the config asks for the
        feasibility check and the feed-forward leaves the governor's margins.
    """
    rx, ry = reference_deg
    mx, my = measured_deg
    dt, gain, drop_bar = step
    pressures, feedforward, correction, integral_out, length_error, tilt_error, saturated = out
    cfg = config[0]
    st = state[0]
    module = geometry[0]
    p_max = cfg.pressure_max_bar
    if not cfg.feedforward_given:
        level_pressures(surface, rx, ry, feedforward)
    if cfg.check_feasible:
        for b in range(3):
            if not cfg.margin_lower_bar <= feedforward[b] <= cfg.margin_upper_bar:
                return INFEASIBLE  # a NaN is infeasible too
    # The length error at the reference, and the one integrated: against the expected
    # response when filtered, else against the reference.
    # The increments live in the integral's output until it is written at the end: no
    # array allocated inside the kernel (NRT's allocation costs 0.3 s of its compile).
    increments = integral_out
    for b in range(3):
        l_meas = _length(module, b, mx, my)
        length_error[b] = _length(module, b, rx, ry) - l_meas
        if cfg.filtered:
            e_int = _length(module, b, st.expected_tilt_deg[0], st.expected_tilt_deg[1]) - l_meas
        else:
            e_int = length_error[b]
        increments[b] = e_int * dt
    tilt_error[0] = rx - mx
    tilt_error[1] = ry - my

    if drop_bar != 0.0:
        for b in range(3):
            if not cfg.product_form:
                st.correction_bar[b] -= drop_bar
            elif gain > 0:
                st.integral_m_s[b] -= drop_bar / gain
    if cfg.integral_enabled:
        if cfg.zero_sum:
            mean = (increments[0] + increments[1] + increments[2]) / 3.0
            for b in range(3):
                increments[b] -= mean
        for b in range(3):
            increment = increments[b]
            # Conditional integration: no increment that pushes a bellows whose command
            # is already at a limit further out.
            previous = feedforward[b] + st.correction_bar[b]
            if (previous >= p_max and increment > 0) or (previous <= 0.0 and increment < 0):
                increment = 0.0
            st.integral_m_s[b] += increment
            if cfg.product_form:
                st.correction_bar[b] = gain * st.integral_m_s[b]
            else:
                st.correction_bar[b] += gain * increment
    any_saturated = False
    for b in range(3):
        raw = feedforward[b] + st.correction_bar[b]
        # np.clip's order: max with 0, then min with p_max; a NaN passes through.
        p = raw
        if raw == raw:
            p = raw if raw > 0.0 else 0.0
            p = p if p < p_max else p_max
        pressures[b] = p
        saturated[b] = raw != p
        any_saturated = any_saturated or saturated[b]
    for b in range(3):
        if cfg.integral_enabled and any_saturated:
            # Back-calculation: the stored correction becomes what was actually applied.
            st.correction_bar[b] = pressures[b] - feedforward[b]
            if cfg.product_form and gain > 0:
                st.integral_m_s[b] = st.correction_bar[b] / gain
    for b in range(3):
        correction[b] = pressures[b] - feedforward[b]
        integral_out[b] = st.integral_m_s[b]
    return DONE
