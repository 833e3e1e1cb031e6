"""First run on a machine: say that kernels compile, and compile the resolver's ahead.

The project's Numba kernels are compiled on first use and cached on disk (``cache=True``;
the cache lives next to the sources or in ``$NUMBA_CACHE_DIR``), so only the first run on
a machine pays for compilation, about 15 s on a 2-core machine. Two things make that
first run bearable:

* **A line saying so.** :class:`KernelWarmup` listens to Numba's ``numba:compile`` event,
  which Numba raises only when a kernel is *not* found in its cache (a cache miss), just
  before it compiles. The first such event for a project kernel prints one line on
  stderr; a run whose kernels are all cached prints nothing.
* **The second core (opt-in).** With ``PNEUTRUNK_BACKGROUND_COMPILE=1``, the first such
  event also starts a child process (``python -m pneutrunk.cascade.warmup``) that resolves
  the demo's goals on the same chain, so the resolver's kernels compile into Numba's
  on-disk cache while this process builds the chain and compiles the twin's and
  controllers' kernels. Before each goal the caller waits
  (:meth:`KernelWarmup.wait_for_goal`) until the child has resolved the same goal, so this
  process loads the resolver's kernels from the cache instead of compiling them again.
  Numba writes cache files atomically; a kernel the child did not reach is compiled here.
  It is off by default because it did not pay on the shared 2-core machine: the
  resolver's kernels are about three quarters of the compile time and one of them
  (``prepare_step``) alone about 40 %, so the child is the critical path, and it also
  repeats the chain build's kernels. Measured with ``benchmarks/bench_cold_start.py``:
  first goal 0.83x and 0.87x of the serial run under heavy load, 1.12x at light load.

The child's stdout carries one line per resolved goal (``goal <index>``), then ``done``;
anything it fails at only costs time, never correctness.
"""

from __future__ import annotations

import argparse
import os
import subprocess
import sys
import time
from pathlib import Path
from types import SimpleNamespace
from typing import IO

from numba.core import event

#: Kernels of this project, by module name (Numba also compiles its own helpers).
PROJECT_PACKAGE = "pneutrunk."
#: What the first run's compilation takes on the 2-core reference machine [s].
TYPICAL_COMPILE_S = 15
#: A child that has not resolved a goal by then is left to finish alone [s].
WAIT_LIMIT_S = 60.0
#: Set to ``1`` to compile the resolver's kernels in a child process (see above).
BACKGROUND_VARIABLE = "PNEUTRUNK_BACKGROUND_COMPILE"


def background_wanted() -> bool:
    """Whether the user asked for the child and a second core is there."""
    return os.environ.get(BACKGROUND_VARIABLE, "0") == "1" and (os.cpu_count() or 1) > 1


def compile_notice(estimate_s: float = TYPICAL_COMPILE_S) -> str:
    """The line shown when kernels compile on first use."""
    return (f"compiling numerical kernels for this machine (first run only, "
            f"about {estimate_s:.0f} s)...")


class _FirstProjectCompile(event.Listener):
    """Calls ``on_first`` once, when Numba starts compiling a project kernel."""

    def __init__(self, on_first) -> None:
        self.on_first = on_first
        self.fired = False

    def on_start(self, ev: event.Event) -> None:
        if self.fired:
            return
        if not ev.data["dispatcher"].py_func.__module__.startswith(PROJECT_PACKAGE):
            return
        self.fired = True
        self.on_first()

    def on_end(self, ev: event.Event) -> None:
        pass


