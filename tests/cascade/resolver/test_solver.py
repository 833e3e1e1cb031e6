"""The OSQP cascade resolver: building blocks against references, then whole solves."""

from __future__ import annotations

import math

import numpy as np
import pinocchio as pin
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st

from pneutrunk.cascade.config import ChainConfig
from pneutrunk.cascade.goals import AxisGoal, GoalError, PoseGoal, PositionGoal
from pneutrunk.cascade.model import build_chain
from pneutrunk.cascade.resolver import solver as solver_module
from pneutrunk.cascade.resolver.limits import check_targets, sample_feasible_targets
from pneutrunk.cascade.resolver.solver import STATUSES, Resolver

FAST = settings(max_examples=8, deadline=None, derandomize=True)
MAX_POSITION_MM = 0.1
MAX_ORIENTATION_DEG = 0.05


def fractions(n: int):
    """Positions in each module's tilt range, as hypothesis draws them."""
    return st.lists(st.floats(-1.0, 1.0), min_size=2 * n, max_size=2 * n).map(
        lambda v: np.reshape(v, (n, 2)))


# -- building blocks ---------------------------------------------------------------------------


@FAST
@given(tilts=fractions(4), levels=st.lists(st.floats(0.0, 1.0), min_size=4, max_size=4))
def test_stacked_feedforward_matches_each_model(resolver_for, tilts, levels):
    r = resolver_for(4)
    lim, rng = r.tilt_limits_rad, r.p_agr_range_bar
    t = lim.mean(axis=2) + tilts * 0.5 * (lim[:, :, 1] - lim[:, :, 0])
    s = rng[:, 0] + np.asarray(levels) * (rng[:, 1] - rng[:, 0])
    ev = r.ff.evaluate(t, s)
    for k, model in enumerate(r.chain.feedforward):
        ax, ay = np.degrees(t[k])
        assert ev.pressures_bar[k] == pytest.approx(model.pressures_bar(ax, ay, s[k]), abs=1e-12)
        jac = model.jacobian(ax, ay, s[k])
        assert ev.dp_dtilt_bar_per_rad[k] == pytest.approx(
            np.degrees(1.0) * jac.dp_dalpha_bar_per_deg, rel=1e-10, abs=1e-10)
        assert ev.dp_dagr[k] == pytest.approx(jac.dp_dagr, rel=1e-10, abs=1e-12)


def test_stacked_feedforward_derivatives_match_finite_differences(resolver_for):
    r = resolver_for(3)
    t = np.radians([[4.0, -3.0], [-6.0, 2.0], [1.0, 7.0]])
    s = np.array([9.0, 10.0, 11.0])
    ev, h = r.ff.evaluate(t, s), 1e-6
    for k in range(3):
        for a in range(2):
            d = np.zeros((3, 2))
            d[k, a] = h
            fd = (r.ff.pressures(t + d, s) - r.ff.pressures(t - d, s))[k] / (2 * h)
            assert ev.dp_dtilt_bar_per_rad[k, :, a] == pytest.approx(fd, rel=1e-6, abs=1e-6)
        e = np.zeros(3)
        e[k] = h
        fd = (r.ff.pressures(t, s + e) - r.ff.pressures(t, s - e))[k] / (2 * h)
        assert ev.dp_dagr[k] == pytest.approx(fd, rel=1e-6, abs=1e-7)


GOALS = {
    "position": lambda pose: PositionGoal(tuple(pose.translation)),
    "pose": lambda pose: PoseGoal.from_se3(pose),
    "axis": lambda pose: AxisGoal(tuple(pose.translation), axis=tuple(pose.rotation[:, 0]),
                                  tool_axis=(1.0, 0.0, 0.0)),
}


@pytest.mark.parametrize("kind", sorted(GOALS))
def test_goal_jacobians_match_finite_differences(default_chain, kind):
    """``e(t + d) = e(t) - J d`` to first order for every goal type."""
    model, data = default_chain.model.model, default_chain.model.model.createData()
    fid = default_chain.frame_id("tip")
    goal = GOALS[kind](default_chain.model.tip_pose(np.radians([[5, -4], [3, 6], [-2, 8]])))
    cols = default_chain.model.tilt_q_index.reshape(-1)

    def term(tilts):
        q = default_chain.model.tilts_to_q(tilts)
        pin.computeJointJacobians(model, data, q)
        pin.updateFramePlacement(model, data, fid)
        jac = pin.getFrameJacobian(model, data, fid, pin.ReferenceFrame.LOCAL_WORLD_ALIGNED)
        return goal.error_term(data.oMf[fid], jac[:, cols])

    t0 = np.radians([[1.0, 2.0], [-3.0, 1.0], [2.0, -1.0]])
    base, h = term(t0), 1e-7
    for j in range(6):
        d = np.zeros(6)
        d[j] = h
        fd = (term(t0 - d.reshape(3, 2)).error - term(t0 + d.reshape(3, 2)).error) / (2 * h)
        assert base.jacobian[:, j] == pytest.approx(fd, rel=1e-5, abs=1e-7)


