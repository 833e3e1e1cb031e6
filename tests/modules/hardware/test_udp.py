"""The lab's UDP text link: its format, and the PC end against a UDP PLC on real sockets."""

from __future__ import annotations

import socket
import time

import numpy as np
import pytest

from pneutrunk.modules.hardware.adapter import CommunicationError
from pneutrunk.modules.hardware.link import LinkModuleAdapter
from pneutrunk.modules.hardware.plc_sim.twin_task import PlcFaults, PlcTwin
from pneutrunk.modules.hardware.plc_sim.udp_plc import serve_udp
from pneutrunk.modules.hardware.udp import (
    MalformedDatagramError,
    UdpLink,
    UdpSettings,
    format_readings,
    format_setpoints,
    parse_readings,
    parse_setpoints,
)
from pneutrunk.modules.physics.multibody import ChainModel
from pneutrunk.modules.profile.parameters import PNEUTRUNK


def test_setpoint_datagram_is_the_labs_format() -> None:
    values = np.zeros((7, 3))
    values[0] = (100, 250, 300)
    values[6] = (1.5, 0, 499)
    text = format_setpoints(values).decode()
    assert text.startswith("tlak1:100,0,0,0,0,0,1.5,tlak2:250,0,")
    assert text.endswith(",tlak3:300,0,0,0,0,0,499,end")
    assert np.array_equal(parse_setpoints(text.encode()), values)


def test_reading_datagram_round_trips() -> None:
    tilts = np.arange(14, dtype=float).reshape(7, 2) - 6.25
    contacts = np.array([0, 1, 0, 0, 0, 0, 1], dtype=float)
    data = format_readings(tilts, contacts)
    assert data.decode().startswith("UhlyX:-6.25,-4.25,")
    assert ",UhlyY:-5.25," in data.decode() and ",Narazy:0,1,0,0,0,0,1" in data.decode()
    got_tilts, got_contacts = parse_readings(data)
    assert np.allclose(got_tilts, tilts) and np.array_equal(got_contacts, contacts)


@pytest.mark.parametrize("data", [
    b"UhlyX:1,2,3",                                               # short
    b"UhlyX:" + b",".join([b"0"] * 6) + b",UhlyY:" + b",".join([b"0"] * 7)
    + b",Narazy:" + b",".join([b"0"] * 7) + b",0",              # one field too many
    format_readings(np.zeros((7, 2)), np.zeros(7)).replace(b"UhlyY", b"UhlyZ"),
    format_readings(np.zeros((7, 2)), np.zeros(7)).replace(b"UhlyX:0", b"UhlyX:abc"),
    b"\xff\xfe" * 20,
    b"",
])
def test_malformed_readings_are_refused(data: bytes) -> None:
    with pytest.raises(MalformedDatagramError):
        parse_readings(data)


def test_a_setpoint_datagram_without_end_is_refused() -> None:
    data = format_setpoints(np.zeros((7, 3)))
    with pytest.raises(MalformedDatagramError, match="end"):
        parse_setpoints(data.replace(b",end", b",fin"))


def test_the_plc_clamps_and_rounds() -> None:
    settings = UdpSettings(plc_address="127.0.0.1", scale_per_bar=100.0, plc_max_value=450)
    assert np.allclose(settings.plc_applied_bar(np.array([123.4, 123.6, 900.0, -5.0])),
                       [1.23, 1.24, 4.5, 0.0])


def _free_udp_port() -> int:
    with socket.socket(socket.AF_INET, socket.SOCK_DGRAM) as s:
        s.bind(("127.0.0.1", 0))
        return s.getsockname()[1]


@pytest.fixture(scope="module")
def chain1() -> ChainModel:
    return ChainModel([PNEUTRUNK])


def _settings() -> UdpSettings:
    plc = _free_udp_port()
    while True:   # the reading port is the next one
        try:
            with socket.socket(socket.AF_INET, socket.SOCK_DGRAM) as s:
                s.bind(("127.0.0.1", plc + 1))
            break
        except OSError:
            plc = _free_udp_port()
    return UdpSettings(plc_address="127.0.0.1", plc_port=plc, plc_reading_port=plc + 1,
                       pc_address="127.0.0.1", pc_port=_free_udp_port(), scale_per_bar=100.0,
                       plc_max_value=500)


def _cycles(adapter: LinkModuleAdapter, setpoint: np.ndarray, count: int) -> list:
    out = []
    for _ in range(count):
        t0 = time.monotonic()
        try:
            out.append(adapter.read())
        except CommunicationError as exc:
            out.append(exc)
        adapter.write(setpoint)
        time.sleep(max(0.0, 0.01 - (time.monotonic() - t0)))
    return out


