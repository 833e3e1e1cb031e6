"""FFvI: feed-forward plus variable-gain integral control of one module (paper eq. 11-14).

``P = sat( FF(alpha_ref, P_agr) + K_i(e_t) * I )`` per bellows, with

- ``FF`` the calibrated feed-forward model (eq. 10), evaluated at the tilt reference and the
  current aggregate-pressure (stiffness) reference;
- ``e_l = l(alpha_ref) - l(alpha_measured)`` [m] the bellows-length error from the inverse
  kinematics (DESIGN 3.5), one integral per bellows;
- ``K_i(e_t)`` a pluggable schedule of the total tilt error ``e_t`` [deg] (eq. 13; linear
  eq. 14 by default, see :mod:`pneutrunk.modules.control.gain_schedule`);
- ``sat`` the regulator range ``[0, p_max]`` per bellows.

Units of the gain. The paper applies ``K_i`` to the integral of a length error in metres
and gets bar, so ``K_i`` is in bar/(m s): the integral ``int e_l dt`` is in m s. On the
PneuTrunk geometry 1 deg of tilt about x is 1.86 mm of bellows-1 length, and the shipped
model asks 0.16 bar/deg of that bellows at zero tilt (about 6 deg per bar), so
``K_i = 350`` corrects 1 deg of residual at 0.65 bar/s, a loop time constant near 0.25 s,
and ``K_i = 75`` near 1.2 s: the paper's "350 is fast, 75 is slow but does not overshoot".

Design choices beyond the paper (each a :class:`FFvIConfig` field, measured on the twin
with ``cascade experiment``):

- ``response_time_s``: the integrator works on the length error against the response the
  feed-forward is expected to give on its own (the reference through a first-order lag),
  not against the raw reference: integrating the plant's travel after each step is what
  makes a feed-forward plus integral overshoot. The time constant is identified from
  open-loop data on scenarios the experiments never evaluate
  (:mod:`pneutrunk.modules.experiments.tuning`, ``cascade experiment tune``): the median of
  first-order fits of the feed-forward-only step responses of three tuning plants (seeds
  1000-1002) at 5 and 11 bar, random steps; session 4: 0.192 s, fits 0.07-0.28 s, shipped
  as 0.19 s. The session before had 0.18 s, picked between two acceptance thresholds of
  the evaluated experiments; that is no longer how it is set. The trade-off remains: the
  integrator leaves the lag of the expected response uncorrected when tracking (sine
  lag about tau) and integrates the plant's travel where the expected response runs ahead
  of it (overshoot after large steps).
- ``gain_error``: the ``e_t`` of the schedule is the error the integrator sees
  (``"integrated"``, default: eq. 11 has one ``e`` in the gain and the integral), or the
  raw reference error (``"reference"``, the default before). With the raw error the gain
  is low during every transient and for a large residual, so it can never correct a
  residual faster than a constant 350; with the integrated error the gain is 350 whenever
  the module follows the expected response and falls only when it does not.
- ``integral_form``: eq. 11 read literally as ``"product"`` (default), ``u_I = K_i(e_t)
  int e_l dt``: while a large residual is being corrected the gain rises as the error
  falls and scales up what was integrated, which is what makes the variable gain faster
  than a constant 350 on a large residual (``cascade experiment gain``, case c); or
  ``"incremental"``, ``u_I = int K_i(e_t) e_l dt``, where a gain change never rescales what
  was already integrated (bumpless), and the variable gain lies between its two
  constants. Both coincide for a constant gain.
- ``zero_sum``: the common mode of the three increments is removed, so the integrators
  correct the tilt and leave the aggregate pressure at the stiffness request; a common
  mode made by saturation is kept (tilt first) until the next stiffness request, which
  removes it along its transition.
- ``limit_stiffness``: a request the model cannot hold at the tilt reference is replaced
  by the nearest level it can (:class:`~pneutrunk.modules.control.base.StiffnessGovernor`).

Anti-windup: an increment that would push a saturated bellows further out of range is not
integrated (conditional integration), and the state is then set back so that the
unsaturated command equals the saturated one (back-calculation with unlimited tracking
gain): every command stays in ``[0, p_max]`` and nothing is stored beyond it.

Example (one controller per module, called at the control rate)::

    from pneutrunk.modules.control import FFvIController
    from pneutrunk.modules.calibration.feedforward import load_default_model
    from pneutrunk.modules.profile.parameters import PNEUTRUNK

    ctrl = FFvIController(load_default_model("pneutrunk"), PNEUTRUNK, stiffness_bar=9.0)
    out = ctrl.update(reference_deg=(8.0, -10.0), measured_deg=(7.6, -9.1), dt_s=0.01)
    regulators.write(out.pressures_bar)        # three setpoints [bar]
    ctrl.set_stiffness(12.0, ramp_s=2.0)       # stiffer, tilt reference kept
"""

