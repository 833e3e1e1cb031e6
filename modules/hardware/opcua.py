"""OPC UA link to a PLC (a B&R PLC's process variables) with ``asyncua``.

One :class:`OpcUaLink` per PLC serves every module on it (:mod:`~pneutrunk.modules.hardware.link`):
per control cycle one batched Read of every module's tilts and pressure readbacks and one
batched Write of every module's setpoints (the Read/Write services with many nodes each);
a subscription only for the PLC's status and alarm variables, whose publish interval would
be too slow and too late for the cyclic data.

Node ids are B&R-style strings (``::AsGlobalPV:pressure_cmd_bar[0]``), written as templates in
the YAML (:class:`OpcUaNodeMap`); their namespace index is looked up from the namespace URI
(B&R: ``http://br-automation.com/OpcUa/PLC/PV/``) at every connect, since it differs between
PLC firmware versions.

The run loop is synchronous (100 Hz); the asyncua client runs on its own event loop in a
daemon thread, and each exchange waits for its result with a timeout. A dropped transport is
never reused (a reused asyncua client can hang): a new client is made in the background, and
exchanges fail with :class:`~pneutrunk.modules.hardware.adapter.CommunicationError` until it is
connected.

Security: ``Basic256Sha256`` with ``SignAndEncrypt`` (or ``Sign``), the client's application
certificate and key, and a username/password (the password from an environment variable,
never from the YAML) or the certificate as the user identity. No security at all must be
asked for explicitly (``policy="none"``) and warns at every connect.
"""

from __future__ import annotations

import asyncio
import concurrent.futures
import os
import threading
import warnings
from collections.abc import Coroutine
from dataclasses import dataclass, field
from typing import Any

import numpy as np

from pneutrunk.modules.hardware.adapter import CommunicationError
from pneutrunk.modules.hardware.link import ChainLink, LinkSnapshot

#: Namespace URI under which B&R PLCs publish their process variables.
BR_PV_NAMESPACE_URI = "http://br-automation.com/OpcUa/PLC/PV/"
SECURITY_NONE = "none"
SECURITY_POLICIES = ("Basic256Sha256",)
SECURITY_MODES = ("SignAndEncrypt", "Sign")
#: ``plc_status`` value of a PLC that is running normally; anything else is an alarm.
STATUS_OK = 0


class InsecureLinkWarning(UserWarning):
    """An OPC UA link without signing and encryption was opened (``security: none``)."""


class OpcUaConnectError(CommunicationError):
    """Connecting to the OPC UA server failed (refused, wrong credentials, missing node)."""


class OpcUaWriteRejectedError(CommunicationError):
    """The server refused a write (e.g. ``BadUserAccessDenied``).

    Attributes:
        status: Name of the OPC UA status code.
    """

    def __init__(self, adapter: str, status: str, node: str) -> None:
        self.status = status
        super().__init__(adapter, f"write of {node} refused: {status}")


@dataclass(frozen=True)
class OpcUaNodeMap:
    """Where the PLC keeps each value: string node id templates.

    ``{module}`` is the module's slot on the PLC (0-based), ``{bellows}`` the bellows
    (0, 1, 2) and ``{channel}`` ``3 * module + bellows`` (a flat array of regulators).

    Attributes:
        pressure_cmd_bar: Setpoint of one bellows [bar] (REAL, written).
        pressure_bar: Regulator readback of one bellows [bar] (REAL, read).
        tilt_x_deg: Tilt ``alpha_x`` of one module [deg] (REAL, read).
        tilt_y_deg: Tilt ``alpha_y`` of one module [deg] (REAL, read).
        status: PLC status word (DINT, 0 = running; subscribed), ``None``: not served.
        alarm: PLC alarm text (STRING, subscribed), ``None``: not served.
    """

    pressure_cmd_bar: str = "::AsGlobalPV:pressure_cmd_bar[{channel}]"
    pressure_bar: str = "::AsGlobalPV:pressure_bar[{channel}]"
    tilt_x_deg: str = "::AsGlobalPV:tilt_x_deg[{module}]"
    tilt_y_deg: str = "::AsGlobalPV:tilt_y_deg[{module}]"
    status: str | None = "::AsGlobalPV:plc_status"
    alarm: str | None = "::AsGlobalPV:plc_alarm"

    @staticmethod
    def expand(template: str, module: int, bellows: int = 0) -> str:
        """The node id string of ``template`` for one module (and bellows)."""
        return template.format(module=module, bellows=bellows, channel=3 * module + bellows)


