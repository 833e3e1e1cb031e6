"""First run on a machine: announce the kernels' compilation, compile the late ones aside.

The project's Numba kernels are compiled on first use and cached on disk (``cache=True``;
the cache lives next to the sources or in ``$NUMBA_CACHE_DIR``), so only the first run on
a machine pays for compilation: about 13 s of CPU on this 2-core machine for the demo's
first goal, two thirds of it the resolver's kernels
(``benchmarks/bench_cold_start.py --kernels`` lists it kernel by kernel, with CPU times).
:class:`KernelWarmup` listens to Numba's ``numba:compile`` event, which Numba raises only
when a kernel is *not* found in its cache (a cache miss), just before it compiles. The
first such event for a project kernel prints one line on stderr; a run whose kernels are
all cached prints nothing. The CLI's ``main`` listens around every command (``cascade demo``,
``run``, ``resolve``, ``bench``, ``twin``, ``experiment``, ...), so whichever compiles first
says so.

On that first cache miss, :class:`KernelWarmup` (when asked, as the CLI does) also starts
``python -m pneutrunk.cascade.warmup``: a helper process that compiles the late kernels
(:func:`late_kernel_arguments`) into the same cache on the other core, while this process
compiles the kernels it needs first. The late kernels are, in this order, the resolver's QP
step (``prepare_step``: the largest kernel, a third of the compile before the first goal,
and the last one a run needs before it: the chain, its load rule and the twin's and FFvI's
kernels come first), the twin's step (the one a run needs just before ``prepare_step``: on
an idle machine the helper has it ready about when the run gets there), the active-set
iteration (needed after the first goal), then the FFvI step (for commands that reach it
late). Whatever the helper has not finished when this process needs it, this process
compiles itself (Numba has no way to wait for another process's compile). By the time
this process calls one it finished, it is in the cache and loads in milliseconds. An
earlier version gave the helper *all* the resolver's kernels: its first goal came 1.12x
later, since the helper became the critical path; this one takes only what comes last.
It compiles by signature, from arguments of the types the callers pass (a test checks
they are the same), so it runs no other kernel. ``PNEUTRUNK_BACKGROUND_COMPILE=0`` turns it off.
"""

from __future__ import annotations

import os
import subprocess
import sys
from collections.abc import Callable
from typing import IO

from numba.core import event

#: Kernels of this project, by module name (Numba also compiles its own helpers).
PROJECT_PACKAGE = "pneutrunk."
#: What the first run's compilation takes on the 2-core reference machine [s].
TYPICAL_COMPILE_S = 15
#: Environment variable that turns the helper process off when set to ``0``.
BACKGROUND_SWITCH = "PNEUTRUNK_BACKGROUND_COMPILE"
#: CLI commands that start the helper: the ones that resolve goals. Not ``plc-sim`` and the
#: other commands: they do not need the resolver's kernels it compiles first, and a core
#: taken for seconds is what a simulated PLC's 10 ms task must not lose.
HELPER_COMMANDS = ("demo", "run", "resolve", "bench")


def compile_notice(estimate_s: float = TYPICAL_COMPILE_S) -> str:
    """The line shown when kernels compile on first use."""
    return (f"compiling numerical kernels (Numba: the resolver's QP and load rule, the "
            f"FFvI step, the twin's physics) for this machine; first run only, "
            f"about {estimate_s:.0f} s...")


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