from __future__ import annotations

import math
from dataclasses import dataclass, field

import numpy as np

from pneutrunk.modules.calibration.feedforward import FeedForwardModel
from pneutrunk.modules.control.base import (
    ControllerOutput,
    FeedForward,
    LengthError,
    StiffnessGovernor,
    check_period,
    check_tilt,
)
from pneutrunk.modules.control.ffvi_step import (
    CONFIG_DTYPE,
    INFEASIBLE,
    STATE_DTYPE,
    ffvi_step,
    output_arrays,
)
from pneutrunk.modules.control.gain_schedule import ConstantGain, GainSchedule, LinearGain
from pneutrunk.modules.control.stiffness import RAMP_SHAPES, StiffnessSetpoint
from pneutrunk.modules.errors import InvalidInputError
from pneutrunk.modules.kinematics import ModuleGeometry
from pneutrunk.modules.profile.parameters import ModuleProfile

INTEGRAL_FORMS: tuple[str, ...] = ("incremental", "product")
GAIN_ERRORS: tuple[str, ...] = ("integrated", "reference")


@dataclass(frozen=True)
class FFvIConfig:
    """Tuning of an FFvI controller.

    Attributes:
        gain_schedule: ``K_i(e_t)`` [bar/(m s)] of the total tilt error [deg].
        integral_enabled: ``False`` gives the feed-forward alone (the paper's "I off").
        integral_form: ``"product"`` (eq. 11 literally) or ``"incremental"`` (see the
            module docstring).
        ramp_shape: Shape of smooth stiffness transitions (see
            :mod:`pneutrunk.modules.control.stiffness`).
        zero_sum: Remove the common mode of every integral increment, and drop the common
            mode of the correction along each stiffness transition. The three length
            errors of a 2-DOF module sum to almost zero, so the common mode of the
            per-bellows integrals is not observable in the tilt; what common mode the
            correction has comes from saturation (the back-calculation raises the
            aggregate pressure when a bellows sits at a limit, which is how the tilt keeps
            priority over a stiffness the module cannot carry). A new stiffness request
            replaces that raised level, so it is removed over the transition.
        limit_stiffness: Use the nearest aggregate pressure the feed-forward model can
            hold at the tilt reference when the request cannot be held there (see
            :class:`~pneutrunk.modules.control.base.StiffnessGovernor`); the output's
            ``stiffness_bar`` is the level used.
        response_time_s: Time constant of the response the feed-forward is expected to
            produce on its own [s]; the integrator works on the error against this
            expected response (a first-order filter of the reference), so it corrects the
            feed-forward's residual and not the plant's travel time (``None``: the raw
            reference, which winds the integrator up during every step).
        gain_error: Which total tilt error [deg] the schedule sees: ``"integrated"`` (the
            error against the expected response, the one integrated) or ``"reference"``
            (the raw ``alpha_ref - alpha_measured``; also what ``"integrated"`` means
            when ``response_time_s`` is ``None``).
    """

    gain_schedule: GainSchedule = field(default_factory=LinearGain)
    integral_enabled: bool = True
    integral_form: str = "product"
    ramp_shape: str = "minimum_jerk"
    zero_sum: bool = True
    limit_stiffness: bool = True
    response_time_s: float | None = 0.19
    gain_error: str = "integrated"

    def __post_init__(self) -> None:
        if self.integral_form not in INTEGRAL_FORMS:
            raise InvalidInputError("integral_form", f"'{self.integral_form}' is not one of "
                                    f"{', '.join(INTEGRAL_FORMS)}")
        if self.gain_error not in GAIN_ERRORS:
            raise InvalidInputError("gain_error", f"'{self.gain_error}' is not one of "
                                    f"{', '.join(GAIN_ERRORS)}")
        if self.ramp_shape not in RAMP_SHAPES:
            raise InvalidInputError("ramp_shape", f"'{self.ramp_shape}' is not one of "
                                    f"{', '.join(RAMP_SHAPES)}")
        if self.response_time_s is not None and not (
                math.isfinite(self.response_time_s) and self.response_time_s > 0):
            raise InvalidInputError("response_time_s", "must be finite and > 0, or None")
        if not isinstance(self.gain_schedule, GainSchedule):
            raise InvalidInputError("gain_schedule", "must be callable with a 'bounds' property")


