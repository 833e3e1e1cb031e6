"""The PneuTrunk lab's UDP text link (the B&R X20CP1684 program's protocol).

Datagrams are ASCII, seven module slots each (a chain of N <= 7 modules uses the first N):

- setpoints, PC -> PLC port 12050:
  ``tlak1:<v1>,...,<v7>,tlak2:<v1>,...,<v7>,tlak3:<v1>,...,<v7>,end`` (bellows 1, 2, 3 of
  every slot, in PLC units: the PLC clamps each at its maximum and rounds it to an integer,
  so the scale from bar, :attr:`UdpSettings.scale_per_bar`, is configuration). The PLC echoes
  each such datagram to its sender.
- readings, PLC port 12051 -> PC port 12050:
  ``UhlyX:<x1>,...,<x7>,UhlyY:<y1>,...,<y7>,Narazy:<n1>,...,<n7>`` (tilts in degrees and a
  contact flag per slot). The PLC then waits for any reply datagram on 12051: on one it sends
  the next reading, without one it resends after 200 of its 10 ms cycles.

So the PC answers every reading. It also sends a reply when a reading is overdue (one control
period without one), so a lost reading or a lost reply stalls the link for about one cycle
instead of the PLC's 2 s resend. The link carries no pressure readbacks: the adapter reports
the setpoints the PLC last echoed, rounded and clamped as the PLC applies them (so the safety
layer's pressure tracking cannot see a regulator fault on this link; the contact flags are kept
in :attr:`UdpLink.contacts`). A malformed or short datagram is counted
(:attr:`UdpLink.malformed`) and dropped.

The format and parse functions here are the only implementation of the text format; the PLC
simulator (:mod:`~pneutrunk.modules.hardware.plc_sim`) uses them too.
"""

from __future__ import annotations

import math
import select
import socket
import time
from dataclasses import dataclass

import numpy as np

from pneutrunk.modules.hardware.adapter import CommunicationError
from pneutrunk.modules.hardware.link import ChainLink, LinkSnapshot

SETPOINT_LABELS = ("tlak1", "tlak2", "tlak3")
SETPOINT_END = "end"
READING_LABELS = ("UhlyX", "UhlyY", "Narazy")
#: What the PC answers a reading with (the PLC accepts any datagram).
REPLY = b"ok"
SLOTS = 7
#: The PLC resends a reading after this many of its cycles without a reply.
PLC_RESEND_CYCLES = 200


class MalformedDatagramError(ValueError):
    """A datagram that is not in the link's text format (too short, bad label or number)."""


@dataclass(frozen=True)
class UdpSettings:
    """One UDP link.

    Attributes:
        plc_address: The PLC's IP address.
        plc_port: PLC port receiving setpoints (12050 on the lab's PLC).
        plc_reading_port: PLC port sending readings and receiving replies (12051).
        pc_address: Local address to bind (``0.0.0.0``: every interface).
        pc_port: Local port receiving readings (12050).
        scale_per_bar: PLC units per bar of a setpoint (the PLC rounds to integers).
        plc_max_value: The PLC's clamp of a setpoint [PLC units].
        slot_count: Module slots per datagram (7).
        stale_after_s: A reading older than this is no answer [s] (default: one and a half
            PLC cycles, so the watchdog counts from the PLC's last reading).
        connect_timeout_s: Longest wait for the first reading [s].
    """

    plc_address: str
    plc_port: int = 12050
    plc_reading_port: int = 12051
    pc_address: str = "0.0.0.0"
    pc_port: int = 12050
    scale_per_bar: float = 100.0
    plc_max_value: int = 500
    slot_count: int = SLOTS
    stale_after_s: float = 0.015
    connect_timeout_s: float = 3.0

    def plc_applied_bar(self, values: np.ndarray) -> np.ndarray:
        """What the PLC applies for setpoint values [PLC units]: clamped, rounded, in bar."""
        v = np.clip(np.asarray(values, dtype=float), 0.0, float(self.plc_max_value))
        return np.round(v) / self.scale_per_bar


# -- the text format --------------------------------------------------------------------------


def _format_number(value: float) -> str:
    text = f"{float(value):.4f}".rstrip("0").rstrip(".")
    return "0" if text in ("-0", "") else text


