"""The repository's architecture rules, checked on the source tree (issue 15).

- the layering contract (``[tool.importlinter]`` in ``pyproject.toml``) holds;
- every package folder is installed under the ``pneutrunk`` namespace;
- the public facade gives what the README and the examples use;
- no non-test function takes more than 8 parameters;
- no code reads a ``_``-prefixed attribute of another object (third-party libraries' private
  API, or another class's internals);
- nothing in the repository, the tests included, touches a private name of numpy, scipy,
  osqp or pinocchio.
"""

from __future__ import annotations

import ast
import importlib
import json
import subprocess
import sys
import tomllib
from pathlib import Path

import pytest

ROOT = Path(__file__).resolve().parents[1]
SOURCE_FOLDERS = ("cascade", "modules", "planners", "benchmarks", "examples")
FOLDER_TO_PACKAGE = {"cascade": "pneutrunk.cascade", "modules": "pneutrunk.modules",
                     "planners": "pneutrunk.planners"}
MAX_PARAMETERS = 8
FACADE = ("Chain", "Resolver", "build_chain", "load_config", "default_config", "PoseGoal",
          "PositionGoal", "AxisGoal")


def _source_files() -> list[Path]:
    return sorted(p for folder in SOURCE_FOLDERS for p in (ROOT / folder).rglob("*.py"))


def _parsed() -> list[tuple[Path, ast.AST]]:
    return [(p, ast.parse(p.read_text(), filename=str(p))) for p in _source_files()]


def _parameter_count(node: ast.FunctionDef | ast.AsyncFunctionDef) -> int:
    args = node.args
    names = [a.arg for a in args.posonlyargs + args.args + args.kwonlyargs]
    if names and names[0] in ("self", "cls"):
        names = names[1:]
    return len(names) + (args.vararg is not None) + (args.kwarg is not None)


def test_layering_contract_holds():
    # Run as a user would (``lint-imports``), from the project root where pyproject.toml is.
    proc = subprocess.run(
        [sys.executable, "-c", "import sys; from importlinter.cli import lint_imports; "
                               "sys.exit(lint_imports(no_cache=True, no_logo=True))"],
        cwd=ROOT, capture_output=True, text=True, timeout=300)
    assert proc.returncode == 0, proc.stdout + proc.stderr
    assert "BROKEN" not in proc.stdout and "KEPT" in proc.stdout


def test_every_package_folder_is_installed_under_the_namespace():
    config = tomllib.loads((ROOT / "pyproject.toml").read_text())["tool"]["setuptools"]
    assert config["package-dir"] == {p: f for f, p in FOLDER_TO_PACKAGE.items()}
    found = set()
    for folder, package in FOLDER_TO_PACKAGE.items():
        for init in (ROOT / folder).rglob("__init__.py"):
            relative = init.parent.relative_to(ROOT / folder).parts
            found.add(".".join((package, *relative)))
    assert set(config["packages"]) == found


def test_the_bare_folder_names_are_not_importable_as_ours(tmp_path):
    # ``modules``, ``planners`` and ``cascade`` are names of other distributions on PyPI;
    # outside the repository, none of them may resolve to our folders.
    code = ("import importlib.util, json; print(json.dumps({n: getattr(importlib.util."
            "find_spec(n), 'origin', None) for n in ('cascade', 'modules', 'planners')}))")
    out = subprocess.run([sys.executable, "-c", code], cwd=tmp_path, capture_output=True,
                         text=True, timeout=60, check=True).stdout
    for name, origin in json.loads(out).items():
        assert origin is None or not Path(origin).resolve().is_relative_to(ROOT), name
    for package in FOLDER_TO_PACKAGE.values():
        origin = importlib.import_module(package).__file__
        assert Path(origin).resolve().is_relative_to(ROOT)


@pytest.mark.parametrize("name", FACADE)
def test_the_facade_gives_the_public_api(name):
    import pneutrunk.cascade as api

    assert name in api.__all__
    assert getattr(api, name) is not None


def test_importing_the_facade_has_no_heavy_side_effects():
    # Names resolve on first use: a bare import loads neither Pinocchio nor Numba.
    code = ("import sys, pneutrunk.cascade; "
            "print(any(m in sys.modules for m in ('pinocchio', 'numba', 'osqp')))")
    out = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True,
                         timeout=120, check=True).stdout.strip()
    assert out == "False"


def test_examples_and_readme_use_the_facade():
    example = (ROOT / "examples" / "api_example.py").read_text()
    readme = (ROOT / "README.md").read_text()
    assert "from pneutrunk.cascade import" in example
    assert "from pneutrunk.cascade import" in readme


def test_no_function_takes_more_than_eight_parameters():
    too_many = [f"{path.relative_to(ROOT)}:{node.lineno} {node.name} ({_parameter_count(node)})"
                for path, tree in _parsed() for node in ast.walk(tree)
                if isinstance(node, ast.FunctionDef | ast.AsyncFunctionDef)
                and _parameter_count(node) > MAX_PARAMETERS]
    assert not too_many, "functions with more than 8 parameters:\n" + "\n".join(too_many)


