"""``cascade fk CONFIG --tilts-deg AX1 AY1 ...``: tip pose of the chain at given tilts."""

from __future__ import annotations

import argparse
import math

from pneutrunk.cascade.cli import Subcommands


def register(subparsers: Subcommands) -> None:
    """Add ``fk``."""
    parser = subparsers.add_parser(
        "fk", help="forward kinematics: tip pose at given module tilts",
        description="Tip pose (Pinocchio FK on the chain's URDF) at the given tilts, as "
                    "position [m] and fixed-axis roll-pitch-yaw [deg].")
    parser.add_argument("config", help="chain YAML, or 'default' for the built-in 3 modules")
    parser.add_argument("--tilts-deg", type=float, nargs="+", required=True,
                        metavar="DEG", help="alpha_x, alpha_y of every module, base first [deg]")
    parser.add_argument("--json", action="store_true", help="print one JSON object")
    parser.set_defaults(func=run_fk)


def run_fk(args: argparse.Namespace) -> int:
    """Run ``cascade fk``."""
    import numpy as np
    import pinocchio as pin

    from pneutrunk.cascade.cli.output import print_json
    from pneutrunk.cascade.config import config_from_argument
    from pneutrunk.cascade.model import build_chain
    from pneutrunk.modules.errors import InvalidInputError

    chain = build_chain(config_from_argument(args.config))
    n = chain.module_count
    if len(args.tilts_deg) != 2 * n:
        raise InvalidInputError("--tilts-deg", f"needs {2 * n} values (alpha_x alpha_y for "
                                               f"each of {n} modules), got {len(args.tilts_deg)}")
    if not all(math.isfinite(v) for v in args.tilts_deg):
        raise InvalidInputError("--tilts-deg", "values must be finite")
    pose = chain.model.tip_pose(np.radians(np.reshape(args.tilts_deg, (n, 2))))
    position = [float(v) for v in pose.translation]
    rpy = [math.degrees(float(v)) for v in pin.rpy.matrixToRpy(pose.rotation)]
    if args.json:
        print_json({"position_m": position, "rpy_deg": rpy})
    else:
        print("position [m]: " + " ".join(f"{v:.6f}" for v in position))
        print("rpy [deg]:    " + " ".join(f"{v:.4f}" for v in rpy))
    return 0
