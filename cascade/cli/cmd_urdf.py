"""``cascade urdf CONFIG [-o FILE]``: the chain's URDF (plates, joints, bellows visuals)."""

from __future__ import annotations

import argparse
import sys
from pathlib import Path

from pneutrunk.cascade.cli import Subcommands


def register(subparsers: Subcommands) -> None:
    """Add ``urdf``."""
    parser = subparsers.add_parser(
        "urdf", help="write the URDF of a configured chain",
        description="Generate the URDF of the chain CONFIG describes (the Pinocchio model is "
                    "built from this text). CONFIG is a YAML file or 'default'.")
    parser.add_argument("config", help="chain YAML, or 'default' for the built-in 3 modules")
    parser.add_argument("-o", "--output", type=Path, metavar="FILE",
                        help="write here instead of standard output")
    parser.set_defaults(func=run_urdf)


def run_urdf(args: argparse.Namespace) -> int:
    """Run ``cascade urdf``."""
    from pneutrunk.cascade.config import config_from_argument
    from pneutrunk.cascade.errors import CascadeError
    from pneutrunk.cascade.model import config_urdf

    text = config_urdf(config_from_argument(args.config))
    if args.output is None:
        sys.stdout.write(text)
        return 0
    try:
        args.output.write_text(text)
    except OSError as exc:
        raise CascadeError(f"{args.output}: cannot write: {exc.strerror}") from None
    print(f"wrote {args.output}", file=sys.stderr)
    return 0
