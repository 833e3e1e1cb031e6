"""``cascade plc-sim CONFIG --protocol {opcua,udp}``: serve the chain twin as a PLC would.

The twin of CONFIG runs in this process at the PLC's 10 ms task class and is served over OPC UA
(an asyncua server with B&R-style node ids) or the lab's UDP text link, so ``cascade run`` /
``cascade demo`` can drive it through the real protocol. The link settings (node map, ports,
scale) are the first module's adapter entry in CONFIG when it names the protocol, else the
defaults. Fault knobs make it misbehave on purpose. It prints one line
``plc-sim ready <protocol> <address>`` on stdout when it serves, and one line on stderr when it
stops.
"""

from __future__ import annotations

import argparse
import math
import os
import sys
from pathlib import Path

from pneutrunk.cascade.cli import Subcommands

READY_PREFIX = "plc-sim ready"


def register(subparsers: Subcommands) -> None:
    """Add ``plc-sim``."""
    parser = subparsers.add_parser(
        "plc-sim", help="serve the chain twin over OPC UA or the UDP link, as a PLC",
        description="Run the twin of CONFIG at a 10 ms task class and serve it over OPC UA or "
                    "the PneuTrunk UDP text link, with fault knobs for testing the safety "
                    "layer. Exit code 0 when it stops (--exit-after-s, SIGTERM, Ctrl-C), 2 on "
                    "an invalid config or argument.")
    parser.add_argument("config", type=Path,
                        help="chain YAML, or 'default' for the built-in 3 modules")
    parser.add_argument("--protocol", choices=("opcua", "udp"), required=True)
    where = parser.add_mutually_exclusive_group()
    where.add_argument("--endpoint", help="OPC UA URL to serve (default opc.tcp://127.0.0.1:4840)")
    where.add_argument("--port", type=int,
                       help="UDP: the PLC's setpoint port (the reading port is the next one) "
                            "[port number]")
    parser.add_argument("--bind", default="127.0.0.1", help="UDP: address the PLC binds")
    parser.add_argument("--pc-port", type=int, help="UDP: the PC's reading port to send "
                                                                    "to [port number]")
    parser.add_argument("--certificate", type=Path, help="OPC UA: server certificate (DER)")
    parser.add_argument("--private-key", type=Path, help="OPC UA: server private key (PEM)")
    parser.add_argument("--user", help="OPC UA: accepted user name (password from "
                                       "--password-env)")
    parser.add_argument("--password-env", default="PNEUTRUNK_PLC_PASSWORD",
                        help="OPC UA: environment variable with the user's password")
    parser.add_argument("--trust-client-cert", type=Path, action="append", default=[],
                        help="OPC UA: client certificate accepted as a user identity")
    parser.add_argument("--drop-rate", type=float, default=0.0,
                        help="fraction of datagrams lost (OPC UA: of task I/O cycles) [1]")
    parser.add_argument("--delay-ms", type=float, default=0.0,
                        help="transport delay of the readings [ms]")
    parser.add_argument("--freeze-after-s", type=float, help="tilt sensors freeze then [s]")
    parser.add_argument("--nan-after-s", type=float, help="readings become NaN then [s]")
    parser.add_argument("--reject-writes-after-s", type=float,
                        help="setpoint writes are refused from then on [s]")
    parser.add_argument("--exit-after-s", type=float,
                        help="stop serving and exit then [s] (every fault time counts from "
                             "the first setpoint the PLC receives)")
    parser.add_argument("--seed", type=int, default=0, help="seed of noise and drops")
    parser.set_defaults(func=run_plc_sim_command)


def _faults(args: argparse.Namespace):
    from pneutrunk.modules.errors import InvalidInputError
    from pneutrunk.modules.hardware.plc_sim.twin_task import PlcFaults

    for name in ("delay_ms", "freeze_after_s", "nan_after_s", "reject_writes_after_s",
                 "exit_after_s"):
        value = getattr(args, name)
        if value is not None and not (math.isfinite(value) and value >= 0):
            raise InvalidInputError(f"--{name.replace('_', '-')}", "must be a number >= 0")
    if not (math.isfinite(args.drop_rate) and 0.0 <= args.drop_rate < 1.0):
        raise InvalidInputError("--drop-rate", "must be in [0, 1)")
    return PlcFaults(drop_rate=args.drop_rate, delay_ms=args.delay_ms,
                     freeze_after_s=args.freeze_after_s, nan_after_s=args.nan_after_s,
                     reject_writes_after_s=args.reject_writes_after_s,
                     exit_after_s=args.exit_after_s, seed=args.seed)


