"""The paper's PID baseline: three identical constant-gain PIDs, one per bellows (Table 4).

Per bellows ``P = sat( P_agr/3 + Kp e_l + I + D )`` with the bellows-length error
``e_l = l(alpha_ref) - l(alpha_measured)`` [m] (the same signal as FFvI), ``I = int Ki e_l dt``
and ``D`` a first-order filtered derivative. Gains (Table 4): ``Kp = 40`` bar/m,
``Ki = 240`` bar/(m s), ``Kd = 5`` bar s/m.

Design choices, stated because the paper does not give them:

- Bias ``P_agr / 3``: the length errors of a 2-DOF module sum to (almost) zero, so three
  length loops cannot set the common-mode pressure; the bias puts it at the requested
  aggregate pressure (the PID has no feed-forward model; its integrators find the tilt).
- Derivative on the measurement (``-d l_measured/dt``), filtered with time constant
  ``derivative_filter_s``: no derivative kick on reference steps, and the potentiometer
  noise (0.05 deg, about 0.1 mm of length) is not amplified into pressure chatter.
- Anti-windup as FFvI: conditional integration plus back-calculation, so every command
  stays in ``[0, p_max]`` and the integrator holds exactly what was applied.

Example::

    ctrl = PIDController(PNEUTRUNK, stiffness_bar=9.0)
    out = ctrl.update((8.0, -10.0), measured_deg, dt_s=0.01)
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np

from pneutrunk.modules.control.base import ControllerOutput, LengthError, check_period, check_tilt
from pneutrunk.modules.control.stiffness import RAMP_SHAPES, StiffnessSetpoint
from pneutrunk.modules.errors import InvalidInputError
from pneutrunk.modules.kinematics import ModuleGeometry
from pneutrunk.modules.profile.parameters import ModuleProfile


@dataclass(frozen=True)
class PIDConfig:
    """Gains and filters of the per-bellows PID.

    Attributes:
        kp_bar_per_m: Proportional gain [bar/m].
        ki_bar_per_m_s: Integral gain [bar/(m s)].
        kd_bar_s_per_m: Derivative gain [bar s/m].
        derivative_filter_s: Time constant of the derivative's first-order filter [s].
        ramp_shape: Shape of smooth stiffness transitions.
    """

    kp_bar_per_m: float = 40.0
    ki_bar_per_m_s: float = 240.0
    kd_bar_s_per_m: float = 5.0
    derivative_filter_s: float = 0.05
    ramp_shape: str = "minimum_jerk"

    def __post_init__(self) -> None:
        for name in ("kp_bar_per_m", "ki_bar_per_m_s", "kd_bar_s_per_m"):
            value = getattr(self, name)
            if not (math.isfinite(value) and value >= 0):
                raise InvalidInputError(name, f"must be finite and >= 0, got {value}")
        if not (math.isfinite(self.derivative_filter_s) and self.derivative_filter_s > 0):
            raise InvalidInputError("derivative_filter_s", "must be finite and > 0")
        if self.ramp_shape not in RAMP_SHAPES:
            raise InvalidInputError("ramp_shape", f"'{self.ramp_shape}' is not one of "
                                    f"{', '.join(RAMP_SHAPES)}")


class PIDController:
    """Three identical PIDs on the bellows-length errors of one module.

    Args:
        profile: Module profile (geometry, pressure range).
        stiffness_bar: Aggregate pressure the bias is set to [bar].
        config: Gains (default: Table 4).
        ff_model: Accepted and ignored, so that a runtime can build every controller
            type with the same ``(ff_model, profile)`` arguments.
    """

    def __init__(self, profile: ModuleProfile, stiffness_bar: float = 9.0,
                 config: PIDConfig | None = None, ff_model: object | None = None) -> None:
        del ff_model  # the PID baseline has no model
        self.profile = profile
        self.config = config if config is not None else PIDConfig()
        self.pressure_max_bar = float(profile.pressure_max_bar)
        self.length_error = LengthError(ModuleGeometry(profile))
        self._stiffness = StiffnessSetpoint(stiffness_bar, 3.0 * self.pressure_max_bar)
        self._integral_bar = np.zeros(3)
        self._integral_m_s = np.zeros(3)
        self._derivative_bar = np.zeros(3)
        self._previous_lengths_m: np.ndarray | None = None

    @property
    def stiffness_bar(self) -> float:
        """Current aggregate-pressure reference [bar]."""
        return self._stiffness.value_bar

    def reset(self) -> None:
        """Clear integrators and the derivative filter; finish any stiffness ramp."""
        self._integral_bar[:] = 0.0
        self._integral_m_s[:] = 0.0
        self._derivative_bar[:] = 0.0
        self._previous_lengths_m = None
        self._stiffness.reset()

    def set_stiffness(self, stiffness_bar: float, ramp_s: float = 0.0) -> None:
        """Request a new aggregate pressure (moves the bias) [bar] over ``ramp_s`` [s]."""
        self._stiffness.request(stiffness_bar, ramp_s, self.config.ramp_shape)

    def update(self, reference_deg: np.ndarray | tuple[float, float],
               measured_deg: np.ndarray | tuple[float, float], dt_s: float) -> ControllerOutput:
        """One control step (see :meth:`FFvIController.update`)."""
        ref = check_tilt("reference_deg", reference_deg)
        meas = check_tilt("measured_deg", measured_deg)
        dt = check_period(dt_s)
        cfg = self.config
        stiffness = self._stiffness.advance(dt)
        bias = np.full(3, stiffness / 3.0)
        e_l = self.length_error(ref, meas)
        lengths = self.length_error.lengths_m(meas)
        if self._previous_lengths_m is not None:
            rate = -(lengths - self._previous_lengths_m) / dt
            alpha = dt / (cfg.derivative_filter_s + dt)
            self._derivative_bar += alpha * (cfg.kd_bar_s_per_m * rate - self._derivative_bar)
        self._previous_lengths_m = lengths
        proportional = cfg.kp_bar_per_m * e_l
        p_max = self.pressure_max_bar

        previous = bias + proportional + self._integral_bar + self._derivative_bar
        push_up = (previous >= p_max) & (e_l > 0)
        push_down = (previous <= 0.0) & (e_l < 0)
        step = np.where(push_up | push_down, 0.0, e_l * dt)
        self._integral_m_s += step
        self._integral_bar += cfg.ki_bar_per_m_s * step
        raw = bias + proportional + self._integral_bar + self._derivative_bar
        pressures = np.clip(raw, 0.0, p_max)
        saturated = raw != pressures
        if np.any(saturated):
            self._integral_bar = pressures - bias - proportional - self._derivative_bar
        e_tilt = ref - meas
        return ControllerOutput(
            pressures_bar=pressures,
            feedforward_bar=np.zeros(3),
            correction_bar=pressures.copy(),
            integral_m_s=self._integral_m_s.copy(),
            gain=cfg.ki_bar_per_m_s,
            length_error_m=e_l,
            tilt_error_deg=e_tilt,
            total_error_deg=math.hypot(e_tilt[0], e_tilt[1]),
            stiffness_bar=stiffness,
            saturated=saturated,
        )
