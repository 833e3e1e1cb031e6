"""The resolver's QP: one OSQP problem of fixed sparsity, built once, updated in place.

Variables ``x = [dq (2N), ds (N)]``: the tilt steps of module ``k`` are ``x[2k]``
(``alpha_x``) and ``x[2k + 1]`` (``alpha_y``), its ``P_agr`` step is ``x[2N + k]``.

Cost ``1/2 x^T P x + g^T x`` with ``P = [[H, 0], [0, diag(h_s)]]``: ``H`` is the dense tilt
block (task Hessian, damping, posture), ``h_s`` the cost of a stiffness step. ``P`` is stored
as its upper triangle in CSC with the pattern built explicitly (every entry of the tilt
block's upper triangle, the stiffness diagonal), so an update never meets a changed pattern
even where a value happens to be zero.

Constraints ``l <= A x <= u``:

* rows ``0 .. 3N-1``: identity on every variable (tilt range and step bounds, ``P_agr``
  range, load minimum and step bounds), in the order of ``x``;
* rows ``3N .. 6N-1``: the linearised feed-forward pressures, row ``3N + 3k + b`` holding
  ``dP_kb/dalpha_x``, ``dP_kb/dalpha_y`` and ``dP_kb/dP_agr`` of module ``k``, bellows ``b``.

Each column of ``A`` has exactly four entries (its identity row, then the three pressure rows
of its module), so ``A``'s values form a ``(3N, 4)`` array in column order, copied from the
pressure derivatives when OSQP needs them.

All values live in one flat buffer; :func:`qp_views` (plain Python) is the one definition
of its layout, giving the named views of :class:`QPArrays` that Python and the kernels
share.

Solving (:meth:`ResolverQP.solve`): when the unconstrained minimiser satisfies every row it
is the solution and OSQP is skipped; otherwise OSQP runs at a loose tolerance, the active
set its duals show is solved exactly (KKT) and checked, and only if that fails does OSQP
continue at the tight fallback tolerance. Every OSQP status is checked; infeasible,
non-convex or unsolved outcomes are reported as not ``ok`` and their step is discarded.
"""

from __future__ import annotations

import math
import time
from collections.abc import Callable
from dataclasses import dataclass
from typing import NamedTuple

import numpy as np
import osqp
from numba import njit
from numba.extending import register_jitable
from scipy import sparse

from pneutrunk.cascade.resolver.feedforward import ff_evaluate

SOLVED = osqp.SolverStatus.OSQP_SOLVED
SOLVED_INACCURATE = osqp.SolverStatus.OSQP_SOLVED_INACCURATE
# A step is only a proposal: the resolver clips it into the boxes and checks every pressure
# against the feed-forward model itself, so an ADMM iterate stopped by the iteration cap is
# still usable; infeasible, non-convex and unsolved outcomes are not.
_USABLE = (SOLVED, SOLVED_INACCURATE, osqp.SolverStatus.OSQP_MAX_ITER_REACHED)
# As plain integers: a membership test on IntEnum members goes through Enum.__eq__.
_USABLE_VALUES = frozenset(int(s) for s in _USABLE)
_INITIAL_RHO = 0.1
# A row whose dual exceeds this fraction of the largest is taken as active.
_ACTIVE_DUAL_FRACTION = 1e-6
# Under a deadline, OSQP gets the ADMM iterations the time left allows, but at least these
# (an ADMM iterate is a usable proposal: the resolver checks it against the model).
_MIN_ADMM_ITERATIONS = 25
# First guess of one ADMM iteration's time before any solve measured it [s].
_ADMM_ITERATION_GUESS_S = 1e-5
# Rounds of the active-set iteration before OSQP takes over.
_ACTIVE_SET_ROUNDS = 8


@dataclass(frozen=True)
class QPSettings:
    """OSQP settings of the resolver QP.

    Attributes:
        eps_abs: Absolute tolerance.
        eps_rel: Relative tolerance.
        max_iter: ADMM iteration cap per solve.
        polishing: Polish the active set after ADMM.
        unconstrained_first: Before calling OSQP, solve the QP's unconstrained minimiser in
            closed form (the stiffness steps have no linear term, so theirs is zero) and take
            it when it satisfies every constraint: it is then the QP's solution. Most
            iterations of a goal inside the workspace end here.
        active_set_first: When the unconstrained minimiser is not feasible, try a few
            rounds of a primal-dual active-set iteration (KKT solves of the rows it holds)
            before OSQP; its result is exact when it checks out.
        refine_active_set: After OSQP, solve the equality-constrained QP of the active set
            its duals identify (a KKT system) and take that solution when it satisfies every
            row with duals of the right sign: OSQP's own polishing, done here because the
            compiled one prints to standard output. Lets the ADMM tolerances stay loose.
        fallback_eps: Tolerances of the second OSQP pass when no active set checks out.
    """

    eps_abs: float = 1e-4
    eps_rel: float = 1e-4
    max_iter: int = 4000
    polishing: bool = False
    unconstrained_first: bool = True
    active_set_first: bool = True
    refine_active_set: bool = True
    fallback_eps: float = 1e-7


