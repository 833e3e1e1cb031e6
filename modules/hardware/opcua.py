"""OPC UA link to a PLC (a B&R PLC's process variables) with ``asyncua``.

One :class:`OpcUaLink` per PLC serves every module on it (:mod:`~pneutrunk.modules.hardware.link`):
per control cycle one batched Read of every module's tilts and pressure readbacks and one
batched Write of every module's setpoints; a subscription only for the PLC's status and alarm
variables, whose publish interval would be too slow and too late for the cyclic data.

Node ids are B&R-style strings, written as templates in the YAML (:class:`OpcUaNodeMap`):
``::AsGlobalPV:pressure_cmd_bar[{channel}]`` names element ``channel`` of the PLC array
``::AsGlobalPV:pressure_cmd_bar``. A B&R PLC serves both the array node (ValueRank 1) and a
node per element; with ``layout: arrays`` (the default) the link reads three array nodes and
writes one per cycle, with ``layout: elements`` one node per value (35 read and 21 written
for seven modules, about ten times the encoding work on both ends). The namespace index is
looked up from the namespace URI (B&R: ``http://br-automation.com/OpcUa/PLC/PV/``) at every
connect, since it differs between PLC firmware versions.

The run loop is synchronous (100 Hz), and so is the link: the asyncua client's event loop
runs in the caller's thread, only inside the link's calls (:class:`_CallerLoop`). Each cycle's
Write, and the next cycle's Read sent with it, are on the wire when the write returns; their
answers wait in the socket and are taken at the next cycle's start, with a timeout. No thread
hop: with a loop thread, every cycle paid a wake-up and a GIL hand-over at each end (measured
at load 6: 0.4 ms median, 3.4 ms p90 from the hand-over to the first request's encoding),
and the answers waited for the GIL behind the caller's own computations. The client's
background work (keep-alive probe, channel renewal, status subscription, reconnect) runs in
those same calls, 100 times a second. The request parameters are built once per connection.
A dropped transport is never reused (a reused asyncua client can hang): a new client is
made, step by step in the following calls, and exchanges fail with
:class:`~pneutrunk.modules.hardware.adapter.CommunicationError` until it is connected. The link
therefore must not be called from a thread that runs an asyncio event loop itself.

Security: ``Basic256Sha256`` with ``SignAndEncrypt`` (or ``Sign``), the client's application
certificate and key, and a username/password (the password from an environment variable,
never from the YAML) or the certificate as the user identity. No security at all must be
asked for explicitly (``policy="none"``) and warns at every connect.
"""

from __future__ import annotations

import asyncio
import os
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


