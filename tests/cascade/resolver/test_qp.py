"""The resolver's QP: its value buffer, kernels against NumPy references, solves."""

from __future__ import annotations

import numpy as np
import pytest

from pneutrunk.cascade.resolver.qp import (
    CostWeights,
    GoalLinearisation,
    QPSettings,
    ResolverQP,
    StepStart,
    _solve_in_place,
    qp_buffer_size,
    qp_views,
)


@pytest.mark.parametrize("n", [1, 2, 5])
def test_the_views_tile_the_buffer(n):
    values = np.zeros(qp_buffer_size(n))
    for i, view in enumerate(qp_views(values, n)):
        assert np.shares_memory(view, values) and view.flags.c_contiguous
        assert np.all(view == 0.0)        # no overlap with an earlier field
        view[...] = i + 1
    assert np.all(values > 0.0)           # nothing left over


def test_the_linear_solve_matches_numpy():
    rng = np.random.default_rng(3)
    for size in (2, 4, 13):
        matrix = rng.standard_normal((size, size)) + 0.1 * np.eye(size)
        matrix[0, 0] = 0.0                 # needs a pivot
        rhs = rng.standard_normal(size)
        x = rhs.copy()
        assert _solve_in_place(matrix.copy(), x)
        assert x == pytest.approx(np.linalg.solve(matrix, rhs), rel=1e-9, abs=1e-12)
    singular = np.array([[1.0, 2.0], [2.0, 4.0]])
    assert not _solve_in_place(singular, np.ones(2))
    assert not _solve_in_place(np.full((2, 2), np.nan), np.ones(2))


def test_a_step_is_written_as_its_numpy_reference(resolver_for):
    r = resolver_for(3)
    n, rng = 3, np.random.default_rng(5)
    tilts = 0.3 * r.tilt_limits_rad[:, :, 1]
    stiffness = r.chain.stiffness_bar.copy()
    floor = r.p_agr_range_bar[:, 0].copy()
    margin = np.full((n, 3), 0.01)
    goal = GoalLinearisation(rng.standard_normal((6, 2 * n)), rng.uniform(1.0, 5.0, 6),
                             1e-3 * rng.standard_normal(6))
    weights = CostWeights(damping=1e-2, regularisation=1e-3, posture_squared=1e-4,
                          stiffness_step=1e-6)
    qp = ResolverQP(n)
    limits = r._limits   # the resolver's own limits, as it passes them to its QP
    added = qp.linearise_and_fill(r.ff.records, goal, weights, StepStart(
        tilts, stiffness, floor, margin), limits)
    a = qp.arrays
    jw = goal.row_weights[:, None] * goal.jacobian
    gauss_newton = jw.T @ jw
    d = gauss_newton.diagonal().max()
    assert added == pytest.approx(1e-2 + 1e-3 * d + 1e-4)
    assert a.cost_matrix[:2 * n, :2 * n] == pytest.approx(gauss_newton + added * np.eye(2 * n))
    assert np.diag(a.cost_matrix)[2 * n:] == pytest.approx(np.full(n, 1e-6 * d))
    gradient = 1e-4 * tilts.ravel() - jw.T @ (goal.row_weights * goal.error)
    assert a.gradient == pytest.approx(np.r_[gradient, np.zeros(n)])
    model = r.ff.evaluate(tilts, stiffness)
    assert a.pressures_bar == pytest.approx(model.pressures_bar)
    assert a.dp_dtilt == pytest.approx(model.dp_dtilt_bar_per_rad)
    assert a.dp_dstiffness == pytest.approx(model.dp_dagr)
    lo_t, hi_t = r.tilt_limits_rad[:, :, 0].ravel(), r.tilt_limits_rad[:, :, 1].ravel()
    step_t, step_s = limits.max_tilt_step_rad, limits.max_stiffness_step_bar
    p_lo, p_hi = r.pressure_band_bar
    hi_p = (p_hi - margin - model.pressures_bar).ravel()
    lower = np.r_[np.clip(lo_t - tilts.ravel(), -step_t, step_t),
                  np.clip(floor - stiffness, -step_s, step_s),
                  np.minimum((p_lo + margin - model.pressures_bar).ravel(), hi_p)]
    upper = np.r_[np.clip(hi_t - tilts.ravel(), -step_t, step_t),
                  np.clip(r.p_agr_range_bar[:, 1] - stiffness, -step_s, step_s), hi_p]
    assert a.lower == pytest.approx(lower) and a.upper == pytest.approx(upper)
    # the unconstrained minimiser, and the CSC values of P's upper triangle
    assert a.tilt_step == pytest.approx(np.linalg.solve(a.cost_matrix[:2 * n, :2 * n],
                                                        -gradient), rel=1e-9)
    rows, cols = np.triu_indices(2 * n)
    order = np.lexsort((rows, cols))             # column by column
    assert a.cost_values[:rows.size] == pytest.approx(
        a.cost_matrix[rows[order], cols[order]])