@dataclass(frozen=True)
class QPSolution:
    """Outcome of one QP solve.

    Attributes:
        ok: Solved (``solved`` or ``solved inaccurate`` with a finite step).
        status: OSQP status text.
        dq: Tilt step ``(N, 2)`` [rad] (zeros when not ``ok``).
        ds: ``P_agr`` step ``(N,)`` [bar] (zeros when not ``ok``).
        admm_iterations: ADMM iterations OSQP ran.
    """

    ok: bool
    status: str
    dq: np.ndarray
    ds: np.ndarray
    admm_iterations: int


class QPArrays(NamedTuple):
    """Named views of the QP's value buffer (see :func:`qp_views`), written in place.

    Attributes:
        cost_values: ``P``'s CSC values: the upper triangle of the tilt block column by
            column, then the stiffness diagonal.
        cost_matrix: ``(3N, 3N)`` dense ``P``.
        gradient: ``(3N,)`` linear cost ``g``.
        pressures_bar: ``(N, 3)`` feed-forward pressures at the step's start [bar].
        dp_dtilt: ``(N, 3, 2)`` their derivatives per tilt, the pressure rows' tilt
            coefficients [bar/rad].
        dp_dstiffness: ``(N, 3)`` their derivatives per ``P_agr`` [bar/bar].
        lower: ``(6N,)`` lower row bounds ``l``.
        upper: ``(6N,)`` upper row bounds ``u``.
        tilt_step: ``(2N,)`` the unconstrained minimiser's tilt step [rad].
    """

    cost_values: np.ndarray
    cost_matrix: np.ndarray
    gradient: np.ndarray
    pressures_bar: np.ndarray
    dp_dtilt: np.ndarray
    dp_dstiffness: np.ndarray
    lower: np.ndarray
    upper: np.ndarray
    tilt_step: np.ndarray


class StepLimits(NamedTuple):
    """The boxes and step sizes of a resolver step (fixed for a resolver).

    Attributes:
        band: ``(N,)`` :data:`~pneutrunk.cascade.resolver.feedforward.BAND_DTYPE` records:
            tilt limits [rad], upper ``P_agr`` limit [bar], bellows pressure band [bar].
        max_tilt_step_rad: Largest tilt step [rad].
        max_stiffness_step_bar: Largest ``P_agr`` step [bar].
    """

    band: np.ndarray
    max_tilt_step_rad: float
    max_stiffness_step_bar: float


class StepStart(NamedTuple):
    """Where a step starts.

    Attributes:
        tilts_rad: ``(N, 2)`` tilts [rad].
        stiffness_bar: ``(N,)`` ``P_agr`` [bar].
        stiffness_floor_bar: ``(N,)`` lowest ``P_agr`` allowed (range and load minimum) [bar].
        pressure_margin_bar: ``(N, 3)`` tightening of each bellows' band [bar].
    """

    tilts_rad: np.ndarray
    stiffness_bar: np.ndarray
    stiffness_floor_bar: np.ndarray
    pressure_margin_bar: np.ndarray


class GoalLinearisation(NamedTuple):
    """The goal error linearised at the iterate: ``e(t + dq) ~ e - J dq``.

    Attributes:
        jacobian: ``(m, 2N)`` goal Jacobian.
        row_weights: ``(m,)`` weight of every error row [1/m or 1/rad].
        error: ``(m,)`` goal error [m or rad].
    """

    jacobian: np.ndarray
    row_weights: np.ndarray
    error: np.ndarray


class CostWeights(NamedTuple):
    """Weights of the QP's cost terms.

    Attributes:
        damping: Levenberg-Marquardt damping ``mu`` on the tilt steps.
        regularisation: Tikhonov term relative to ``d``, the largest diagonal entry of
            ``J_w^T J_w``.
        posture_squared: Squared posture weight [1/rad^2].
        stiffness_step: Cost of a ``P_agr`` step relative to ``d``.
    """

    damping: float
    regularisation: float
    posture_squared: float
    stiffness_step: float