#: How the cyclic values are addressed: one node per PLC array, or one per element.
NODE_LAYOUTS = ("arrays", "elements")
#: The index each cyclic template ends with when its PLC variable is an array.
ARRAY_INDEX = {"pressure_cmd_bar": "channel", "pressure_bar": "channel",
               "tilt_x_deg": "module", "tilt_y_deg": "module"}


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
        layout: ``"arrays"``: the four cyclic templates end in ``[{channel}]`` (pressures) or
            ``[{module}]`` (tilts) and the link exchanges the array nodes they are elements
            of (the id without that subscript); ``"elements"``: one node per value.
    """

    pressure_cmd_bar: str = "::AsGlobalPV:pressure_cmd_bar[{channel}]"
    pressure_bar: str = "::AsGlobalPV:pressure_bar[{channel}]"
    tilt_x_deg: str = "::AsGlobalPV:tilt_x_deg[{module}]"
    tilt_y_deg: str = "::AsGlobalPV:tilt_y_deg[{module}]"
    status: str | None = "::AsGlobalPV:plc_status"
    alarm: str | None = "::AsGlobalPV:plc_alarm"
    layout: str = "arrays"

    def __post_init__(self) -> None:
        if self.layout not in NODE_LAYOUTS:
            raise ValueError(f"node layout '{self.layout}': expected one of "
                             f"{', '.join(NODE_LAYOUTS)}")
        if self.layout == "arrays":
            for name, index in ARRAY_INDEX.items():
                if self.array_id(name) is None:
                    raise ValueError(f"{name} '{getattr(self, name)}': layout 'arrays' needs "
                                     f"the array's id followed by '[{{{index}}}]' (or "
                                     "layout 'elements')")

    @staticmethod
    def expand(template: str, module: int, bellows: int = 0) -> str:
        """The node id string of ``template`` for one module (and bellows)."""
        return template.format(module=module, bellows=bellows, channel=3 * module + bellows)

    def array_id(self, name: str) -> str | None:
        """The id of the PLC array whose elements the cyclic template ``name`` names.

        ``::AsGlobalPV:pressure_bar[{channel}]`` is element ``channel`` of
        ``::AsGlobalPV:pressure_bar`` (B&R's naming); ``None`` if the template is not of that
        form.
        """
        template, subscript = getattr(self, name), f"[{{{ARRAY_INDEX[name]}}}]"
        if not template.endswith(subscript):
            return None
        base = template[:-len(subscript)]
        return base if base and "{" not in base else None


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


class _CallerLoop:
    """An asyncio event loop run by a synchronous caller, only inside its calls (no thread).

    Between calls nothing runs: arriving answers wait in the socket's buffer, and timers that
    fall due are served at the next call (asyncio serves a socket's data before the timers
    due in the same pass, so a late call does not turn an arrived answer into a timeout).
    """

    def __init__(self) -> None:
        self.loop = asyncio.new_event_loop()

    def run(self, coro: Coroutine[Any, Any, Any], timeout_s: float) -> Any:
        """Run ``coro`` to its end; after ``timeout_s`` cancel it and raise TimeoutError."""
        return self.loop.run_until_complete(asyncio.wait_for(coro, timeout_s))

    def start(self, coro: Coroutine[Any, Any, Any]) -> asyncio.Task:
        """Start ``coro`` and run it up to its first wait (a request is sent by then)."""
        task = self.loop.create_task(coro)
        self.pump()
        return task

    def pump(self) -> None:
        """Serve what is ready now (arrived data, due timers, started tasks); no waiting."""
        self.loop.run_until_complete(asyncio.sleep(0))

    def wait(self, tasks: list[asyncio.Task], timeout_s: float) -> bool:
        """Serve the loop until ``tasks`` are done or ``timeout_s`` passed; all done?"""
        self.loop.run_until_complete(asyncio.wait(tasks, timeout=timeout_s))
        return all(task.done() for task in tasks)

    def cancel(self, tasks: list[asyncio.Task]) -> None:
        """Cancel ``tasks`` and let them end (their exceptions retrieved)."""
        for task in tasks:
            task.cancel()
        if tasks:
            self.loop.run_until_complete(asyncio.gather(*tasks, return_exceptions=True))

    def stop(self) -> None:
        """Cancel what still runs (the client's background tasks) and close the loop."""
        try:
            self.cancel([t for t in asyncio.all_tasks(self.loop) if not t.done()])
        finally:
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
class _CyclicNodes:
    """The cycle's requests on one connection, prepared at connect (the nodes never change).

    Attributes:
        read: The Read of every cyclic reading (array nodes or element nodes).
        read_ids: ``ns=N;s=...`` of each node read, for messages.
        read_lengths: Values each node read holds (1 for an element node).
        pick: Positions in the concatenated read values of the used slots' ``alpha_x``,
            then ``alpha_y``, then bellows pressures (slot-major).
        command_id: The setpoint array node (layout ``arrays``), else ``None``.
        command_ids: Element setpoint nodes, ``[slot][bellows]`` (layout ``elements``).
        command_image: The setpoint array as last sent (layout ``arrays``): a Write sends
            it whole, so slots not written this time keep what they had.
    """

    read: Any
    read_ids: list[str]
    read_lengths: list[int]
    pick: np.ndarray
    command_id: Any = None
    command_ids: dict[int, list[Any]] = field(default_factory=dict)
    command_image: np.ndarray | None = None


@dataclass
class _Session:
    client: Any
    cyclic: _CyclicNodes
    status: _StatusHandler | None
    namespace: int


@dataclass(frozen=True)
class _CycleResult:
    """What one cycle's job brought back: the Write's statuses and the prefetched Read.

    Attributes:
        write: Status codes of the written nodes, or why the Write failed.
        read: DataValues of the Read sent with it (``None``: not sent), or why it failed.
    """

    write: list | BaseException
    read: list | BaseException | None


@dataclass(frozen=True)
class _InFlight:
    """The cycle's requests on the wire: the Write and (prefetching) the next cycle's Read."""

    write: asyncio.Task
    read: asyncio.Task | None
    session: _Session
    written: tuple[str, ...]
    read_issued_s: float | None

    def tasks(self) -> list[asyncio.Task]:
        return [self.write] if self.read is None else [self.write, self.read]

    def result(self) -> _CycleResult:
        """How the (finished or cancelled) requests ended."""
        return _CycleResult(_outcome(self.write),
                            None if self.read is None else _outcome(self.read))


@dataclass(frozen=True)
class _Prefetched:
    """A Read sent with the previous Write, collected at this cycle's start."""

    session: _Session
    values: list | BaseException
    issued_s: float


class OpcUaLink(ChainLink):
    """A batched OPC UA connection to one PLC.

    Only the slots in use are read and written in layout ``elements`` (each node costs the
    Read encoding work on both ends); layout ``arrays`` reads the whole arrays.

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
        self._loop: _CallerLoop | None = None
        self._session: _Session | None = None
        self._reconnecting: asyncio.Task | None = None
        self._in_flight: _InFlight | None = None
        self._prefetched: _Prefetched | None = None
        self.reconnects = 0

    # -- ChainLink hooks ---------------------------------------------------------------------
    def open(self) -> None:
        """Connect a new client (the previous one, if any, is dropped first)."""
        self.close()
        self._loop = _CallerLoop()
        self._session = self._connect_blocking()

    def close(self) -> None:
        """Disconnect and stop the client's event loop."""
        if self._loop is None:
            return
        if self._reconnecting is not None:
            self._loop.cancel([self._reconnecting])
            self._reconnecting = None
        self._settle()   # let the last setpoints (a safe state) arrive
        self._prefetched = None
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

        With :attr:`OpcUaSettings.prefetch_read` the Read was already sent with the previous
        cycle's Write and is only collected here (its values are those of the PLC's task
        cycle after that Write, up to one control period older than a Read sent now);
        otherwise it is sent and waited for now.
        """
        self._settle()
        session = self._live_session()
        prefetched, self._prefetched = self._prefetched, None
        try:
            if prefetched is not None and prefetched.session is session:
                issued_s, values = prefetched.issued_s, prefetched.values
                if isinstance(values, BaseException):
                    raise values
            else:
                issued_s = self.now_s()
                values = self._loop.run(session.client.uaclient.read(session.cyclic.read),
                                        self.settings.request_timeout_s)
        except Exception as exc:   # noqa: BLE001 - asyncua raises many kinds on a lost link
            self._dropped(exc)
            raise CommunicationError(self.name, f"read failed: {_describe(exc)}") from exc
        numbers = self._numbers(session.cyclic, values)
        if session.status is not None and session.status.status != STATUS_OK:
            raise CommunicationError(self.name, f"PLC alarm {session.status.status}: "
                                                f"{session.status.alarm or 'no text'}")
        used, n = self.used_slots, len(self.used_slots)
        tilts = np.full((self.slot_count, 2), np.nan)
        pressures = np.full((self.slot_count, 3), np.nan)
        tilts[list(used)] = np.radians(numbers[:2 * n].reshape(2, n).T)
        pressures[list(used)] = numbers[2 * n:].reshape(n, 3)
        return LinkSnapshot(issued_s, tilts, pressures)

    def _numbers(self, cyclic: _CyclicNodes, values: list) -> np.ndarray:
        """The used slots' readings, in :attr:`_CyclicNodes.pick` order, from a Read's values."""
        parts = []
        for node_id, length, dv in zip(cyclic.read_ids, cyclic.read_lengths, values,
                                       strict=True):
            if dv.StatusCode is not None and not dv.StatusCode.is_good():
                raise CommunicationError(self.name, f"read of {node_id} returned "
                                                    f"{dv.StatusCode.name}")
            value = None if dv.Value is None else dv.Value.Value
            if value is None:   # an empty value is no reading: NaN, the safety layer's case
                parts.append(np.full(length, np.nan))
                continue
            part = np.asarray(value, dtype=float).reshape(-1)
            if part.size != length:
                raise CommunicationError(self.name, f"read of {node_id}: {part.size} values, "
                                                    f"{length} at connect")
            parts.append(part)
        return np.concatenate(parts)[cyclic.pick]

    def exchange_write(self, setpoints_bar: np.ndarray, mask: np.ndarray) -> None:
        """One Write of the setpoints of the masked slots, not waited for.

        The PLC applies a setpoint at its next task cycle anyway, so the loop does not wait
        for the Write's answer: it is checked at the next exchange (a refused write makes
        that cycle's reads no answer, see :attr:`write_error`), which takes one round trip
        off every cycle. The next cycle's Read goes in the same job
        (:attr:`OpcUaSettings.prefetch_read`).
        """
        self._settle()
        session = self._live_session()
        params, written = self._write_parameters(session, setpoints_bar, mask)
        prefetch = self.settings.prefetch_read and self._prefetched is None
        uaclient = session.client.uaclient
        # Both tasks are started before the loop runs, so both requests leave in this pump.
        write = self._loop.loop.create_task(uaclient.write(params))
        read = (self._loop.loop.create_task(uaclient.read(session.cyclic.read)) if prefetch
                else None)
        self._loop.pump()
        self._in_flight = _InFlight(write, read, session, written,
                                    self.now_s() if prefetch else None)

    def _write_parameters(self, session: _Session, setpoints_bar: np.ndarray,
                          mask: np.ndarray) -> tuple[Any, tuple[str, ...]]:
        """The Write of the masked slots' setpoints, and the ids of the nodes it writes."""
        from asyncua import ua

        cyclic, ns = session.cyclic, session.namespace
        params = ua.WriteParameters()
        if cyclic.command_image is not None:
            for slot in self.used_slots:
                if mask[slot]:
                    cyclic.command_image[3 * slot:3 * slot + 3] = setpoints_bar[slot]
            params.NodesToWrite.append(_write_value(cyclic.command_id,
                                                    cyclic.command_image.tolist()))
            return params, (_node_text(ns, cyclic.command_id),)
        written = []
        for slot in self.used_slots:
            if mask[slot]:
                for b, node_id in enumerate(cyclic.command_ids[slot]):
                    params.NodesToWrite.append(_write_value(node_id,
                                                            float(setpoints_bar[slot, b])))
                    written.append(_node_text(ns, node_id))
        return params, tuple(written)

    def _settle(self) -> None:
        """Collect the job in flight: record how its Write ended, keep its Read.

        Waits for it if it is still open (at most one request timeout).
        """
        job, self._in_flight = self._in_flight, None
        if job is None:
            return
        if self._loop.wait(job.tasks(), self.settings.request_timeout_s):
            result = job.result()
        else:
            self._loop.cancel(job.tasks())
            late = TimeoutError(f"no answer within {self.settings.request_timeout_s} s")
            result = _CycleResult(late, late if job.read is not None else None)
        if job.read_issued_s is not None:
            self._prefetched = _Prefetched(job.session, result.read, job.read_issued_s)
        if isinstance(result.write, BaseException):
            self._dropped(result.write)
            self.write_error = CommunicationError(self.name,
                                                  f"write failed: {_describe(result.write)}")
            return
        for index, status in enumerate(result.write):
            if not status.is_good():
                node = job.written[min(index, len(job.written) - 1)]
                self.write_error = OpcUaWriteRejectedError(self.name, status.name, node)
                return
        self.write_error = None

    # -- connection --------------------------------------------------------------------------
    def _live_session(self) -> _Session:
        if self._session is None:
            self._start_reconnect()   # or take its next steps
        if self._session is None:
            raise CommunicationError(self.name, "connection lost; reconnecting with a new "
                                                "client")
        return self._session

    def _dropped(self, exc: BaseException) -> None:
        """Forget a session whose transport failed (a timeout alone keeps it)."""
        if isinstance(exc, TimeoutError):
            return
        session, self._session = self._session, None
        if session is not None and self._loop is not None:
            # Close its socket without waiting; the client object is never used again.
            session.client.disconnect_socket()
            self._loop.pump()

    def _start_reconnect(self) -> None:
        """Start connecting a new client, or serve the steps of the one under way."""
        if self._loop is None:
            return
        if self._reconnecting is not None and not self._reconnecting.done():
            self._loop.pump()
            return
        self._reconnecting = self._loop.start(self._reconnect_loop())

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
        except TimeoutError:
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

        s, nodes = self.settings, self.settings.nodes
        namespaces = await client.get_namespace_array()
        if s.namespace_uri not in namespaces:
            raise OpcUaConnectError(self.name, f"namespace '{s.namespace_uri}' not served "
                                               f"(the server has {namespaces})")
        ns = namespaces.index(s.namespace_uri)
        if nodes.layout == "arrays":
            cyclic = await self._array_nodes(client, ns)
        else:
            cyclic = await self._element_nodes(client, ns)
        status = None
        if nodes.status is not None or nodes.alarm is not None:
            watched = [client.get_node(ua.NodeId(i, ns)) for i in (nodes.status, nodes.alarm)
                       if i is not None]
            status = _StatusHandler(
                client.get_node(ua.NodeId(nodes.status, ns)) if nodes.status else None,
                client.get_node(ua.NodeId(nodes.alarm, ns)) if nodes.alarm else None)
            subscription = await client.create_subscription(50.0, status)
            await subscription.subscribe_data_change(watched)
        return _Session(client, cyclic, status, ns)

    async def _checked_values(self, client: Any, ns: int, string_ids: list[str]) -> list:
        """One Read of ``string_ids``' values; the first node that does not answer is named."""
        from asyncua import ua

        values = await client.uaclient.read(_read_parameters(
            [ua.NodeId(i, ns) for i in string_ids]))
        for string_id, dv in zip(string_ids, values, strict=True):
            if dv.StatusCode is not None and not dv.StatusCode.is_good():
                raise OpcUaConnectError(self.name, f"node 'ns={ns};s={string_id}': "
                                                   f"{dv.StatusCode.name}")
        return values

    async def _element_nodes(self, client: Any, ns: int) -> _CyclicNodes:
        """One node per value: the used slots' tilts, readbacks and setpoints."""
        from asyncua import ua

        nodes, used = self.settings.nodes, self.used_slots
        read_ids = ([nodes.expand(nodes.tilt_x_deg, k) for k in used]
                    + [nodes.expand(nodes.tilt_y_deg, k) for k in used]
                    + [nodes.expand(nodes.pressure_bar, k, b) for k in used for b in range(3)])
        write_ids = {k: [nodes.expand(nodes.pressure_cmd_bar, k, b) for b in range(3)]
                     for k in used}
        await self._checked_values(client, ns, read_ids + [i for k in used
                                                           for i in write_ids[k]])
        return _CyclicNodes(
            read=_read_parameters([ua.NodeId(i, ns) for i in read_ids]),
            read_ids=[f"ns={ns};s={i}" for i in read_ids], read_lengths=[1] * len(read_ids),
            pick=np.arange(len(read_ids)),
            command_ids={k: [ua.NodeId(i, ns) for i in ids] for k, ids in write_ids.items()})

    async def _array_nodes(self, client: Any, ns: int) -> _CyclicNodes:
        """Three array nodes read (``alpha_x``, ``alpha_y``, readbacks), one written."""
        from asyncua import ua

        nodes, used = self.settings.nodes, self.used_slots
        names = ("tilt_x_deg", "tilt_y_deg", "pressure_bar", "pressure_cmd_bar")
        ids = [nodes.array_id(name) for name in names]
        values = await self._checked_values(client, ns, ids)
        lengths = []
        for name, string_id, dv in zip(names, ids, values, strict=True):
            value = None if dv.Value is None else dv.Value.Value
            needed = (used[-1] + 1) * (3 if ARRAY_INDEX[name] == "channel" else 1)
            if not isinstance(value, list) or len(value) < needed:
                got = f"{len(value)} values" if isinstance(value, list) else "not an array"
                raise OpcUaConnectError(self.name, f"node 'ns={ns};s={string_id}': {got}, "
                                                   f"slot {used[-1]} needs {needed} "
                                                   "(or layout 'elements')")
            lengths.append(len(value))
        length_x, length_y = lengths[0], lengths[1]
        pick = np.array([k for k in used] + [length_x + k for k in used]
                        + [length_x + length_y + 3 * k + b for k in used for b in range(3)])
        return _CyclicNodes(
            read=_read_parameters([ua.NodeId(i, ns) for i in ids[:3]]),
            read_ids=[f"ns={ns};s={i}" for i in ids[:3]], read_lengths=lengths[:3], pick=pick,
            command_id=ua.NodeId(ids[3], ns),
            command_image=np.asarray(values[3].Value.Value, dtype=float))


def _read_parameters(node_ids: list) -> Any:
    """A Read of the Value attribute of ``node_ids``, built once and sent every cycle."""
    from asyncua import ua

    params = ua.ReadParameters()
    for node_id in node_ids:
        params.NodesToRead.append(ua.ReadValueId(NodeId=node_id,
                                                 AttributeId=ua.AttributeIds.Value))
    return params


def _write_value(node_id: Any, value: float | list[float]) -> Any:
    """A WriteValue of REAL (an OPC UA Float) or an array of them."""
    from asyncua import ua

    return ua.WriteValue(NodeId=node_id, AttributeId=ua.AttributeIds.Value,
                         Value=ua.DataValue(ua.Variant(value, ua.VariantType.Float)))


def _node_text(namespace: int, node_id: Any) -> str:
    return f"ns={namespace};s={node_id.Identifier}"


def _outcome(task: asyncio.Task) -> Any:
    """A finished task's result, or the exception it ended with."""
    if task.cancelled():
        return asyncio.CancelledError()
    return task.exception() or task.result()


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