@pytest.mark.parametrize("shortcut", [True, False])
def test_qp_solves_a_box_constrained_least_squares_problem(shortcut):
    qp = ResolverQP(1, QPSettings(unconstrained_first=shortcut))
    hess = np.array([[2.0, 0.5], [0.5, 1.0]])
    qp.set_cost(hess, 1.0, np.array([-2.0, -1.0]))
    qp.set_pressure_rows(np.zeros((1, 3, 2)), np.zeros((1, 3)))
    lower, upper = np.full(6, -10.0), np.full(6, 10.0)
    qp.set_bounds(lower, upper)
    free = qp.solve()
    assert free.ok and free.dq.ravel() == pytest.approx(np.linalg.solve(hess, [2.0, 1.0]),
                                                        abs=1e-5)
    upper[0] = 0.2                      # bound alpha_x's step
    qp.set_bounds(lower, upper)
    bound = qp.solve()
    assert bound.dq[0, 0] == pytest.approx(0.2, abs=1e-5)
    assert bound.dq[0, 1] == pytest.approx((1.0 - 0.5 * 0.2) / 1.0, abs=1e-5)
    # The free problem's minimiser is feasible: closed form unless disabled; the bounded one
    # is solved by the active-set iteration from the unconstrained minimiser, or by OSQP
    # when that is disabled too.
    assert (qp.unconstrained_steps, qp.active_set_solves, qp.solves) == (
        (1, 1, 0) if shortcut else (0, 0, 2))


@pytest.mark.parametrize("seed", range(6))
def test_the_active_set_iteration_finds_osqp_s_solution(seed):
    """Random convex QPs of the resolver's shape (boxes and pressure rows, a few active):
    the active-set solution, when it checks out, is OSQP's at a tight tolerance."""
    n = 3
    rng = np.random.default_rng(seed)
    exact = ResolverQP(n, QPSettings(unconstrained_first=True))
    reference = ResolverQP(n, QPSettings(unconstrained_first=False, active_set_first=False,
                                         refine_active_set=False, eps_abs=1e-10,
                                         eps_rel=1e-10, max_iter=200_000))
    m = rng.normal(size=(2 * n, 2 * n))
    hess, gradient = m @ m.T + 0.1 * np.eye(2 * n), rng.normal(size=2 * n)
    dp_dtilt, dp_ds = rng.normal(size=(n, 3, 2)), rng.uniform(0.2, 0.5, (n, 3))
    free = np.linalg.solve(hess, -gradient)
    pressure_rows = np.einsum("kbi,ki->kb", dp_dtilt, free.reshape(n, 2)).ravel()
    # Loose bounds everywhere, then a few tilt steps and one pressure row bound halfway to
    # the free minimiser (so they bind).
    lower = np.r_[np.full(3 * n, -10.0), -np.abs(pressure_rows) - 1.0]
    upper = np.r_[np.full(3 * n, 10.0), np.abs(pressure_rows) + 1.0]
    for i in rng.choice(2 * n, 2, replace=False):
        if free[i] > 0:
            upper[i] = 0.5 * free[i]
        else:
            lower[i] = 0.5 * free[i]
    row = 3 * n + int(rng.integers(3 * n))
    if pressure_rows[row - 3 * n] > 0:
        upper[row] = 0.5 * pressure_rows[row - 3 * n]
    else:
        lower[row] = 0.5 * pressure_rows[row - 3 * n]
    for qp in (exact, reference):
        qp.set_cost(hess, 1.0, gradient)
        qp.set_pressure_rows(dp_dtilt, dp_ds)
        qp.set_bounds(lower, upper)
    ours, theirs = exact.solve(), reference.solve()
    assert ours.ok and theirs.ok
    assert exact.active_set_solves == 1
    assert ours.dq == pytest.approx(theirs.dq, abs=1e-6)
    assert ours.ds == pytest.approx(theirs.ds, abs=1e-6)


def test_refinement_rejects_a_degenerate_active_set():
    """Two identical active rows make the KKT system singular: no refinement, no crash."""
    qp = ResolverQP(1)
    qp.set_cost(np.eye(2), 1.0, np.array([-1.0, 0.0]))
    qp.set_pressure_rows(np.array([[[1.0, 0.0], [1.0, 0.0], [0.0, 1.0]]]), np.zeros((1, 3)))
    upper = np.full(6, 10.0)
    upper[3:5] = 0.5                         # both rows say alpha_x step <= 0.5
    qp.set_bounds(-10.0, upper)
    y = np.zeros(6)
    y[3:5] = 1.0
    assert qp.refine(y) is None
    sol = qp.solve()
    assert sol.ok and sol.dq[0, 0] == pytest.approx(0.5, abs=1e-5)