@pytest.fixture(scope="module")
def loaded_case(resolver_for):
    """A tip payload and feasible tilts at which the load rule binds on the base module.

    Searched over payloads and tilts so the test does not hang on one calibration's numbers.
    """
    for mass in (1.0, 2.0, 3.0, 5.0, 8.0):
        r = resolver_for(3, payload={"mass_kg": mass, "offset_m": (0.0, 0.0, 0.0)})
        lim = r.tilt_limits_rad[0, 0, 1]
        for frac in (0.4, 0.6, 0.8):
            tilts, stiffness = sample_feasible_targets(r, fractions=np.tile([frac, 0.0], (3, 1)))
            s_min = r.minimum_stiffness_bar(tilts)
            if np.isfinite(s_min[0]) and s_min[0] > r.p_agr_range_bar[0, 0] + 0.05:
                return r, tilts, mass, frac * lim
    pytest.fail("no payload up to 8 kg makes the load rule bind")


def test_load_rule_base_modules_need_more_stiffness_under_a_tip_payload(resolver_for,
                                                                        loaded_case):
    loaded, tilts, _, _ = loaded_case
    bare = resolver_for(3)
    s_bare, s_loaded = bare.minimum_stiffness_bar(tilts), loaded.minimum_stiffness_bar(tilts)
    assert s_loaded[0] > s_loaded[-1]
    assert np.all(np.diff(s_loaded) <= 1e-9)           # base to tip: never more
    assert np.all(s_loaded >= s_bare - 1e-9)
    sag = loaded.load.sag_rad(tilts, loaded.chain.model.tilts_to_q(tilts))
    assert np.all(np.diff(sag, axis=1) <= 1e-12)       # stiffer at higher P_agr
    assert np.all(sag[:, 0] >= sag[-1, 0] - 1e-12)     # the tip module carries the least
    assert np.all(loaded.minimum_stiffness_bar(np.zeros((3, 2))) ==
                  loaded.p_agr_range_bar[:, 0])        # upright: no gravity torque


def test_resolved_targets_respect_the_load_minimum_under_payload(loaded_case):
    r, tilts, _, _ = loaded_case
    res = r.solve(PoseGoal.from_se3(r.chain.model.tip_pose(tilts)))
    assert res.status in ("reached", "clamped")
    mins = [m.min_stiffness_bar for m in res.modules]
    assert mins[0] > mins[-1]
    assert res.stiffness_bar[0] >= mins[0] - 1e-3
    assert check_targets(r, res.tilts_rad, res.stiffness_bar).ok()


# -- whole solves ------------------------------------------------------------------------------


@pytest.mark.parametrize("n", range(1, 9))
@FAST
@given(data=st.data())
def test_reachable_goals_are_resolved(resolver_for, n, data):
    """The tip pose of any feasible target set is reached to 0.1 mm and 0.05 deg."""
    r = resolver_for(n)
    tilts, _ = sample_feasible_targets(r, fractions=data.draw(fractions(n)))
    pose = r.chain.model.tip_pose(tilts)
    kind = data.draw(st.sampled_from(sorted(GOALS)))
    res = r.solve(GOALS[kind](pose))
    assert res.status in ("reached", "clamped")
    assert res.position_error_mm <= MAX_POSITION_MM
    assert res.orientation_error_deg is None or res.orientation_error_deg <= MAX_ORIENTATION_DEG
    assert np.linalg.norm(res.tip_position_m - pose.translation) * 1e3 <= MAX_POSITION_MM
    assert check_targets(r, res.tilts_rad, res.stiffness_bar).ok()


# Tip poses of 7-module targets whose first solution found overloads a module (found by a
# seeded search; without the relief each one ends 'overloaded').
_OVERLOADING_FRACTIONS = {
    "a": [[-0.1, -0.4], [0.5, -0.9], [-0.9, -0.2], [-0.5, 0.7], [0.5, 0.1], [0.3, 0.4],
          [0.6, 0.9]],
    "b": [[-0.7, -1.0], [0.7, 0.4], [0.5, -0.4], [-0.2, -0.6], [0.2, 0.7], [0.6, 0.9],
          [-0.5, 0.4]],
}