class ResolverQP:
    """Fixed-sparsity QP of an N-module chain.

    Args:
        module_count: Number of modules ``N``.
        settings: OSQP settings.
        clock: The clock of deadlines [s].
    """

    def __init__(self, module_count: int, settings: QPSettings | None = None,
                 clock: Callable[[], float] = time.perf_counter) -> None:
        settings = settings or QPSettings()
        self.settings = settings
        n = module_count
        self.module_count = n
        self._tilt_count = 2 * n
        self._variable_count = 3 * n
        nt, nx = self._tilt_count, self._variable_count
        self._values = np.zeros(qp_buffer_size(n))
        self.arrays = qp_views(self._values, n)
        a = self.arrays
        a.cost_matrix[:] = np.eye(nx)
        a.lower[:], a.upper[:] = -1.0, 1.0
        # P: tilt column j holds rows 0..j (upper triangle), stiffness column j row j.
        self._triangle_rows = np.concatenate([np.arange(j + 1) for j in range(nt)])
        self._triangle_cols = np.concatenate([np.full(j + 1, j) for j in range(nt)])
        p_indices = np.r_[self._triangle_rows, np.arange(nt, nx)]
        p_indptr = np.r_[0, np.cumsum(np.r_[np.arange(1, nt + 1), np.ones(n, int)])]
        cost = sparse.csc_matrix((np.ones(p_indices.size), p_indices, p_indptr),
                                 shape=(nx, nx))
        # A: column j -> rows [j, 3N + 3k + 0..2] with k the module of variable j; its values
        # per column: the identity entry, then the three pressure rows.
        module_of = np.r_[np.repeat(np.arange(n), 2), np.arange(n)]
        a_indices = np.stack([np.arange(nx)] + [nx + 3 * module_of + b for b in range(3)],
                             axis=1).ravel()
        self._a_values = np.ones((nx, 4))
        self._a_values_flat = self._a_values.reshape(-1)   # a view: OSQP's Ax
        constraints = sparse.csc_matrix((self._a_values_flat.copy(), a_indices,
                                         4 * np.arange(nx + 1)), shape=(2 * nx, nx))
        self._solver = osqp.OSQP()
        self._solver.setup(cost, a.gradient, constraints, a.lower, a.upper, verbose=False,
                           eps_abs=settings.eps_abs, eps_rel=settings.eps_rel,
                           max_iter=settings.max_iter, polishing=settings.polishing,
                           warm_starting=True, adaptive_rho=True, check_termination=5,
                           rho=_INITIAL_RHO)
        self._matrices_changed = True
        self._solved_since_reset = False
        self._unconstrained_feasible: bool | None = None
        # Whether arrays.tilt_step is the minimiser of the current cost.
        self._step_current = False
        self.solves = 0
        self.unconstrained_steps = 0
        self.refined = 0
        self._zero_primal = np.zeros(nx)
        self._zero_dual = np.zeros(2 * nx)
        self._max_iter = settings.max_iter
        self._deadline_s = math.inf
        self._clock = clock
        self._multipliers = np.zeros(2 * nx)
        self._active_x = np.zeros(nx)
        self.active_set_solves = 0
        #: Running estimate of one ADMM iteration's wall time [s] (from the solves so far).
        self.admm_iteration_s = _ADMM_ITERATION_GUESS_S

    # -- writing the problem -------------------------------------------------------------------
    def linearise_and_fill(self, feedforward: np.ndarray, goal: GoalLinearisation,
                           weights: CostWeights, start: StepStart, limits: StepLimits) -> float:
        """Linearise the feed-forward model and write the cost, pressure rows and bounds.

        Args:
            feedforward: ``(N,)`` the modules' feed-forward records (see
                :func:`~pneutrunk.cascade.resolver.feedforward.ff_evaluate`).
            goal: The goal error linearised at ``start``.
            weights: Weights of the cost terms.
            start: The iterate.
            limits: The boxes and step sizes.

        Returns:
            The term added to the tilt block's diagonal (damping, regularisation, posture):
            the tilt block minus it is ``J_w^T J_w``.
        """
        added, self._unconstrained_feasible = prepare_step(feedforward, goal, weights, start,
                                                           limits, self.arrays)
        self._matrices_changed = True
        self._step_current = True
        return added

    def refill_bounds(self, start: StepStart, limits: StepLimits) -> None:
        """Rewrite the bounds only (after a change of ``start.pressure_margin_bar``)."""
        feasible = fill_bounds(start, limits, self.arrays)
        # The stored minimiser is still that of the cost unless set_cost replaced it.
        self._unconstrained_feasible = feasible if self._step_current else None

    def set_cost(self, tilt_hessian: np.ndarray, stiffness_curvature: float,
                 tilt_gradient: np.ndarray) -> None:
        """Set the cost directly (the stiffness steps have no linear term).

        Args:
            tilt_hessian: Symmetric ``(2N, 2N)`` tilt block ``H``.
            stiffness_curvature: Diagonal value of the stiffness block.
            tilt_gradient: ``(2N,)`` linear term of the tilt steps.
        """
        a, nt, nx = self.arrays, self._tilt_count, self._variable_count
        a.cost_matrix[:] = 0.0
        a.cost_matrix[:nt, :nt] = tilt_hessian
        a.cost_matrix[np.arange(nt, nx), np.arange(nt, nx)] = stiffness_curvature
        a.cost_values[:self._triangle_rows.size] = tilt_hessian[self._triangle_rows,
                                                                self._triangle_cols]
        a.cost_values[self._triangle_rows.size:] = stiffness_curvature
        a.gradient[:nt] = tilt_gradient
        a.gradient[nt:] = 0.0
        self._matrices_changed = True
        self._unconstrained_feasible = None
        self._step_current = False

    def set_pressure_rows(self, dp_dtilt: np.ndarray, dp_dstiffness: np.ndarray) -> None:
        """Set the linearised pressure rows' coefficients directly.

        Args:
            dp_dtilt: ``(N, 3, 2)`` pressure derivatives per tilt [bar/rad].
            dp_dstiffness: ``(N, 3)`` pressure derivatives per ``P_agr`` [bar/bar].
        """
        self.arrays.dp_dtilt[:] = dp_dtilt
        self.arrays.dp_dstiffness[:] = dp_dstiffness
        self._matrices_changed = True
        self._unconstrained_feasible = None

    def set_bounds(self, lower: np.ndarray | float, upper: np.ndarray | float) -> None:
        """Set the row bounds directly (``(6N,)`` each, variable rows then pressure rows)."""
        self.arrays.lower[:] = lower
        self.arrays.upper[:] = upper
        self._unconstrained_feasible = None

    def tilt_block(self) -> np.ndarray:
        """The tilt block ``H`` of the current cost (a read-only view)."""
        view = self.arrays.cost_matrix[:self._tilt_count, :self._tilt_count]
        view.flags.writeable = False
        return view

    def tilt_gradient(self) -> np.ndarray:
        """A copy of the linear cost of the tilt steps ``(2N,)``."""
        return self.arrays.gradient[:self._tilt_count].copy()

    def reset_warm_start(self) -> None:
        """Start the next solve from zero primal and dual iterates and the initial ``rho``.

        ``rho`` adapts during solves; carried over to an unrelated goal it can make ADMM
        stop at a poor iterate, so every goal starts from the same state (and a goal's
        result does not depend on the goals before it).
        """
        if self._solved_since_reset:   # else the iterates and rho are still the initial ones
            self._solver.warm_start(x=self._zero_primal, y=self._zero_dual)
            self._solver.update_settings(rho=_INITIAL_RHO)
            self._solved_since_reset = False

    @property
    def osqp_problem(self) -> osqp.OSQP:
        """The OSQP problem (set up once; every solve updates it in place)."""
        return self._solver

    # -- solving -------------------------------------------------------------------------------
    def solve(self, deadline_s: float = math.inf) -> QPSolution:
        """Solve with the current values.

        The closed-form unconstrained minimiser when it is feasible (see
        :attr:`QPSettings.unconstrained_first`), else OSQP updated in place, checking its
        status.

        Args:
            deadline_s: Time of the clock by which to be done: OSQP's iteration
                cap is lowered to what the time left allows at the measured time per ADMM
                iteration (at least 25 iterations; OSQP itself has no time limit in this
                build).
        """
        self._deadline_s = deadline_s
        n, nt = self.module_count, self._tilt_count
        if self.settings.unconstrained_first and self._unconstrained_is_feasible():
            self.unconstrained_steps += 1
            return QPSolution(True, "unconstrained optimum",
                              self.arrays.tilt_step.reshape(n, 2).copy(), np.zeros(n), 0)
        if self.settings.active_set_first and self._step_current:
            x = self.active_set()
            if x is not None:
                self.active_set_solves += 1
                return QPSolution(True, "active set", x[:nt].reshape(n, 2).copy(),
                                  x[nt:].copy(), 0)
        status_value, status, x, y, admm = self._osqp()
        ok = _usable(status_value, x)
        if ok and self.settings.refine_active_set:
            refined = self.refine(y)
            if refined is None and self._clock() < self._deadline_s:
                # No clean active set at the loose tolerance: finish the ADMM (warm-started
                # from where it stopped) at the tight one (out of time, the loose iterate is
                # the proposal: the resolver checks every step against the model anyway).
                self._set_tolerances(self.settings.fallback_eps, self.settings.fallback_eps)
                status_value, status, x, y, more = self._osqp()
                self._set_tolerances(self.settings.eps_abs, self.settings.eps_rel)
                admm += more
                ok = _usable(status_value, x)
            elif refined is not None:
                x, status = refined, f"{status}, active set refined"
                self.refined += 1
        if not ok:
            return QPSolution(False, str(status), np.zeros((n, 2)), np.zeros(n), int(admm))
        return QPSolution(True, str(status), x[:nt].reshape(n, 2).copy(), x[nt:].copy(),
                          int(admm))

    def refine(self, duals: np.ndarray | None) -> np.ndarray | None:
        """Exact solution ``(3N,)`` on the active set ``duals`` show, if it checks out."""
        if duals is None:
            return None
        x = np.empty(self._variable_count)
        code = refine_active_set(self.arrays, np.ascontiguousarray(duals, dtype=float), x,
                                 self._multipliers)
        return x if code == ACTIVE_SET_OK else None

    def active_set(self, rounds: int = _ACTIVE_SET_ROUNDS) -> np.ndarray | None:
        """The QP's solution by a primal-dual active-set iteration, or None.

        Starts from the rows the unconstrained minimiser violates; each round solves the
        KKT system of the current set (:func:`refine_active_set`), releases rows whose
        multiplier has the wrong sign and holds rows the new point violates, until the
        point checks out (the exact solution) or the set repeats or ``rounds`` pass (then
        OSQP takes over). Small dense QPs with a few active bounds, as here, take 1-3
        rounds where ADMM may take thousands of iterations. One compiled call
        (:func:`active_set_iteration`).
        """
        if self._clock() >= self._deadline_s:
            return None   # OSQP at its least iterations gives a usable step sooner
        x = self._active_x
        if active_set_iteration(self.arrays, rounds, x, self._multipliers) == ACTIVE_SET_OK:
            return x.copy()
        return None

    def _unconstrained_is_feasible(self) -> bool:
        """Whether the unconstrained minimiser (in ``arrays.tilt_step``) is feasible."""
        if self._unconstrained_feasible is None:   # values written since the last check
            self._unconstrained_feasible = unconstrained_step(self.arrays)
            self._step_current = True
        return self._unconstrained_feasible

    def _set_tolerances(self, eps_abs: float, eps_rel: float) -> None:
        self._solver.update_settings(eps_abs=eps_abs, eps_rel=eps_rel)

    def _iteration_cap(self) -> int:
        """ADMM iterations allowed before the deadline of the current solve."""
        if self._deadline_s == math.inf:
            return self.settings.max_iter
        left_s = self._deadline_s - self._clock()
        allowed = int(left_s / self.admm_iteration_s) if left_s > 0.0 else 0
        # Rounded down to a power of two: the cap then changes seldom, and every change is
        # an OSQP update_settings call (about 0.1 ms).
        allowed = 1 << (allowed.bit_length() - 1) if allowed > 0 else 0
        return min(self.settings.max_iter, max(_MIN_ADMM_ITERATIONS, allowed))

    def _osqp(self) -> tuple:
        """One OSQP solve with the current values: (status value, text, x, y, iterations)."""
        a, nt = self.arrays, self._tilt_count
        cap = self._iteration_cap()
        if cap != self._max_iter:
            self._solver.update_settings(max_iter=cap)
            self._max_iter = cap
        if self._matrices_changed:   # a new P or A means a new KKT factorisation
            # A's values per column: a_values[2k + axis, 1 + b] = dP_kb / dalpha_axis.
            self._a_values[:nt, 1:] = a.dp_dtilt.transpose(0, 2, 1).reshape(nt, 3)
            self._a_values[nt:, 1:] = a.dp_dstiffness
            self._solver.update(q=a.gradient, l=a.lower, u=a.upper, Px=a.cost_values,
                                Ax=self._a_values_flat)
            self._matrices_changed = False
        else:
            self._solver.update(q=a.gradient, l=a.lower, u=a.upper)
        started_s = self._clock()
        result = self._solver.solve(raise_error=False)
        iterations = result.info.iter
        if iterations >= 10:   # long enough to time the iterations, not the set-up
            per_iteration_s = (self._clock() - started_s) / iterations
            self.admm_iteration_s += 0.2 * (per_iteration_s - self.admm_iteration_s)
        self.solves += 1
        self._solved_since_reset = True
        return result.info.status_val, result.info.status, result.x, result.y, iterations


