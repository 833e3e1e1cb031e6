"""The first-run compile notice."""

from __future__ import annotations

import io

import numba
import numpy as np

from pneutrunk.cascade import warmup
from pneutrunk.cascade.warmup import KernelWarmup, compile_notice


def _fresh_kernel():
    # Not cached on disk: every new dispatcher is a Numba cache miss on its first call.
    @numba.njit(cache=False)
    def add_one(x):
        return x + 1.0

    return add_one


def test_notice_once_when_a_project_kernel_compiles(monkeypatch) -> None:
    monkeypatch.setattr(warmup, "PROJECT_PACKAGE", __name__)
    kernel, other = _fresh_kernel(), _fresh_kernel()
    stream = io.StringIO()
    with KernelWarmup(stream=stream, command_name="cascade demo") as w:
        kernel(1.0)
        other(np.float64(2.0))
        kernel(np.arange(3.0))
    assert stream.getvalue() == f"cascade demo: {compile_notice()}\n"
    assert w.compiled_here


def test_nothing_said_when_nothing_compiles(monkeypatch) -> None:
    monkeypatch.setattr(warmup, "PROJECT_PACKAGE", __name__)
    kernel = _fresh_kernel()
    kernel(1.0)  # compiled before the warmup listens
    stream = io.StringIO()
    with KernelWarmup(stream=stream) as w:
        assert kernel(2.0) == 3.0
    assert stream.getvalue() == "" and not w.compiled_here


def test_other_packages_kernels_are_not_announced(monkeypatch) -> None:
    monkeypatch.setattr(warmup, "PROJECT_PACKAGE", "pneutrunk.no_such_package")
    stream = io.StringIO()
    with KernelWarmup(stream=stream):
        _fresh_kernel()(1.0)
    assert stream.getvalue() == ""


def test_listener_is_removed_on_exit(monkeypatch) -> None:
    monkeypatch.setattr(warmup, "PROJECT_PACKAGE", __name__)
    stream = io.StringIO()
    w = KernelWarmup(stream=stream).start()
    w.stop()
    w.stop()  # twice is harmless
    _fresh_kernel()(1.0)
    assert stream.getvalue() == ""


def test_every_cli_command_announces_a_first_run_compile(monkeypatch, capsys) -> None:
    """main() wraps every command: a command that compiles a kernel says so on stderr."""
    from pneutrunk.cascade import cli

    monkeypatch.setattr(warmup, "PROJECT_PACKAGE", __name__)
    kernel = _fresh_kernel()
    parser = cli.build_parser()
    # `cascade fk` runs a kernel that is not in Numba's cache (a first run).
    parser.subcommands["fk"].set_defaults(func=lambda args: int(kernel(1.0) != 2.0))
    monkeypatch.setattr(cli, "build_parser", lambda: parser)
    assert cli.main(["fk", "default", "--tilts-deg", "0", "0"]) == 0
    assert capsys.readouterr().err == f"cascade fk: {compile_notice()}\n"
