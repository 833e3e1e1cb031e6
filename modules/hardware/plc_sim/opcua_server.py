"""The simulated PLC over OPC UA: an asyncua server with a B&R-style address space.

Process variables live in the namespace ``http://br-automation.com/OpcUa/PLC/PV/`` under
B&R-style string ids built from the same
:class:`~pneutrunk.modules.hardware.opcua.OpcUaNodeMap` the client uses. As a B&R PLC does, it
serves each PLC array both as one node (``::AsGlobalPV:pressure_cmd_bar``, ValueRank 1, REAL)
and as a node per element (``::AsGlobalPV:pressure_cmd_bar[0]``), so a client may use either
layout; both address the same process image. Another namespace is registered first, so the
index is not the first free one and a client that hard-codes it fails.

Security as configured: ``Basic256Sha256`` (SignAndEncrypt and Sign) with the server's
certificate, and username/password users and/or trusted client certificates; or no security
at all. The task (:class:`~pneutrunk.modules.hardware.plc_sim.twin_task.PlcTwin`) runs every
10 ms on the server's event loop, reading the command nodes and writing the reading nodes
directly in the address space.
"""

from __future__ import annotations

import asyncio
import time
from collections.abc import Callable
from dataclasses import dataclass, field
from pathlib import Path

import numpy as np

from pneutrunk.modules.hardware.opcua import BR_PV_NAMESPACE_URI, STATUS_OK, OpcUaNodeMap
from pneutrunk.modules.hardware.plc_sim.twin_task import TASK_PERIOD_S, PlcTwin

#: The application URI the framework's OPC UA client presents (its certificate names it).
CLIENT_APPLICATION_URI = "urn:pneutrunk:cascade"
SERVER_APPLICATION_URI = "urn:pneutrunk:plc-sim"
#: A namespace registered before the PV namespace so its index is not a guessable constant.
DECOY_NAMESPACE_URI = "urn:pneutrunk:plc-sim:system"


@dataclass(frozen=True)
class CertificateFiles:
    """Self-signed certificates and keys for a server and a client.

    Attributes:
        server_certificate: Server certificate (DER).
        server_key: Server private key (PEM).
        client_certificate: Client certificate (DER).
        client_key: Client private key (PEM).
    """

    server_certificate: Path
    server_key: Path
    client_certificate: Path
    client_key: Path


def generate_certificates(folder: Path, host: str = "localhost") -> CertificateFiles:
    """Generate a server and a client certificate into ``folder`` (asyncua's helpers)."""
    from asyncua.crypto.cert_gen import setup_self_signed_certificate
    from cryptography.x509.oid import ExtendedKeyUsageOID

    folder = Path(folder)
    folder.mkdir(parents=True, exist_ok=True)
    files = CertificateFiles(folder / "server_cert.der", folder / "server_key.pem",
                             folder / "client_cert.der", folder / "client_key.pem")

    async def make() -> None:
        await setup_self_signed_certificate(
            files.server_key, files.server_certificate, SERVER_APPLICATION_URI, host,
            [ExtendedKeyUsageOID.SERVER_AUTH, ExtendedKeyUsageOID.CLIENT_AUTH],
            {"commonName": "pneutrunk plc-sim"})
        await setup_self_signed_certificate(
            files.client_key, files.client_certificate, CLIENT_APPLICATION_URI, host,
            [ExtendedKeyUsageOID.CLIENT_AUTH], {"commonName": "pneutrunk cascade"})

    asyncio.run(make())
    return files


@dataclass(frozen=True)
class OpcUaServerSettings:
    """How the simulated PLC serves.

    Attributes:
        endpoint: URL to listen on, e.g. ``opc.tcp://127.0.0.1:4840``.
        nodes: Node id templates (the client's).
        secure: Serve only ``Basic256Sha256`` (needs ``certificate`` and ``private_key``);
            False serves without security.
        certificate: Server certificate file.
        private_key: Server key file.
        users: ``{username: password}`` accepted; empty with no trusted certificates
            accepts anyone.
        trusted_client_certificates: Client certificates accepted as user identities.
    """

    endpoint: str
    nodes: OpcUaNodeMap = field(default_factory=OpcUaNodeMap)
    secure: bool = False
    certificate: Path | None = None
    private_key: Path | None = None
    users: dict[str, str] = field(default_factory=dict)
    trusted_client_certificates: tuple[Path, ...] = ()


