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
