"""Performance figures of recorded responses: step metrics, error integrals, tracking.

Step metrics use python-control's ``step_info``, which assumes a response that starts at
zero and settles at ``final_output``: the paper's steps start at a tilt (e.g. -8 deg), so the
initial value is subtracted and ``final_output`` is the step size (DESIGN 3.7). The final
value is the *reference*, not the last sample, so "settled" means settled on the target.
"""

from __future__ import annotations

import math
from dataclasses import asdict, dataclass

import control
import numpy as np


@dataclass(frozen=True)
class StepMetrics:
    """Figures of one axis' step response.

    Attributes:
        rise_s: 10-90 % rise time [s] (``nan`` if 90 % is never reached).
        settling_s: Time after which the response stays within the band [s] (``inf``:
            never settled in the window).
        first_max_s: Time of the first maximum of the response [s].
        overshoot_pct: Overshoot beyond the target, % of the step size.
        overshoot_deg: The same in degrees [deg].
        iae: Integral of the absolute error [deg s].
        ise: Integral of the squared error [deg^2 s].
        itae: Integral of time times absolute error [deg s^2].
    """

    rise_s: float
    settling_s: float
    first_max_s: float
    overshoot_pct: float
    overshoot_deg: float
    iae: float
    ise: float
    itae: float

    def to_dict(self) -> dict[str, float | None]:
        """JSON-ready dict (``inf``/``nan`` become ``None``)."""
        return {k: (v if math.isfinite(v) else None) for k, v in asdict(self).items()}


def error_integrals(time_s: np.ndarray, error: np.ndarray) -> tuple[float, float, float]:
    """IAE [deg s], ISE [deg^2 s] and ITAE [deg s^2] of ``error`` over ``time_s``.

    Time for ITAE runs from ``time_s[0]``. Trapezoidal rule.
    """
    t = np.asarray(time_s, float) - float(time_s[0])
    e = np.abs(np.asarray(error, float))
    return (float(np.trapezoid(e, t)), float(np.trapezoid(e * e, t)),
            float(np.trapezoid(t * e, t)))


def settling_time_s(time_s: np.ndarray, response: np.ndarray, target: float,
                    band: float) -> float:
    """Time (from ``time_s[0]``) after which ``|response - target| <= band`` holds [s]."""
    outside = np.nonzero(np.abs(np.asarray(response) - target) > band)[0]
    if outside.size == 0:
        return 0.0
    if outside[-1] == len(time_s) - 1:
        return math.inf
    return round(float(time_s[outside[-1] + 1] - time_s[0]), 9)  # no float-subtraction tails


def first_maximum_s(time_s: np.ndarray, progress: np.ndarray, drop: float) -> float:
    """Time of the first maximum of ``progress`` (response towards the target, >= 0).

    The first maximum is where ``progress`` first falls back by more than ``drop`` below
    its running maximum (so noise smaller than ``drop`` does not count); without such a
    fall, the time of the global maximum.
    """
    running = np.maximum.accumulate(progress)
    fallen = np.nonzero(running - progress > drop)[0]
    end = fallen[0] if fallen.size else len(progress)
    return round(float(time_s[int(np.argmax(progress[:end]))] - time_s[0]), 9)