def _usable(status_value: int, x: np.ndarray | None) -> bool:
    return status_value in _USABLE_VALUES and x is not None and bool(np.isfinite(x).all())


# -- compiled kernels --


def _offsets(n: int) -> tuple[int, ...]:
    """Where each field of :class:`QPArrays` starts in the buffer, in order, then its end."""
    nt, nx = 2 * n, 3 * n
    # P's upper triangle: the tilt block's nt (nt + 1) / 2 entries, then the stiffness diagonal.
    cost_matrix = nt * (nt + 1) // 2 + n
    gradient = cost_matrix + nx * nx
    pressures = gradient + nx
    dp_dtilt = pressures + 3 * n
    dp_dstiffness = dp_dtilt + 6 * n
    lower = dp_dstiffness + 3 * n
    upper = lower + 2 * nx
    tilt_step = upper + 2 * nx
    return (0, cost_matrix, gradient, pressures, dp_dtilt, dp_dstiffness, lower, upper,
            tilt_step, tilt_step + nt)


def qp_buffer_size(n: int) -> int:
    """Length of the value buffer of an ``n``-module QP (see :func:`qp_views`)."""
    return int(_offsets(n)[-1])


def qp_views(values: np.ndarray, n: int) -> QPArrays:
    """The named views of an ``n``-module QP's value buffer: its one layout definition.

    Args:
        values: ``(qp_buffer_size(n),)`` buffer.
        n: Module count.

    Returns:
        :class:`QPArrays` of views into ``values``, in this order. The kernels take this
        tuple (about 4 us per call to pass its nine arrays; making the views inside every
        kernel instead compiled for about 1 s on a fresh install).
    """
    nx = 3 * n
    o = _offsets(n)
    return QPArrays(
        cost_values=values[o[0]:o[1]],
        cost_matrix=values[o[1]:o[2]].reshape(nx, nx),
        gradient=values[o[2]:o[3]],
        pressures_bar=values[o[3]:o[4]].reshape(n, 3),
        dp_dtilt=values[o[4]:o[5]].reshape(n, 3, 2),
        dp_dstiffness=values[o[5]:o[6]].reshape(n, 3),
        lower=values[o[6]:o[7]],
        upper=values[o[7]:o[8]],
        tilt_step=values[o[8]:o[9]])


