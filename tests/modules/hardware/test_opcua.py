"""The OPC UA link against a real asyncua server with the B&R-style address space."""

from __future__ import annotations

import socket
import threading
import time
import warnings

import numpy as np
import pytest

from pneutrunk.modules.hardware.adapter import CommunicationError
from pneutrunk.modules.hardware.link import LinkModuleAdapter
from pneutrunk.modules.hardware.opcua import (
    InsecureLinkWarning,
    OpcUaConnectError,
    OpcUaLink,
    OpcUaNodeMap,
    OpcUaSecurity,
    OpcUaSettings,
    OpcUaWriteRejectedError,
)
from pneutrunk.modules.hardware.plc_sim.opcua_server import (
    OpcUaServerSettings,
    generate_certificates,
    serve_opcua,
)
from pneutrunk.modules.hardware.plc_sim.twin_task import PlcFaults, PlcTwin
from pneutrunk.modules.physics.multibody import ChainModel
from pneutrunk.modules.profile.parameters import PNEUTRUNK

PASSWORD_ENV = "PNEUTRUNK_TEST_OPCUA_PASSWORD"


@pytest.fixture(scope="module")
def chain2() -> ChainModel:
    return ChainModel([PNEUTRUNK] * 2)


@pytest.fixture(scope="module")
def certificates(tmp_path_factory):
    return generate_certificates(tmp_path_factory.mktemp("pki"))


def _endpoint() -> str:
    with socket.socket() as s:
        s.bind(("127.0.0.1", 0))
        return f"opc.tcp://127.0.0.1:{s.getsockname()[1]}"


LAYOUTS = ("arrays", "elements")


def _insecure(endpoint: str, layout: str = "arrays", **kwargs) -> OpcUaSettings:
    return OpcUaSettings(endpoint, OpcUaSecurity("none"), slot_count=4,
                         request_timeout_s=2.0, nodes=kwargs.pop("nodes", OpcUaNodeMap(
                             layout=layout)), **kwargs)


def _secure(endpoint: str, certs, username: str | None = "cascade",
            layout: str = "arrays") -> OpcUaSettings:
    return OpcUaSettings(endpoint, OpcUaSecurity(
        "Basic256Sha256", "SignAndEncrypt", str(certs.client_certificate),
        str(certs.client_key), str(certs.server_certificate), username,
        PASSWORD_ENV if username else None), nodes=OpcUaNodeMap(layout=layout), slot_count=4,
        request_timeout_s=2.0)


def _adapters(link: OpcUaLink, slots=(0, 1)) -> list[LinkModuleAdapter]:
    adapters = [LinkModuleAdapter(link, s, f"m{s + 1}") for s in slots]
    for a in adapters:
        a.configure()
        a.activate()
    return adapters


def _cycle(adapters, setpoints) -> list:
    readings = [a.read() for a in adapters]
    for a, p in zip(adapters, setpoints, strict=True):
        a.write(np.asarray(p, dtype=float))
    return readings


def _close(adapters) -> None:
    for a in adapters:
        a.close()


@pytest.mark.parametrize("layout", LAYOUTS)
def test_round_trip_with_batched_read_and_write(chain2: ChainModel, serving, layout) -> None:
    endpoint = _endpoint()
    twin = PlcTwin(chain2, 4, PlcFaults())
    with serving(lambda ready: serve_opcua(twin, OpcUaServerSettings(endpoint), ready)), \
            warnings.catch_warnings():
        warnings.simplefilter("ignore", InsecureLinkWarning)
        link = OpcUaLink(_insecure(endpoint, layout), 5.0, used_slots=(0, 1))
        adapters = _adapters(link)
        for _ in range(30):
            readings = _cycle(adapters, [(3.0, 2.5, 3.5), (1.0, 4.0, 2.0)])
            time.sleep(0.01)
        sent = link._session.cyclic   # noqa: SLF001 - our own session
        _close(adapters)
    # One Read per cycle: three array nodes, or a node per value of the used slots.
    assert len(sent.read.NodesToRead) == (3 if layout == "arrays" else 2 * 2 + 2 * 3)
    assert np.allclose(twin.setpoints_bar[:2], [(3.0, 2.5, 3.5), (1.0, 4.0, 2.0)])
    assert np.allclose(twin.setpoints_bar[2:], 0.0)
    # The readback follows the regulators (first-order lag, 0.3 s of commanding).
    assert readings[1].pressures_bar[1] > readings[1].pressures_bar[0]
    assert np.allclose(readings[0].tilts_rad, np.radians(twin.image.tilts_deg[0]), atol=0.02)


