"""One PLC link shared by the modules it serves, exchanged in one batch per control cycle.

A PLC serves several modules (the lab's serves seven), and the cheapest exchange is one request
for all of them: one OPC UA Read and one Write, or one UDP datagram each way. The run loop,
though, talks to one :class:`~pneutrunk.modules.hardware.adapter.ModuleAdapter` per module:
every module reads, then every module writes. :class:`ChainLink` joins the two: module adapters
(:class:`LinkModuleAdapter`) are views onto one link, each on its *slot* of the PLC's arrays.

Batching rule (no call from the run loop is needed to mark a cycle):

- a read of a slot that has already been read since the last exchange starts a new cycle: the
  pending setpoints are sent, then every slot is read in one exchange;
- a write is kept until the slot with the highest index has written (the run loop writes base
  to tip), or until the next cycle's first read, then every pending setpoint goes in one
  exchange;
- a fault's safe state (:meth:`LinkModuleAdapter.on_error`) is sent at once, not batched;
- while the PLC refuses (or loses) the setpoints, every read is no answer too
  (:attr:`ChainLink.write_error`): a link that cannot command is not a working link, so the
  safety layer's watchdog trips instead of the run going on with commands nobody applies.

The protocol (OPC UA, UDP) implements :meth:`ChainLink.exchange_read`,
:meth:`ChainLink.exchange_write`, :meth:`ChainLink.open` and :meth:`ChainLink.close`.
"""

from __future__ import annotations

import threading
import time
from abc import ABC, abstractmethod
from dataclasses import dataclass

import numpy as np

from pneutrunk.modules.hardware.adapter import CommunicationError, ModuleAdapter, ModuleReading


@dataclass(frozen=True)
class LinkSnapshot:
    """One batched reading of every slot of a PLC.

    Attributes:
        time_s: When it was received, on the link's monotonic clock [s].
        tilts_rad: ``(slots, 2)`` tilts ``(alpha_x, alpha_y)`` [rad].
        pressures_bar: ``(slots, 3)`` pressure readbacks of bellows 1, 2, 3 [bar].
    """

    time_s: float
    tilts_rad: np.ndarray
    pressures_bar: np.ndarray