@register_jitable
def _pressure_row(n, k, b):  # pragma: no cover - compiled
    """Row of the pressure of module ``k``, bellows ``b`` (of ``n`` modules)."""
    return 3 * n + 3 * k + b


@register_jitable
def _box_step(lower_limit, upper_limit, value, max_step):  # pragma: no cover - compiled
    """Bounds of a step from ``value`` inside ``[lower_limit, upper_limit]`` and ``max_step``."""
    low = min(max(lower_limit - value, -max_step), max_step)
    high = min(max(upper_limit - value, -max_step), max_step)
    return low, high


@njit(cache=True)
def fill_bounds(start, limits, qp):  # pragma: no cover - compiled
    """Bounds of the resolver QP's rows (see :mod:`pneutrunk.cascade.resolver.qp`).

    Variable rows: each box intersected with the step bound; pressure rows: the band,
    shrunk by the margin, minus the pressures at the start (never crossing).

    Args:
        start: :class:`StepStart`.
        limits: :class:`StepLimits`.
        qp: :class:`QPArrays`, whose bounds are written.

    Returns:
        Whether the stored unconstrained minimiser ``(qp.tilt_step, 0)`` satisfies every
        row under the new bounds (so a margin change needs no second compiled call).
    """
    n = start.stiffness_bar.shape[0]
    for k in range(n):
        band = limits.band[k]
        for axis in range(2):
            qp.lower[2 * k + axis], qp.upper[2 * k + axis] = _box_step(
                band.tilt_lower_rad[axis], band.tilt_upper_rad[axis],
                start.tilts_rad[k, axis], limits.max_tilt_step_rad)
        qp.lower[2 * n + k], qp.upper[2 * n + k] = _box_step(
            start.stiffness_floor_bar[k], band.stiffness_upper_bar, start.stiffness_bar[k],
            limits.max_stiffness_step_bar)
        for b in range(3):
            margin = start.pressure_margin_bar[k, b]
            high = band.pressure_upper_bar[b] - margin - qp.pressures_bar[k, b]
            low = band.pressure_lower_bar[b] + margin - qp.pressures_bar[k, b]
            row = _pressure_row(n, k, b)
            qp.lower[row] = min(low, high)
            qp.upper[row] = high
    return _stored_step_is_feasible(qp)