def test_the_namespace_index_comes_from_the_uri(chain2: ChainModel, serving) -> None:
    """The server registers another namespace first; a hard-coded ns=2 would miss."""
    endpoint = _endpoint()
    twin = PlcTwin(chain2, 4, PlcFaults())
    with serving(lambda ready: serve_opcua(twin, OpcUaServerSettings(endpoint), ready)), \
            warnings.catch_warnings():
        warnings.simplefilter("ignore", InsecureLinkWarning)
        adapters = _adapters(OpcUaLink(_insecure(endpoint), 5.0, used_slots=(0, 1)))
        node = adapters[0].link._session.cyclic.read.NodesToRead[0].NodeId   # noqa: SLF001
        _close(adapters)
        wrong = OpcUaLink(_insecure(endpoint, namespace_uri="urn:not:served"), 5.0)
        with pytest.raises(OpcUaConnectError, match="namespace 'urn:not:served' not served"):
            LinkModuleAdapter(wrong, 0, "m1").configure()
    assert node.NamespaceIndex == 3 and node.Identifier == "::AsGlobalPV:tilt_x_deg"


@pytest.mark.parametrize(("layout", "named"), [("arrays", r"::Task1:alpha_y'"),
                                               ("elements", r"::Task1:alpha_y\[0\]'")])
def test_a_missing_node_is_named_at_connect(chain2: ChainModel, serving, layout, named) -> None:
    endpoint = _endpoint()
    twin = PlcTwin(chain2, 4, PlcFaults())
    with serving(lambda ready: serve_opcua(twin, OpcUaServerSettings(endpoint), ready)), \
            warnings.catch_warnings():
        warnings.simplefilter("ignore", InsecureLinkWarning)
        settings = _insecure(endpoint, nodes=OpcUaNodeMap(
            tilt_y_deg="::Task1:alpha_y[{module}]", layout=layout))
        with pytest.raises(OpcUaConnectError, match=f"{named}: BadNodeIdUnknown"):
            LinkModuleAdapter(OpcUaLink(settings, 5.0), 0, "m1").configure()


def test_an_array_too_short_for_the_slots_is_named_at_connect(chain2, serving) -> None:
    """The PLC serves 2 slots; the link is told the module sits on slot 3."""
    endpoint = _endpoint()
    twin = PlcTwin(chain2, 2, PlcFaults())
    with serving(lambda ready: serve_opcua(twin, OpcUaServerSettings(endpoint), ready)), \
            warnings.catch_warnings():
        warnings.simplefilter("ignore", InsecureLinkWarning)
        link = OpcUaLink(_insecure(endpoint), 5.0, used_slots=(3,))
        with pytest.raises(OpcUaConnectError) as info:
            LinkModuleAdapter(link, 3, "m4").configure()
    message = str(info.value)
    assert "tilt_x_deg': 2 values, slot 3 needs 4" in message and "\n" not in message


@pytest.mark.parametrize("name", ["pressure_cmd_bar", "tilt_x_deg"])
def test_the_array_layout_needs_element_templates_of_an_array(name: str) -> None:
    with pytest.raises(ValueError, match=f"{name} '::PLC:x': layout 'arrays' needs"):
        OpcUaNodeMap(**{name: "::PLC:x"})
    OpcUaNodeMap(**{name: "::PLC:x"}, layout="elements")   # one node for all: its own choice


def test_a_safe_state_of_one_slot_keeps_the_others_setpoints(chain2, serving) -> None:
    """Layout ``arrays`` writes the whole setpoint array; the other slots keep theirs."""
    endpoint = _endpoint()
    twin = PlcTwin(chain2, 4, PlcFaults())
    with serving(lambda ready: serve_opcua(twin, OpcUaServerSettings(endpoint), ready)), \
            warnings.catch_warnings():
        warnings.simplefilter("ignore", InsecureLinkWarning)
        adapters = _adapters(OpcUaLink(_insecure(endpoint), 5.0, used_slots=(0, 1)))
        for _ in range(5):
            _cycle(adapters, [(3.0, 2.5, 3.5), (1.0, 4.0, 2.0)])
            time.sleep(0.02)
        adapters[1].on_error("test: vent slot 1")   # the fault path: sent at once, alone
        for _ in range(5):   # the PLC's next task cycles take it
            time.sleep(0.02)
            adapters[0].read()
        _close(adapters)
    assert np.allclose(twin.setpoints_bar[:2], [(3.0, 2.5, 3.5), (0.0, 0.0, 0.0)])


