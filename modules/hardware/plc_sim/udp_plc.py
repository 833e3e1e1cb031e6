"""The simulated PLC over the lab's UDP text link (:mod:`~pneutrunk.modules.hardware.udp`).

As the lab's B&R program: setpoint datagrams arrive on the PLC port (12050), are clamped at
the maximum, rounded to integers, applied at the next task cycle and echoed to their sender;
readings leave from the reading port (12051) to the PC's port, and the next one is sent in
the first task cycle after any reply arrived on the reading port, or after 200 cycles without
one. Lost datagrams (``drop_rate``) are drawn independently in each direction.
"""

from __future__ import annotations

import asyncio
import time
from collections.abc import Callable
from dataclasses import dataclass

from pneutrunk.modules.hardware.plc_sim.twin_task import TASK_PERIOD_S, PlcTwin
from pneutrunk.modules.hardware.udp import (
    PLC_RESEND_CYCLES,
    MalformedDatagramError,
    UdpSettings,
    format_readings,
    parse_setpoints,
)


@dataclass
class UdpPlcCounters:
    """What the simulated PLC saw.

    Attributes:
        setpoints: Setpoint datagrams applied.
        malformed: Datagrams dropped as malformed.
        readings_sent: Reading datagrams sent (including lost ones).
        resends: Readings sent because no reply came for 200 cycles.
        replies: Replies received.
    """

    setpoints: int = 0
    malformed: int = 0
    readings_sent: int = 0
    resends: int = 0
    replies: int = 0


class _Receiver(asyncio.DatagramProtocol):
    def __init__(self, on_datagram: Callable[[bytes, tuple], None]) -> None:
        self.on_datagram = on_datagram
        self.transport: asyncio.DatagramTransport | None = None

    def connection_made(self, transport) -> None:
        self.transport = transport

    def datagram_received(self, data: bytes, addr: tuple) -> None:
        self.on_datagram(data, addr)

    def error_received(self, exc: Exception) -> None:
        pass   # ICMP unreachable while the PC is not listening yet: keep serving


async def serve_udp(twin: PlcTwin, settings: UdpSettings, bind_address: str,
                    ready: Callable[[str], None] | None = None) -> str:
    """Serve ``twin`` over the UDP link until its exit fault fires (or cancelled).

    Args:
        twin: The PLC task.
        settings: The link's ports, scale, clamp and slot count (the PC's view of it).
        bind_address: Address the PLC's two ports listen on.
        ready: Called with ``address:port`` once both ports are bound.

    Returns:
        Why serving ended.
    """
    loop = asyncio.get_running_loop()
    counters = UdpPlcCounters()
    state = {"reply": True, "since_send": 0}

    def on_setpoints(data: bytes, addr: tuple) -> None:
        if twin.drop() or twin.writes_rejected():
            return
        try:
            values = parse_setpoints(data, settings.slot_count)
        except MalformedDatagramError:
            counters.malformed += 1
            return
        twin.setpoints_bar = settings.plc_applied_bar(values)
        twin.mark_commanded()
        counters.setpoints += 1
        if not twin.drop():
            setpoint_port.transport.sendto(data, addr)

    def on_reply(data: bytes, addr: tuple) -> None:
        if twin.drop():
            return
        counters.replies += 1
        state["reply"] = True

    setpoint_port = _Receiver(on_setpoints)
    reading_port = _Receiver(on_reply)
    await loop.create_datagram_endpoint(lambda: setpoint_port,
                                        local_addr=(bind_address, settings.plc_port))
    await loop.create_datagram_endpoint(lambda: reading_port,
                                        local_addr=(bind_address, settings.plc_reading_port))
    pc = (settings.pc_address if settings.pc_address != "0.0.0.0" else bind_address,
          settings.pc_port)
    if ready is not None:
        ready(f"{bind_address}:{settings.plc_port}")
    start = time.monotonic()
    try:
        while True:
            if twin.should_exit():
                return f"exit {twin.fault_clock_s():.2f} s after the first setpoint"
            image = twin.tick()
            state["since_send"] += 1
            resend = state["since_send"] >= PLC_RESEND_CYCLES
            if state["reply"] or resend:
                counters.resends += int(resend and not state["reply"])
                state["reply"] = False
                state["since_send"] = 0
                counters.readings_sent += 1
                if not twin.drop():
                    reading_port.transport.sendto(
                        format_readings(image.tilts_deg, image.contacts), pc)
            due = start + twin.cycles * TASK_PERIOD_S
            await asyncio.sleep(max(0.0, due - time.monotonic()))
    except asyncio.CancelledError:
        return "cancelled"
    finally:
        setpoint_port.transport.close()
        reading_port.transport.close()