@njit(cache=True)  # shared by several kernels: compiled once
def _satisfies_rows(x, qp, relative_tolerance):  # pragma: no cover - compiled
    """Whether step ``x = (dq, ds)`` satisfies every row within ``tol (1 + |row|)``.

    A NaN row (a singular solve) fails.

    Args:
        x: ``(3N,)`` step.
        qp: :class:`QPArrays`.
        relative_tolerance: ``tol``.
    """
    n = qp.dp_dstiffness.shape[0]
    for i in range(3 * n):
        tol = relative_tolerance * (1.0 + abs(x[i]))
        if not (qp.lower[i] - tol <= x[i] <= qp.upper[i] + tol):
            return False
    for k in range(n):
        for b in range(3):
            r = _pressure_row(n, k, b)
            v = (qp.dp_dtilt[k, b, 0] * x[2 * k] + qp.dp_dtilt[k, b, 1] * x[2 * k + 1]
                 + qp.dp_dstiffness[k, b] * x[2 * n + k])
            tol = relative_tolerance * (1.0 + abs(v))
            if not (qp.lower[r] - tol <= v <= qp.upper[r] + tol):
                return False
    return True


@njit(cache=True)  # shared by several kernels: compiled once
def _solve_in_place(matrix, rhs):  # pragma: no cover - compiled
    """Solve ``matrix x = rhs`` by Gaussian elimination with partial pivoting, in place.

    LAPACK's ``gesv`` algorithm (and its criterion: an exactly zero pivot is singular),
    written out because compiling Numba's ``np.linalg`` bindings takes 10-20 s per kernel
    on a fresh install. ``matrix`` is overwritten; ``rhs`` becomes ``x``.

    Returns:
        False if the matrix is singular or not finite (``rhs`` is then meaningless).
    """
    size = rhs.shape[0]
    for col in range(size):
        pivot_row, largest = col, abs(matrix[col, col])
        for r in range(col + 1, size):
            if abs(matrix[r, col]) > largest:
                pivot_row, largest = r, abs(matrix[r, col])
        if not largest > 0.0:        # zero or NaN
            return False
        if pivot_row != col:
            for c in range(col, size):
                matrix[col, c], matrix[pivot_row, c] = matrix[pivot_row, c], matrix[col, c]
            rhs[col], rhs[pivot_row] = rhs[pivot_row], rhs[col]
        for r in range(col + 1, size):
            factor = matrix[r, col] / matrix[col, col]
            if factor != 0.0:
                for c in range(col + 1, size):
                    matrix[r, c] -= factor * matrix[col, c]
                rhs[r] -= factor * rhs[col]
    for r in range(size - 1, -1, -1):
        acc = rhs[r]
        for c in range(r + 1, size):
            acc -= matrix[r, c] * rhs[c]
        rhs[r] = acc / matrix[r, r]
    return True


@register_jitable
def _stored_step_is_feasible(qp):  # pragma: no cover - compiled
    """Whether ``(qp.tilt_step, 0)`` satisfies every row (it is then the QP's solution)."""
    x = np.zeros(qp.gradient.shape[0])
    for i in range(qp.tilt_step.shape[0]):
        x[i] = qp.tilt_step[i]
    return _satisfies_rows(x, qp, 0.0)


@register_jitable
def _solve_unconstrained(qp):  # pragma: no cover - compiled
    """The unconstrained minimiser ``dq = -H^-1 g_t, ds = 0`` into ``qp.tilt_step``.

    ``H`` is positive definite (damping on its diagonal); were it singular or not finite,
    the step is NaN and infeasible, and OSQP takes over.
    """
    nt = qp.tilt_step.shape[0]
    step = qp.tilt_step
    hessian = np.empty((nt, nt))
    for i in range(nt):
        for j in range(nt):
            hessian[i, j] = qp.cost_matrix[i, j]
        step[i] = -qp.gradient[i]
    if not _solve_in_place(hessian, step):
        for i in range(nt):
            step[i] = np.nan


@njit(cache=True)
def unconstrained_step(qp):  # pragma: no cover - compiled
    """The unconstrained minimiser into ``qp.tilt_step``; whether it is feasible."""
    _solve_unconstrained(qp)
    return _stored_step_is_feasible(qp)


#: Outcomes of :func:`refine_active_set`.
ACTIVE_SET_OK, ACTIVE_SET_DEGENERATE, ACTIVE_SET_WRONG_SIGN, ACTIVE_SET_INFEASIBLE = 0, 1, 2, 3