def test_read_write_round_trip_over_real_sockets(chain1: ChainModel, serving) -> None:
    settings = _settings()
    twin = PlcTwin(chain1, 7, PlcFaults())
    with serving(lambda ready: serve_udp(twin, settings, "127.0.0.1", ready)):
        link = UdpLink(settings, 5.0)
        adapter = LinkModuleAdapter(link, 0, "m1")
        adapter.configure()
        adapter.activate()
        results = _cycles(adapter, np.array([3.123, 2.0, 4.9]), 30)
        adapter.deactivate()
        adapter.close()
    assert not any(isinstance(r, Exception) for r in results)
    # The PLC echoes what it applied: rounded to its integer units (0.01 bar) and clamped.
    assert np.allclose(results[-1].pressures_bar, [3.12, 2.0, 4.9])
    assert np.allclose(twin.setpoints_bar[0], [3.12, 2.0, 4.9])
    assert np.allclose(twin.setpoints_bar[1:], 0.0)        # unused slots stay at zero
    # Tilts are the twin's, in radians, and the link answered every reading.
    assert np.allclose(results[-1].tilts_rad, np.radians(twin.image.tilts_deg[0]), atol=0.02)
    assert link.readings >= 20 and link.malformed == 0


def test_a_malformed_datagram_is_counted_and_dropped(chain1: ChainModel, serving) -> None:
    settings = _settings()
    twin = PlcTwin(chain1, 7, PlcFaults())
    with serving(lambda ready: serve_udp(twin, settings, "127.0.0.1", ready)):
        link = UdpLink(settings, 5.0)
        adapter = LinkModuleAdapter(link, 0, "m1")
        adapter.configure()
        adapter.activate()
        # A second socket bound to the PLC's address sends junk to the PC's reading port.
        with socket.socket(socket.AF_INET, socket.SOCK_DGRAM) as junk:
            for data in (b"UhlyX:1,2", b"garbage", b"\xff" * 10):
                junk.sendto(data, ("127.0.0.1", settings.pc_port))
            results = _cycles(adapter, np.full(3, 3.0), 20)
        adapter.close()
    assert link.malformed == 3
    assert not any(isinstance(r, Exception) for r in results)


def test_without_replies_the_plc_resends_after_200_cycles(chain1: ChainModel, serving) -> None:
    settings = _settings()
    twin = PlcTwin(chain1, 7, PlcFaults())
    with serving(lambda ready: serve_udp(twin, settings, "127.0.0.1", ready)), \
            socket.socket(socket.AF_INET, socket.SOCK_DGRAM) as pc:
        pc.bind(("127.0.0.1", settings.pc_port))
        pc.settimeout(5.0)
        pc.recvfrom(2048)                  # the first reading; we do not answer it
        t0 = time.monotonic()
        pc.recvfrom(2048)                  # the resend
        waited_s = time.monotonic() - t0
    assert 1.8 <= waited_s <= 3.5          # 200 cycles of 10 ms (plus a loaded machine)


def test_ten_percent_loss_is_ridden_out(chain1: ChainModel, serving) -> None:
    settings = _settings()
    twin = PlcTwin(chain1, 7, PlcFaults(drop_rate=0.1, seed=3))
    with serving(lambda ready: serve_udp(twin, settings, "127.0.0.1", ready)):
        link = UdpLink(settings, 5.0)
        adapter = LinkModuleAdapter(link, 0, "m1")
        adapter.configure()
        adapter.activate()
        results = _cycles(adapter, np.full(3, 3.0), 300)
        adapter.close()
    failures = [r for r in results if isinstance(r, Exception)]
    # A lost reading or reply costs a cycle (the PC asks again), never the PLC's 2 s resend.
    assert len(failures) <= 15
    assert link.pokes > 0


def test_a_dead_plc_is_no_answer(chain1: ChainModel, serving) -> None:
    settings = _settings()
    twin = PlcTwin(chain1, 7, PlcFaults(exit_after_s=0.5))
    with serving(lambda ready: serve_udp(twin, settings, "127.0.0.1", ready)) as state:
        link = UdpLink(settings, 5.0)
        adapter = LinkModuleAdapter(link, 0, "m1")
        adapter.configure()
        adapter.activate()
        results = _cycles(adapter, np.full(3, 3.0), 150)
        adapter.close()
    assert "after the first setpoint" in state["reason"]
    assert isinstance(results[-1], CommunicationError)
    assert "no reading from the PLC" in str(results[-1])


def test_no_plc_at_all_is_refused_at_connect(chain1: ChainModel, serving) -> None:
    settings = UdpSettings(**{**_settings().__dict__, "connect_timeout_s": 0.3})
    adapter = LinkModuleAdapter(UdpLink(settings, 5.0), 0, "m1")
    with pytest.raises(CommunicationError, match="no reading from the PLC"):
        adapter.configure()
