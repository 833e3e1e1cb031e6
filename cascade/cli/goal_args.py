"""The goal options shared by ``cascade resolve`` and ``cascade run``."""

from __future__ import annotations

import argparse


def add_goal_arguments(parser: argparse.ArgumentParser, required: bool = True) -> None:
    """Add ``--pose X Y Z [--rpy-deg R P Y | --axis X Y Z]`` (``--pose`` required or not)."""
    parser.add_argument("--pose", type=float, nargs=3, metavar=("X", "Y", "Z"), required=required,
                        help="tool position in the world [m]")
    group = parser.add_mutually_exclusive_group()
    group.add_argument("--rpy-deg", type=float, nargs=3, metavar=("R", "P", "Y"),
                       help="tool orientation, fixed-axis roll-pitch-yaw [deg]")
    group.add_argument("--axis", type=float, nargs=3, metavar=("X", "Y", "Z"),
                       help="direction the tool z axis should point to, in the world "
                            "(any length; normalised) [1]")


def goal_from_args(args: argparse.Namespace):  # noqa: ANN201 - a Goal
    """The goal the options describe (position only without ``--rpy-deg`` / ``--axis``).

    ``args.stiffness_bar``, when the command has it, is the requested P_agr per module.
    """
    from pneutrunk.cascade.goals import AxisGoal, PoseGoal, PositionGoal
    from pneutrunk.modules.errors import InvalidInputError

    requested = getattr(args, "stiffness_bar", None)
    stiffness = None if requested is None else tuple(requested)
    if args.rpy_deg is not None:
        return PoseGoal.from_rpy_deg(tuple(args.pose), tuple(args.rpy_deg),
                                     stiffness_bar=stiffness)
    if args.axis is not None:
        if not any(args.axis):
            raise InvalidInputError("--axis", "must be a non-zero direction")
        return AxisGoal(tuple(args.pose), axis=tuple(args.axis), stiffness_bar=stiffness)
    return PositionGoal(tuple(args.pose), stiffness_bar=stiffness)