def _is_private(name: str) -> bool:
    return name.startswith("_") and not (name.startswith("__") and name.endswith("__"))


def test_no_private_attribute_of_another_object_is_used():
    found = []
    for path, tree in _parsed():
        for node in ast.walk(tree):
            where = f"{path.relative_to(ROOT)}:{getattr(node, 'lineno', '?')}"
            if isinstance(node, ast.Attribute) and _is_private(node.attr):
                owner = node.value
                if not (isinstance(owner, ast.Name) and owner.id in ("self", "cls")):
                    found.append(f"{where} {ast.unparse(node)}")
            elif isinstance(node, ast.ImportFrom) and node.module and any(
                    _is_private(part) for part in node.module.split(".")):
                found.append(f"{where} from {node.module} import ...")
            elif (isinstance(node, ast.Call) and isinstance(node.func, ast.Name)
                  and node.func.id in ("getattr", "hasattr", "setattr") and len(node.args) > 1
                  and isinstance(node.args[1], ast.Constant)
                  and isinstance(node.args[1].value, str) and _is_private(node.args[1].value)):
                found.append(f"{where} {ast.unparse(node)}")
    assert not found, "private attributes used from outside their class:\n" + "\n".join(found)


#: Libraries whose private API nothing in the repository may use, the tests included.
GUARDED_LIBRARIES = ("numpy", "scipy", "osqp", "pinocchio")


def _library_aliases(tree: ast.AST) -> set[str]:
    """Names bound to a guarded library or to something imported from one."""
    aliases = set()
    for node in ast.walk(tree):
        if isinstance(node, ast.Import):
            for alias in node.names:
                if alias.name.split(".")[0] in GUARDED_LIBRARIES:
                    aliases.add(alias.asname or alias.name.split(".")[0])
        elif (isinstance(node, ast.ImportFrom) and node.module
              and node.module.split(".")[0] in GUARDED_LIBRARIES):
            aliases.update(alias.asname or alias.name for alias in node.names)
    return aliases


def _root_name(node: ast.AST) -> str | None:
    """The name an attribute chain (``a.b().c[0].d``) starts from."""
    while isinstance(node, ast.Attribute | ast.Call | ast.Subscript):
        node = node.func if isinstance(node, ast.Call) else node.value
    return node.id if isinstance(node, ast.Name) else None


def _private_library_uses(path: Path) -> list[str]:
    tree = ast.parse(path.read_text(), filename=str(path))
    aliases = _library_aliases(tree)
    found = []
    for node in ast.walk(tree):
        where = f"{path.relative_to(ROOT)}:{getattr(node, 'lineno', '?')}"
        modules = ([a.name for a in node.names] if isinstance(node, ast.Import)
                   else [node.module or ""] if isinstance(node, ast.ImportFrom) else [])
        for module in modules:
            parts = module.split(".")
            if parts[0] in GUARDED_LIBRARIES and any(_is_private(p) for p in parts):
                found.append(f"{where} import of {module}")
        if isinstance(node, ast.ImportFrom) and (node.module or "").split(".")[0] in \
                GUARDED_LIBRARIES:
            found += [f"{where} from {node.module} import {a.name}" for a in node.names
                      if _is_private(a.name)]
        if (isinstance(node, ast.Attribute) and _is_private(node.attr)
                and _root_name(node.value) in aliases):
            found.append(f"{where} {ast.unparse(node)}")
        if (isinstance(node, ast.Call) and isinstance(node.func, ast.Name)
                and node.func.id in ("getattr", "hasattr", "setattr") and len(node.args) > 1
                and _root_name(node.args[0]) in aliases and isinstance(node.args[1], ast.Constant)
                and isinstance(node.args[1].value, str) and _is_private(node.args[1].value)):
            found.append(f"{where} {ast.unparse(node)}")
    return found


def test_no_private_name_of_numpy_scipy_osqp_or_pinocchio_anywhere():
    files = _source_files() + sorted((ROOT / "tests").rglob("*.py"))
    found = [use for path in files for use in _private_library_uses(path)]
    assert not found, "private names of " + ", ".join(GUARDED_LIBRARIES) + " used:\n" + \
        "\n".join(found)


@pytest.mark.parametrize("snippet", [
    "import numpy as np\nnp.linalg._umath_linalg.solve1(a, b)",
    "from numpy.linalg import _umath_linalg",
    "import numpy.linalg._umath_linalg",
    "import osqp\nosqp.OSQP()._solver",
    "import pinocchio as pin\ngetattr(pin, '_hidden')",
    "from scipy import sparse as sp\nsp.csc_matrix(a)._shape",
])
def test_the_private_name_check_finds_what_it_must(tmp_path, snippet):
    path = ROOT / "tests" / f"_probe_{abs(hash(snippet))}.py"
    try:
        path.write_text(snippet + "\n")
        assert _private_library_uses(path)
    finally:
        path.unlink(missing_ok=True)