@dataclass(frozen=True)
class OpcUaSecurity:
    """How the link is secured.

    Attributes:
        policy: ``"Basic256Sha256"`` or ``"none"`` (spelled out; warns).
        mode: ``"SignAndEncrypt"`` or ``"Sign"``.
        certificate: The client's application certificate (PEM or DER file).
        private_key: Its private key (PEM file).
        server_certificate: The server's certificate to trust (``None``: taken from the
            server's endpoint list at connect).
        username: User name; ``None`` authenticates with the certificate (or anonymously
            with ``policy="none"``).
        password_env: Environment variable holding the password (never the YAML).
    """

    policy: str
    mode: str = "SignAndEncrypt"
    certificate: str | None = None
    private_key: str | None = None
    server_certificate: str | None = None
    username: str | None = None
    password_env: str | None = None

    def __post_init__(self) -> None:
        if self.policy != SECURITY_NONE and self.policy not in SECURITY_POLICIES:
            raise ValueError(f"security policy '{self.policy}': expected one of "
                             f"{', '.join(SECURITY_POLICIES)} or '{SECURITY_NONE}'")
        if self.mode not in SECURITY_MODES:
            raise ValueError(f"security mode '{self.mode}': expected one of "
                             f"{', '.join(SECURITY_MODES)}")
        if self.policy != SECURITY_NONE and (self.certificate is None
                                             or self.private_key is None):
            raise ValueError(f"security policy '{self.policy}' needs 'certificate' and "
                             "'private_key' (the client's application certificate)")
        if (self.username is None) != (self.password_env is None):
            raise ValueError("give both 'username' and 'password_env', or neither")


@dataclass(frozen=True)
class OpcUaSettings:
    """One OPC UA link.

    Attributes:
        endpoint: Server URL, e.g. ``opc.tcp://192.168.0.10:4840``.
        security: Security settings (required; ``OpcUaSecurity("none")`` to go without).
        namespace_uri: URI of the namespace the node ids live in.
        nodes: Node id templates.
        slot_count: Module slots the PLC serves.
        request_timeout_s: Longest wait for one Read or Write [s].
        connect_timeout_s: Longest wait for connecting [s].
        reconnect_interval_s: Pause between reconnect attempts after a drop [s].
        prefetch_read: Send the next cycle's Read right after each Write, so the loop only
            collects it (readings up to one control period older; the cycle does not wait
            for a round trip).
    """

    endpoint: str
    security: OpcUaSecurity
    namespace_uri: str = BR_PV_NAMESPACE_URI
    nodes: OpcUaNodeMap = field(default_factory=OpcUaNodeMap)
    slot_count: int = 7
    request_timeout_s: float = 0.05
    connect_timeout_s: float = 15.0
    reconnect_interval_s: float = 1.0
    prefetch_read: bool = True


class _EventLoopThread:
    """An asyncio event loop in a daemon thread, for a synchronous caller."""

    def __init__(self, name: str) -> None:
        self.loop = asyncio.new_event_loop()
        self._thread = threading.Thread(target=self.loop.run_forever, name=name, daemon=True)
        self._thread.start()

    def run(self, coro: Coroutine[Any, Any, Any], timeout_s: float) -> Any:
        future = asyncio.run_coroutine_threadsafe(coro, self.loop)
        try:
            return future.result(timeout_s)
        except concurrent.futures.TimeoutError:
            future.cancel()
            raise

    def submit(self, coro: Coroutine[Any, Any, Any]) -> concurrent.futures.Future:
        return asyncio.run_coroutine_threadsafe(coro, self.loop)

    def stop(self) -> None:
        self.loop.call_soon_threadsafe(self.loop.stop)
        self._thread.join(timeout=2.0)
        if not self._thread.is_alive():
            self.loop.close()


class _StatusHandler:
    """Keeps the latest status and alarm values the subscription delivers."""

    def __init__(self, status_node: object, alarm_node: object) -> None:
        self._status_node = status_node
        self._alarm_node = alarm_node
        self.status: int = STATUS_OK
        self.alarm: str = ""

    def datachange_notification(self, node: object, val: object, data: object) -> None:
        if node == self._status_node:
            self.status = int(val) if val is not None else STATUS_OK
        elif node == self._alarm_node:
            self.alarm = str(val or "")