class KernelWarmup:
    """Announce a first-run compilation, and compile the resolver's kernels in a child.

    Use as a context manager around the run; call :meth:`wait_for_goal` before each goal.

    Args:
        config_path: The chain YAML the run uses (``None``: the built-in default); the
            child resolves the demo goals on the same chain.
        stream: Where the notice goes (stderr: it must not mix with ``--json`` stdout).
        background: Start the child process on the first compilation (default: when
            :func:`background_wanted`).
        command_name: Prefix of the notice (e.g. ``cascade demo``).
    """

    def __init__(self, config_path: Path | None = None, stream: IO[str] | None = None,
                 background: bool | None = None, command_name: str = "cascade") -> None:
        self.config_path = config_path
        self.stream = stream if stream is not None else sys.stderr
        self.background = background_wanted() if background is None else background
        self.command_name = command_name
        self.child: subprocess.Popen | None = None
        self.goals_resolved = -1  # index of the last goal the child reported
        self.compiled_here = False
        self._listener = _FirstProjectCompile(self._first_compile)
        self._listening = False

    def start(self) -> KernelWarmup:
        """Start listening for compilations of project kernels."""
        event.register("numba:compile", self._listener)
        self._listening = True
        return self

    def stop(self) -> None:
        """Stop listening; let the child finish (see :meth:`close`)."""
        if self._listening:
            event.unregister("numba:compile", self._listener)
            self._listening = False
        self.close()

    def __enter__(self) -> KernelWarmup:
        return self.start()

    def __exit__(self, *exc: object) -> None:
        self.stop()

    def _first_compile(self) -> None:
        """Print the notice; start the child (this runs inside Numba's compile call)."""
        self.compiled_here = True
        print(f"{self.command_name}: {compile_notice()}", file=self.stream, flush=True)
        if self.background:
            self.child = start_child(self.config_path)

    def wait_for_goal(self, index: int, limit_s: float = WAIT_LIMIT_S) -> None:
        """Block until the child has resolved goal ``index`` (or ended, or ``limit_s``)."""
        child = self.child
        if child is None or self.goals_resolved >= index:
            return
        deadline = time.monotonic() + limit_s
        while self.goals_resolved < index and time.monotonic() < deadline:
            line = child.stdout.readline()
            if not line:  # the child ended (done or failed): nothing more to wait for
                self.goals_resolved = sys.maxsize
                return
            word, _, value = line.strip().partition(" ")
            if word == "goal" and value.isdigit():
                self.goals_resolved = int(value)
            elif word == "done":
                self.goals_resolved = sys.maxsize

    def close(self, limit_s: float = 5.0) -> None:
        """Let the child finish writing the cache (up to ``limit_s``), then stop it."""
        child, self.child = self.child, None
        if child is None:
            return
        try:
            child.wait(timeout=limit_s)
        except subprocess.TimeoutExpired:
            child.terminate()  # cache files are replaced atomically: none is left broken
            child.wait()
        child.stdout.close()


def start_child(config_path: Path | None) -> subprocess.Popen:
    """Start ``python -m pneutrunk.cascade.warmup`` on the same chain config."""
    command = [sys.executable, "-m", "pneutrunk.cascade.warmup"]
    if config_path is not None:
        command += ["--config", os.fspath(config_path)]
    return subprocess.Popen(command, stdout=subprocess.PIPE, stderr=subprocess.DEVNULL,
                            stdin=subprocess.DEVNULL, text=True, bufsize=1)


def resolve_demo_goals(config_path: Path | None, out: IO[str]) -> None:
    """Resolve the demo's goals once each on the config's chain, reporting on ``out``.

    The resolver runs exactly as in the demo (same chain, same goal kinds, warm-started
    from the previous goal), so its kernels compile with the signatures the demo needs.
    """
    from pneutrunk.cascade.config import config_from_argument, default_config
    from pneutrunk.cascade.demo import demo_goals
    from pneutrunk.cascade.model import build_chain
    from pneutrunk.cascade.resolver.solver import Resolver

    config = default_config() if config_path is None else config_from_argument(config_path)
    built = build_chain(config)
    resolver = Resolver(built)
    # demo_goals reads only the chain's size and its built model.
    goals = demo_goals(SimpleNamespace(module_count=built.module_count, built=built))
    tilts = stiffness = None
    for index, goal in enumerate(goals):
        result = resolver.solve(goal.goal, initial_tilts_rad=tilts,
                                initial_stiffness_bar=stiffness)
        tilts, stiffness = result.tilts_rad, result.stiffness_bar
        print(f"goal {index}", file=out, flush=True)
    print("done", file=out, flush=True)


def main(argv: list[str] | None = None) -> int:
    """Entry of the child process: compile the resolver's kernels into Numba's cache."""
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--config", type=Path, help="chain YAML (default: built-in)")
    args = parser.parse_args(argv)
    resolve_demo_goals(args.config, sys.stdout)
    return 0


if __name__ == "__main__":
    sys.exit(main())
