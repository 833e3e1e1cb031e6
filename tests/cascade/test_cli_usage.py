"""What a new user meets on the command line: help, descriptions, units, defaults, and bad
arguments that end in one line with exit code 2.

The checks walk every registered subcommand (nested ones too), so commands added later are
held to the same rules.
"""

from __future__ import annotations

import argparse
import re
from collections.abc import Iterator
from pathlib import Path

import pytest

from pneutrunk.cascade.cli import CascadeParser, build_parser, finite_float, main, seed_int

#: Option names that carry their unit (DESIGN 2: every name that carries a unit says so).
UNIT_SUFFIXES = ("_m", "_mm", "_deg", "_rad", "_bar", "_s", "_ms", "_hz", "_n", "_kg")
#: A unit in brackets in the help text: ``[m]``, ``[deg]``, ``[1]`` for dimensionless.
BRACKETED_UNIT = re.compile(r"\[[^\]]+\]")
NUMERIC_TYPES = (float, int, finite_float, seed_int)


def subcommands(parser: CascadeParser, prefix: tuple[str, ...] = ()
                ) -> Iterator[tuple[tuple[str, ...], CascadeParser]]:
    """Every subcommand parser below ``parser``, with its name path."""
    for name, child in sorted(parser.subcommands.items()):
        yield prefix + (name,), child
        yield from subcommands(child, prefix + (name,))


def options_of(parser: argparse.ArgumentParser) -> list[argparse.Action]:
    """The parser's actions, as its help formatter sees them (argparse lists them privately)."""
    seen: list[argparse.Action] = []

    class Recorder(parser.formatter_class):
        def add_argument(self, action: argparse.Action) -> None:
            seen.append(action)
            super().add_argument(action)

    original = parser.formatter_class
    parser.formatter_class = Recorder
    try:
        parser.format_help()
    finally:
        parser.formatter_class = original
    return [a for a in seen if a.option_strings]


ALL = list(subcommands(build_parser()))
IDS = [" ".join(path) for path, _ in ALL]


def test_the_tree_holds_the_known_commands() -> None:
    names = {" ".join(path) for path, _ in ALL}
    assert {"demo", "run", "resolve", "fk", "urdf", "sweep", "calibrate", "ff", "experiment",
            "bench", "twin", "twin report"} <= names


@pytest.mark.parametrize(("path", "parser"), ALL, ids=IDS)
def test_every_subcommand_has_a_description_and_shows_defaults(path, parser) -> None:
    assert parser.description and len(parser.description) > 20, f"{' '.join(path)}"
    body = parser.format_help().split("\noptions:", 1)[1]
    entries = {m.group(1): m.group(0) for m in
               re.finditer(r"\n  (-[^\n]*?)(?=[ ,\n])[^\n]*(?:\n {6,}[^\n]*)*", body)}
    for action in options_of(parser):
        if action.default in (None, False, argparse.SUPPRESS) or not action.help:
            continue
        entry = next(e for e in entries.values() if action.option_strings[-1] in e)
        assert "default" in entry, f"cascade {' '.join(path)} {action.option_strings[-1]}"


@pytest.mark.parametrize(("path", "parser"), ALL, ids=IDS)
def test_every_numeric_option_names_its_unit(path, parser) -> None:
    missing = []
    for action in options_of(parser):
        # A seed identifies a random stream: no quantity, no unit.
        if action.type not in NUMERIC_TYPES or action.choices is not None \
                or action.type is seed_int or action.dest.endswith("seed"):
            continue
        named = action.dest.endswith(UNIT_SUFFIXES)
        if not (named or BRACKETED_UNIT.search(action.help or "")):
            missing.append(action.option_strings[-1])
    assert missing == [], f"cascade {' '.join(path)}: no unit in the name or help of {missing}"


def test_bare_cascade_prints_help(capsys) -> None:
    assert main([]) == 0
    out = capsys.readouterr().out
    assert out.startswith("usage: cascade") and "demo" in out and "--version" in out


def test_version(capsys) -> None:
    assert main(["--version"]) == 0
    assert re.fullmatch(r"cascade \S+\n", capsys.readouterr().out)


def test_help_states_defaults(capsys) -> None:
    assert main(["run", "--help"]) == 0
    assert "(default: 15.0)" in capsys.readouterr().out   # --timeout-s


def _typo_config(tmp_path: Path) -> str:
    path = tmp_path / "typo.yaml"
    path.write_text("name: typo\nmodul_count: 3\n")
    return str(path)


#: Bad input, and what its one line must name.
BAD_INPUT = [
    (["demo", "--seed", "-1"], "argument --seed: expected an integer >= 0, got -1"),
    (["demo", "--seed", "1.5"], "argument --seed"),
    (["demo", "--bogus"], "unrecognized arguments: --bogus"),
    (["run", "default", "--pose", "nan", "0", "0.4"], "argument --pose: expected a finite"),
    (["run", "default", "--pose", "0", "0"], "argument --pose: expected 3 arguments"),
    (["run", "default", "--pose", "0", "0", "0.4", "--rpy-deg", "0", "nan", "0"],
     "argument --rpy-deg: expected a finite number, got 'nan'"),
    (["run", "default", "--pose", "0", "0", "0.4", "--axis", "inf", "0", "0"],
     "argument --axis: expected a finite"),
    (["run", "default", "--pose", "0", "0", "0.4", "--axis", "0", "0", "0"], "--axis"),
    (["run", "default", "--pose", "0", "0", "0.4", "--timeout-s", "nan"], "--timeout-s"),
    (["run", "default", "--pose", "0", "0", "0.4", "--timeout-s", "-1"], "--timeout-s"),
    (["resolve", "default", "--pose", "0", "0", "0.4", "--stiffness-bar", "nan"],
     "argument --stiffness-bar"),
    (["fk", "default", "--tilts-deg", "nan", "0"], "argument --tilts-deg"),
    (["sweep", "--step-bar", "inf", "-o", "x.csv"], "argument --step-bar"),
    (["twin", "report", "--grid-step-bar", "nan"], "argument --grid-step-bar"),
    (["twin"], "required: ACTION"),
    (["nosuch"], "invalid choice: 'nosuch'"),
    (["demo", "--config", "no_such_chain.yaml"], "no_such_chain.yaml"),
    (["demo", "--config", "TYPO"], "typo.yaml:2: modul_count: unknown field; did you mean "
                                   "'module_count'?"),
]


@pytest.mark.parametrize(("argv", "named"), BAD_INPUT, ids=[" ".join(a) for a, _ in BAD_INPUT])
def test_bad_input_ends_in_one_line_with_exit_2(argv, named, capsys, tmp_path) -> None:
    argv = [_typo_config(tmp_path) if a == "TYPO" else a for a in argv]
    code = main(argv)
    err = capsys.readouterr().err
    assert code == 2
    assert err.count("\n") == 1 and err.startswith("cascade"), err
    assert named in err