@njit(cache=True)
def refine_active_set(qp, duals, x_out, multipliers_out):  # pragma: no cover - compiled
    """Exact minimiser of the resolver QP on the active set ``duals`` show.

    Rows whose dual exceeds ``1e-6`` of the largest in magnitude are held at their bound
    (lower for a negative dual, upper for a positive one, OSQP's sign convention); the
    equality-constrained QP is solved through its KKT system. The result is the QP's
    solution if it satisfies every row and the multipliers have the right signs (then it
    meets the KKT conditions of the convex QP).

    Args:
        qp: :class:`QPArrays`.
        duals: ``(6N,)`` OSQP duals, or ``+1`` / ``-1`` / ``0`` marking rows held at the
            upper / lower bound / free.
        x_out: ``(3N,)`` the minimiser on that active set (written unless degenerate).
        multipliers_out: ``(6N,)`` its multipliers (zero on free rows; written likewise).

    Returns:
        :data:`ACTIVE_SET_OK` (the QP's solution), :data:`ACTIVE_SET_DEGENERATE` (dependent
        or too many rows, not finite), :data:`ACTIVE_SET_WRONG_SIGN` (a multiplier says a
        row should be released) or :data:`ACTIVE_SET_INFEASIBLE` (another row is violated).
    """
    n = qp.dp_dstiffness.shape[0]
    nx, row_count = 3 * n, 6 * n
    scale = 0.0
    for i in range(row_count):
        if not math.isfinite(duals[i]):
            return ACTIVE_SET_DEGENERATE
        scale = max(scale, abs(duals[i]))
    threshold = _ACTIVE_DUAL_FRACTION * max(scale, 1e-300)
    active = np.empty(row_count, dtype=np.int64)
    at_upper = np.empty(row_count, dtype=np.bool_)
    m = 0
    for i in range(row_count):
        if abs(duals[i]) > threshold:
            active[m] = i
            at_upper[m] = duals[i] > 0.0
            m += 1
    if m > nx:
        return ACTIVE_SET_DEGENERATE
    size = nx + m
    kkt = np.zeros((size, size))
    rhs = np.zeros(size)
    for i in range(nx):
        for j in range(nx):
            kkt[i, j] = qp.cost_matrix[i, j]
        rhs[i] = -qp.gradient[i]
    for a in range(m):
        r = active[a]
        kkt_row = nx + a
        if r < nx:        # a variable row
            kkt[kkt_row, r] = 1.0
            kkt[r, kkt_row] = 1.0
        else:             # the pressure row of module k, bellows b
            k, b = (r - nx) // 3, (r - nx) % 3
            columns = (2 * k, 2 * k + 1, 2 * n + k)
            coefficients = (qp.dp_dtilt[k, b, 0], qp.dp_dtilt[k, b, 1],
                            qp.dp_dstiffness[k, b])
            for c in range(3):
                kkt[kkt_row, columns[c]] = coefficients[c]
                kkt[columns[c], kkt_row] = coefficients[c]
        rhs[kkt_row] = qp.upper[r] if at_upper[a] else qp.lower[r]
    if not _solve_in_place(kkt, rhs):   # a degenerate active set (dependent rows)
        return ACTIVE_SET_DEGENERATE
    solution = rhs
    for i in range(nx):
        x_out[i] = solution[i]
    for i in range(row_count):
        multipliers_out[i] = 0.0
    # KKT: H x + g + A_act^T lambda = 0: lambda >= 0 at an upper, <= 0 at a lower bound
    # (OSQP's dual convention).
    sign_ok = True
    for a in range(m):
        multiplier = solution[nx + a]
        multipliers_out[active[a]] = multiplier
        if (not at_upper[a] and multiplier > 1e-12) or (at_upper[a] and multiplier < -1e-12):
            sign_ok = False
    if not sign_ok:
        return ACTIVE_SET_WRONG_SIGN
    if not _satisfies_rows(solution[:nx], qp, 1e-9):
        return ACTIVE_SET_INFEASIBLE
    return ACTIVE_SET_OK


@register_jitable
def _row_values_into(qp, x, out):  # pragma: no cover - compiled
    """``A x`` into ``out``: the variable rows, then every module's three pressure rows."""
    n = qp.dp_dstiffness.shape[0]
    for i in range(3 * n):
        out[i] = x[i]
    for k in range(n):
        for b in range(3):
            out[_pressure_row(n, k, b)] = (qp.dp_dtilt[k, b, 0] * x[2 * k]
                                           + qp.dp_dtilt[k, b, 1] * x[2 * k + 1]
                                           + qp.dp_dstiffness[k, b] * x[2 * n + k])