@dataclass
class _Session:
    client: Any
    read_nodes: list
    write_nodes: list
    write_ids: list[str]
    status: _StatusHandler | None


class OpcUaLink(ChainLink):
    """A batched OPC UA connection to one PLC.

    Only the slots in use are read and written (each node costs the Read about 0.7 ms of
    asyncua encoding on a loaded machine).

    Args:
        settings: Endpoint, security, node map, timeouts.
        pressure_limit_bar: The regulators' working maximum [bar].
        used_slots: Slots modules are attached to (``None``: all).
    """

    def __init__(self, settings: OpcUaSettings, pressure_limit_bar: float,
                 used_slots: tuple[int, ...] | None = None) -> None:
        super().__init__(settings.endpoint, settings.slot_count, pressure_limit_bar,
                         used_slots)
        self.settings = settings
        self._loop: _EventLoopThread | None = None
        self._session: _Session | None = None
        self._reconnecting: concurrent.futures.Future | None = None
        self._pending_write: tuple[concurrent.futures.Future, list] | None = None
        self._prefetch: tuple[concurrent.futures.Future, _Session, float] | None = None
        self.reconnects = 0

    # -- ChainLink hooks ---------------------------------------------------------------------
    def open(self) -> None:
        """Connect a new client (the previous one, if any, is dropped first)."""
        self.close()
        self._loop = _EventLoopThread(f"opcua-{self.name}")
        self._session = self._connect_blocking()

    def close(self) -> None:
        """Disconnect and stop the client's event loop."""
        if self._loop is None:
            return
        if self._reconnecting is not None:
            self._reconnecting.cancel()
            self._reconnecting = None
        self._check_pending_write()   # let the last setpoints (a safe state) arrive
        if self._prefetch is not None:
            self._prefetch[0].cancel()
            self._prefetch = None
        session, self._session = self._session, None
        if session is not None:
            try:
                self._loop.run(session.client.disconnect(), 2.0)
            except Exception:   # noqa: BLE001 - the server may be gone; we are closing anyway
                pass
        self._loop.stop()
        self._loop = None

    def exchange_read(self) -> LinkSnapshot:
        """One Read of every slot's tilts and readbacks.

        With :attr:`OpcUaSettings.prefetch_read` the Read was already sent right after the
        previous cycle's Write and is only collected here (its values are those of the
        PLC's task cycle after that Write, up to one control period older than a Read sent
        now); otherwise it is sent and waited for now.
        """
        self._check_pending_write()
        session = self._live_session()
        used, n = self.used_slots, len(self.used_slots)
        prefetched, self._prefetch = self._prefetch, None
        try:
            if prefetched is not None and prefetched[1] is session:
                future, _, issued_s = prefetched
                try:
                    values = future.result(self.settings.request_timeout_s)
                except concurrent.futures.TimeoutError:
                    future.cancel()
                    raise
            else:
                issued_s = self.now_s()
                values = self._loop.run(session.client.read_attributes(session.read_nodes),
                                        self.settings.request_timeout_s)
        except Exception as exc:   # noqa: BLE001 - asyncua raises many kinds on a lost link
            self._dropped(exc)
            raise CommunicationError(self.name, f"read failed: {_describe(exc)}") from exc
        numbers = np.empty(len(values))
        for i, dv in enumerate(values):
            if dv.StatusCode is not None and not dv.StatusCode.is_good():
                raise CommunicationError(self.name, f"read of {session.read_nodes[i].nodeid} "
                                                    f"returned {dv.StatusCode.name}")
            numbers[i] = np.nan if dv.Value is None or dv.Value.Value is None \
                else float(dv.Value.Value)
        if session.status is not None and session.status.status != STATUS_OK:
            raise CommunicationError(self.name, f"PLC alarm {session.status.status}: "
                                                f"{session.status.alarm or 'no text'}")
        tilts = np.full((self.slot_count, 2), np.nan)
        pressures = np.full((self.slot_count, 3), np.nan)
        tilts[list(used)] = np.radians(numbers[:2 * n].reshape(2, n).T)
        pressures[list(used)] = numbers[2 * n:].reshape(n, 3)
        return LinkSnapshot(issued_s, tilts, pressures)

    def exchange_write(self, setpoints_bar: np.ndarray, mask: np.ndarray) -> None:
        """One Write of the setpoints of the masked slots, not waited for.

        The PLC applies a setpoint at its next task cycle anyway, so the loop does not wait
        for the Write's answer: it is checked at the next exchange (a refused write makes
        that cycle's reads no answer, see :attr:`write_error`), which takes one round trip
        off every cycle.
        """
        from asyncua import ua

        self._check_pending_write()
        session = self._live_session()
        nodes, values = [], []
        for i, slot in enumerate(self.used_slots):
            if not mask[slot]:
                continue
            for b in range(3):
                nodes.append(session.write_nodes[3 * i + b])
                values.append(ua.DataValue(ua.Variant(float(setpoints_bar[slot, b]),
                                                      ua.VariantType.Float)))
        future = self._loop.submit(session.client.write_values(nodes, values, False))
        self._pending_write = (future, nodes)
        if self.settings.prefetch_read and self._prefetch is None:
            self._prefetch = (self._loop.submit(session.client.read_attributes(
                session.read_nodes)), session, self.now_s())

    def _check_pending_write(self) -> None:
        """Record in :attr:`write_error` how the previous Write ended (waits if still open)."""
        pending, self._pending_write = self._pending_write, None
        if pending is None:
            return
        future, nodes = pending
        try:
            results = future.result(self.settings.request_timeout_s)
        except Exception as exc:   # noqa: BLE001 - asyncua raises many kinds on a lost link
            future.cancel()
            self._dropped(exc)
            self.write_error = CommunicationError(self.name,
                                                  f"write failed: {_describe(exc)}")
            return
        for node, status in zip(nodes, results, strict=True):
            if not status.is_good():
                self.write_error = OpcUaWriteRejectedError(self.name, status.name,
                                                           str(node.nodeid))
                return
        self.write_error = None

    # -- connection --------------------------------------------------------------------------
    def _live_session(self) -> _Session:
        if self._session is None:
            self._start_reconnect()
            raise CommunicationError(self.name, "connection lost; reconnecting with a new "
                                                "client")
        return self._session

    def _dropped(self, exc: BaseException) -> None:
        """Forget a session whose transport failed (a timeout alone keeps it)."""
        if isinstance(exc, concurrent.futures.TimeoutError | TimeoutError):
            return
        session, self._session = self._session, None
        if session is not None and self._loop is not None:
            # Close its socket without waiting; the client object is never used again.
            self._loop.loop.call_soon_threadsafe(session.client.disconnect_socket)

    def _start_reconnect(self) -> None:
        if self._loop is None or (self._reconnecting is not None
                                  and not self._reconnecting.done()):
            return
        self._reconnecting = self._loop.submit(self._reconnect_loop())

    async def _reconnect_loop(self) -> None:
        while self._session is None:
            try:
                session = await asyncio.wait_for(self._connect(),
                                                 self.settings.connect_timeout_s)
            except Exception:   # noqa: BLE001 - keep trying until closed
                await asyncio.sleep(self.settings.reconnect_interval_s)
                continue
            self._session = session
            self.write_error = None
            self.reconnects += 1

    def _connect_blocking(self) -> _Session:
        try:
            return self._loop.run(self._connect(), self.settings.connect_timeout_s)
        except concurrent.futures.TimeoutError:
            raise OpcUaConnectError(self.name, f"no connection within "
                                               f"{self.settings.connect_timeout_s} s") from None
        except OpcUaConnectError:
            raise
        except Exception as exc:   # noqa: BLE001 - report any connect failure in one line
            raise OpcUaConnectError(self.name, f"cannot connect: {_describe(exc)}") from None

    async def _connect(self) -> _Session:
        from asyncua import Client, ua

        s = self.settings
        client = Client(s.endpoint, timeout=max(s.request_timeout_s, 1.0))
        await _apply_security(client, s.security, self.name)
        try:
            await client.connect()
        except ua.UaStatusCodeError as exc:
            raise OpcUaConnectError(self.name, f"the server refused the session: "
                                               f"{_describe(exc)}") from None
        try:
            return await self._session_on(client)
        except BaseException:
            await _quiet_disconnect(client)
            raise

    async def _session_on(self, client: Any) -> _Session:
        from asyncua import ua

        s, nodes, used = self.settings, self.settings.nodes, self.used_slots
        namespaces = await client.get_namespace_array()
        if s.namespace_uri not in namespaces:
            raise OpcUaConnectError(self.name, f"namespace '{s.namespace_uri}' not served "
                                               f"(the server has {namespaces})")
        ns = namespaces.index(s.namespace_uri)

        def node(string_id: str) -> Any:
            return client.get_node(ua.NodeId(string_id, ns))

        read_ids = ([nodes.expand(nodes.tilt_x_deg, k) for k in used]
                    + [nodes.expand(nodes.tilt_y_deg, k) for k in used]
                    + [nodes.expand(nodes.pressure_bar, k, b) for k in used
                       for b in range(3)])
        write_ids = [nodes.expand(nodes.pressure_cmd_bar, k, b) for k in used
                     for b in range(3)]
        read_nodes = [node(i) for i in read_ids]
        write_nodes = [node(i) for i in write_ids]
        # Every node must exist: one Read of all of them, naming the first that does not.
        checks = await client.read_attributes(read_nodes + write_nodes)
        for string_id, dv in zip(read_ids + write_ids, checks, strict=True):
            if dv.StatusCode is not None and not dv.StatusCode.is_good():
                raise OpcUaConnectError(self.name, f"node 'ns={ns};s={string_id}': "
                                                   f"{dv.StatusCode.name}")
        status = None
        if nodes.status is not None or nodes.alarm is not None:
            watched = [node(i) for i in (nodes.status, nodes.alarm) if i is not None]
            status = _StatusHandler(node(nodes.status) if nodes.status else None,
                                    node(nodes.alarm) if nodes.alarm else None)
            subscription = await client.create_subscription(50.0, status)
            await subscription.subscribe_data_change(watched)
        return _Session(client, read_nodes, write_nodes, write_ids, status)


