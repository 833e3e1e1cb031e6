"""The run loop's resolver, off the control path: its own thread, a budget, held targets.

:class:`TaskResolver` runs :meth:`Resolver.solve` in a worker thread. At a task tick the
loop calls :meth:`TaskResolver.tick`: it hands the worker the new request if the worker is
idle and waits for the result at most ``wait_s`` (the solve's own budget, so a solve that
keeps to it is applied in the tick it was asked in); if the worker is still busy it does
not wait at all. A solve that takes longer does not
hold up the loop: the tick returns nothing, the module controllers keep running on the last
targets, and the result is picked up at a later tick; every tick at which the previous solve
was still running is counted (``late_ticks``). Off the wall clock (a simulated run paced by
its own chain time) the loop waits for every result (``wait_s=None``), so a simulated run
does not depend on how busy the machine is.

The worker is a thread, not a process: the resolver's compiled kernels and OSQP run without
Python objects, and while the worker holds the interpreter the loop thread gets it back at
the latest after ``sys.getswitchinterval()`` (5 ms by default).
"""

from __future__ import annotations

import threading
from dataclasses import dataclass
from typing import Any, Protocol

import numpy as np

from pneutrunk.cascade.goals import Goal


class SolvesGoals(Protocol):
    """What the task resolver needs of a resolver."""

    def solve(self, goal: Goal, initial_tilts_rad: np.ndarray | None = None,
              initial_stiffness_bar: np.ndarray | None = None,
              budget_s: float | None = None) -> Any:
        """Resolve ``goal`` warm-started from the given targets within ``budget_s``."""
        ...


@dataclass(frozen=True)
class TaskRequest:
    """One goal for the worker.

    Attributes:
        goal: The goal.
        tilts_rad: ``(N, 2)`` warm start [rad].
        stiffness_bar: ``(N,)`` warm start [bar].
        final: Whether the goal is the last one of its motion.
    """

    goal: Goal
    tilts_rad: np.ndarray
    stiffness_bar: np.ndarray
    final: bool


@dataclass(frozen=True)
class TaskResult:
    """A finished solve and what it was asked.

    Attributes:
        request: The request.
        result: The resolver's result.
    """

    request: TaskRequest
    result: Any


class TaskResolver:
    """A resolver in a worker thread, fed at task ticks.

    Args:
        resolver: The resolver (or a test double with the same ``solve``).
        budget_s: Time budget of each solve [s] (``None``: none).
        wait_s: Longest wait for a result at a tick [s] (``None``: wait for it).
    """

    def __init__(self, resolver: SolvesGoals, budget_s: float | None,
                 wait_s: float | None) -> None:
        self.resolver = resolver
        self.budget_s = budget_s
        self.wait_s = wait_s
        #: Task ticks at which the previous solve had not finished (targets held).
        self.late_ticks = 0
        #: Solves whose result came back ``timed_out``.
        self.timed_out = 0
        self.solves = 0
        self._lock = threading.Lock()
        self._wake = threading.Condition(self._lock)
        self._pending: TaskRequest | None = None
        self._busy = False
        self._finished: TaskResult | None = None
        self._done = threading.Event()
        self._error: BaseException | None = None
        self._closed = False
        self._thread = threading.Thread(target=self._work, name="cascade-resolver", daemon=True)
        self._thread.start()

    @property
    def busy(self) -> bool:
        """Whether a solve is running or waiting to run."""
        with self._lock:
            return self._busy

    def tick(self, request: TaskRequest) -> TaskResult | None:
        """A task tick: submit ``request`` if the worker is idle, then collect a result.

        Returns:
            The newest finished solve (possibly of an earlier request), or ``None`` if none
            finished in time (the caller holds its targets).

        Raises:
            BaseException: What the resolver raised in the worker (re-raised here).
        """
        with self._lock:
            late = self._busy
            if late:
                self.late_ticks += 1
            else:
                self._pending, self._busy = request, True
                self._done.clear()
                self._wake.notify()
        if not late:   # the late solve's result is collected at a later tick, unwaited
            self._done.wait(self.wait_s)
        return self._collect()

    def _collect(self) -> TaskResult | None:
        with self._lock:
            if self._error is not None:
                error, self._error = self._error, None
                raise error
            finished, self._finished = self._finished, None
        return finished

    def _work(self) -> None:
        while True:
            with self._lock:
                while self._pending is None and not self._closed:
                    self._wake.wait()
                if self._closed:
                    return
                request, self._pending = self._pending, None
            try:
                result = self.resolver.solve(request.goal,
                                             initial_tilts_rad=request.tilts_rad,
                                             initial_stiffness_bar=request.stiffness_bar,
                                             budget_s=self.budget_s)
            except BaseException as exc:  # noqa: BLE001 - handed to the loop thread
                with self._lock:
                    self._error, self._busy = exc, False
                self._done.set()
                continue
            with self._lock:
                self._finished = TaskResult(request, result)
                self._busy = False
                self.solves += 1
                if getattr(result, "status", None) == "timed_out":
                    self.timed_out += 1
            self._done.set()

    def close(self) -> None:
        """Stop the worker (a running solve finishes first; idempotent)."""
        with self._lock:
            self._closed = True
            self._wake.notify()
        self._thread.join(timeout=5.0)