@pytest.mark.parametrize("case", sorted(_OVERLOADING_FRACTIONS))
def test_a_met_but_overloaded_solution_is_relieved_to_one_that_carries_its_load(
        resolver_for, monkeypatch, case):
    """On the PneuTrunk's 7 modules the first solution of a pose goal can hold a module
    where no P_agr of its range carries its load; the relief finds another solution of the
    redundant chain with the goal still met and every load carried."""
    r = resolver_for(7)
    tilts, _ = sample_feasible_targets(r, fractions=np.array(_OVERLOADING_FRACTIONS[case]))
    goal = PoseGoal.from_se3(r.chain.model.tip_pose(tilts))
    monkeypatch.setattr(solver_module, "_RELIEF_ITERATIONS", 0)
    unrelieved = r.solve(goal)
    assert unrelieved.status == "overloaded" and unrelieved.overloaded_modules
    monkeypatch.undo()
    res = r.solve(goal)
    assert res.status in ("reached", "clamped")
    assert res.position_error_mm <= MAX_POSITION_MM
    assert res.orientation_error_deg <= MAX_ORIENTATION_DEG
    assert np.all(np.isfinite(res.min_stiffness_bar))
    assert np.all(res.stiffness_bar >= res.min_stiffness_bar - 1e-3)
    assert check_targets(r, res.tilts_rad, res.stiffness_bar).ok()


@pytest.mark.parametrize("n", [1, 3, 6])
@FAST
@given(position=st.tuples(st.floats(-0.6, 0.6), st.floats(-0.6, 0.6), st.floats(-0.2, 1.2)),
       rpy=st.one_of(st.none(), st.tuples(*[st.floats(-1.0, 1.0)] * 3)),
       stiffness=st.floats(1.0, 15.0))
def test_any_goal_gives_feasible_finite_targets(resolver_for, n, position, rpy, stiffness):
    r = resolver_for(n)
    goal = PositionGoal(position, stiffness_bar=(stiffness,) * n) if rpy is None else \
        PoseGoal.from_rpy(position, rpy, stiffness_bar=(stiffness,) * n)
    res = r.solve(goal)
    assert res.status in STATUSES
    check = check_targets(r, res.tilts_rad, res.stiffness_bar)
    assert check.ok(), check
    values = np.r_[res.tilts_rad.ravel(), res.stiffness_bar, res.pressures_bar.ravel(),
                   res.position_error_m]
    assert np.all(np.isfinite(values))
    pressures = np.array([m.pressures_bar for m in res.modules])
    assert pressures == pytest.approx(r.ff.pressures(res.tilts_rad, res.stiffness_bar))
    if res.status == "unreachable":
        tol_ori = r.settings.orientation_tolerance_deg
        assert res.position_error_mm > r.settings.position_tolerance_mm or (
            res.orientation_error_deg is not None and res.orientation_error_deg > tol_ori)


def test_far_goal_is_unreachable_with_its_residual(resolver_for):
    r = resolver_for(3)
    res = r.solve(PositionGoal((0.0, 0.0, 2.0)))
    assert res.status == "unreachable"
    tip = r.chain.model.tip_pose(res.tilts_rad).translation
    assert res.position_error_m == pytest.approx(np.linalg.norm(tip - [0, 0, 2.0]))
    assert res.position_error_mm > 1000.0
    assert check_targets(r, res.tilts_rad, res.stiffness_bar).ok()


def test_requested_stiffness_is_kept_when_feasible(resolver_for):
    r = resolver_for(2)
    lo, hi = r.p_agr_range_bar[0]
    want = (0.6 * lo + 0.4 * hi,) * 2
    res = r.solve(PositionGoal(tuple(r.chain.model.tip_pose(np.zeros((2, 2))).translation),
                               stiffness_bar=want))
    assert res.status == "reached"
    assert res.stiffness_bar == pytest.approx(want, abs=1e-3)


def test_stiffness_out_of_range_is_clamped(resolver_for):
    r = resolver_for(2)
    res = r.solve(PositionGoal(tuple(r.chain.model.tip_pose(np.zeros((2, 2))).translation),
                               stiffness_bar=(20.0, 1.0)))
    assert res.status == "clamped"
    assert res.stiffness_bar == pytest.approx(r.p_agr_range_bar[[0, 1], [1, 0]], abs=1e-9)
    assert [m.stiffness_clamped for m in res.modules] == [True, True]