def test_a_write_is_on_the_wire_when_it_returns_without_a_thread(chain2, serving) -> None:
    """The cycle's setpoints reach the PLC's next task cycle with no further call of the link.

    The client's event loop runs only inside the link's calls (no loop thread), so the Write
    (and the next cycle's Read) must have left by the time the write returns.
    """
    endpoint = _endpoint()
    twin = PlcTwin(chain2, 4, PlcFaults())
    with serving(lambda ready: serve_opcua(twin, OpcUaServerSettings(endpoint), ready)), \
            warnings.catch_warnings():
        warnings.simplefilter("ignore", InsecureLinkWarning)
        threads = threading.active_count()
        adapters = _adapters(OpcUaLink(_insecure(endpoint), 5.0, used_slots=(0, 1)))
        opened_threads = threading.active_count()
        _cycle(adapters, [(3.0, 2.5, 3.5), (1.0, 4.0, 2.0)])
        deadline = time.monotonic() + 2.0   # the link is not called while the PLC runs
        while time.monotonic() < deadline and not np.allclose(twin.setpoints_bar[1],
                                                                (1.0, 4.0, 2.0)):
            time.sleep(0.01)
        applied = twin.setpoints_bar[:2].copy()
        readings = _cycle(adapters, [(3.0, 2.5, 3.5), (1.0, 4.0, 2.0)])   # the prefetched Read
        _close(adapters)
    assert opened_threads == threads
    assert np.allclose(applied, [(3.0, 2.5, 3.5), (1.0, 4.0, 2.0)])
    assert np.isfinite(readings[1].pressures_bar).all()


def test_security_none_warns(chain2: ChainModel, serving) -> None:
    endpoint = _endpoint()
    twin = PlcTwin(chain2, 4, PlcFaults())
    with serving(lambda ready: serve_opcua(twin, OpcUaServerSettings(endpoint), ready)):
        with pytest.warns(InsecureLinkWarning, match="no signing or encryption"):
            adapters = _adapters(OpcUaLink(_insecure(endpoint), 5.0, used_slots=(0,)), (0,))
        _close(adapters)


def _secure_server(endpoint: str, certs, trusted=()) -> OpcUaServerSettings:
    return OpcUaServerSettings(endpoint, secure=True, certificate=certs.server_certificate,
                               private_key=certs.server_key, users={"cascade": "s3cret"},
                               trusted_client_certificates=tuple(trusted))


def test_sign_and_encrypt_with_a_password(chain2, certificates, serving, monkeypatch) -> None:
    monkeypatch.setenv(PASSWORD_ENV, "s3cret")
    endpoint = _endpoint()
    twin = PlcTwin(chain2, 4, PlcFaults())
    with serving(lambda ready: serve_opcua(twin, _secure_server(endpoint, certificates),
                                           ready)):
        link = OpcUaLink(_secure(endpoint, certificates), 5.0, used_slots=(0, 1))
        adapters = _adapters(link)
        for _ in range(5):
            _cycle(adapters, [(2.0, 2.0, 2.0), (3.0, 3.0, 3.0)])
            time.sleep(0.02)
        policy = link._session.client.security_policy.URI   # noqa: SLF001 - our own session
        _close(adapters)
    assert policy.endswith("#Basic256Sha256")
    assert np.allclose(twin.setpoints_bar[:2], [(2.0,) * 3, (3.0,) * 3])


def test_a_wrong_password_is_refused_at_connect_in_one_line(chain2, certificates, serving,
                                                            monkeypatch) -> None:
    monkeypatch.setenv(PASSWORD_ENV, "guess")
    endpoint = _endpoint()
    twin = PlcTwin(chain2, 4, PlcFaults())
    with serving(lambda ready: serve_opcua(twin, _secure_server(endpoint, certificates),
                                           ready)):
        adapter = LinkModuleAdapter(OpcUaLink(_secure(endpoint, certificates), 5.0), 0, "m1")
        with pytest.raises(OpcUaConnectError) as info:
            adapter.configure()
    message = str(info.value)
    assert "\n" not in message and "refused the session" in message
    assert "Bad" in message   # the server's status code, e.g. BadUserAccessDenied