def _user_manager(settings: OpcUaServerSettings):
    """A user manager accepting the configured passwords and client certificates."""
    from asyncua.crypto import uacrypto
    from asyncua.crypto.permission_rules import User, UserRole
    from asyncua.server.user_managers import UserManager

    trusted = [uacrypto.der_from_x509(uacrypto.x509_from_der(p.read_bytes()))
               for p in settings.trusted_client_certificates]
    open_to_all = not settings.users and not trusted

    class PlcUsers(UserManager):
        def get_user(self, iserver, username=None, password=None, certificate=None):
            if open_to_all:
                return User(role=UserRole.User)
            if username is not None:
                ok = settings.users.get(username) == password
                return User(role=UserRole.User, name=username) if ok else None
            if certificate is None:
                return None
            der = certificate if isinstance(certificate, bytes) else \
                uacrypto.der_from_x509(certificate)
            if der in trusted:
                return User(role=UserRole.User, name="certificate")
            return None

    return PlcUsers()


async def serve_opcua(twin: PlcTwin, settings: OpcUaServerSettings,
                      ready: Callable[[str], None] | None = None) -> str:
    """Serve ``twin`` until its exit fault fires (or the task is cancelled).

    Args:
        twin: The PLC task.
        settings: Endpoint, node map, security, users.
        ready: Called with the endpoint once the server accepts connections.

    Returns:
        Why serving ended.
    """
    from asyncua import Server, ua

    server = Server(user_manager=_user_manager(settings))
    await server.init()
    server.set_endpoint(settings.endpoint)
    server.set_server_name("pneutrunk plc-sim")
    await server.set_application_uri(SERVER_APPLICATION_URI)
    if settings.secure:
        if settings.certificate is None or settings.private_key is None:
            raise ValueError("a secure server needs a certificate and a private key")
        await server.load_certificate(str(settings.certificate))
        await server.load_private_key(str(settings.private_key))
        server.set_security_policy([ua.SecurityPolicyType.Basic256Sha256_SignAndEncrypt,
                                    ua.SecurityPolicyType.Basic256Sha256_Sign])
    else:
        server.set_security_policy([ua.SecurityPolicyType.NoSecurity])
    await server.register_namespace(DECOY_NAMESPACE_URI)
    ns = await server.register_namespace(BR_PV_NAMESPACE_URI)
    folder = await server.nodes.objects.add_folder(ua.NodeId("PLC", ns), "PLC")
    nodes, slots = settings.nodes, twin.slot_count

    async def variable(string_id: str, value: object, kind: ua.VariantType,
                       writable: bool = False):
        node = await folder.add_variable(ua.NodeId(string_id, ns),
                                         ua.QualifiedName(string_id, ns),
                                         ua.Variant(value, kind))
        if writable:
            await node.set_writable()
        return node.nodeid

    async def array(string_id: str, length: int, writable: bool = False):
        """A REAL array variable (ValueRank 1), as B&R serves a PLC array."""
        node = await folder.add_variable(ua.NodeId(string_id, ns),
                                         ua.QualifiedName(string_id, ns),
                                         ua.Variant([0.0] * length, ua.VariantType.Float))
        await node.write_value_rank(ua.ValueRank.OneDimension)
        await node.write_array_dimensions([length])
        if writable:
            await node.set_writable()
        return node.nodeid

    # Written setpoints land in the PLC's input image (the task reads it every cycle).
    commands = np.zeros(3 * slots)
    # Readings are served from the latest process image when a client reads them (no
    # per-cycle writes into the address space: they cost the task ~2.5 ms per cycle).
    current = {"image": twin.image}
    channels = [(k, b) for k in range(slots) for b in range(3)]

    def served(value_of: Callable[[], float | list[float]]):
        """A read callback serving the current process image (element or whole array)."""
        def callback(nodeid, attr):
            return ua.DataValue(ua.Variant(value_of(), ua.VariantType.Float))
        return callback

    def command_setter(first: int, count: int):
        def setter(nodedata, attr, datavalue) -> None:
            value = np.asarray(datavalue.Value.Value, dtype=float).reshape(-1)
            if value.size != count:   # the whole request is refused (a ServiceFault)
                raise ua.uaerrors.BadTypeMismatch()
            commands[first:first + count] = value
            twin.mark_commanded()
        return setter

    cmd = []   # every setpoint node: element nodes and the array node
    for i, (k, b) in enumerate(channels):
        node_id = await variable(nodes.expand(nodes.pressure_cmd_bar, k, b), 0.0,
                                 ua.VariantType.Float, True)
        server.set_attribute_value_setter(node_id, command_setter(i, 1))
        server.set_attribute_value_callback(node_id, served(lambda i=i: float(commands[i])))
        cmd.append(node_id)
    for k, b in channels:
        node_id = await variable(nodes.expand(nodes.pressure_bar, k, b), 0.0,
                                 ua.VariantType.Float)
        server.set_attribute_value_callback(
            node_id, served(lambda k=k, b=b: float(current["image"].pressures_bar[k, b])))
    for k in range(slots):
        for axis, template in enumerate((nodes.tilt_x_deg, nodes.tilt_y_deg)):
            node_id = await variable(nodes.expand(template, k), 0.0, ua.VariantType.Float)
            server.set_attribute_value_callback(
                node_id, served(lambda k=k, a=axis: float(current["image"].tilts_deg[k, a])))
    arrays = {"pressure_bar": lambda: current["image"].pressures_bar.reshape(-1).tolist(),
              "tilt_x_deg": lambda: current["image"].tilts_deg[:, 0].tolist(),
              "tilt_y_deg": lambda: current["image"].tilts_deg[:, 1].tolist()}
    for name, value_of in arrays.items():
        if nodes.array_id(name) is not None:
            node_id = await array(nodes.array_id(name), len(value_of()))
            server.set_attribute_value_callback(node_id, served(value_of))
    if nodes.array_id("pressure_cmd_bar") is not None:
        node_id = await array(nodes.array_id("pressure_cmd_bar"), commands.size, True)
        server.set_attribute_value_setter(node_id, command_setter(0, commands.size))
        server.set_attribute_value_callback(node_id, served(lambda: commands.tolist()))
        cmd.append(node_id)
    if nodes.status:   # the simulated PLC never raises an alarm of its own
        await variable(nodes.status, STATUS_OK, ua.VariantType.Int32)
    if nodes.alarm:
        await variable(nodes.alarm, "", ua.VariantType.String)

    rejecting = False
    async with server:
        if ready is not None:
            ready(settings.endpoint)
        start = time.monotonic()
        try:
            while True:
                if twin.should_exit():
                    return f"exit {twin.fault_clock_s():.2f} s after the first setpoint"
                if not rejecting and twin.writes_rejected():
                    rejecting = True
                    for node_id in cmd:   # the user may read but no longer write them
                        await server.write_attribute_value(
                            node_id, ua.DataValue(ua.Variant(ua.AccessLevel.CurrentRead.mask,
                                                             ua.VariantType.Byte)),
                            ua.AttributeIds.UserAccessLevel)
                if not twin.drop():
                    twin.setpoints_bar = commands.reshape(slots, 3).copy()
                    current["image"] = twin.tick()
                else:
                    twin.tick()   # a lost I/O cycle: the image is not exchanged
                due = start + twin.cycles * TASK_PERIOD_S
                await asyncio.sleep(max(0.0, due - time.monotonic()))
        except asyncio.CancelledError:
            return "cancelled"