def run_plc_sim_command(args: argparse.Namespace) -> int:
    """Run ``cascade plc-sim``."""
    import asyncio

    from pneutrunk.cascade.cli.cmd_demo import exit_on_sigterm, load_chain_config
    from pneutrunk.cascade.config import OpcUaAdapterConfig, UdpAdapterConfig
    from pneutrunk.cascade.model import build_chain
    from pneutrunk.cascade.runtime.adapters import udp_settings
    from pneutrunk.modules.errors import InvalidInputError
    from pneutrunk.modules.hardware.plc_sim.twin_task import PlcTwin
    from pneutrunk.modules.hardware.udp import UdpSettings

    exit_on_sigterm()
    config = load_chain_config(args.config)
    faults = _faults(args)
    entry = config.modules[0].adapter
    built = build_chain(config)
    limit = min(p.regulator.working_max_bar for p in built.profiles)

    def ready(address: str) -> None:
        print(f"{READY_PREFIX} {args.protocol} {address}", flush=True)

    if args.protocol == "opcua":
        from pneutrunk.modules.hardware.opcua import OpcUaNodeMap
        from pneutrunk.modules.hardware.plc_sim.opcua_server import (
            OpcUaServerSettings,
            serve_opcua,
        )

        cfg = entry if isinstance(entry, OpcUaAdapterConfig) else None
        nodes = OpcUaNodeMap(**cfg.nodes.model_dump()) if cfg else OpcUaNodeMap()
        slots = cfg.slot_count if cfg else 7
        if (args.certificate is None) != (args.private_key is None):
            raise InvalidInputError("--certificate", "give both --certificate and "
                                                     "--private-key, or neither")
        users = {}
        if args.user is not None:
            password = os.environ.get(args.password_env)
            if password is None:
                raise InvalidInputError("--password-env", f"environment variable "
                                                          f"'{args.password_env}' is not set")
            users[args.user] = password
        settings = OpcUaServerSettings(
            endpoint=args.endpoint or (cfg.endpoint if cfg else "opc.tcp://127.0.0.1:4840"),
            nodes=nodes, secure=args.certificate is not None, certificate=args.certificate,
            private_key=args.private_key, users=users,
            trusted_client_certificates=tuple(args.trust_client_cert))
        twin = PlcTwin(built.model, slots, faults,
                       physics_dt_s=1.0 / config.rates.physics_rate_hz)
        serve = serve_opcua(twin, settings, ready)
    else:
        base = (udp_settings(entry, limit) if isinstance(entry, UdpAdapterConfig)
                else UdpSettings(plc_address=args.bind,
                                 plc_max_value=int(round(limit * 100.0))))
        plc_port = args.port if args.port is not None else base.plc_port
        settings = UdpSettings(
            plc_address=args.bind, plc_port=plc_port, plc_reading_port=plc_port + 1
            if args.port is not None else base.plc_reading_port,
            pc_address=args.bind, pc_port=args.pc_port or base.pc_port,
            scale_per_bar=base.scale_per_bar, plc_max_value=base.plc_max_value,
            slot_count=base.slot_count)
        twin = PlcTwin(built.model, settings.slot_count, faults,
                       physics_dt_s=1.0 / config.rates.physics_rate_hz)
        from pneutrunk.modules.hardware.plc_sim.udp_plc import serve_udp

        serve = serve_udp(twin, settings, args.bind, ready)
    try:
        reason = asyncio.run(serve)
    except OSError as exc:
        raise InvalidInputError("--endpoint" if args.protocol == "opcua" else "--port",
                                f"cannot serve: {exc.strerror or exc}") from None
    except FloatingPointError as exc:
        print(f"cascade plc-sim: the twin diverged ({exc})", file=sys.stderr)
        return 1
    print(f"cascade plc-sim: stopped: {reason}", file=sys.stderr)
    return 0
