"""The safety layer between a module's controller and its adapter (DESIGN 3.8).

What trusted robot stacks (ros2_control, libfranka, UR RTDE) do, for one module:

- a defined safe command (vent to 0 bar, or hold the measured pressures) is applied on
  activation, before the first valid command arrives;
- non-finite commands are rejected (the previous command stays in force) and counted;
- every command is clamped to ``0..pressure_limit_bar`` and slew-limited, each clamp counted;
- a communication watchdog: no valid command, or no answer from the hardware, for longer
  than ``watchdog_timeout_s`` puts the module into the configured safe state (hold or vent);
- a non-finite reading (NaN or infinity in a tilt or a pressure readback) is a fault of its
  own at once; the layer then returns the last finite reading, marked stale;
- sensor plausibility: a tilt outside its band, a reading stuck while the differential
  pressure changed, or a jump faster than the module can move;
- pressure tracking: a readback away from the command for longer than ``tracking_time_s``;
- a fault latches: the safe state stays applied and commands are ignored until
  :meth:`SafetyLayer.reset_fault` is called explicitly. HOLD holds the last *applied*
  command (never a readback); VENT sends 0 bar and then hands the module to the hardware's
  own safe state (:meth:`ModuleAdapter.error`), as does a safe command that cannot be sent;
- the slew step is computed over at most one control period, and the first command after
  activation or a reset starts from the measured pressures, so a reset ramps from the
  measured state without a jump (the jump after reactivation is a known failure of
  ros2_control-based drivers).

Faults the layer cannot see itself (another module's fault under the chain's fault policy, a
loop overrun) are latched from outside with :meth:`SafetyLayer.latch_fault`.

The software is not the emergency stop: a hardware exhaust valve is required.
"""

from __future__ import annotations

import enum
import math
from dataclasses import dataclass

import numpy as np

from pneutrunk.modules.errors import InvalidInputError
from pneutrunk.modules.hardware.adapter import (
    AdapterError,
    AdapterState,
    CommunicationError,
    ModuleAdapter,
    ModuleReading,
)
from pneutrunk.modules.profile.parameters import ModuleProfile

#: Rounding allowance of clock comparisons [s] (times are float sums of control periods).
_CLOCK_TOLERANCE_S = 1e-9


class SafeState(enum.Enum):
    """What a module does when it faults or has not been commanded yet."""

    # Keep the last applied command (before any command: the measured pressures), so the
    # tilt and stiffness stay.
    HOLD = "hold"
    VENT = "vent"  # exhaust every bellows to 0 bar (the module goes limp)


class FaultCode(enum.Enum):
    """Why the safety layer latched a fault."""

    WATCHDOG = "watchdog"
    NON_FINITE_READING = "non_finite_reading"
    SENSOR_OUT_OF_BAND = "sensor_out_of_band"
    SENSOR_STUCK = "sensor_stuck"
    SENSOR_JUMP = "sensor_jump"
    PRESSURE_TRACKING = "pressure_tracking"
    CHAIN_POLICY = "chain_policy"  # another module faulted; the chain's policy applies here
    OVERRUN = "overrun"            # the control loop overran its period too often in a row


class NonFiniteReadingError(AdapterError):
    """The hardware answered with NaN or infinity where no finite reading exists to fall back on.

    Attributes:
        reading: The offending reading.
    """

    def __init__(self, adapter: str, reading: ModuleReading, what: str) -> None:
        self.reading = reading
        self.detail = what
        super().__init__(adapter, what)


class FaultResetError(AdapterError):
    """A fault could not be reset (it stays latched).

    Attributes:
        fault: The fault that stays latched.
    """

    def __init__(self, adapter: str, fault: Fault, why: str) -> None:
        self.fault = fault
        super().__init__(adapter, f"fault '{fault.code.value}' stays latched: {why}")


@dataclass(frozen=True)
class Fault:
    """A latched fault.

    Attributes:
        code: The kind of fault.
        message: What was seen, with the numbers.
        time_s: When, on the adapter's clock [s].
    """

    code: FaultCode
    message: str
    time_s: float