def test_stiffness_gives_way_to_the_goal_at_the_pressure_band(resolver_for):
    """A tilt the band forbids at the requested P_agr is reached at another P_agr."""
    r = resolver_for(1)
    lo, hi = r.pressure_band_bar
    grid = r.load.grid_bar[0]
    tilt = np.radians([[10.0, 0.0]])
    p = np.array([r.ff.pressures(tilt, [g])[0] for g in grid])
    ok = np.all((p >= lo[0]) & (p <= hi[0]), axis=1)
    if ok.all() or not ok.any():
        pytest.skip("the shipped model's band does not constrain this tilt")
    request = grid[~ok][0]
    res = r.solve(PoseGoal.from_se3(r.chain.model.tip_pose(tilt), stiffness_bar=(request,)))
    assert res.status == "clamped"
    assert res.position_error_mm <= MAX_POSITION_MM
    assert check_targets(r, res.tilts_rad, res.stiffness_bar).ok()


def test_warm_start_from_the_result_converges_at_once(resolver_for):
    r = resolver_for(4)
    tilts, _ = sample_feasible_targets(r, fractions=np.full((4, 2), 0.3))
    goal = PoseGoal.from_se3(r.chain.model.tip_pose(tilts))
    first = r.solve(goal)
    again = r.solve(goal, initial_tilts_rad=first.tilts_rad,
                    initial_stiffness_bar=first.stiffness_bar)
    assert again.iterations == 0 and again.qp_solves == 0
    assert again.tilts_rad == pytest.approx(first.tilts_rad)


def test_one_qp_problem_serves_every_goal(resolver_for):
    r = resolver_for(2)
    solver = r.qp.osqp_problem
    for goal in (PositionGoal((0.01, 0.0, 0.3)), PoseGoal((0.0, 0.01, 0.31)),
                 AxisGoal((0.0, 0.0, 0.32), axis=(0.05, 0.0, 1.0))):
        r.solve(goal)
    assert r.qp.osqp_problem is solver


@pytest.mark.parametrize("bad", [
    lambda: PositionGoal((0.0, math.nan, 0.3)),
    lambda: PoseGoal((0.0, 0.0, 0.3), rotation=np.diag([1.0, 1.0, -1.0])),
    lambda: AxisGoal((0.0, 0.0, 0.3), axis=(0.0, 0.0, 0.0)),
    lambda: PositionGoal((0.0, 0.0, 0.3), stiffness_bar=(-1.0,)),
])
def test_malformed_goals_are_rejected(bad):
    with pytest.raises(GoalError):
        bad()


def test_malformed_starts_are_rejected(resolver_for):
    r = resolver_for(2)
    goal = PositionGoal((0.0, 0.0, 0.3))
    with pytest.raises(GoalError):
        r.solve(goal, initial_tilts_rad=np.zeros(3))
    with pytest.raises(GoalError):
        r.solve(goal, initial_stiffness_bar=[math.inf, 9.0])
    with pytest.raises(GoalError):
        r.solve(PositionGoal((0.0, 0.0, 0.3), stiffness_bar=(9.0,)))


def test_module_docstring_example_runs():
    import pneutrunk.cascade.resolver.solver as module

    block = module.__doc__.split("Example::")[1]
    code = "\n".join(line[4:] for line in block.splitlines() if line.startswith("    "))
    namespace: dict = {}
    exec(code, namespace)  # noqa: S102 - our own documented example
    assert namespace["result"].status == "reached"
    assert namespace["result"].position_error_mm <= MAX_POSITION_MM


def test_goals_for_other_frames(resolver_for):
    r = resolver_for(3)
    tilts = np.radians([[4.0, -3.0], [2.0, 5.0], [0.0, 0.0]])
    mid = r.chain.model.top_poses(tilts)[1]
    res = r.solve(PositionGoal(tuple(mid.translation), frame="m2_top"))
    assert res.status == "reached" and res.position_error_mm <= MAX_POSITION_MM
    assert res.tilts_rad[2] == pytest.approx([0.0, 0.0], abs=1e-6)   # nothing asks it to move
    from pneutrunk.cascade.model import FrameNotFoundError

    with pytest.raises(FrameNotFoundError):
        r.solve(PositionGoal((0.0, 0.0, 0.3), frame="gripper"))


# -- time budget, warm starts ------------------------------------------------------------------