async def _apply_security(client: Any, security: OpcUaSecurity, name: str) -> None:
    """Set the client's security policy and user identity."""
    from asyncua import ua
    from asyncua.crypto import security_policies

    if security.policy == SECURITY_NONE:
        warnings.warn(f"OPC UA link {name}: no signing or encryption (security: none)",
                      InsecureLinkWarning, stacklevel=2)
    else:
        client.application_uri = await _application_uri(security.certificate,
                                                        client.application_uri)
        policy = getattr(security_policies, f"SecurityPolicy{security.policy}")
        mode = getattr(ua.MessageSecurityMode, security.mode)
        try:
            await client.set_security(policy, security.certificate, security.private_key,
                                      server_certificate=security.server_certificate, mode=mode)
        except Exception as exc:   # noqa: BLE001 - file or endpoint problems, one line
            raise OpcUaConnectError(name, f"cannot set up {security.policy} "
                                          f"{security.mode}: {_describe(exc)}") from None
    if security.username is not None:
        password = os.environ.get(security.password_env or "")
        if password is None:
            raise OpcUaConnectError(name, f"environment variable '{security.password_env}' "
                                          "(the OPC UA password) is not set")
        client.set_user(security.username)
        client.set_password(password)
    elif security.policy != SECURITY_NONE:
        await client.load_client_certificate(security.certificate)
        await client.load_private_key(security.private_key)


async def _application_uri(certificate: str, default: str) -> str:
    """The application URI a certificate names (the client must present the same one)."""
    from asyncua.crypto import uacrypto
    from cryptography import x509

    try:
        cert = await uacrypto.load_certificate(certificate)
        names = cert.extensions.get_extension_for_class(x509.SubjectAlternativeName)
    except (OSError, ValueError, x509.ExtensionNotFound):
        return default
    uris = names.value.get_values_for_type(x509.UniformResourceIdentifier)
    return uris[0] if uris else default


async def _quiet_disconnect(client: Any) -> None:
    try:
        await client.disconnect()
    except Exception:   # noqa: BLE001 - best effort on a failed connect
        client.disconnect_socket()


def _describe(exc: BaseException) -> str:
    """One line for an asyncua / socket exception."""
    text = str(exc).strip().splitlines()
    first = text[0] if text else ""
    return f"{type(exc).__name__}: {first}" if first else type(exc).__name__
