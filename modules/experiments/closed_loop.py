"""Closed-loop harness: one controller at its own rate driving the module twin at 1 kHz.

Rate. The controller runs at 100 Hz (10 ms) by default: the fastest standard cyclic task
class of a B&R PLC that the lab's controller would be placed in (task class #1, 10 ms by
default). It is also what the plant needs: the regulators' fill time constant is 60 ms
and the fastest tilt rise about 0.4 s, so a 10 ms period is more than 6 samples per
regulator time constant; the hold and the I/O delay (15 ms together) cost about 3 deg of
phase at the integral loop's crossover (about 4 rad/s with ``K_i = 350``). Measured on the step
experiment (FFvI defaults, sum of IAE over the four transitions): 20.0 / 16.3 / 15.5 /
15.4 deg s at 20 / 50 / 100 / 200 Hz, so 100 Hz is within 1 % of twice the rate and 20 Hz
is not.

I/O timing: the one model of every run loop (:mod:`~pneutrunk.modules.hardware.output_latch`,
shared with the chain's ``sim`` adapter): a command written in control cycle ``k`` reaches the
regulators at the start of cycle ``k + 1`` and is held there (zero-order hold), as the PLC's
10 ms task writes its outputs at the end of the cycle in which it read the inputs.

Each control period: read the potentiometers (noise, ADC steps), call
``controller.update``, write the command to the output latch, hand the twin the command that
is due (the previous cycle's), and advance the twin ``rate`` physics steps. An optional
disturbance (e.g. the load rig) is evaluated from the true state and applied as external
wrenches, held for ``LoopConfig.disturbance_hold_steps`` physics steps.
"""

from __future__ import annotations

from collections.abc import Callable, Sequence
from dataclasses import dataclass

import numpy as np

from pneutrunk.modules.control.base import TiltController
from pneutrunk.modules.errors import InvalidInputError
from pneutrunk.modules.hardware.output_latch import OutputLatch
from pneutrunk.modules.physics.dynamics import ExternalWrench
from pneutrunk.modules.twin.module_twin import ModuleTwin

#: ``reference(t_s) -> (alpha_x, alpha_y)`` [deg].
Reference = Callable[[float], Sequence[float]]
#: ``disturbance(t_s, tilts_rad) -> wrenches`` evaluated every ``disturbance_hold_steps``.
Disturbance = Callable[[float, np.ndarray], Sequence[ExternalWrench]]
#: ``event(t_s, controller)`` called once at its time (e.g. a stiffness change).
Event = tuple[float, Callable[[float, TiltController], None]]


@dataclass(frozen=True)
class LoopConfig:
    """Timing of the closed loop (the I/O delay is the shared one-cycle model).

    Attributes:
        control_rate_hz: Controller rate [Hz]; must divide the physics rate.
        disturbance_hold_steps: Physics steps one evaluation of a disturbance is held for
            (1: every step; never beyond the control period). Evaluating the load rig and
            its wrench costs about 20 physics steps; held over 10 steps (one control period
            at the default rates, the rig's masses move at most 0.7 mm in it) the load
            experiment runs 2-5x faster and its worst errors changed by at most 0.002 deg
            (0.4-1.3 %; plant seed 5: 70 mm/s at 6 bar FFvI, 70 mm/s at 12 bar FF alone,
            30 mm/s at 9 bar FFvI; session 4).
    """

    control_rate_hz: float = 100.0
    disturbance_hold_steps: int = 10

    def __post_init__(self) -> None:
        if not (np.isfinite(self.control_rate_hz) and self.control_rate_hz > 0):
            raise InvalidInputError("control_rate_hz", "must be finite and > 0")
        if int(self.disturbance_hold_steps) != self.disturbance_hold_steps \
                or self.disturbance_hold_steps < 1:
            raise InvalidInputError("disturbance_hold_steps", "must be an integer >= 1")


@dataclass(frozen=True)
class LoopRecord:
    """Time series of a closed-loop run, one row per control period.

    Attributes:
        time_s: Time of the sensor read [s], ``(K,)``.
        reference_deg: Tilt reference ``(K, 2)`` [deg].
        measured_deg: Potentiometer tilts ``(K, 2)`` [deg].
        tilt_deg: True tilts ``(K, 2)`` [deg].
        command_bar: Controller output ``(K, 3)`` [bar].
        feedforward_bar: Feed-forward part ``(K, 3)`` [bar].
        pressure_bar: True bellows pressures ``(K, 3)`` [bar].
        gain: Integral gain used ``(K,)`` [bar/(m s)].
        stiffness_bar: Aggregate-pressure reference ``(K,)`` [bar].
        saturated: Saturation flags ``(K, 3)``.
        disturbance_torque_nm: Torque of the disturbance about the world x and y axes at
            the top-plate origin ``(K, 2)`` [N m] (zeros without a disturbance).
    """

    time_s: np.ndarray
    reference_deg: np.ndarray
    measured_deg: np.ndarray
    tilt_deg: np.ndarray
    command_bar: np.ndarray
    feedforward_bar: np.ndarray
    pressure_bar: np.ndarray
    gain: np.ndarray
    stiffness_bar: np.ndarray
    saturated: np.ndarray
    disturbance_torque_nm: np.ndarray

    @property
    def error_deg(self) -> np.ndarray:
        """True tilt error ``reference - tilt``, ``(K, 2)`` [deg]."""
        return self.reference_deg - self.tilt_deg

    @property
    def total_error_deg(self) -> np.ndarray:
        """True total tilt error ``e_t`` ``(K,)`` [deg]."""
        return np.hypot(self.error_deg[:, 0], self.error_deg[:, 1])

    def window(self, start_s: float, end_s: float) -> LoopRecord:
        """The rows with ``start_s <= time_s < end_s``."""
        keep = (self.time_s >= start_s - 1e-9) & (self.time_s < end_s - 1e-9)
        return LoopRecord(**{name: getattr(self, name)[keep]
                             for name in self.__dataclass_fields__})