def step_metrics(time_s: np.ndarray, response_deg: np.ndarray, from_deg: float,
                 to_deg: float, settling_threshold: float = 0.05,
                 min_band_deg: float = 0.0) -> StepMetrics:
    """Metrics of a step from ``from_deg`` to ``to_deg`` that does not start at zero.

    Args:
        time_s: Sample times, starting at the step [s].
        response_deg: The axis' response [deg].
        from_deg: Value before the step [deg].
        to_deg: Target [deg].
        settling_threshold: Settling band as a fraction of the step size (paper: 5 %).
        min_band_deg: Lower limit of the settling band [deg].

    Returns:
        The step metrics; the error integrals are of ``to_deg - response``.
    """
    t = np.asarray(time_s, float) - float(time_s[0])
    y = np.asarray(response_deg, float)
    size = to_deg - from_deg
    try:
        rise_s = float(control.step_info(y - from_deg, timepts=t, final_output=size,
                                         SettlingTimeThreshold=settling_threshold)["RiseTime"])
    except IndexError:
        # step_info indexes the first sample past 90 % of the step: a response that
        # never gets there (e.g. feed-forward alone with a residual) has no rise time.
        rise_s = math.nan
    band = max(settling_threshold * abs(size), min_band_deg)
    progress = (y - from_deg) * math.copysign(1.0, size)
    overshoot_deg = max(0.0, float(np.max(progress)) - abs(size))
    iae, ise, itae = error_integrals(t, to_deg - y)
    return StepMetrics(
        rise_s=rise_s,
        settling_s=settling_time_s(t, y, to_deg, band),
        first_max_s=first_maximum_s(t, progress, drop=max(0.1, 0.01 * abs(size))),
        overshoot_pct=100.0 * overshoot_deg / abs(size),
        overshoot_deg=overshoot_deg,
        iae=iae, ise=ise, itae=itae,
    )


@dataclass(frozen=True)
class TrackingMetrics:
    """Figures of tracking a time-varying reference.

    Attributes:
        rms_deg: RMS of the total error ``e_t`` [deg].
        max_err_deg: Maximum of ``e_t`` [deg].
        lag_s: Delay of the response behind the reference that best explains it (the
            shift minimising the RMS difference over both axes) [s].
        rms_axis_deg: RMS error per axis ``(x, y)`` [deg].
        peak_overshoot_deg: Per axis, how far the response's extreme exceeds the
            reference's extreme [deg].
    """

    rms_deg: float
    max_err_deg: float
    lag_s: float
    rms_axis_deg: tuple[float, float]
    peak_overshoot_deg: tuple[float, float]


def response_lag_s(time_s: np.ndarray, reference: np.ndarray, response: np.ndarray,
                   max_lag_s: float = 1.5, resolution_s: float = 0.005) -> float:
    """Shift ``L`` minimising ``rms(response(t) - reference(t - L))`` over all axes [s].

    The reference is interpolated; only samples with ``t - L`` inside the record count.
    """
    t = np.asarray(time_s, float)
    ref = np.asarray(reference, float).reshape(len(t), -1)
    y = np.asarray(response, float).reshape(len(t), -1)
    lags = np.arange(-0.5, max_lag_s + resolution_s / 2, resolution_s)
    cost = np.empty(lags.size)
    for i, lag in enumerate(lags):
        keep = (t - lag >= t[0]) & (t - lag <= t[-1])
        shifted = np.column_stack([np.interp(t[keep] - lag, t, ref[:, j])
                                   for j in range(ref.shape[1])])
        cost[i] = np.mean((y[keep] - shifted) ** 2)
    return float(lags[int(np.argmin(cost))])


def tracking_metrics(time_s: np.ndarray, reference_deg: np.ndarray,
                     response_deg: np.ndarray) -> TrackingMetrics:
    """Tracking figures of a ``(K, 2)`` response against its ``(K, 2)`` reference."""
    ref = np.asarray(reference_deg, float)
    y = np.asarray(response_deg, float)
    err = ref - y
    total = np.hypot(err[:, 0], err[:, 1])
    rms_axis = np.sqrt(np.mean(err ** 2, axis=0))
    peak = np.max(np.abs(y), axis=0) - np.max(np.abs(ref), axis=0)
    return TrackingMetrics(
        rms_deg=float(np.sqrt(np.mean(total ** 2))),
        max_err_deg=float(np.max(total)),
        lag_s=response_lag_s(time_s, ref, y),
        rms_axis_deg=(float(rms_axis[0]), float(rms_axis[1])),
        peak_overshoot_deg=(float(peak[0]), float(peak[1])),
    )
