"""The ``cascade`` command line: one command, subcommands in ``cascade/cli/cmd_*.py``.

Each ``cmd_*`` module defines ``register(subparsers)``, which adds its subparser and sets
``func`` (called with the parsed arguments, returning the exit code). Errors of the project's
packages print one line and exit 2; no traceback reaches the user.

Every parser is a :class:`CascadeParser`, which gives each subcommand (also the ones added
later, and nested ones such as ``twin report``) the same rules: defaults shown in ``--help``,
every ``type=float`` value finite (``nan`` is refused with the option's name), every
``--seed`` an integer >= 0, and a bad argument reported in one line with exit code 2.
"""

from __future__ import annotations

import argparse
import copy
import importlib
import importlib.metadata
import math
import os
import pkgutil
import sys
from collections.abc import Sequence
from typing import Any, NoReturn, Protocol

EXIT_OK = 0
EXIT_FAILURE = 1
EXIT_USAGE = 2
DISTRIBUTION = "pneutrunk-cascade"


class Subcommands(Protocol):
    """What a ``cmd_*`` module's ``register`` receives: ``add_subparsers()``'s result.

    argparse's own class for it is private (``_SubParsersAction``), so the CLI names the one
    method it uses.
    """

    def add_parser(self, name: str, **kwargs: Any) -> argparse.ArgumentParser:
        """Add the subcommand ``name``; keyword arguments as for ``ArgumentParser``."""


def finite_float(text: str) -> float:
    """A ``float`` argument that must be finite (``nan`` and ``inf`` are refused)."""
    try:
        value = float(text)
    except ValueError:
        raise argparse.ArgumentTypeError(f"expected a number, got '{text}'") from None
    if not math.isfinite(value):
        raise argparse.ArgumentTypeError(f"expected a finite number, got '{text}'")
    return value


def seed_int(text: str) -> int:
    """A random seed: an integer >= 0 (numpy's rule)."""
    try:
        value = int(text)
    except ValueError:
        raise argparse.ArgumentTypeError(f"expected an integer >= 0, got '{text}'") from None
    if value < 0:
        raise argparse.ArgumentTypeError(f"expected an integer >= 0, got {value}")
    return value


class DefaultsHelpFormatter(argparse.HelpFormatter):
    """Help that states each option's default.

    Unless it has none (``None``, a flag's ``False``) or its help already says it.
    """

    def add_argument(self, action: argparse.Action) -> None:
        """As ``HelpFormatter.add_argument``, with ``(default: ...)`` appended to the help."""
        shown = action.help not in (None, argparse.SUPPRESS) and action.option_strings \
            and action.default not in (None, False, argparse.SUPPRESS) \
            and "default" not in action.help
        if shown:
            action = copy.copy(action)
            action.help = f"{action.help} (default: %(default)s)"
        super().add_argument(action)


class CascadeParser(argparse.ArgumentParser):
    """An ``ArgumentParser`` with the rules every ``cascade`` (sub)command follows.

    Attributes:
        subcommands: The subcommand parsers made through :meth:`add_subparsers`, by name.
    """

    def __init__(self, *args: Any, **kwargs: Any) -> None:
        kwargs.setdefault("formatter_class", DefaultsHelpFormatter)
        super().__init__(*args, **kwargs)
        # ``type=float`` resolves through the registry, so every float option (also in
        # argument groups, which share it) is checked for finiteness.
        self.register("type", float, finite_float)
        self.subcommands: dict[str, CascadeParser] = {}

    def add_argument(self, *args: Any, **kwargs: Any) -> argparse.Action:
        """As ``ArgumentParser.add_argument``; a seed (``--seed``, ``--...-seed``) is >= 0."""
        is_seed = any(str(a).startswith("--") and str(a).endswith("seed") for a in args)
        if is_seed and kwargs.get("type") in (None, int):
            kwargs["type"] = seed_int
        return super().add_argument(*args, **kwargs)

    def add_subparsers(self, **kwargs: Any) -> Any:  # noqa: ANN401 - argparse's private class
        """As ``ArgumentParser.add_subparsers``; the subcommands are :class:`CascadeParser`."""
        kwargs.setdefault("parser_class", self._subcommand)
        return super().add_subparsers(**kwargs)

    def _subcommand(self, **kwargs: Any) -> CascadeParser:
        child = CascadeParser(**kwargs)
        self.subcommands[str(kwargs.get("prog", "")).split()[-1]] = child
        return child

    def error(self, message: str) -> NoReturn:
        """One line on stderr naming the command and what is wrong; exit code 2."""
        self.exit(EXIT_USAGE, f"{self.prog}: error: {message} (see {self.prog} --help)\n")


def version() -> str:
    """The installed version of the package."""
    try:
        return importlib.metadata.version(DISTRIBUTION)
    except importlib.metadata.PackageNotFoundError:
        return "unknown (not installed)"


def _command_modules() -> list[str]:
    package = importlib.import_module("pneutrunk.cascade.cli")
    return sorted(m.name for m in pkgutil.iter_modules(package.__path__)
                  if m.name.startswith("cmd_"))


def build_parser() -> CascadeParser:
    """The argument parser with every discovered subcommand."""
    parser = CascadeParser(
        prog="cascade",
        description="Control framework for pneumatic-bellows cascade manipulators. "
                    "Start with 'cascade demo'; every command has --help.",
    )
    parser.add_argument("--version", action="version", version=f"%(prog)s {version()}")
    subparsers = parser.add_subparsers(dest="command", metavar="COMMAND")
    for name in _command_modules():
        importlib.import_module(f"pneutrunk.cascade.cli.{name}").register(subparsers)
    return parser


def main(argv: Sequence[str] | None = None) -> int:
    """Entry point of the ``cascade`` console script."""
    from pneutrunk.cascade.errors import CascadeError
    from pneutrunk.modules.errors import ModuleError
    from pneutrunk.planners.errors import PlannerError

    parser = build_parser()
    try:
        args = parser.parse_args(argv)
    except SystemExit as stop:   # --help, --version, or a bad argument (its line printed)
        return int(stop.code or EXIT_OK)
    if args.command is None:  # bare `cascade`: say what there is
        parser.print_help()
        return EXIT_OK
    from pneutrunk.cascade.warmup import HELPER_COMMANDS, KernelWarmup

    try:
        # Every command that compiles kernels on a first run says so while it does.
        with KernelWarmup(command_name=f"cascade {args.command}",
                          background=args.command in HELPER_COMMANDS):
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