class ClosedLoop:
    """Runs a controller against a twin.

    Args:
        twin: The module twin (its physics step sets the fine time base).
        controller: Any :class:`~pneutrunk.modules.control.base.TiltController`.
        config: Timing.
    """

    def __init__(self, twin: ModuleTwin, controller: TiltController,
                 config: LoopConfig | None = None) -> None:
        self.twin = twin
        self.controller = controller
        self.config = config if config is not None else LoopConfig()
        ratio = 1.0 / (self.config.control_rate_hz * twin.dt_s)
        if abs(ratio - round(ratio)) > 1e-9 or round(ratio) < 1:
            raise InvalidInputError(
                "control_rate_hz", f"{self.config.control_rate_hz} Hz does not divide the "
                f"physics rate {1.0 / twin.dt_s:g} Hz")
        self.substeps = int(round(ratio))
        self.period_s = self.substeps * twin.dt_s
        self.time_s = 0.0
        #: The twin's regulator commands; made at the first run from what they hold then.
        self.outputs: OutputLatch | None = None

    def run(self, duration_s: float, reference: Reference,
            events: Sequence[Event] = (), disturbance: Disturbance | None = None,
            progress: Callable[[float], None] | None = None) -> LoopRecord:
        """Run for ``duration_s`` [s] and record every control period.

        Args:
            duration_s: Length of the run [s].
            reference: Tilt reference as a function of the run's time [deg].
            events: ``(time_s, action)`` pairs, each called once at the first control
                period at or after ``time_s`` (run time).
            disturbance: External wrenches from the true state, evaluated every
                ``disturbance_hold_steps`` physics steps.
            progress: Called with the fraction done, about every simulated second.

        Returns:
            The recorded time series (time from 0 at the start of this run).
        """
        periods = int(round(duration_s / self.period_s))
        rows = _Rows(periods)
        pending_events = sorted(events, key=lambda e: e[0])
        twin, ctrl, sub, dt = self.twin, self.controller, self.substeps, self.twin.dt_s
        # Before the first command arrives, the regulators hold what they have.
        if self.outputs is None:
            self.outputs = OutputLatch(twin.dynamics.setpoint_bar[0], self.period_s)
        outputs = self.outputs
        torque = np.zeros(2)
        report_every = max(1, int(round(1.0 / self.period_s)))
        for k in range(periods):
            t = k * self.period_s
            while pending_events and pending_events[0][0] <= t + 1e-9:
                pending_events.pop(0)[1](t, ctrl)
            ref = np.asarray(reference(t), dtype=float)
            measured = twin.measure_tilts_deg()
            out = ctrl.update(ref, measured, self.period_s)
            now_s = twin.time_s
            outputs.write(now_s, out.pressures_bar)
            twin.set_pressures(outputs.update(now_s))   # the previous cycle's command
            rows.put(k, t, ref, measured, twin.tilts_deg, out, twin.pressures_bar, torque)
            if disturbance is None:
                twin.step(sub)
            else:
                hold = self.config.disturbance_hold_steps
                for j in range(0, sub, hold):
                    wrenches = disturbance(t + j * dt, twin.dynamics.tilts_rad[0])
                    twin.set_external_wrenches(wrenches)
                    twin.step(min(hold, sub - j))
                torque = np.array([sum(w.torque_nm[0] for w in wrenches),
                                   sum(w.torque_nm[1] for w in wrenches)])
            if progress is not None and k % report_every == 0:
                progress(k / max(periods, 1))
        self.time_s += periods * self.period_s
        if progress is not None:
            progress(1.0)
        return rows.record()


class _Rows:
    """Preallocated buffers of a :class:`LoopRecord`."""

    def __init__(self, n: int) -> None:
        self.time_s = np.zeros(n)
        self.reference_deg = np.zeros((n, 2))
        self.measured_deg = np.zeros((n, 2))
        self.tilt_deg = np.zeros((n, 2))
        self.command_bar = np.zeros((n, 3))
        self.feedforward_bar = np.zeros((n, 3))
        self.pressure_bar = np.zeros((n, 3))
        self.gain = np.zeros(n)
        self.stiffness_bar = np.zeros(n)
        self.saturated = np.zeros((n, 3), dtype=bool)
        self.disturbance_torque_nm = np.zeros((n, 2))

    def put(self, k: int, t: float, ref: np.ndarray, measured: np.ndarray, tilt: np.ndarray,
            out: object, pressure: np.ndarray, torque: np.ndarray) -> None:
        self.time_s[k] = t
        self.reference_deg[k] = ref
        self.measured_deg[k] = measured
        self.tilt_deg[k] = tilt
        self.command_bar[k] = out.pressures_bar  # type: ignore[attr-defined]
        self.feedforward_bar[k] = out.feedforward_bar  # type: ignore[attr-defined]
        self.pressure_bar[k] = pressure
        self.gain[k] = out.gain  # type: ignore[attr-defined]
        self.stiffness_bar[k] = out.stiffness_bar  # type: ignore[attr-defined]
        self.saturated[k] = out.saturated  # type: ignore[attr-defined]
        self.disturbance_torque_nm[k] = torque

    def record(self) -> LoopRecord:
        return LoopRecord(**{name: getattr(self, name)
                             for name in LoopRecord.__dataclass_fields__})
