"""The run loop's resolver off the control path: a busy resolver never stalls the FFvI loop."""

from __future__ import annotations

import time

import numpy as np
import pytest

from pneutrunk.cascade.config import default_config
from pneutrunk.cascade.goals import PositionGoal
from pneutrunk.cascade.runtime.run_log import read_run_log
from pneutrunk.cascade.runtime.runtime import Chain
from pneutrunk.cascade.runtime.task_resolver import TaskRequest, TaskResolver

SLOW_S = 0.1


class SlowResolver:
    """A test double: the real resolver after a 100 ms sleep (budget or not)."""

    def __init__(self, resolver) -> None:  # noqa: ANN001
        self.resolver = resolver
        self.calls = 0

    def solve(self, goal, initial_tilts_rad=None, initial_stiffness_bar=None,  # noqa: ANN001
              budget_s=None):  # noqa: ANN001, ANN201
        self.calls += 1
        time.sleep(SLOW_S)
        return self.resolver.solve(goal, initial_tilts_rad=initial_tilts_rad,
                                   initial_stiffness_bar=initial_stiffness_bar,
                                   budget_s=budget_s)


def test_the_ffvi_loop_keeps_its_rate_while_the_resolver_sleeps(tmp_path):
    log = tmp_path / "run.jsonl"
    chain = Chain(default_config(), log_path=log, realtime=True)
    chain.start()
    chain.resolver = slow = SlowResolver(chain.resolver)
    chain.task_resolver.resolver = slow
    goal_tip = chain.tip_pose(np.radians([[4.0, -3.0], [2.0, 3.0], [-2.0, 2.0]]))
    chain.command_pose(PositionGoal(tuple(goal_tip.translation)), motion_time_s=2.0)
    cycles = 100
    with chain:
        chain.step(20)      # catch up with the wall clock after the slow command_pose
        chain.step(cycles)
    run = read_run_log(log)
    period_s = chain.control_period_s
    wall = run.wall_s[-cycles:]
    gaps = np.diff(wall)
    # A loop that waited for the resolver would take 100 ms at every task tick (5 s for
    # these 100 cycles). Paced to the wall clock, it keeps its 10 ms in the median (less
    # while it catches up after a busy machine held it up).
    ticks = cycles // chain.task_every
    assert wall[-1] - wall[0] < 0.5 * ticks * SLOW_S
    assert np.median(gaps) <= 1.5 * period_s
    timing = run.timing
    assert timing is not None
    assert timing["task_cycles"] >= cycles // chain.task_every
    # Most task ticks found the sleeping resolver busy, and said so; its results arrived.
    assert timing["resolver_late"] >= timing["task_cycles"] // 2
    assert slow.calls >= 3
    refs = run.reference_deg[-cycles:]
    assert np.ptp(refs[:, 0, 0]) > 0.1         # targets still changed as results came in


def test_results_come_back_in_the_tick_when_the_solve_keeps_its_budget(default_chain):
    from pneutrunk.cascade.resolver.solver import Resolver

    resolver = Resolver(default_chain)
    worker = TaskResolver(resolver, budget_s=0.5, wait_s=0.5)
    try:
        tip = default_chain.model.tip_pose(np.radians([[2.0, 1.0], [1.0, -1.0], [0.0, 1.0]]))
        request = TaskRequest(PositionGoal(tuple(tip.translation)), np.zeros((3, 2)),
                              default_chain.stiffness_bar.copy(), final=True)
        finished = worker.tick(request)
        assert finished is not None and finished.request is request
        assert finished.result.status == "reached"
        assert worker.late_ticks == 0 and worker.solves == 1
    finally:
        worker.close()


def test_a_resolver_error_reaches_the_loop_thread(default_chain):
    class Broken:
        def solve(self, *args, **kwargs):  # noqa: ANN002, ANN003, ANN202
            raise RuntimeError("broken resolver")

    worker = TaskResolver(Broken(), budget_s=None, wait_s=None)
    try:
        with pytest.raises(RuntimeError, match="broken resolver"):
            worker.tick(TaskRequest(PositionGoal((0.0, 0.0, 0.4)), np.zeros((3, 2)),
                                    np.full(3, 9.0), final=True))
        assert not worker.busy
    finally:
        worker.close()