@dataclass(frozen=True)
class SafetyConfig:
    """Limits and detection thresholds of one module's safety layer.

    Attributes:
        pressure_limit_bar: Commands are clamped to ``[0, pressure_limit_bar]`` [bar].
        slew_limit_bar_per_s: Largest command change rate [bar/s].
        control_period_s: Period of the loop that commands the module [s]: the slew step is
            computed over at most this long, however long ago the last command was applied.
        safe_state: Safe state before the first valid command and on an orderly
            deactivation; also on a fault unless ``fault_state`` says otherwise.
        fault_state: Safe state on this module's own fault (``None``: ``safe_state``).
        watchdog_timeout_s: Longest time without a valid command or a hardware answer [s].
        tilt_band_deg: Plausible readings ``((x_min, x_max), (y_min, y_max))`` [deg].
        jump_floor_deg: Per-sample change always accepted (noise, ADC steps) [deg].
        jump_rate_deg_per_s: Fastest plausible tilt rate [deg/s]; a per-sample change above
            ``jump_floor_deg + jump_rate_deg_per_s * dt`` is a jump.
        stuck_time_s: A reading unchanged this long is stuck if the differential pressure
            moved by ``stuck_pressure_change_bar`` meanwhile [s].
        stuck_pressure_change_bar: Differential pressure change that must move the tilt [bar].
        tracking_tolerance_bar: Allowed readback-to-command difference [bar].
        tracking_time_s: How long the difference may persist [s].
    """

    pressure_limit_bar: float = 5.0
    slew_limit_bar_per_s: float = 40.0
    control_period_s: float = 0.01
    safe_state: SafeState = SafeState.VENT
    fault_state: SafeState | None = None
    watchdog_timeout_s: float = 0.1
    tilt_band_deg: tuple[tuple[float, float], tuple[float, float]] = ((-35.0, 35.0),
                                                                      (-35.0, 35.0))
    jump_floor_deg: float = 1.0
    jump_rate_deg_per_s: float = 300.0
    stuck_time_s: float = 0.5
    stuck_pressure_change_bar: float = 0.8
    tracking_tolerance_bar: float = 0.5
    tracking_time_s: float = 1.0

    def __post_init__(self) -> None:
        positive = ("pressure_limit_bar", "slew_limit_bar_per_s", "control_period_s",
                    "watchdog_timeout_s",
                    "jump_rate_deg_per_s", "stuck_time_s", "stuck_pressure_change_bar",
                    "tracking_tolerance_bar", "tracking_time_s")
        for name in positive:
            value = getattr(self, name)
            if not (np.isfinite(value) and value > 0):
                raise InvalidInputError(name, f"must be a positive finite number, got {value}")
        if not (np.isfinite(self.jump_floor_deg) and self.jump_floor_deg >= 0):
            raise InvalidInputError("jump_floor_deg", "must be >= 0")
        band = np.asarray(self.tilt_band_deg, dtype=float)
        if band.shape != (2, 2) or not np.all(band[:, 0] < band[:, 1]):
            raise InvalidInputError("tilt_band_deg", "must be ((x_min, x_max), (y_min, y_max))")

    @classmethod
    def for_profile(cls, profile: ModuleProfile, margin_deg: float = 5.0,
                    **overrides: object) -> SafetyConfig:
        """Defaults from a module profile: its working pressure and its stops plus a margin.

        Args:
            profile: The module profile.
            margin_deg: Band beyond the mechanical stops still accepted [deg].
            **overrides: Any other field.
        """
        lx, ly = profile.tilt_limits_x_deg, profile.tilt_limits_y_deg
        band = ((lx[0] - margin_deg, lx[1] + margin_deg), (ly[0] - margin_deg, ly[1] + margin_deg))
        kwargs: dict[str, object] = {"pressure_limit_bar": profile.pressure_max_bar,
                                     "tilt_band_deg": band}
        kwargs.update(overrides)
        return cls(**kwargs)  # type: ignore[arg-type]

    @property
    def on_fault(self) -> SafeState:
        """The safe state this module takes on its own fault."""
        return self.safe_state if self.fault_state is None else self.fault_state


