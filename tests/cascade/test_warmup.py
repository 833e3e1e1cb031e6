"""The first-run compile notice, and the helper process that compiles the late kernels."""

from __future__ import annotations

import io
import json
import os
import subprocess
import sys

import numba
import numpy as np
import pytest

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
    monkeypatch.setenv(warmup.BACKGROUND_SWITCH, "0")  # no helper for a test kernel
    kernel = _fresh_kernel()
    parser = cli.build_parser()
    # `cascade fk` runs a kernel that is not in Numba's cache (a first run).
    parser.subcommands["fk"].set_defaults(func=lambda args: int(kernel(1.0) != 2.0))
    monkeypatch.setattr(cli, "build_parser", lambda: parser)
    assert cli.main(["fk", "default", "--tilts-deg", "0", "0"]) == 0
    assert capsys.readouterr().err == f"cascade fk: {compile_notice()}\n"


def test_the_late_kernels_are_compiled_for_the_types_their_callers_pass() -> None:
    """What the helper compiles is what the resolver, the FFvI controller and the twin call."""
    from pneutrunk.cascade import PoseGoal, Resolver, build_chain, default_config
    from pneutrunk.modules.calibration.feedforward import load_default_model
    from pneutrunk.modules.control import FFvIController
    from pneutrunk.modules.physics.dynamics import ChainDynamics
    from pneutrunk.modules.physics.multibody import ChainModel
    from pneutrunk.modules.profile.parameters import PNEUTRUNK

    warmup.compile_late_kernels()
    controller = FFvIController(load_default_model("pneutrunk"), PNEUTRUNK, 9.0)
    out = controller.update(np.array([2.0, 1.0]), np.array([0.5, 0.0]), 0.01)
    twin = ChainDynamics(ChainModel([PNEUTRUNK, PNEUTRUNK]))
    twin.set_setpoints(np.full((2, 3), 2.0))
    twin.step(5)
    built = build_chain(default_config())
    resolver = Resolver(built)
    tilts = np.radians([[4.0, -3.0], [3.0, 2.0], [-2.0, 4.0]])
    result = resolver.solve(PoseGoal.from_se3(built.model.tip_pose(tilts)))
    # The active-set kernels, called as the QP calls them (no budget: nothing skips them).
    resolver.qp.refine(np.zeros(6 * built.module_count))
    resolver.qp.active_set()
    assert np.all(np.isfinite(out.pressures_bar)) and np.all(np.isfinite(twin.q))
    assert result.status in ("reached", "clamped")
    for kernel, _ in warmup.late_kernel_arguments():
        assert len(kernel.signatures) == 1, (kernel.py_func.__name__, kernel.signatures)


_LOADS_WITHOUT_COMPILING = """
import json
from numba.core import event
from pneutrunk.cascade import warmup

compiled = []

class Recorder(event.Listener):
    def on_start(self, ev):
        compiled.append(ev.data["dispatcher"].py_func.__name__)

    def on_end(self, ev):
        pass

event.register("numba:compile", Recorder())
warmup.compile_late_kernels()
print(json.dumps(compiled))
"""


def test_the_helper_fills_the_cache_with_the_late_kernels(tmp_path) -> None:
    """After the helper ran on an empty cache, a new process loads them, compiling nothing."""
    env = {**os.environ, "NUMBA_CACHE_DIR": str(tmp_path)}
    subprocess.run([sys.executable, "-m", "pneutrunk.cascade.warmup"], env=env, check=True,
                   timeout=600)
    assert list(tmp_path.rglob("*.nbi")), "the helper wrote no cache index"
    done = subprocess.run([sys.executable, "-c", _LOADS_WITHOUT_COMPILING], env=env,
                          check=True, timeout=600, capture_output=True, text=True)
    assert json.loads(done.stdout.strip().splitlines()[-1]) == []


def test_the_helper_starts_on_the_first_cache_miss_and_ends_at_stop(monkeypatch) -> None:
    monkeypatch.setattr(warmup, "PROJECT_PACKAGE", __name__)
    monkeypatch.delenv(warmup.BACKGROUND_SWITCH, raising=False)
    with KernelWarmup(stream=io.StringIO(), background=True) as w:
        assert w.helper is None  # nothing compiled yet
        _fresh_kernel()(1.0)
        assert w.helper is not None
    assert w.helper.poll() is not None  # ended (or done) when the warmup stopped


@pytest.mark.parametrize("background, switch", [(False, None), (True, "0")])
def test_no_helper_when_not_asked_or_switched_off(monkeypatch, background, switch) -> None:
    monkeypatch.setattr(warmup, "PROJECT_PACKAGE", __name__)
    if switch is None:
        monkeypatch.delenv(warmup.BACKGROUND_SWITCH, raising=False)
    else:
        monkeypatch.setenv(warmup.BACKGROUND_SWITCH, switch)
    with KernelWarmup(stream=io.StringIO(), background=background) as w:
        _fresh_kernel()(1.0)
    assert w.compiled_here and w.helper is None