def _format_groups(labels: tuple[str, ...], rows: np.ndarray) -> str:
    return ",".join(f"{label}:" + ",".join(_format_number(v) for v in row)
                    for label, row in zip(labels, rows, strict=True))


def _parse_groups(data: bytes, labels: tuple[str, ...], slots: int,
                  trailer: str | None) -> np.ndarray:
    """``(len(labels), slots)`` numbers of a datagram, or :class:`MalformedDatagramError`."""
    try:
        tokens = data.decode("ascii").strip().split(",")
    except UnicodeDecodeError:
        raise MalformedDatagramError("not ASCII") from None
    expected = len(labels) * slots + (1 if trailer is not None else 0)
    if len(tokens) != expected:
        raise MalformedDatagramError(f"{len(tokens)} fields, expected {expected}")
    if trailer is not None and tokens[-1] != trailer:
        raise MalformedDatagramError(f"ends with '{tokens[-1][:20]}', expected '{trailer}'")
    out = np.empty((len(labels), slots))
    for g, label in enumerate(labels):
        first = tokens[g * slots]
        prefix = f"{label}:"
        if not first.startswith(prefix):
            raise MalformedDatagramError(f"field {g * slots + 1} is '{first[:20]}', expected "
                                    f"'{prefix}<value>'")
        fields = [first[len(prefix):]] + tokens[g * slots + 1:(g + 1) * slots]
        for i, text in enumerate(fields):
            try:
                out[g, i] = float(text)
            except ValueError:
                raise MalformedDatagramError(f"{label} value {i + 1} is '{text[:20]}', not a "
                                        "number") from None
    return out


def format_setpoints(values: np.ndarray) -> bytes:
    """The setpoint datagram of ``(slots, 3)`` values [PLC units]."""
    rows = np.asarray(values, dtype=float).T
    return (_format_groups(SETPOINT_LABELS, rows) + f",{SETPOINT_END}").encode("ascii")


def parse_setpoints(data: bytes, slots: int = SLOTS) -> np.ndarray:
    """``(slots, 3)`` setpoint values [PLC units] of a setpoint datagram.

    Raises:
        MalformedDatagramError: If it is not one.
    """
    return _parse_groups(data, SETPOINT_LABELS, slots, SETPOINT_END).T.copy()


def format_readings(tilts_deg: np.ndarray, contacts: np.ndarray) -> bytes:
    """The reading datagram of ``(slots, 2)`` tilts [deg] and ``(slots,)`` contact flags."""
    t = np.asarray(tilts_deg, dtype=float)
    rows = np.vstack([t[:, 0], t[:, 1], np.asarray(contacts, dtype=float)])
    return _format_groups(READING_LABELS, rows).encode("ascii")


def parse_readings(data: bytes, slots: int = SLOTS) -> tuple[np.ndarray, np.ndarray]:
    """``(slots, 2)`` tilts [deg] and ``(slots,)`` contact flags of a reading datagram.

    Raises:
        MalformedDatagramError: If it is not one.
    """
    g = _parse_groups(data, READING_LABELS, slots, None)
    return g[:2].T.copy(), g[2].copy()


# -- the PC side ------------------------------------------------------------------------------