def late_kernel_arguments() -> tuple[tuple[Callable, tuple], ...]:
    """The late kernels in the helper's order, each with arguments of its callers' types.

    Built from the same record types and constructors as the callers
    (:class:`~pneutrunk.cascade.resolver.solver.Resolver` and its
    :class:`~pneutrunk.cascade.resolver.qp.ResolverQP`,
    :class:`~pneutrunk.modules.control.ffvi.FFvIController`,
    :class:`~pneutrunk.modules.physics.dynamics.ChainDynamics`), without running any kernel.
    """
    import numpy as np

    from pneutrunk.cascade.resolver.feedforward import BAND_DTYPE
    from pneutrunk.cascade.resolver.qp import (
        CostWeights,
        GoalLinearisation,
        StepLimits,
        StepStart,
        active_set_iteration,
        prepare_step,
        qp_buffer_size,
        qp_views,
    )
    from pneutrunk.modules.calibration.feedforward import FEEDFORWARD_DTYPE
    from pneutrunk.modules.control.ffvi_step import (
        CONFIG_DTYPE,
        STATE_DTYPE,
        ffvi_step,
        output_arrays,
    )
    from pneutrunk.modules.kinematics import GEOMETRY_DTYPE
    from pneutrunk.modules.physics.bellows import BELLOWS_DTYPE
    from pneutrunk.modules.physics.forces import (
        BELLOWS_STATE_DTYPE,
        JOINT_DTYPE,
        MOTION_DTYPE,
        REGULATOR_DTYPE,
        RELAXATION_DTYPE,
        twin_step_to_forces,
    )

    tilt_deg = (0.0, 0.0)
    step = (0.01, 0.0, 0.0)  # (dt_s, gain, drop_bar)
    ffvi = (tilt_deg, tilt_deg, step, np.zeros((3, 6)), np.zeros(1, GEOMETRY_DTYPE),
            np.zeros(1, CONFIG_DTYPE), np.zeros(1, STATE_DTYPE), output_arrays())
    plant = (np.zeros(1, GEOMETRY_DTYPE), np.zeros(1, BELLOWS_DTYPE), np.zeros(1, JOINT_DTYPE),
             np.zeros(1, REGULATOR_DTYPE), np.zeros(1, RELAXATION_DTYPE))
    chain_state = (np.zeros(2), np.zeros(2), np.zeros(2), np.zeros(2),  # q, v, a, tau
                   np.zeros((1, 2), dtype=np.int64), np.zeros((1, 3)), np.zeros(1, MOTION_DTYPE),
                   np.zeros((1, 3), BELLOWS_STATE_DTYPE))
    twin = (plant, np.zeros((1, 3)), chain_state, 1e-3, True, True)  # setpoints, dt_s, flags
    n = 1  # the types do not depend on the module count
    qp = qp_views(np.zeros(qp_buffer_size(n)), n)
    step_args = (np.zeros(n, FEEDFORWARD_DTYPE),
                 GoalLinearisation(np.zeros((3, 2 * n)), np.zeros(3), np.zeros(3)),
                 CostWeights(damping=0.0, regularisation=0.0, posture_squared=0.0,
                             stiffness_step=0.0),
                 StepStart(np.zeros((n, 2)), np.zeros(n), np.zeros(n), np.zeros((n, 3))),
                 StepLimits(np.zeros(n, BAND_DTYPE), 0.0, 0.0), qp)
    # The active-set iteration and, compiled within it, the refinement it calls.
    active_set = (qp, 5, np.zeros(3 * n), np.zeros(6 * n))  # rounds, x, multipliers
    return ((prepare_step, step_args), (twin_step_to_forces, twin),
            (active_set_iteration, active_set), (ffvi_step, ffvi))


def compile_late_kernels() -> None:
    """Compile (or load from the cache) the late kernels for their callers' types."""
    from numba import typeof

    for kernel, arguments in late_kernel_arguments():
        kernel.compile(tuple(typeof(a) for a in arguments))


def start_background_compile() -> subprocess.Popen | None:
    """Start the helper process (``None`` when :data:`BACKGROUND_SWITCH` is ``0``)."""
    if os.environ.get(BACKGROUND_SWITCH, "1") == "0":
        return None
    return subprocess.Popen([sys.executable, "-m", "pneutrunk.cascade.warmup"],
                            stdin=subprocess.DEVNULL, stdout=subprocess.DEVNULL,
                            stderr=subprocess.DEVNULL)


class KernelWarmup:
    """Announce a first-run compilation of the project's kernels.

    Use as a context manager around the run (or :meth:`start` and :meth:`stop`).

    Args:
        stream: Where the notice goes (stderr: it must not mix with ``--json`` stdout).
        command_name: Prefix of the notice (e.g. ``cascade demo``).
        background: On the first cache miss, also start the helper process that compiles
            the late kernels (see the module docs); :meth:`stop` ends it if it still
            runs.
    """

    def __init__(self, stream: IO[str] | None = None, command_name: str = "cascade",
                 background: bool = False) -> None:
        self.stream = stream if stream is not None else sys.stderr
        self.command_name = command_name
        self.background = background
        self.compiled_here = False
        #: The helper process, once started.
        self.helper: subprocess.Popen | None = None
        self._listener = _FirstProjectCompile(self._first_compile)
        self._listening = False

    def start(self) -> KernelWarmup:
        """Start listening for compilations of project kernels."""
        event.register("numba:compile", self._listener)
        self._listening = True
        return self

    def stop(self) -> None:
        """Stop listening, and end the helper if it still runs (twice is harmless).

        A helper ended early leaves nothing broken: Numba writes each cache entry whole
        (a new file moved into place), and what it did not write compiles on next use.
        """
        if self._listening:
            event.unregister("numba:compile", self._listener)
            self._listening = False
        if self.helper is not None and self.helper.poll() is None:
            self.helper.terminate()
            self.helper.wait()

    def __enter__(self) -> KernelWarmup:
        return self.start()

    def __exit__(self, *exc: object) -> None:
        self.stop()

    def _first_compile(self) -> None:
        """Print the notice, start the helper (this runs inside Numba's compile call)."""
        self.compiled_here = True
        print(f"{self.command_name}: {compile_notice()}", file=self.stream, flush=True)
        if self.background:
            self.helper = start_background_compile()


if __name__ == "__main__":
    compile_late_kernels()
