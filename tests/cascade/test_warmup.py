"""The first-run compile notice and the background compile of the resolver's kernels."""

from __future__ import annotations

import io
import subprocess
import sys

import numba
import numpy as np

from pneutrunk.cascade import warmup
from pneutrunk.cascade.warmup import KernelWarmup, compile_notice, resolve_demo_goals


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
    with KernelWarmup(stream=stream, background=False, command_name="cascade demo") as w:
        kernel(1.0)
        other(np.float64(2.0))
        kernel(np.arange(3.0))
    assert stream.getvalue() == f"cascade demo: {compile_notice()}\n"
    assert w.compiled_here and w.child is None


def test_nothing_said_when_nothing_compiles(monkeypatch) -> None:
    monkeypatch.setattr(warmup, "PROJECT_PACKAGE", __name__)
    kernel = _fresh_kernel()
    kernel(1.0)  # compiled before the warmup listens
    stream = io.StringIO()
    with KernelWarmup(stream=stream, background=False) as w:
        assert kernel(2.0) == 3.0
    assert stream.getvalue() == "" and not w.compiled_here


def test_other_packages_kernels_are_not_announced(monkeypatch) -> None:
    monkeypatch.setattr(warmup, "PROJECT_PACKAGE", "pneutrunk.no_such_package")
    stream = io.StringIO()
    with KernelWarmup(stream=stream, background=False):
        _fresh_kernel()(1.0)
    assert stream.getvalue() == ""


def test_listener_is_removed_on_exit(monkeypatch) -> None:
    monkeypatch.setattr(warmup, "PROJECT_PACKAGE", __name__)
    stream = io.StringIO()
    w = KernelWarmup(stream=stream, background=False).start()
    w.stop()
    w.stop()  # twice is harmless
    _fresh_kernel()(1.0)
    assert stream.getvalue() == ""


def test_wait_for_goal_reads_the_childs_progress() -> None:
    w = KernelWarmup(background=False)
    w.child = subprocess.Popen(
        [sys.executable, "-c", "print('goal 0'); print('goal 1'); print('done')"],
        stdout=subprocess.PIPE, text=True)
    w.wait_for_goal(0)
    assert w.goals_resolved == 0
    w.wait_for_goal(1)
    assert w.goals_resolved == 1
    w.wait_for_goal(5)  # "done": nothing more to wait for
    assert w.goals_resolved > 5
    w.close()
    assert w.child is None


def test_wait_returns_when_the_child_fails() -> None:
    w = KernelWarmup(background=False)
    w.child = subprocess.Popen([sys.executable, "-c", "raise SystemExit(3)"],
                               stdout=subprocess.PIPE, text=True)
    w.wait_for_goal(0)
    w.close()


def test_without_a_child_waiting_is_a_no_op() -> None:
    KernelWarmup(background=False).wait_for_goal(3)


def test_background_switch(monkeypatch) -> None:
    monkeypatch.delenv(warmup.BACKGROUND_VARIABLE, raising=False)
    assert not warmup.background_wanted()  # off by default
    assert not KernelWarmup().background
    monkeypatch.setenv(warmup.BACKGROUND_VARIABLE, "1")
    monkeypatch.setattr(warmup.os, "cpu_count", lambda: 2)
    assert warmup.background_wanted()
    monkeypatch.setattr(warmup.os, "cpu_count", lambda: 1)
    assert not warmup.background_wanted()


def test_child_resolves_every_demo_goal() -> None:
    out = io.StringIO()
    resolve_demo_goals(None, out)
    *goals, last = out.getvalue().splitlines()
    assert last == "done"
    assert len(goals) >= 5 and goals == [f"goal {i}" for i in range(len(goals))]