class UdpLink(ChainLink):
    """The PC end of the lab's UDP link, batched per control cycle.

    Args:
        settings: Addresses, ports, scale.
        pressure_limit_bar: The regulators' working maximum [bar].

    Attributes:
        malformed: Datagrams dropped as malformed or short.
        foreign: Datagrams dropped because they came from another address.
        readings: Readings received.
        pokes: Replies sent because a reading was overdue.
        contacts: The contact flag of every slot in the latest reading.
    """

    def __init__(self, settings: UdpSettings, pressure_limit_bar: float) -> None:
        super().__init__(f"udp://{settings.plc_address}:{settings.plc_port}",
                         settings.slot_count, pressure_limit_bar)
        self.settings = settings
        self._readings_sock: socket.socket | None = None
        self._setpoint_sock: socket.socket | None = None
        self._latest: LinkSnapshot | None = None
        self._echoed_bar = np.zeros((settings.slot_count, 3))
        self._sent_values = np.zeros((settings.slot_count, 3))
        self._plc_ip = ""
        self.malformed = 0
        self.foreign = 0
        self.readings = 0
        self.pokes = 0
        self.contacts = np.zeros(settings.slot_count)

    def open(self) -> None:
        """Bind the reading port, and wait for the PLC's first reading."""
        self.close()
        s = self.settings
        try:
            self._plc_ip = socket.gethostbyname(s.plc_address)
            readings = socket.socket(socket.AF_INET, socket.SOCK_DGRAM)
            readings.bind((s.pc_address, s.pc_port))
            readings.setblocking(False)
            setpoints = socket.socket(socket.AF_INET, socket.SOCK_DGRAM)
            setpoints.bind((s.pc_address if s.pc_address != "0.0.0.0" else "", 0))
            setpoints.setblocking(False)
        except OSError as exc:
            self.close()
            raise CommunicationError(self.name, f"cannot open the UDP link: {exc}") from None
        self._readings_sock, self._setpoint_sock = readings, setpoints
        self._latest = None
        deadline = time.monotonic() + s.connect_timeout_s
        while self._latest is None:
            self._poke()
            remaining = deadline - time.monotonic()
            if remaining <= 0:
                self.close()
                raise CommunicationError(self.name, f"no reading from the PLC on port "
                                                    f"{s.pc_port} within "
                                                    f"{s.connect_timeout_s} s")
            select.select([readings], [], [], min(remaining, 0.05))
            self._receive_readings()

    def close(self) -> None:
        """Close both sockets."""
        for sock in (self._readings_sock, self._setpoint_sock):
            if sock is not None:
                sock.close()
        self._readings_sock = self._setpoint_sock = None

    def exchange_read(self) -> LinkSnapshot:
        """The latest reading (every one received is answered), or no answer if stale."""
        self._require_sockets()
        before = self.readings
        self._receive_readings()
        self._receive_echoes()
        if self.readings == before:
            self._poke()   # a reading or our reply was lost: ask again now, not in 2 s
        latest = self._latest
        age = self.now_s() - latest.time_s
        if age > self.settings.stale_after_s:
            raise CommunicationError(self.name, f"no reading from the PLC for {age:.3f} s")
        return LinkSnapshot(latest.time_s, latest.tilts_rad, self._echoed_bar.copy())

    def exchange_write(self, setpoints_bar: np.ndarray, mask: np.ndarray) -> None:
        """One setpoint datagram with every slot (unmasked slots repeat their last value)."""
        self._require_sockets()
        self._sent_values[mask] = setpoints_bar[mask] * self.settings.scale_per_bar
        try:
            self._setpoint_sock.sendto(format_setpoints(self._sent_values),
                                       (self._plc_ip, self.settings.plc_port))
        except OSError as exc:
            raise CommunicationError(self.name, f"setpoint datagram not sent: {exc}") from None
        self.write_error = None

    # -- internals ---------------------------------------------------------------------------
    def _require_sockets(self) -> None:
        if self._readings_sock is None or self._setpoint_sock is None:
            raise CommunicationError(self.name, "not connected")

    def _poke(self) -> None:
        try:
            self._readings_sock.sendto(REPLY, (self._plc_ip, self.settings.plc_reading_port))
            self.pokes += 1
        except OSError:
            pass   # the next cycle tries again; staleness reports a dead link

    def _datagrams(self, sock: socket.socket):
        while True:
            try:
                data, (host, port) = sock.recvfrom(2048)
            except (BlockingIOError, InterruptedError):
                return
            except OSError:
                return   # e.g. ICMP port unreachable reported on a later call
            if host != self._plc_ip:
                self.foreign += 1
                continue
            yield data, port

    def _receive_readings(self) -> None:
        slots = self.settings.slot_count
        for data, port in self._datagrams(self._readings_sock):
            try:
                tilts_deg, contacts = parse_readings(data, slots)
            except MalformedDatagramError:
                self.malformed += 1
                continue
            if not all(math.isfinite(c) for c in contacts):
                self.malformed += 1
                continue
            try:
                self._readings_sock.sendto(REPLY, (self._plc_ip, port))
            except OSError:
                pass
            self.readings += 1
            self.contacts = contacts
            self._latest = LinkSnapshot(self.now_s(), np.radians(tilts_deg),
                                        self._echoed_bar.copy())

    def _receive_echoes(self) -> None:
        for data, _ in self._datagrams(self._setpoint_sock):
            try:
                values = parse_setpoints(data, self.settings.slot_count)
            except MalformedDatagramError:
                self.malformed += 1
                continue
            self._echoed_bar = self.settings.plc_applied_bar(values)