class FFvIController:
    """Feed-forward plus variable-gain integral controller of one module.

    Args:
        ff_model: Calibrated feed-forward model of the module.
        profile: Module profile (geometry for the inverse kinematics, pressure range).
        stiffness_bar: Initial aggregate-pressure reference ``P_agr`` [bar].
        config: Tuning (default: the paper's linear schedule, incremental form).
    """

    def __init__(self, ff_model: FeedForwardModel, profile: ModuleProfile,
                 stiffness_bar: float = 9.0, config: FFvIConfig | None = None) -> None:
        self.profile = profile
        self.config = config if config is not None else FFvIConfig()
        self.pressure_max_bar = float(profile.pressure_max_bar)
        #: Feed-forward evaluator; a runtime may replace it with a subclass (e.g. one that
        #: adds a load offset), the controller calls whatever is here.
        self.feedforward = FeedForward(ff_model)
        self.governor = StiffnessGovernor(self.pressure_max_bar)
        self.length_error = LengthError(ModuleGeometry(profile))
        self._stiffness = StiffnessSetpoint(stiffness_bar, 3.0 * self.pressure_max_bar)
        # All dynamic state in one record the compiled step updates in place
        # (pneutrunk.modules.control.ffvi_step.STATE_DTYPE); the views below are what Python
        # reads and writes.
        self._state = np.zeros(1, dtype=STATE_DTYPE)
        self._integral_m_s = self._state["integral_m_s"][0]
        self._correction_bar = self._state["correction_bar"][0]
        self._expected_tilt_deg = self._state["expected_tilt_deg"][0]
        self._common_to_drop_bar = 0.0
        self._dropped_fraction = 1.0
        self._geometry = self.length_error.geometry.records
        cfg = self.config
        flags = np.zeros(1, dtype=CONFIG_DTYPE)
        flags["pressure_max_bar"] = self.pressure_max_bar
        flags["margin_lower_bar"] = self.governor.margin_bar
        flags["margin_upper_bar"] = self.pressure_max_bar - self.governor.margin_bar
        flags["integral_enabled"] = cfg.integral_enabled
        flags["zero_sum"] = cfg.zero_sum
        flags["product_form"] = cfg.integral_form == "product"
        flags["filtered"] = cfg.response_time_s is not None
        # Three configurations of the step: the plain model with the governor's feasibility
        # test, without it (after the governor moved the level), and a replaced evaluator.
        self._flags = flags
        self._flags_checked = flags.copy()
        self._flags_checked["check_feasible"] = cfg.limit_stiffness
        self._flags_given = flags.copy()
        self._flags_given["feedforward_given"] = True
        self._blend_dt = math.nan
        self._blend = 0.0
        self._expected: tuple[float, float] | None = None  # the expected response [deg]

    # -- construction of the paper's configurations -------------------------------------------
    @classmethod
    def constant_gain(cls, ff_model: FeedForwardModel, profile: ModuleProfile, gain: float,
                      stiffness_bar: float = 9.0, **config: object) -> FFvIController:
        """FF plus a constant-gain integral (the paper's 350 and 75) [bar/(m s)]."""
        return cls(ff_model, profile, stiffness_bar,
                   FFvIConfig(gain_schedule=ConstantGain(gain), **config))  # type: ignore[arg-type]

    @classmethod
    def feedforward_only(cls, ff_model: FeedForwardModel, profile: ModuleProfile,
                         stiffness_bar: float = 9.0) -> FFvIController:
        """The feed-forward alone (I part off)."""
        return cls(ff_model, profile, stiffness_bar, FFvIConfig(integral_enabled=False))

    # -- state -----------------------------------------------------------------------------
    @property
    def stiffness_bar(self) -> float:
        """Current aggregate-pressure reference (mid-ramp value during a ramp) [bar]."""
        return self._stiffness.value_bar

    @property
    def stiffness_target_bar(self) -> float:
        """Aggregate pressure the current transition ends at [bar]."""
        return self._stiffness.target_bar

    @property
    def integral_m_s(self) -> np.ndarray:
        """Integral of the bellows-length errors [m s] (a copy)."""
        return self._integral_m_s.copy()

    def reset(self) -> None:
        """Clear the integrators and finish any stiffness ramp at its target."""
        self._state[:] = np.zeros(1, dtype=STATE_DTYPE)  # integrals, corrections, expected
        self._expected = None
        self._common_to_drop_bar = 0.0
        self._dropped_fraction = 1.0
        self._stiffness.reset()

    def set_stiffness(self, stiffness_bar: float, ramp_s: float = 0.0) -> None:
        """Request a new aggregate pressure online; the tilt reference is untouched.

        Args:
            stiffness_bar: Target ``P_agr`` in ``[0, 3 p_max]`` [bar].
            ramp_s: Transition time (0: sharp step) [s]; shape from the config.

        Raises:
            InvalidInputError: If the target or the duration is out of range.
        """
        self._stiffness.request(stiffness_bar, ramp_s, self.config.ramp_shape)
        if self.config.zero_sum:
            self._common_to_drop_bar = float(self._correction_bar.mean())
            self._dropped_fraction = 0.0

    # -- control step ----------------------------------------------------------------------
    def update(self, reference_deg: np.ndarray | tuple[float, float],
               measured_deg: np.ndarray | tuple[float, float], dt_s: float) -> ControllerOutput:
        """One control step.

        Args:
            reference_deg: Tilt reference ``(alpha_x, alpha_y)`` [deg].
            measured_deg: Measured tilt ``(alpha_x, alpha_y)`` [deg].
            dt_s: Time since the previous step (the control period) [s].

        Returns:
            The commanded pressures and the controller's internals.

        Raises:
            InvalidInputError: On a non-finite or misshaped input, or ``dt_s <= 0``.
        """
        ref, rx, ry = _tilt("reference_deg", reference_deg)
        meas, mx, my = _tilt("measured_deg", measured_deg)
        dt = dt_s if type(dt_s) is float and 0.0 < dt_s < math.inf else check_period(dt_s)
        cfg = self.config
        stiffness = self._stiffness.advance(dt)
        drop_bar = 0.0
        if self._dropped_fraction < 1.0:
            # Follow the transition: remove the old level's saturation-made common mode.
            progress = self._stiffness.progress
            drop_bar = (progress - self._dropped_fraction) * self._common_to_drop_bar
            self._dropped_fraction = progress
        e_t = math.hypot(rx - mx, ry - my)
        e_gain = e_t
        if cfg.response_time_s is not None:
            if dt != self._blend_dt:
                self._blend_dt, self._blend = dt, 1.0 - math.exp(-dt / cfg.response_time_s)
            # The expected response starts where the module is.
            ex, ey = (mx, my) if self._expected is None else self._expected
            ex += self._blend * (rx - ex)
            ey += self._blend * (ry - ey)
            self._expected = (ex, ey)
            expected = self._expected_tilt_deg
            expected[0] = ex
            expected[1] = ey
            if cfg.gain_error == "integrated":
                e_gain = math.hypot(ex - mx, ey - my)
        gain = float(cfg.gain_schedule(e_gain)) if cfg.integral_enabled else 0.0
        # One fresh block per step: callers keep outputs (e.g. a command queued for the
        # next cycle), so they must not be overwritten by the next step.
        arrays = output_arrays()
        pressures, ff_bar, correction, integral, length_error, tilt_error, saturated = arrays
        reference, measured, step = (rx, ry), (mx, my), (dt, gain, drop_bar)
        feedforward = self.feedforward
        if type(feedforward) is FeedForward:
            # The plain model: evaluated inside the compiled step, with the governor's
            # feasibility test there too; the governor's search only when it fails.
            code = ffvi_step(reference, measured, step, feedforward.surface_for(stiffness),
                             self._geometry, self._flags_checked, self._state, arrays)
            if code == INFEASIBLE:
                stiffness = self.governor(feedforward, ref, stiffness)
                ffvi_step(reference, measured, step, feedforward.surface_for(stiffness),
                          self._geometry, self._flags, self._state, arrays)
        else:
            # A replaced evaluator (e.g. a runtime's load-compensated one): call it, once
            # more only if the governor moves the level.
            ff = feedforward(ref, stiffness)
            if cfg.limit_stiffness and not self.governor.feasible(ff):
                stiffness = self.governor(feedforward, ref, stiffness)
                ff = feedforward(ref, stiffness)
            ff_bar[:] = ff
            ffvi_step(reference, measured, step, _NO_SURFACE, self._geometry,
                      self._flags_given, self._state, arrays)
        return ControllerOutput(
            pressures_bar=pressures,
            feedforward_bar=ff_bar,
            correction_bar=correction,
            integral_m_s=integral,
            gain=gain,
            length_error_m=length_error,
            tilt_error_deg=tilt_error,
            total_error_deg=e_t,
            stiffness_bar=stiffness,
            saturated=saturated,
        )


_NO_SURFACE = np.zeros((3, 6))
_FLOAT = np.dtype(float)


def _tilt(name: str, value: np.ndarray | tuple[float, float]) -> tuple[np.ndarray, float, float]:
    """A validated tilt [deg] as an array and two floats (fast for a finite float ``(2,)``)."""
    if type(value) is not np.ndarray or value.shape != (2,) or value.dtype != _FLOAT:
        value = check_tilt(name, value)
    x, y = value.tolist()
    if not (math.isfinite(x) and math.isfinite(y)):
        check_tilt(name, value)  # raises, with the message every tilt check gives
    return value, x, y
