"""First run on a machine: say that the numerical kernels are being compiled.

The project's Numba kernels are compiled on first use and cached on disk (``cache=True``;
the cache lives next to the sources or in ``$NUMBA_CACHE_DIR``), so only the first run on
a machine pays for compilation: about 15 s on this 2-core machine (15.4 s measured)
(``benchmarks/bench_cold_start.py --kernels`` lists it kernel by kernel).
:class:`KernelWarmup` listens to Numba's ``numba:compile`` event, which Numba raises only
when a kernel is *not* found in its cache (a cache miss), just before it compiles. The
first such event for a project kernel prints one line on stderr; a run whose kernels are
all cached prints nothing. The CLI's ``main`` listens around every command (``cascade demo``,
``run``, ``resolve``, ``bench``, ``twin``, ``experiment``, ...), so whichever compiles first
says so.

Compiling in a second process (which an earlier version offered, opt-in) did not pay on
the shared 2-core machine (first goal 1.12x later at light load): the resolver's kernels
are most of the compile time, so the child was the critical path.
"""

from __future__ import annotations

import sys
from typing import IO

from numba.core import event

#: Kernels of this project, by module name (Numba also compiles its own helpers).
PROJECT_PACKAGE = "pneutrunk."
#: What the first run's compilation takes on the 2-core reference machine [s].
TYPICAL_COMPILE_S = 15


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
    """Announce a first-run compilation of the project's kernels.

    Use as a context manager around the run (or :meth:`start` and :meth:`stop`).

    Args:
        stream: Where the notice goes (stderr: it must not mix with ``--json`` stdout).
        command_name: Prefix of the notice (e.g. ``cascade demo``).
    """

    def __init__(self, stream: IO[str] | None = None, command_name: str = "cascade") -> None:
        self.stream = stream if stream is not None else sys.stderr
        self.command_name = command_name
        self.compiled_here = False
        self._listener = _FirstProjectCompile(self._first_compile)
        self._listening = False

    def start(self) -> KernelWarmup:
        """Start listening for compilations of project kernels."""
        event.register("numba:compile", self._listener)
        self._listening = True
        return self

    def stop(self) -> None:
        """Stop listening (twice is harmless)."""
        if self._listening:
            event.unregister("numba:compile", self._listener)
            self._listening = False

    def __enter__(self) -> KernelWarmup:
        return self.start()

    def __exit__(self, *exc: object) -> None:
        self.stop()

    def _first_compile(self) -> None:
        """Print the notice (this runs inside Numba's compile call)."""
        self.compiled_here = True
        print(f"{self.command_name}: {compile_notice()}", file=self.stream, flush=True)