def test_a_spent_budget_returns_the_feasible_start_as_timed_out(resolver_for):
    """A budget gone by the first check: no step is taken; the start comes back, flagged."""
    r = resolver_for(3)
    tilts, _ = sample_feasible_targets(r, fractions=np.full((3, 2), 0.6))
    res = r.solve(PoseGoal.from_se3(r.chain.model.tip_pose(tilts)), budget_s=1e-9)
    assert res.status == "timed_out" and res.iterations == 0
    assert res.tilts_rad == pytest.approx(np.zeros((3, 2)))
    tip = r.chain.model.tip_pose(res.tilts_rad).translation
    assert res.position_error_m == pytest.approx(np.linalg.norm(tip - r.chain.model.tip_pose(
        tilts).translation))
    assert check_targets(r, res.tilts_rad, res.stiffness_bar).ok()


def test_a_budget_stops_a_long_solve_at_its_best_feasible_iterate(resolver_for):
    """Just off the workspace, a cold solve searches with restarts; a budget cuts it short
    with a residual no worse than the start's."""
    r = resolver_for(3)
    tilts, _ = sample_feasible_targets(r, fractions=np.full((3, 2), 1.0))
    pose = r.chain.model.tip_pose(tilts)
    goal = PositionGoal(tuple(pose.translation + 0.004 * pose.translation
                              / np.linalg.norm(pose.translation)))
    full = r.solve(goal)
    cut = r.solve(goal, budget_s=2e-4)
    assert full.status == "unreachable" and cut.status in ("timed_out", "unreachable")
    assert cut.iterations <= full.iterations
    start_error = np.linalg.norm(r.chain.model.tip_pose(np.zeros((3, 2))).translation
                                 - np.asarray(goal.position_m))
    assert cut.position_error_m <= start_error
    assert check_targets(r, cut.tilts_rad, cut.stiffness_bar).ok()


class _TickingClock:
    """A clock that advances a fixed step at every reading: iterations cost "time" in
    proportion to the clock readings they make, the same on every machine."""

    def __init__(self, step_s: float) -> None:
        self.now_s, self.step_s = 0.0, step_s

    def __call__(self) -> float:
        self.now_s += self.step_s
        return self.now_s


@pytest.mark.parametrize("budget_s", [2e-3, 5e-3])
def test_a_budget_is_kept_once_the_iteration_cost_is_known(budget_s):
    """After a first solve has measured what an iteration costs, a long budgeted solve
    only starts an iteration that fits: it ends within its budget, not one iteration after
    it, and still at a feasible iterate."""
    clock = _TickingClock(1e-4)
    r = Resolver(build_chain(ChainConfig(name="t3", module_count=3)), clock=clock)
    tilts, _ = sample_feasible_targets(r, fractions=np.full((3, 2), 1.0))
    pose = r.chain.model.tip_pose(tilts)
    r.solve(PositionGoal(tuple(pose.translation)))          # learns the iteration cost
    assert r.iteration_estimate_s > 0.0
    off = PositionGoal(tuple(pose.translation + 0.004 * pose.translation
                             / np.linalg.norm(pose.translation)))
    started_s = clock.now_s
    res = r.solve(off, budget_s=budget_s)
    assert res.status == "timed_out" and res.iterations > 1
    # The solve's first reading starts its budget: one step after started_s.
    assert clock.now_s - started_s <= budget_s + clock.step_s * (1.0 + 1e-9)
    assert check_targets(r, res.tilts_rad, res.stiffness_bar).ok()


@pytest.mark.parametrize("budget", [0.0, -1.0, math.nan, math.inf])
def test_a_bad_budget_is_rejected(resolver_for, budget):
    with pytest.raises(GoalError, match="budget_s"):
        resolver_for(1).solve(PositionGoal((0.0, 0.0, 0.1)), budget_s=budget)


def test_a_warm_start_near_the_goal_does_not_restart(resolver_for):
    """Tracking a point that moved 1 mm off the workspace: no restart search (a cold solve
    of the same goal may restart), the closest feasible targets all the same."""
    r = resolver_for(3)
    tilts, stiffness = sample_feasible_targets(r, fractions=np.full((3, 2), 1.0))
    pose = r.chain.model.tip_pose(tilts)
    outward = pose.translation / np.linalg.norm(pose.translation)
    goal = PositionGoal(tuple(pose.translation + 0.001 * outward))
    warm = r.solve(goal, initial_tilts_rad=tilts, initial_stiffness_bar=stiffness)
    assert warm.restarts == 0
    assert warm.status in ("unreachable", "reached", "clamped")
    assert warm.position_error_mm <= 1.0 + 1e-6     # no worse than where it started
    assert check_targets(r, warm.tilts_rad, warm.stiffness_bar).ok()