@dataclass
class SafetyCounters:
    """How often each protection acted (monotonic counters, cleared only on request).

    Attributes:
        commands: Commands received.
        rejected_nonfinite: Commands rejected for NaN or infinity.
        rejected_in_fault: Commands ignored because a fault was latched.
        clamped_low: Bellows setpoints raised to 0 bar.
        clamped_high: Bellows setpoints lowered to the pressure limit.
        slew_limited: Bellows setpoints slowed down by the slew limit.
        communication_errors: Reads or writes the hardware did not answer.
        non_finite_readings: Readings with NaN or infinity in a tilt or a pressure.
        faults: Faults latched.
    """

    commands: int = 0
    rejected_nonfinite: int = 0
    rejected_in_fault: int = 0
    clamped_low: int = 0
    clamped_high: int = 0
    slew_limited: int = 0
    communication_errors: int = 0
    non_finite_readings: int = 0
    faults: int = 0


@dataclass
class _Monitor:
    last_tilts_rad: tuple[float, float] | None = None
    last_time_s: float = 0.0
    unchanged_since_s: float = 0.0
    diff_anchor_bar: tuple[float, float, float] = (0.0, 0.0, 0.0)
    tracking_since_s: float | None = None


class SafetyLayer:
    """Wraps any :class:`ModuleAdapter` with command limits, watchdog and plausibility.

    It has the adapter's lifecycle (``configure``, ``activate``, ``read``, ``write``,
    ``deactivate``); :meth:`read` and :meth:`write` never raise on bad numbers: they
    latch a fault or reject, clamp and count. A fault latches its safe state until
    :meth:`reset_fault`.

    Args:
        adapter: The hardware or twin adapter.
        config: Limits and thresholds.
    """

    def __init__(self, adapter: ModuleAdapter, config: SafetyConfig) -> None:
        if config.pressure_limit_bar > adapter.pressure_limit_bar:
            raise InvalidInputError(
                "pressure_limit_bar",
                f"{config.pressure_limit_bar} bar exceeds the adapter's working range "
                f"{adapter.pressure_limit_bar} bar")
        self.adapter = adapter
        self.config = config
        self.counters = SafetyCounters()
        self.fault: Fault | None = None
        self.applied_bar = np.zeros(3)
        self._armed = False
        self._last_valid_command_s = 0.0
        self._last_applied_s: float | None = None
        self._last_good: ModuleReading | None = None
        self._last_good_read_s = 0.0
        self._mon = _Monitor()

    @property
    def name(self) -> str:
        """Name of the wrapped adapter."""
        return self.adapter.name

    @property
    def faulted(self) -> bool:
        """True while a fault is latched."""
        return self.fault is not None

    @property
    def commanding(self) -> bool:
        """True once a valid command has been applied and no fault is latched."""
        return self._armed and self.fault is None

    # -- lifecycle --------------------------------------------------------------------------
    def configure(self) -> None:
        """Configure the adapter."""
        self.adapter.configure()

    def activate(self) -> None:
        """Activate the adapter and apply the safe command before any valid one.

        Raises:
            NonFiniteReadingError: If the first reading is not finite (the adapter is put
                into FAULT: there is no measured state to start from).
        """
        self.adapter.activate()
        self.fault = None
        self._start_from_measured_state("activate", self.config.safe_state, None)

    def deactivate(self) -> None:
        """Deactivate the adapter; an orderly one (no fault latched) applies the safe state.

        A latched fault keeps the safe state it applied (a hold stays a hold).
        """
        if self.adapter.state is AdapterState.ACTIVE:
            if self.fault is None:
                self._apply(self.config.safe_state, self.applied_bar, hand_over=False)
            self.adapter.deactivate()

    def reset_fault(self) -> None:
        """Clear a latched fault; the safe command stays until the next valid command.

        An adapter the fault handed to the hardware (FAULT) is configured and activated
        again. The next command ramps from the measured pressures.

        Raises:
            CommunicationError: If the hardware does not answer (the fault stays latched).
            FaultResetError: If the reading is not finite (the fault stays latched).
        """
        fault = self.fault
        if fault is None:
            return
        handed_over = self.adapter.state is not AdapterState.ACTIVE
        if self.adapter.state is AdapterState.FAULT:
            self.adapter.configure()
        if self.adapter.state is AdapterState.INACTIVE:
            self.adapter.activate()
        # A module the fault handed to the hardware restarts vented; a held one keeps its hold.
        state = SafeState.VENT if handed_over else SafeState.HOLD
        try:
            self._start_from_measured_state("reset", state, self.applied_bar)
        except NonFiniteReadingError as exc:
            raise FaultResetError(self.name, fault, exc.detail) from None
        self.fault = None

    def latch_fault(self, code: FaultCode, message: str,
                    safe_state: SafeState | None = None) -> None:
        """Latch a fault found outside the layer (the chain's fault policy, a loop overrun).

        Args:
            code: The kind of fault.
            message: What happened, with the numbers.
            safe_state: The safe state to take (``None``: the layer's own fault state). A
                layer already faulted keeps its fault and takes this state.
        """
        state = self.config.on_fault if safe_state is None else safe_state
        if self.fault is None:
            self.fault = Fault(code, message, self.adapter.now_s())
            self.counters.faults += 1
        self._apply(state, self.applied_bar, reason=f"{code.value}: {message}")

    # -- cyclic -----------------------------------------------------------------------------
    def read(self) -> ModuleReading:
        """Read the module and check the watchdog and the readings' plausibility.

        Returns:
            The reading; when the hardware did not answer or answered with a non-finite
            value, or the module was handed to the hardware by a fault, the last finite
            one with ``fresh=False``.

        Raises:
            CommunicationError: If the hardware did not answer and no reading exists yet.
        """
        now = self.adapter.now_s()
        if self.adapter.state is AdapterState.FAULT:
            return self._stale()   # handed to the hardware: nothing to read until a reset
        try:
            reading = self.adapter.read()
        except CommunicationError as exc:
            self.counters.communication_errors += 1
            self._check_watchdog(now, f"no answer from the hardware ({exc})")
            if self._last_good is None:
                raise
            reading = self._stale()
        else:
            problem = _non_finite(reading)
            if problem is not None:
                self.counters.non_finite_readings += 1
                self._trip(FaultCode.NON_FINITE_READING, problem, now)
                reading = self._stale()
            else:
                self._accept_reading(reading, now)
                if self.fault is None:
                    self._check_watchdog(now, "no valid command")
                if self.fault is None:
                    self._check_plausibility(reading, now)
        if self.fault is not None and self.adapter.state is AdapterState.ACTIVE:
            self._send(self.applied_bar)  # HOLD: keep the hardware's own watchdog fed
        return reading

    def write(self, pressures_bar: np.ndarray) -> np.ndarray:
        """Apply a command through the limits.

        Args:
            pressures_bar: Three setpoints [bar] (geometric bellows order).

        Returns:
            The setpoints actually applied [bar] (the previous ones when rejected).
        """
        self.counters.commands += 1
        now = self.adapter.now_s()
        if self.fault is not None:
            self.counters.rejected_in_fault += 1
            return self.applied_bar.copy()
        p = np.asarray(pressures_bar, dtype=float).reshape(-1)
        if p.shape != (3,) or not np.isfinite(p).all():
            self.counters.rejected_nonfinite += 1
            self._check_watchdog(now, "no valid command (non-finite commands)")
            return self.applied_bar.copy()
        values = p.tolist()      # scalar arithmetic below: three values per cycle
        cfg = self.config
        limit = cfg.pressure_limit_bar
        # One control period at most: a command after a pause (lost writes, a reset) moves
        # one period's slew step, not the pause's.
        if self._last_applied_s is None:
            dt = cfg.control_period_s
        else:
            dt = min(max(now - self._last_applied_s, 0.0), cfg.control_period_s)
        step = cfg.slew_limit_bar_per_s * dt
        counters = self.counters
        # The first command after activation or a reset starts from the measured state.
        if self._armed or self._last_good is None:
            prev = self.applied_bar.tolist()
        else:
            prev = np.clip(self._last_good.pressures_bar, 0.0, limit).tolist()
        out = [0.0, 0.0, 0.0]
        for i in range(3):
            v = values[i]
            if v < 0.0:
                v = 0.0
                counters.clamped_low += 1
            elif v > limit:
                v = limit
                counters.clamped_high += 1
            lo, hi = prev[i] - step, prev[i] + step
            if v < lo - 1e-12 or v > hi + 1e-12:
                v = min(max(v, lo), hi)
                counters.slew_limited += 1
            out[i] = v
        p = np.array(out)
        self._armed = True
        self._last_valid_command_s = now
        if self._send(p):
            self.applied_bar = p
            self._last_applied_s = now
        return self.applied_bar.copy()

    # -- internals --------------------------------------------------------------------------
    def _start_from_measured_state(self, operation: str, state: SafeState,
                                   hold_bar: np.ndarray | None) -> None:
        """First reading after activation or a reset: check it, send ``state``, disarm.

        ``hold_bar`` is what HOLD sends (``None``: the measured pressures).
        """
        now = self.adapter.now_s()
        reading = self.adapter.read()
        problem = _non_finite(reading)
        if problem is not None:
            self.counters.non_finite_readings += 1
            if self.fault is None:   # at activation: nothing to hold, hand it over
                self.adapter.error(f"cannot {operation}: {problem}")
            raise NonFiniteReadingError(self.name, reading, f"cannot {operation}: {problem}")
        self._accept_reading(reading, now)
        self._reset_monitor(reading, now)
        self._armed = False
        self._apply(state, reading.pressures_bar if hold_bar is None else hold_bar,
                    hand_over=False)

    def _stale(self) -> ModuleReading:
        g = self._last_good
        if g is None:
            raise CommunicationError(self.name, "no finite reading yet")
        return ModuleReading(g.time_s, g.tilts_rad, g.pressures_bar, fresh=False)

    def _send(self, p: np.ndarray) -> bool:
        try:
            self.adapter.write(p)
        except CommunicationError:
            self.counters.communication_errors += 1
            return False
        return True

    def _apply(self, state: SafeState, hold_bar: np.ndarray, reason: str | None = None,
               hand_over: bool = True) -> None:
        """Send the safe command of ``state`` (HOLD: ``hold_bar``, clipped; VENT: 0 bar).

        On a fault (``hand_over``), a vent or a safe command that could not be sent hands
        the module to the hardware's own safe state (:meth:`ModuleAdapter.error`).
        """
        if self.adapter.state is not AdapterState.ACTIVE:
            return
        if state is SafeState.VENT:
            target = np.zeros(3)
        else:
            target = np.clip(np.asarray(hold_bar, dtype=float), 0.0,
                             self.config.pressure_limit_bar)
        sent = self._send(target)
        if sent:
            self.applied_bar = target
            self._last_applied_s = self.adapter.now_s()
        if hand_over and (state is SafeState.VENT or not sent):
            self.adapter.error(reason or "safety fault")

    def _trip(self, code: FaultCode, message: str, now: float) -> None:
        if self.fault is not None:
            return
        self.fault = Fault(code, message, now)
        self.counters.faults += 1
        self._apply(self.config.on_fault, self.applied_bar, reason=f"{code.value}: {message}")

    def _accept_reading(self, reading: ModuleReading, now: float) -> None:
        self._last_good = reading
        self._last_good_read_s = now

    def _check_watchdog(self, now: float, what: str) -> None:
        # Clock times are float sums of periods: a silence of exactly the timeout is not
        # more than it, whatever the rounding.
        timeout = self.config.watchdog_timeout_s + _CLOCK_TOLERANCE_S
        silent_s = now - self._last_good_read_s
        if silent_s > timeout:
            self._trip(FaultCode.WATCHDOG,
                       f"no answer from the hardware for {silent_s:.3f} s > "
                       f"{self.config.watchdog_timeout_s} s", now)
        elif self._armed and now - self._last_valid_command_s > timeout:
            self._trip(FaultCode.WATCHDOG,
                       f"{what} for {now - self._last_valid_command_s:.3f} s > "
                       f"{self.config.watchdog_timeout_s} s", now)

    def _reset_monitor(self, reading: ModuleReading, now: float) -> None:
        self._mon = _Monitor(last_tilts_rad=(float(reading.tilts_rad[0]),
                                             float(reading.tilts_rad[1])),
                             last_time_s=now, unchanged_since_s=now,
                             diff_anchor_bar=_differential(reading.pressures_bar))

    def _check_plausibility(self, reading: ModuleReading, now: float) -> None:
        # Scalar arithmetic on purpose: this runs every control cycle of every module.
        cfg, mon = self.config, self._mon
        tx, ty = math.degrees(reading.tilts_rad[0]), math.degrees(reading.tilts_rad[1])
        (xlo, xhi), (ylo, yhi) = cfg.tilt_band_deg
        for axis, value, lo, hi in (("x", tx, xlo, xhi), ("y", ty, ylo, yhi)):
            if not lo <= value <= hi:
                self._trip(FaultCode.SENSOR_OUT_OF_BAND,
                           f"tilt {axis} reads {value:.2f} deg, outside [{lo}, {hi}] deg", now)
                return
        p = reading.pressures_bar
        p1, p2, p3 = float(p[0]), float(p[1]), float(p[2])
        if mon.last_tilts_rad is not None:
            dt = max(now - mon.last_time_s, 0.0)
            dx = abs(tx - math.degrees(mon.last_tilts_rad[0]))
            dy = abs(ty - math.degrees(mon.last_tilts_rad[1]))
            limit = cfg.jump_floor_deg + cfg.jump_rate_deg_per_s * dt
            if dx > limit or dy > limit:
                self._trip(FaultCode.SENSOR_JUMP,
                           f"tilt jumped {max(dx, dy):.2f} deg in {dt * 1e3:.1f} ms "
                           f"(limit {limit:.2f} deg)", now)
                return
            mean = (p1 + p2 + p3) / 3.0
            diff = (p1 - mean, p2 - mean, p3 - mean)
            if dx > 0.0 or dy > 0.0:
                mon.unchanged_since_s = now
                mon.diff_anchor_bar = diff
            elif now - mon.unchanged_since_s >= cfg.stuck_time_s:
                a = mon.diff_anchor_bar
                moved = max(abs(diff[0] - a[0]), abs(diff[1] - a[1]), abs(diff[2] - a[2]))
                if moved >= cfg.stuck_pressure_change_bar:
                    self._trip(FaultCode.SENSOR_STUCK,
                               f"tilt reading unchanged for {now - mon.unchanged_since_s:.2f} s "
                               f"while the differential pressure moved {moved:.2f} bar", now)
                    return
        mon.last_tilts_rad = (float(reading.tilts_rad[0]), float(reading.tilts_rad[1]))
        mon.last_time_s = now
        if self._armed:
            c = self.applied_bar
            err = max(abs(p1 - c[0]), abs(p2 - c[1]), abs(p3 - c[2]))
            if err <= cfg.tracking_tolerance_bar:
                mon.tracking_since_s = None
            elif mon.tracking_since_s is None:
                mon.tracking_since_s = now
            elif now - mon.tracking_since_s > cfg.tracking_time_s:
                self._trip(FaultCode.PRESSURE_TRACKING,
                           f"pressure readback {err:.2f} bar away from the command for "
                           f"{now - mon.tracking_since_s:.2f} s", now)


def _non_finite(reading: ModuleReading) -> str | None:
    """What is not finite in ``reading`` (``None``: every value is finite)."""
    # Scalar checks: math.isfinite of six floats is cheaper than two numpy reductions.
    tilts = [float(v) for v in np.asarray(reading.tilts_rad).reshape(-1)]
    pressures = [float(v) for v in np.asarray(reading.pressures_bar).reshape(-1)]
    bad_tilt = len(tilts) != 2 or not all(math.isfinite(v) for v in tilts)
    bad_pressure = len(pressures) != 3 or not all(math.isfinite(v) for v in pressures)
    if not (bad_tilt or bad_pressure):
        return None
    parts = []
    if bad_tilt:
        parts.append(f"tilt reading {[round(math.degrees(v), 3) for v in tilts]} deg")
    if bad_pressure:
        parts.append(f"pressure readback {pressures} bar")
    return "non-finite " + " and ".join(parts)


def _differential(pressures_bar: np.ndarray) -> tuple[float, float, float]:
    p1, p2, p3 = (float(v) for v in pressures_bar)
    mean = (p1 + p2 + p3) / 3.0
    return (p1 - mean, p2 - mean, p3 - mean)
