"""A simulated PLC in a child process, for commands that drive the twin through a protocol.

:func:`simulated_plc` starts ``cascade plc-sim`` on free loopback ports, waits for its ready
line, yields the chain configuration with every module's adapter pointed at it, and stops the
child however the ``with`` block ends (normally, on an error, on Ctrl-C or SIGTERM turned into
``SystemExit``), so no process is left behind. Over OPC UA the link is secured as a real one
should be: ``Basic256Sha256`` ``SignAndEncrypt`` with certificates generated into a temporary
folder and a random password passed through the environment.
"""

from __future__ import annotations

import contextlib
import logging
import os
import secrets
import socket
import subprocess
import sys
import tempfile
import threading
import time
from collections.abc import Iterator
from pathlib import Path

from pneutrunk.cascade.cli.cmd_plc_sim import READY_PREFIX
from pneutrunk.cascade.config import (
    ChainConfig,
    OpcUaAdapterConfig,
    OpcUaSecurityConfig,
    UdpAdapterConfig,
)
from pneutrunk.cascade.errors import CascadeError

PASSWORD_ENV = "PNEUTRUNK_PLC_PASSWORD"
USER = "cascade"
#: The child compiles the twin's kernels on a fresh machine: allow for it.
READY_TIMEOUT_S = 180.0
#: PLC setpoints per bar of the simulated UDP link (the PLC's integer resolution: 0.01 bar).
UDP_SCALE_PER_BAR = 100.0


class PlcChildError(CascadeError):
    """The simulated PLC did not start (its last line of stderr says why)."""


def free_port(kind: int = socket.SOCK_STREAM) -> int:
    """A port free on loopback now (the OS picks it)."""
    with socket.socket(socket.AF_INET, kind) as sock:
        sock.bind(("127.0.0.1", 0))
        return int(sock.getsockname()[1])


def _free_udp_pair() -> int:
    """A UDP port ``p`` with ``p + 1`` free too (the PLC's setpoint and reading ports)."""
    for _ in range(50):
        port = free_port(socket.SOCK_DGRAM)
        if port >= 65535:
            continue
        with socket.socket(socket.AF_INET, socket.SOCK_DGRAM) as sock:
            try:
                sock.bind(("127.0.0.1", port + 1))
            except OSError:
                continue
        return port
    raise PlcChildError("no two adjacent free UDP ports on loopback")


@contextlib.contextmanager
def simulated_plc(config_argument: str, config: ChainConfig, protocol: str,
                  extra_args: tuple[str, ...] = ()) -> Iterator[ChainConfig]:
    """Serve the twin of ``config`` over ``protocol`` in a child process.

    Args:
        config_argument: What the child gets as CONFIG (the YAML path or ``default``).
        config: The loaded configuration.
        protocol: ``opcua`` or ``udp``.
        extra_args: More ``cascade plc-sim`` arguments (fault knobs).

    Yields:
        ``config`` with every module's adapter on the child.

    Raises:
        PlcChildError: If the child does not become ready.
    """
    logging.getLogger("asyncua").setLevel(logging.ERROR)   # its notices are not ours
    with tempfile.TemporaryDirectory(prefix="pneutrunk-plc-") as tmp:
        folder = Path(tmp)
        args = [sys.executable, "-m", "pneutrunk.cascade", "plc-sim", config_argument,
                "--protocol", protocol, *extra_args]
        env = dict(os.environ)
        if protocol == "opcua":
            from pneutrunk.modules.hardware.plc_sim.opcua_server import generate_certificates

            certs = generate_certificates(folder / "pki")
            endpoint = f"opc.tcp://127.0.0.1:{free_port()}"
            password = secrets.token_urlsafe(16)
            env[PASSWORD_ENV] = password
            args += ["--endpoint", endpoint, "--certificate", str(certs.server_certificate),
                     "--private-key", str(certs.server_key), "--user", USER,
                     "--password-env", PASSWORD_ENV]
            entry = OpcUaAdapterConfig(
                kind="opcua", endpoint=endpoint, security=OpcUaSecurityConfig(
                    policy="Basic256Sha256", mode="SignAndEncrypt",
                    certificate=str(certs.client_certificate),
                    private_key=str(certs.client_key),
                    server_certificate=str(certs.server_certificate),
                    username=USER, password_env=PASSWORD_ENV))
        else:
            plc_port, pc_port = _free_udp_pair(), free_port(socket.SOCK_DGRAM)
            password = None
            args += ["--port", str(plc_port), "--pc-port", str(pc_port)]
            entry = UdpAdapterConfig(kind="udp", plc_address="127.0.0.1", plc_port=plc_port,
                                     plc_reading_port=plc_port + 1, pc_address="127.0.0.1",
                                     pc_port=pc_port, scale_per_bar=UDP_SCALE_PER_BAR)
        stderr_path = folder / "plc-sim.stderr"
        with open(stderr_path, "wb") as stderr:
            child = subprocess.Popen(args, stdout=subprocess.PIPE, stderr=stderr, env=env,
                                     start_new_session=True)
        try:
            _wait_ready(child, stderr_path)
            previous = os.environ.get(PASSWORD_ENV)
            if password is not None:
                os.environ[PASSWORD_ENV] = password
            try:
                yield config.model_copy(update={"modules": tuple(
                    m.model_copy(update={"adapter": entry}) for m in config.modules)})
            finally:
                if password is not None:
                    if previous is None:
                        os.environ.pop(PASSWORD_ENV, None)
                    else:
                        os.environ[PASSWORD_ENV] = previous
        finally:
            stop_child(child)


def _wait_ready(child: subprocess.Popen, stderr_path: Path) -> None:
    """Block until the child prints its ready line; raise if it exits or takes too long."""
    line: list[bytes] = []
    reader = threading.Thread(target=lambda: line.append(child.stdout.readline()),
                              daemon=True)
    reader.start()
    deadline = time.monotonic() + READY_TIMEOUT_S
    while reader.is_alive() and time.monotonic() < deadline:
        reader.join(0.1)
        if child.poll() is not None and reader.is_alive():
            break
    text = line[0].decode(errors="replace").strip() if line else ""
    if text.startswith(READY_PREFIX):
        return
    lines = stderr_path.read_text(errors="replace").strip().splitlines()
    why = lines[-1] if lines else (f"exit code {child.poll()}" if child.poll() is not None
                                   else f"not ready within {READY_TIMEOUT_S:.0f} s")
    raise PlcChildError(f"the simulated PLC did not start: {why}")


def stop_child(child: subprocess.Popen, timeout_s: float = 5.0) -> None:
    """Terminate the child (SIGTERM, then SIGKILL) and reap it."""
    if child.poll() is None:
        child.terminate()
        try:
            child.wait(timeout_s)
        except subprocess.TimeoutExpired:
            child.kill()
            child.wait()
    if child.stdout is not None:
        child.stdout.close()