def test_a_missing_password_variable_is_named(chain2, certificates, monkeypatch) -> None:
    monkeypatch.delenv(PASSWORD_ENV, raising=False)
    adapter = LinkModuleAdapter(OpcUaLink(_secure(_endpoint(), certificates), 5.0), 0, "m1")
    with pytest.raises(OpcUaConnectError, match=f"'{PASSWORD_ENV}'.* is not set"):
        adapter.configure()


def test_the_certificate_as_user_identity(chain2, certificates, serving) -> None:
    endpoint = _endpoint()
    twin = PlcTwin(chain2, 4, PlcFaults())
    server = _secure_server(endpoint, certificates, [certificates.client_certificate])
    with serving(lambda ready: serve_opcua(twin, server, ready)):
        adapters = _adapters(OpcUaLink(_secure(endpoint, certificates, username=None), 5.0,
                                       used_slots=(0,)), (0,))
        for _ in range(5):   # a cycle's Write is not waited for: let a few reach the PLC
            _cycle(adapters, [(1.5, 1.5, 1.5)])
            time.sleep(0.02)
        _close(adapters)
    assert np.allclose(twin.setpoints_bar[0], 1.5)


@pytest.mark.parametrize(("layout", "node"), [("arrays", "s=::AsGlobalPV:pressure_cmd_bar "),
                                              ("elements", "s=::AsGlobalPV:pressure_cmd_bar[0]")])
def test_rejected_writes_raise_bad_user_access_denied(chain2, certificates, serving,
                                                      monkeypatch, layout, node) -> None:
    monkeypatch.setenv(PASSWORD_ENV, "s3cret")
    endpoint = _endpoint()
    twin = PlcTwin(chain2, 4, PlcFaults(reject_writes_after_s=0.3))
    with serving(lambda ready: serve_opcua(twin, _secure_server(endpoint, certificates),
                                           ready)):
        adapters = _adapters(OpcUaLink(_secure(endpoint, certificates, layout=layout), 5.0,
                                       used_slots=(0,)), (0,))
        failed = None
        for _ in range(200):
            try:
                _cycle(adapters, [(2.0, 2.0, 2.0)])
            except CommunicationError as exc:
                failed = exc
                break
            time.sleep(0.01)
        refused = adapters[0].link.write_error
        _close(adapters)
    # The refusal makes the cycle's reads no answer (the safety layer's watchdog trips).
    assert failed is not None and "setpoints not accepted" in str(failed)
    assert isinstance(refused, OpcUaWriteRejectedError)
    assert refused.status == "BadUserAccessDenied" and node in str(failed)


def test_a_dropped_transport_reconnects_with_a_new_client(chain2: ChainModel, serving) -> None:
    endpoint = _endpoint()
    twin = PlcTwin(chain2, 4, PlcFaults())
    with warnings.catch_warnings():
        warnings.simplefilter("ignore", InsecureLinkWarning)
        with serving(lambda ready: serve_opcua(twin, OpcUaServerSettings(endpoint), ready)):
            link = OpcUaLink(OpcUaSettings(endpoint, OpcUaSecurity("none"), slot_count=4,
                                           request_timeout_s=1.0, reconnect_interval_s=0.2),
                             5.0, used_slots=(0,))
            adapters = _adapters(link, (0,))
            first_client = link._session.client   # noqa: SLF001 - our own session
            _cycle(adapters, [(2.0, 2.0, 2.0)])
        # The server is gone: the next exchanges are no answer, not a hang.
        t0 = time.monotonic()
        with pytest.raises(CommunicationError):
            for _ in range(5):
                _cycle(adapters, [(2.0, 2.0, 2.0)])
        assert time.monotonic() - t0 < 3.0
        twin2 = PlcTwin(chain2, 4, PlcFaults())
        with serving(lambda ready: serve_opcua(twin2, OpcUaServerSettings(endpoint), ready)):
            deadline = time.monotonic() + 30.0
            while time.monotonic() < deadline:
                try:
                    _cycle(adapters, [(2.5, 2.5, 2.5)])
                    break
                except CommunicationError:
                    time.sleep(0.1)
            for _ in range(5):   # the new client commands the PLC's next task cycles
                _cycle(adapters, [(2.5, 2.5, 2.5)])
                time.sleep(0.02)
            second_client = link._session.client   # noqa: SLF001 - our own session
            _close(adapters)
            time.sleep(0.05)
    assert link.reconnects == 1 and second_client is not first_client
    assert np.allclose(twin2.setpoints_bar[0], 2.5)