@njit(cache=True)
def active_set_iteration(qp, rounds, x, multipliers):  # pragma: no cover - compiled
    """Primal-dual active-set iteration of the resolver QP (see :meth:`ResolverQP.active_set`).

    Args:
        qp: :class:`QPArrays` (with the unconstrained minimiser in ``tilt_step``).
        rounds: Most KKT solves.
        x: ``(3N,)`` the solution when :data:`ACTIVE_SET_OK` is returned.
        multipliers: ``(6N,)`` its multipliers (work array otherwise).

    Returns:
        :data:`ACTIVE_SET_OK`, or :data:`ACTIVE_SET_DEGENERATE` when the set repeats, a
        KKT system is degenerate, or ``rounds`` pass without a checked solution.
    """
    n = qp.dp_dstiffness.shape[0]
    nt, row_count = 2 * n, 6 * n
    for i in range(nt):
        x[i] = qp.tilt_step[i]
    for i in range(nt, 3 * n):
        x[i] = 0.0
    signs = np.zeros(row_count)
    held = np.empty(row_count)
    values = np.empty(row_count)
    for _ in range(rounds):
        _row_values_into(qp, x, values)
        any_held = False
        for i in range(row_count):
            held[i] = signs[i]
            if signs[i] != 0.0:
                any_held = True
                # A multiplier of the wrong sign releases its row.
                if (signs[i] > 0.0 and multipliers[i] < -1e-12) or (
                        signs[i] < 0.0 and multipliers[i] > 1e-12):
                    held[i] = 0.0
            tol = 1e-9 * (1.0 + abs(values[i]))
            if values[i] > qp.upper[i] + tol:
                held[i] = 1.0
            if values[i] < qp.lower[i] - tol:
                held[i] = -1.0
        repeated = True
        for i in range(row_count):
            if held[i] != signs[i]:
                repeated = False
            signs[i] = held[i]
        if repeated and any_held:
            return ACTIVE_SET_DEGENERATE   # the set repeats without checking out
        code = refine_active_set(qp, signs, x, multipliers)
        if code == ACTIVE_SET_OK:
            return code
        if code == ACTIVE_SET_DEGENERATE:
            return code
        for i in range(3 * n):
            if not math.isfinite(x[i]):
                return ACTIVE_SET_DEGENERATE
    return ACTIVE_SET_DEGENERATE


@register_jitable
def _assemble_cost(goal, tilts, weights, qp):  # pragma: no cover - compiled
    """Cost of the resolver QP from the weighted goal error (one pass, no temporaries).

    ``H = J_w^T J_w + (mu + reg d + w_post^2) I`` with ``J_w = diag(w) J`` and ``d`` the
    largest diagonal entry of ``J_w^T J_w``; ``g = w_post^2 t - J_w^T (w e)``; the stiffness
    block is ``c_s d I`` with no linear term.

    Args:
        goal: :class:`GoalLinearisation`.
        tilts: ``(2N,)`` current tilts [rad].
        weights: :class:`CostWeights`.
        qp: :class:`QPArrays`, whose cost is written.

    Returns:
        ``add = mu + reg d + w_post^2``, the term added to the diagonal of the tilt block.
    """
    jac, w, err = goal.jacobian, goal.row_weights, goal.error
    m, nt = jac.shape
    nx = qp.cost_matrix.shape[0]
    p_dense = qp.cost_matrix
    weighted = np.empty((m, nt))
    for i in range(m):
        for j in range(nt):
            weighted[i, j] = w[i] * jac[i, j]
    d = 1e-12
    for a in range(nt):
        for b in range(a, nt):
            acc = 0.0
            for i in range(m):
                acc += weighted[i, a] * weighted[i, b]
            p_dense[a, b] = acc
            p_dense[b, a] = acc
        d = max(d, p_dense[a, a])
    add = weights.damping + weights.regularisation * d + weights.posture_squared
    for a in range(nt):
        p_dense[a, a] += add
        acc = 0.0
        for i in range(m):
            acc += weighted[i, a] * w[i] * err[i]
        qp.gradient[a] = weights.posture_squared * tilts[a] - acc
    k = 0
    for b in range(nt):
        for a in range(b + 1):
            qp.cost_values[k] = p_dense[a, b]
            k += 1
    stiffness_curvature = weights.stiffness_step * d
    for j in range(nt, nx):
        p_dense[j, j] = stiffness_curvature
        qp.cost_values[k] = stiffness_curvature
        qp.gradient[j] = 0.0
        k += 1
    return add


@njit(cache=True)
def prepare_step(feedforward, goal, weights, start, limits, qp):  # pragma: no cover
    """Everything a resolver step writes into its QP, and its unconstrained minimiser.

    The feed-forward model linearised at the start
    (:func:`~pneutrunk.cascade.resolver.feedforward.ff_evaluate`), the cost, every bound
    (:func:`fill_bounds`) and the unconstrained minimiser (:func:`unconstrained_step`), in
    one call.

    Args:
        feedforward: ``(N,)`` feed-forward records of the modules.
        goal: :class:`GoalLinearisation` at the start.
        weights: :class:`CostWeights`.
        start: :class:`StepStart`.
        limits: :class:`StepLimits`.
        qp: :class:`QPArrays`, written.

    Returns:
        ``add`` of :func:`_assemble_cost` and whether the unconstrained minimiser is
        feasible.
    """
    n = start.stiffness_bar.shape[0]
    # A run-time True: a literal one would compile ff_evaluate a second time.
    with_derivatives = n >= 0
    ff_evaluate(feedforward, start.tilts_rad, start.stiffness_bar, with_derivatives,
                qp.pressures_bar, qp.dp_dtilt, qp.dp_dstiffness)
    add = _assemble_cost(goal, start.tilts_rad.reshape(-1), weights, qp)
    _solve_unconstrained(qp)
    return add, fill_bounds(start, limits, qp)
