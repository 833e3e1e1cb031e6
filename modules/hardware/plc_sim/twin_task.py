"""The simulated PLC's cyclic task: the chain twin behind a process image, with faults.

Every task cycle (10 ms, like the lab's B&R task class) the task takes the setpoints the
protocol last delivered, clamps them to the regulators' working range (as the PLC does),
hands them to the twin, runs the twin's physics for one cycle and publishes the new readings.
A written setpoint therefore reaches the regulators at the next cycle boundary, as on the PLC
(:mod:`~pneutrunk.modules.hardware.output_latch`).

Fault knobs (:class:`PlcFaults`) make the PLC misbehave on purpose, for the safety tests: lost
datagrams, a transport delay, tilt sensors that freeze, readings that become NaN, writes that
are refused, and a PLC that goes away.
"""

from __future__ import annotations

from collections import deque
from dataclasses import dataclass

import numpy as np

from pneutrunk.modules.hardware.sim import SimFaultInjection, SimulatedChain
from pneutrunk.modules.physics.multibody import ChainModel

TASK_PERIOD_S = 0.01


@dataclass(frozen=True)
class PlcFaults:
    """Faults the simulated PLC injects.

    Times count from the first setpoint the PLC receives, so a fault meets a running client
    however long it took to connect.

    Attributes:
        drop_rate: Fraction of datagrams lost in each direction (UDP); over OPC UA, the
            fraction of task cycles whose process image is not updated (TCP loses nothing).
        delay_ms: Transport delay of the readings [ms].
        freeze_after_s: From then on every tilt reading stays at its value (stuck sensors) [s].
        nan_after_s: From then on every tilt reading and pressure readback is NaN [s].
        reject_writes_after_s: From then on setpoint writes are refused (OPC UA:
            ``BadUserAccessDenied``; UDP: neither applied nor echoed) [s].
        exit_after_s: The PLC process stops serving and exits then [s].
        seed: Seed of the drops and of the twin's sensor noise.
    """

    drop_rate: float = 0.0
    delay_ms: float = 0.0
    freeze_after_s: float | None = None
    nan_after_s: float | None = None
    reject_writes_after_s: float | None = None
    exit_after_s: float | None = None
    seed: int = 0

    def __post_init__(self) -> None:
        if not 0.0 <= self.drop_rate < 1.0:
            raise ValueError(f"drop_rate must be in [0, 1), got {self.drop_rate}")
        if not self.delay_ms >= 0.0:
            raise ValueError(f"delay_ms must be >= 0, got {self.delay_ms}")
        for name in ("freeze_after_s", "nan_after_s", "reject_writes_after_s",
                     "exit_after_s"):
            value = getattr(self, name)
            if value is not None and not value >= 0.0:
                raise ValueError(f"{name} must be >= 0, got {value}")

    @staticmethod
    def active(after_s: float | None, elapsed_s: float | None) -> bool:
        """Whether a fault that starts at ``after_s`` is on at ``elapsed_s`` (``None``: before)."""
        return after_s is not None and elapsed_s is not None and elapsed_s >= after_s


@dataclass(frozen=True)
class ProcessImage:
    """What the PLC publishes after a task cycle (every slot; unused slots are zero).

    Attributes:
        tilts_deg: ``(slots, 2)`` tilt readings [deg].
        pressures_bar: ``(slots, 3)`` regulator readbacks [bar].
        contacts: ``(slots,)`` contact flags (the twin has no contact sensing: zero).
    """

    tilts_deg: np.ndarray
    pressures_bar: np.ndarray
    contacts: np.ndarray


class PlcTwin:
    """The PLC task on the chain twin.

    Args:
        chain: The chain model (its modules occupy the first slots).
        slot_count: Slots of the PLC's arrays (at least the module count).
        faults: Faults to inject.
        physics_dt_s: Physics step of the twin [s].
    """

    def __init__(self, chain: ChainModel, slot_count: int, faults: PlcFaults,
                 physics_dt_s: float = 1e-3) -> None:
        if slot_count < chain.module_count:
            raise ValueError(f"the PLC has {slot_count} slots for {chain.module_count} modules")
        self.chain = chain
        self.slot_count = slot_count
        self.faults = faults
        self.sim = SimulatedChain(chain, physics_dt_s=physics_dt_s, seed=faults.seed,
                                  control_period_s=TASK_PERIOD_S)
        self.rng = np.random.default_rng(faults.seed + 1)
        self.setpoints_bar = np.zeros((slot_count, 3))
        self.cycles = 0
        self._first_command_cycle: int | None = None
        self._limits_bar = np.array([p.regulator.working_max_bar for p in chain.profiles])
        self._frozen = False
        delay_cycles = int(round(faults.delay_ms / (TASK_PERIOD_S * 1e3)))
        self._delayed: deque[ProcessImage] = deque(maxlen=delay_cycles + 1)
        self.image = self._measure(None)

    def elapsed_s(self) -> float:
        """Task time since the start [s]."""
        return self.cycles * TASK_PERIOD_S

    def mark_commanded(self) -> None:
        """A setpoint arrived: the fault clock starts at the first one."""
        if self._first_command_cycle is None:
            self._first_command_cycle = self.cycles

    def fault_clock_s(self) -> float | None:
        """Task time since the first setpoint [s] (``None`` before it)."""
        if self._first_command_cycle is None:
            return None
        return (self.cycles - self._first_command_cycle) * TASK_PERIOD_S

    def writes_rejected(self) -> bool:
        """Whether setpoint writes are refused now."""
        return PlcFaults.active(self.faults.reject_writes_after_s, self.fault_clock_s())

    def drop(self) -> bool:
        """Draw whether one datagram (or one image update) is lost."""
        return self.faults.drop_rate > 0.0 and self.rng.random() < self.faults.drop_rate

    def should_exit(self) -> bool:
        """Whether the PLC goes away now."""
        return PlcFaults.active(self.faults.exit_after_s, self.fault_clock_s())

    def tick(self) -> ProcessImage:
        """One task cycle: apply the setpoints, run the physics, publish the readings."""
        n = self.chain.module_count
        for k in range(n):
            self.sim.write_module(k, np.clip(self.setpoints_bar[k], 0.0, self._limits_bar[k]))
        self.sim.advance(TASK_PERIOD_S)
        self.cycles += 1
        elapsed = self.fault_clock_s()
        if not self._frozen and PlcFaults.active(self.faults.freeze_after_s, elapsed):
            self._frozen = True
            for k in range(n):
                self.sim.inject(k, SimFaultInjection(freeze_tilts=True))
        self._delayed.append(self._measure(elapsed))
        self.image = self._delayed[0]   # the oldest kept: delay_ms behind
        return self.image

    def _measure(self, elapsed_s: float | None) -> ProcessImage:
        n, slots = self.chain.module_count, self.slot_count
        tilts = np.zeros((slots, 2))
        pressures = np.zeros((slots, 3))
        for k in range(n):
            reading = self.sim.read_module(k)
            tilts[k] = np.degrees(reading.tilts_rad)
            pressures[k] = reading.pressures_bar
        if PlcFaults.active(self.faults.nan_after_s, elapsed_s):
            tilts[:n] = np.nan
            pressures[:n] = np.nan
        return ProcessImage(tilts, pressures, np.zeros(slots))