class ChainLink(ABC):
    """A connection to one PLC serving ``slot_count`` module slots, batched per cycle.

    Args:
        name: Name in messages (e.g. the endpoint).
        slot_count: Module slots the PLC serves.
        pressure_limit_bar: Upper end of the PLC's regulators' working range [bar].
        used_slots: The slots modules are attached to (``None``: all); a protocol that
            addresses slots one by one exchanges only these.
    """

    def __init__(self, name: str, slot_count: int, pressure_limit_bar: float,
                 used_slots: tuple[int, ...] | None = None) -> None:
        if slot_count < 1:
            raise ValueError(f"link '{name}': slot_count must be >= 1, got {slot_count}")
        used = tuple(range(slot_count)) if used_slots is None else tuple(sorted(used_slots))
        if not used or used[0] < 0 or used[-1] >= slot_count:
            raise ValueError(f"link '{name}': used slots {used} outside 0..{slot_count - 1}")
        self.name = name
        self.slot_count = slot_count
        self.used_slots = used
        self.pressure_limit_bar = float(pressure_limit_bar)
        self._clock_zero = time.monotonic()
        self._lock = threading.Lock()
        self._snapshot: LinkSnapshot | None = None
        self._consumed = np.ones(slot_count, dtype=bool)
        self._pending = np.zeros((slot_count, 3))
        self._pending_mask = np.zeros(slot_count, dtype=bool)
        self._writers: set[int] = set()
        self._users = 0
        self._open = False
        #: Why the last Write failed; the protocol clears it when one succeeds (OPC UA learns
        #: that one exchange later).
        self.write_error: CommunicationError | None = None

    # -- protocol hooks --------------------------------------------------------------------------
    @abstractmethod
    def open(self) -> None:
        """Connect (a new connection every time; raises :class:`CommunicationError`)."""

    @abstractmethod
    def close(self) -> None:
        """Disconnect; never raises."""

    @abstractmethod
    def exchange_read(self) -> LinkSnapshot:
        """Read every slot in one exchange (raises :class:`CommunicationError`)."""

    @abstractmethod
    def exchange_write(self, setpoints_bar: np.ndarray, mask: np.ndarray) -> None:
        """Send the setpoints ``(slots, 3)`` [bar] of the slots where ``mask`` is True.

        Raises:
            CommunicationError: If the PLC did not accept them.
        """

    # -- shared by the module views ----------------------------------------------------------
    def now_s(self) -> float:
        """The link's monotonic clock [s]."""
        return time.monotonic() - self._clock_zero

    def attach(self, slot: int) -> None:
        """Register a module view on ``slot``; the first one connects.

        Raises:
            CommunicationError: If the connection fails.
        """
        with self._lock:
            if not self._open:
                self.open()
                self._open = True
                self._consumed[:] = True
                self._pending_mask[:] = False
            self._writers.add(slot)
            self._users += 1

    def detach(self, slot: int) -> None:
        """Unregister a module view; the last one sends what is pending and disconnects."""
        with self._lock:
            self._users = max(self._users - 1, 0)
            self._writers.discard(slot)
            if self._users == 0 and self._open:
                try:
                    self._flush()
                except CommunicationError:
                    pass   # closing anyway; the PLC's own watchdog takes over
                self.close()
                self._open = False

    def reconnect(self) -> None:
        """Drop the connection and open a new one (a dropped transport is never reused).

        Raises:
            CommunicationError: If the new connection fails.
        """
        with self._lock:
            self.close()
            self._open = False
            self._snapshot = None
            self._consumed[:] = True
            self._pending_mask[:] = False
            self.write_error = None
            self.open()
            self._open = True

    def read_slot(self, slot: int) -> ModuleReading:
        """The reading of ``slot`` from this cycle's batch (a new batch if already read)."""
        with self._lock:
            self._require_open()
            if self._snapshot is None or self._consumed[slot]:
                try:
                    self._flush()
                except CommunicationError:
                    pass   # recorded in write_error, reported below
                self._snapshot = self.exchange_read()
                self._consumed[:] = False
            self._consumed[slot] = True
            if self.write_error is not None:
                raise CommunicationError(self.name, f"setpoints not accepted: "
                                                    f"{self.write_error}")
            s = self._snapshot
            return ModuleReading(s.time_s, s.tilts_rad[slot].copy(), s.pressures_bar[slot].copy())

    def write_slot(self, slot: int, pressures_bar: np.ndarray) -> None:
        """Keep ``slot``'s setpoints [bar]; send the batch once the last writer has written."""
        with self._lock:
            self._require_open()
            self._pending[slot] = pressures_bar
            self._pending_mask[slot] = True
            if slot >= max(self._writers, default=slot):
                self._flush()

    def send_now(self, slot: int, pressures_bar: np.ndarray) -> None:
        """Send ``slot``'s setpoints [bar] at once (a safe state), with anything pending."""
        with self._lock:
            self._require_open()
            self._pending[slot] = pressures_bar
            self._pending_mask[slot] = True
            self._flush()

    def _flush(self) -> None:
        if not self._pending_mask.any():
            return
        mask = self._pending_mask.copy()
        self._pending_mask[:] = False
        try:
            self.exchange_write(self._pending.copy(), mask)
        except CommunicationError as exc:
            self.write_error = exc
            raise

    def _require_open(self) -> None:
        if not self._open:
            raise CommunicationError(self.name, "not connected")


class LinkModuleAdapter(ModuleAdapter):
    """One module on one slot of a :class:`ChainLink`.

    Configure connects the link (the first module to do so), a configure after a fault opens
    a new connection when the old one was lost; :meth:`close` releases the link.

    Args:
        link: The shared link.
        slot: The module's slot on the PLC, 0-based.
        name: Adapter name.
    """

    def __init__(self, link: ChainLink, slot: int, name: str) -> None:
        super().__init__(name)
        if not 0 <= slot < link.slot_count:
            raise IndexError(f"slot {slot} outside 0..{link.slot_count - 1} of link "
                             f"'{link.name}'")
        self.link = link
        self.slot = slot
        self._attached = False
        self._lost = False

    def now_s(self) -> float:
        """The link's monotonic clock [s]."""
        return self.link.now_s()

    @property
    def pressure_limit_bar(self) -> float:
        """The PLC regulators' working maximum [bar]."""
        return self.link.pressure_limit_bar

    def on_configure(self) -> None:
        """Connect (the first module) or, after a lost link, reconnect with a new client."""
        if not self._attached:
            self.link.attach(self.slot)
            self._attached = True
        elif self._lost:
            self.link.reconnect()
        self._lost = False

    def on_error(self, reason: str) -> None:
        """Vent this module's bellows at once (the PLC's own watchdog covers a lost link)."""
        if not self._attached:
            return
        try:
            self.link.send_now(self.slot, np.zeros(3))
        except CommunicationError:
            self._lost = True

    def on_read(self) -> ModuleReading:
        """This module's part of the cycle's batched read."""
        try:
            return self.link.read_slot(self.slot)
        except CommunicationError:
            self._lost = True
            raise

    def on_write(self, pressures_bar: np.ndarray) -> None:
        """This module's part of the cycle's batched write."""
        try:
            self.link.write_slot(self.slot, pressures_bar)
        except CommunicationError:
            self._lost = True
            raise

    def close(self) -> None:
        """Release the link (the last module disconnects it)."""
        if self._attached:
            self._attached = False
            self.link.detach(self.slot)
