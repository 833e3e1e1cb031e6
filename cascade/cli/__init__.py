"""The ``cascade`` command line: one command, subcommands in ``cascade/cli/cmd_*.py``.

Each ``cmd_*`` module defines ``register(subparsers)``, which adds its subparser and sets
``func`` (called with the parsed arguments, returning the exit code). Errors of the project's
packages print one line and exit 2; no traceback reaches the user.
"""

from __future__ import annotations

import argparse
import importlib
import os
import pkgutil
import sys
from collections.abc import Sequence
from typing import Any, Protocol

EXIT_OK = 0
EXIT_FAILURE = 1
EXIT_USAGE = 2


class Subcommands(Protocol):
    """What a ``cmd_*`` module's ``register`` receives: ``add_subparsers()``'s result.

    argparse's own class for it is private (``_SubParsersAction``), so the CLI names the one
    method it uses.
    """

    def add_parser(self, name: str, **kwargs: Any) -> argparse.ArgumentParser:
        """Add the subcommand ``name``; keyword arguments as for ``ArgumentParser``."""


def _command_modules() -> list[str]:
    package = importlib.import_module("pneutrunk.cascade.cli")
    return sorted(m.name for m in pkgutil.iter_modules(package.__path__)
                  if m.name.startswith("cmd_"))


def build_parser() -> argparse.ArgumentParser:
    """The argument parser with every discovered subcommand."""
    parser = argparse.ArgumentParser(
        prog="cascade",
        description="Control framework for pneumatic-bellows cascade manipulators.",
    )
    subparsers = parser.add_subparsers(dest="command", metavar="COMMAND")
    subparsers.required = True
    for name in _command_modules():
        importlib.import_module(f"pneutrunk.cascade.cli.{name}").register(subparsers)
    return parser


def main(argv: Sequence[str] | None = None) -> int:
    """Entry point of the ``cascade`` console script."""
    from pneutrunk.cascade.errors import CascadeError
    from pneutrunk.modules.errors import ModuleError
    from pneutrunk.planners.errors import PlannerError

    parser = build_parser()
    args = parser.parse_args(argv)
    try:
        return int(args.func(args) or EXIT_OK)
    except (CascadeError, ModuleError, PlannerError) as exc:
        print(f"cascade {args.command}: error: {exc}", file=sys.stderr)
        return EXIT_USAGE
    except FileNotFoundError as exc:
        print(f"cascade {args.command}: error: {exc.filename}: file not found", file=sys.stderr)
        return EXIT_USAGE
    except BrokenPipeError:
        # The reader went away (e.g. `| head`): not an error of ours; silence the flush.
        sys.stdout = open(os.devnull, "w")  # noqa: SIM115 - replaces the closed stdout
        return EXIT_OK
    except KeyboardInterrupt:
        print(f"cascade {args.command}: interrupted", file=sys.stderr)
        return 130


if __name__ == "__main__":  # pragma: no cover
    sys.exit(main())
