"""The resolver's QP: one OSQP problem of fixed sparsity, built once, updated in place.

Variables ``x = [dq (2N: alpha_x, alpha_y per module), ds (N: P_agr per module)]``.

Cost ``1/2 x^T P x + g^T x`` with ``P = [[H, 0], [0, diag(h_s)]]``: ``H`` is the dense tilt
block (task Hessian, damping, posture), ``h_s`` the cost of a stiffness step. ``P`` is stored
as its upper triangle in CSC with the pattern built explicitly (every entry of the tilt
block's upper triangle, the stiffness diagonal), so ``update(Px=...)`` never meets a
changed pattern even where a value happens to be zero.

Constraints ``l <= A x <= u``:

* rows ``0 .. 3N-1``: identity on every variable (tilt range and step bounds, ``P_agr``
  range, load minimum and step bounds);
* rows ``3N .. 6N-1``: the linearised feed-forward pressures, row ``3N + 3k + b`` holding
  ``dP_kb/dalpha_x``, ``dP_kb/dalpha_y`` and ``dP_kb/dP_agr`` of module ``k``, bellows ``b``.

Each column of ``A`` has exactly four entries (its identity row, then three pressure rows),
so ``Ax`` is an ``(3N, 4)`` array in column order.

Solving (:meth:`ResolverQP.solve`): when the unconstrained minimiser satisfies every row it
is the solution and OSQP is skipped; otherwise OSQP runs at a loose tolerance, the active
set its duals show is solved exactly (KKT) and checked, and only if that fails does OSQP
continue at the tight fallback tolerance. Every OSQP status is checked; infeasible,
non-convex or unsolved outcomes are reported as not ``ok`` and their step is discarded.
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np
import osqp
from numba import njit
from scipy import sparse

from pneutrunk.cascade.resolver.feedforward import ff_evaluate

try:
    # The gufunc behind ``np.linalg.solve`` (the same LAPACK call, the same result): the
    # public wrapper's checks and error-state context cost more than the 20 x 20 solve.
    from numpy.linalg._umath_linalg import solve1 as _solve1
except ImportError:  # pragma: no cover - other NumPy builds
    _solve1 = None

SOLVED = osqp.SolverStatus.OSQP_SOLVED
SOLVED_INACCURATE = osqp.SolverStatus.OSQP_SOLVED_INACCURATE
# A step is only a proposal: the resolver clips it into the boxes and checks every pressure
# against the feed-forward model itself, so an ADMM iterate stopped by the iteration cap is
# still usable; infeasible, non-convex and unsolved outcomes are not.
_USABLE = (SOLVED, SOLVED_INACCURATE, osqp.SolverStatus.OSQP_MAX_ITER_REACHED)
# As plain integers: a membership test on IntEnum members goes through Enum.__eq__.
_USABLE_VALUES = frozenset(int(s) for s in _USABLE)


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


class ResolverQP:
    """Fixed-sparsity QP of an N-module chain.

    Args:
        module_count: Number of modules ``N``.
        settings: OSQP settings.
    """

    def __init__(self, module_count: int, settings: QPSettings | None = None) -> None:
        settings = settings or QPSettings()
        self.settings = settings
        n = module_count
        self.module_count = n
        self.nt = 2 * n
        self.nx = 3 * n
        # P: tilt column j holds rows 0..j (upper triangle), stiffness column j row j.
        self._tri_rows = np.concatenate([np.arange(j + 1) for j in range(self.nt)])
        self._tri_cols = np.concatenate([np.full(j + 1, j) for j in range(self.nt)])
        self._p_nnz_tilt = self._tri_rows.size
        p_indices = np.r_[self._tri_rows, np.arange(self.nt, self.nx)]
        p_indptr = np.r_[0, np.cumsum(np.r_[np.arange(1, self.nt + 1), np.ones(n, int)])]
        self._px = np.ones(p_indices.size)
        P = sparse.csc_matrix((self._px.copy(), p_indices, p_indptr), shape=(self.nx, self.nx))
        # A: column j -> rows [j, 3N + 3k + 0..2] with k the module of variable j.
        module_of = np.r_[np.repeat(np.arange(n), 2), np.arange(n)]
        a_indices = np.stack([np.arange(self.nx)] + [self.nx + 3 * module_of + b
                                                     for b in range(3)], axis=1).ravel()
        a_indptr = 4 * np.arange(self.nx + 1)
        self._ax = np.ones((self.nx, 4))
        self._ax_flat = self._ax.reshape(-1)   # a view: writes to _ax show here
        A = sparse.csc_matrix((self._ax.ravel().copy(), a_indices, a_indptr),
                              shape=(2 * self.nx, self.nx))
        self.l = np.full(2 * self.nx, -1.0)
        self.u = np.full(2 * self.nx, 1.0)
        self.g = np.zeros(self.nx)
        self._solver = osqp.OSQP()
        self._solver.setup(P, self.g, A, self.l, self.u, verbose=False,
                           eps_abs=settings.eps_abs, eps_rel=settings.eps_rel,
                           max_iter=settings.max_iter, polishing=settings.polishing,
                           warm_starting=True, adaptive_rho=True, check_termination=5,
                           rho=0.1)
        self._rho0 = 0.1
        self._matrices_changed = True
        self.solves = 0
        self.unconstrained_steps = 0
        self.refined = 0
        self._hess = np.eye(self.nt)
        self._p_dense = np.eye(self.nx)
        self._s_diag = np.arange(self.nt, self.nx)
        self._x0 = np.zeros(self.nx)
        self._y0 = np.zeros(self.l.size)
        self._zero_ds = np.zeros(n)
        ext = getattr(self._solver, "_solver", None)
        self._ext = ext if all(hasattr(ext, a) for a in (
            "update_data_vec", "update_data_mat", "solve", "info", "solution")) else None

    def set_cost(self, tilt_hessian: np.ndarray, stiffness_curvature: float,
                 tilt_gradient: np.ndarray) -> None:
        """Set the cost (the stiffness steps have no linear term).

        Args:
            tilt_hessian: Symmetric ``(2N, 2N)`` tilt block ``H``.
            stiffness_curvature: Diagonal value of the stiffness block.
            tilt_gradient: ``(2N,)`` linear term of the tilt steps.
        """
        self._hess = tilt_hessian
        self._matrices_changed = True
        self._px[:self._p_nnz_tilt] = tilt_hessian[self._tri_rows, self._tri_cols]
        self._p_dense[:self.nt, :self.nt] = tilt_hessian
        self._p_dense[self._s_diag, self._s_diag] = stiffness_curvature
        self._px[self._p_nnz_tilt:] = stiffness_curvature
        self.g[:self.nt] = tilt_gradient
        self.g[self.nt:] = 0.0

    def assemble_cost(self, jacobian: np.ndarray, weights: np.ndarray, error: np.ndarray,
                      tilts: np.ndarray, mu: float, reg: float, w_post2: float,
                      c_s: float) -> tuple[float, float]:
        """Build the cost from the weighted goal error in place.

        See :func:`assemble_cost` for the arguments.

        Returns:
            ``(d, add)``: the largest diagonal entry of ``J_w^T J_w`` and the term added to
            the tilt block's diagonal.
        """
        d, add = assemble_cost(np.ascontiguousarray(jacobian), weights, error, tilts, mu, reg,
                               w_post2, c_s, self._px, self._p_dense, self.g)
        self._matrices_changed = True
        self._hess = self._p_dense[:self.nt, :self.nt]
        return d, add

    def cost_and_rows_written(self) -> None:
        """Note that the cost, pressure rows and bounds were written in place (by a kernel).

        The next OSQP solve then passes the new ``P`` and ``A`` (a new factorisation).
        """
        self._matrices_changed = True
        self._hess = self._p_dense[:self.nt, :self.nt]

    def tilt_block(self) -> np.ndarray:
        """The tilt block ``H`` of the current cost (a view)."""
        return self._hess

    def set_pressure_rows(self, dp_dtilt: np.ndarray, dp_ds: np.ndarray) -> None:
        """Set the linearised pressure rows' coefficients.

        The bounds live in :attr:`l` and :attr:`u` (``(6N,)``: variable rows, then pressure
        rows), which the caller writes in place before :meth:`solve`.

        Args:
            dp_dtilt: ``(N, 3, 2)`` pressure derivatives per tilt [bar/rad].
            dp_ds: ``(N, 3)`` pressure derivatives per ``P_agr`` [1].
        """
        pressure_rows(np.ascontiguousarray(dp_dtilt, dtype=float),
                      np.ascontiguousarray(dp_ds, dtype=float), self._ax)
        self._matrices_changed = True

    def reset_warm_start(self) -> None:
        """Start the next solve from zero primal and dual iterates and the initial ``rho``.

        ``rho`` adapts during solves; carried over to an unrelated goal it can make ADMM
        stop at a poor iterate, so every goal starts from the same state (and a goal's
        result does not depend on the goals before it).
        """
        self._solver.warm_start(x=self._x0, y=self._y0)
        if self._ext is not None:
            self._ext.update_rho(self._rho0)
        else:  # pragma: no cover - other osqp builds
            self._solver.update_settings(rho=self._rho0)

    def _unconstrained(self) -> QPSolution | None:
        """The unconstrained minimiser if it satisfies every constraint, else None."""
        n = self.module_count
        if _solve1 is not None:
            # H is positive definite (damping on the diagonal); were it singular, the NaN
            # step fails the feasibility test below and OSQP takes over.
            dq = _solve1(self._hess, -self.g[:self.nt], signature="dd->d")
        else:  # pragma: no cover - other NumPy builds
            try:
                dq = np.linalg.solve(self._hess, -self.g[:self.nt])
            except np.linalg.LinAlgError:
                return None
        if not tilt_step_feasible(dq, self._ax, self.l, self.u, n):
            return None
        self.unconstrained_steps += 1
        return QPSolution(True, "unconstrained optimum", dq.reshape(n, 2), self._zero_ds.copy(),
                          0)

    def solve(self) -> QPSolution:
        """Solve with the current values.

        The closed-form unconstrained minimiser when it is feasible (see
        :attr:`QPSettings.unconstrained_first`), else OSQP updated in place, checking its
        status.
        """
        if self.settings.unconstrained_first:
            shortcut = self._unconstrained()
            if shortcut is not None:
                return shortcut
        n = self.module_count
        status_val, status, x, y, admm = self._osqp()
        ok = status_val in _USABLE_VALUES and x is not None and bool(np.isfinite(x).all())
        if ok and self.settings.refine_active_set:
            refined = self._refine(y)
            if refined is None:
                # No clean active set at the loose tolerance: finish the ADMM (warm-started
                # from where it stopped) at the tight one.
                self._set_eps(self.settings.fallback_eps)
                status_val, status, x, y, more = self._osqp()
                self._set_eps(self.settings.eps_abs, self.settings.eps_rel)
                admm += more
                ok = status_val in _USABLE_VALUES and x is not None and bool(np.isfinite(x).all())
            else:
                x, status = refined, f"{status}, active set refined"
                self.refined += 1
        if not ok:
            return QPSolution(False, str(status), np.zeros((n, 2)), np.zeros(n), int(admm))
        return QPSolution(True, str(status), x[:self.nt].reshape(n, 2).copy(),
                          x[self.nt:].copy(), int(admm))

    def _set_eps(self, eps_abs: float, eps_rel: float | None = None) -> None:
        self._solver.update_settings(eps_abs=eps_abs,
                                     eps_rel=eps_abs if eps_rel is None else eps_rel)

    def _osqp(self) -> tuple:
        """One OSQP solve with the current values: (status value, text, x, y, iterations)."""
        ext = self._ext
        if ext is not None:
            # The compiled solver behind ``osqp.OSQP``: the same update and solve without
            # the Python wrapper's per-call copies, clipping and result namespaces (about
            # half of a warm solve's time on this problem size).
            ext.update_data_vec(q=self.g, l=self.l, u=self.u)
            if self._matrices_changed:   # a new P or A means a new KKT factorisation
                ext.update_data_mat(P_x=self._px, P_i=None, A_x=self._ax_flat, A_i=None)
                self._matrices_changed = False
            ext.solve()
            info = ext.info
            out = (info.status_val, info.status, ext.solution.x, ext.solution.y, info.iter)
        else:  # pragma: no cover - other osqp builds
            self._solver.update(q=self.g, l=self.l, u=self.u, Px=self._px, Ax=self._ax_flat)
            self._matrices_changed = False
            result = self._solver.solve(raise_error=False)
            out = (result.info.status_val, result.info.status, result.x, result.y,
                   result.info.iter)
        self.solves += 1
        return out

    def dense_constraints(self) -> np.ndarray:
        """The constraint matrix ``A`` ``(6N, 3N)`` as a dense array (current values)."""
        return self._active_rows(np.arange(2 * self.nx))

    def _active_rows(self, rows: np.ndarray) -> np.ndarray:
        """Dense rows of ``A`` (identity rows, then pressure rows of three entries)."""
        nx, nt = self.nx, self.nt
        out = np.zeros((rows.size, nx))
        var = rows < nx
        out[np.flatnonzero(var), rows[var]] = 1.0
        where = np.flatnonzero(~var)
        r = rows[~var] - nx
        k, b = r // 3, r % 3
        out[where, 2 * k] = self._ax[2 * k, 1 + b]
        out[where, 2 * k + 1] = self._ax[2 * k + 1, 1 + b]
        out[where, nt + k] = self._ax[nt + k, 1 + b]
        return out

    def _refine(self, y: np.ndarray | None) -> np.ndarray | None:
        """Exact solution on the active set OSQP's duals show, if it checks out."""
        if y is None:
            return None
        x = np.empty(self.nx)
        try:
            ok = refine_active_set(self._p_dense, self.g, self._ax, self.l, self.u,
                                   np.ascontiguousarray(y, dtype=float), self.module_count, x)
        except np.linalg.LinAlgError:   # a degenerate active set (dependent rows)
            return None
        return x if ok else None


# -- compiled kernels --


@njit(cache=True)
def fill_bounds(tilts, s, tilt_lo, tilt_hi, step_tilt, s_lo, s_hi, step_s, p, p_lo, p_hi,
                margin, lower, upper):  # pragma: no cover - compiled
    """Bounds of the resolver QP's rows (see :mod:`pneutrunk.cascade.resolver.qp`).

    Variable rows: each box intersected with the step bound; pressure rows: the band,
    shrunk by ``margin``, minus the current pressures (never crossing).

    Args:
        tilts: ``(2N,)`` current tilts [rad].
        s: ``(N,)`` current ``P_agr`` [bar].
        tilt_lo: ``(2N,)`` lower tilt limits [rad].
        tilt_hi: ``(2N,)`` upper tilt limits [rad].
        step_tilt: Tilt step bound [rad].
        s_lo: ``(N,)`` lower ``P_agr`` bounds [bar].
        s_hi: ``(N,)`` upper ``P_agr`` bounds [bar].
        step_s: ``P_agr`` step bound [bar].
        p: ``(3N,)`` current pressures [bar].
        p_lo: ``(3N,)`` lowest pressures [bar].
        p_hi: ``(3N,)`` highest pressures [bar].
        margin: ``(3N,)`` tightening of the pressure band [bar].
        lower: ``(6N,)`` output lower bounds.
        upper: ``(6N,)`` output upper bounds.
    """
    nt = tilts.shape[0]
    n = s.shape[0]
    for j in range(nt):
        lower[j] = min(max(tilt_lo[j] - tilts[j], -step_tilt), step_tilt)
        upper[j] = min(max(tilt_hi[j] - tilts[j], -step_tilt), step_tilt)
    for k in range(n):
        lower[nt + k] = min(max(s_lo[k] - s[k], -step_s), step_s)
        upper[nt + k] = min(max(s_hi[k] - s[k], -step_s), step_s)
    for r in range(3 * n):
        hi = p_hi[r] - margin[r] - p[r]
        lower[3 * n + r] = min(p_lo[r] + margin[r] - p[r], hi)
        upper[3 * n + r] = hi


@njit(cache=True)
def tilt_step_feasible(dq, ax, lower, upper, n):  # pragma: no cover - compiled
    """Whether ``x = (dq, 0)`` satisfies every row of the resolver QP.

    Args:
        dq: ``(2N,)`` tilt step [rad].
        ax: ``(3N, 4)`` the constraint matrix values in column order (identity entry, then
            the three pressure-row entries of the column).
        lower: ``(6N,)`` lower bounds.
        upper: ``(6N,)`` upper bounds.
        n: Module count.
    """
    nt = 2 * n
    for j in range(nt):
        if not (lower[j] <= dq[j] <= upper[j]):   # NaN (a singular solve) fails too
            return False
    for k in range(n):
        if lower[nt + k] > 0.0 or upper[nt + k] < 0.0:
            return False
        for b in range(3):
            dp = ax[2 * k, 1 + b] * dq[2 * k] + ax[2 * k + 1, 1 + b] * dq[2 * k + 1]
            r = 3 * n + 3 * k + b
            if dp < lower[r] or dp > upper[r]:
                return False
    return True


@njit(cache=True)
def pressure_rows(dt, ds, ax):  # pragma: no cover - compiled
    """Write the linearised pressure rows into the constraint values ``ax`` ``(3N, 4)``.

    Args:
        dt: ``(N, 3, 2)`` pressure derivatives per tilt [bar/rad].
        ds: ``(N, 3)`` pressure derivatives per ``P_agr`` [1].
        ax: ``(3N, 4)`` constraint values in column order (see :func:`tilt_step_feasible`).
    """
    n = ds.shape[0]
    for k in range(n):
        for b in range(3):
            ax[2 * k, 1 + b] = dt[k, b, 0]
            ax[2 * k + 1, 1 + b] = dt[k, b, 1]
            ax[2 * n + k, 1 + b] = ds[k, b]


@njit(cache=True)
def band_violation(p, p_lo, p_hi, out):  # pragma: no cover - compiled
    """Excursion of every pressure beyond its band into ``out``; returns the largest.

    Args:
        p: ``(N, 3)`` pressures [bar].
        p_lo: ``(N, 3)`` lowest pressures [bar].
        p_hi: ``(N, 3)`` highest pressures [bar].
        out: ``(N, 3)`` excursions (``<= 0`` inside) [bar].
    """
    worst = -math.inf
    for k in range(p.shape[0]):
        for b in range(3):
            v = max(p[k, b] - p_hi[k, b], p_lo[k, b] - p[k, b])
            out[k, b] = v
            worst = max(worst, v)
    return worst


@njit(cache=True)
def row_values(x, ax, n, out):  # pragma: no cover - compiled
    """``A x`` of the resolver QP for a full step ``x = (dq, ds)``.

    Args:
        x: ``(3N,)`` step.
        ax: ``(3N, 4)`` constraint values in column order (see :func:`tilt_step_feasible`).
        n: Module count.
        out: ``(6N,)`` row values.
    """
    nt = 2 * n
    for j in range(3 * n):
        out[j] = x[j]
    for k in range(n):
        for b in range(3):
            out[3 * n + 3 * k + b] = (ax[2 * k, 1 + b] * x[2 * k]
                                      + ax[2 * k + 1, 1 + b] * x[2 * k + 1]
                                      + ax[nt + k, 1 + b] * x[nt + k])


@njit(cache=True)
def refine_active_set(p_dense, g, ax, lower, upper, y, n, x_out):  # pragma: no cover
    """Exact minimiser of the resolver QP on the active set its duals ``y`` show.

    Rows with ``|y_i| > 1e-6 max|y|`` are held at their bound (lower for ``y < 0``, upper for
    ``y > 0``, OSQP's sign convention); the equality-constrained QP is solved through its
    KKT system. The result is the QP's solution if it satisfies every row and the
    multipliers have the right signs (then it meets the KKT conditions of the convex QP).

    Args:
        p_dense: ``(3N, 3N)`` cost matrix.
        g: ``(3N,)`` linear cost.
        ax: ``(3N, 4)`` constraint values in column order.
        lower: ``(6N,)`` lower bounds.
        upper: ``(6N,)`` upper bounds.
        y: ``(6N,)`` OSQP duals.
        n: Module count.
        x_out: ``(3N,)`` the refined solution (valid when True is returned).

    Returns:
        Whether the refined solution checks out.
    """
    nx, nt, m_rows = 3 * n, 2 * n, 6 * n
    scale = 0.0
    for i in range(m_rows):
        if not math.isfinite(y[i]):
            return False
        scale = max(scale, abs(y[i]))
    thr = 1e-6 * max(scale, 1e-300)
    active = np.empty(m_rows, dtype=np.int64)
    side = np.empty(m_rows, dtype=np.int64)
    m = 0
    for i in range(m_rows):
        if y[i] < -thr or y[i] > thr:
            active[m] = i
            side[m] = -1 if y[i] < 0.0 else 1
            m += 1
    if m > nx:
        return False
    size = nx + m
    kkt = np.zeros((size, size))
    rhs = np.zeros(size)
    for i in range(nx):
        for j in range(nx):
            kkt[i, j] = p_dense[i, j]
        rhs[i] = -g[i]
    for a in range(m):
        r = active[a]
        row = nx + a
        if r < nx:
            kkt[row, r] = 1.0
            kkt[r, row] = 1.0
        else:
            k = (r - nx) // 3
            b = (r - nx) % 3
            for col in (2 * k, 2 * k + 1, nt + k):
                kkt[row, col] = ax[col, 1 + b]
                kkt[col, row] = ax[col, 1 + b]
        rhs[row] = lower[r] if side[a] < 0 else upper[r]
    sol = np.linalg.solve(kkt, rhs)
    for a in range(m):
        nu = sol[nx + a]
        if (side[a] < 0 and nu > 1e-12) or (side[a] > 0 and nu < -1e-12):
            return False
    rows = np.empty(m_rows)
    row_values(sol[:nx], ax, n, rows)
    for i in range(m_rows):
        tol = 1e-9 * (1.0 + abs(rows[i]))
        if rows[i] < lower[i] - tol or rows[i] > upper[i] + tol or not math.isfinite(rows[i]):
            return False
    for i in range(nx):
        x_out[i] = sol[i]
    return True


@njit(cache=True)
def assemble_cost(jac, w, err, tilts, mu, reg, w_post2, c_s, px, p_dense,
                  g):  # pragma: no cover - compiled
    """Cost of the resolver QP from the weighted goal error (one pass, no temporaries).

    ``H = J_w^T J_w + (mu + reg d + w_post^2) I`` with ``J_w = diag(w) J`` and ``d`` the
    largest diagonal entry of ``J_w^T J_w``; ``g = w_post^2 t - J_w^T (w e)``; the stiffness
    block is ``c_s d I`` with no linear term.

    Args:
        jac: ``(m, 2N)`` goal Jacobian.
        w: ``(m,)`` row weights.
        err: ``(m,)`` goal error.
        tilts: ``(2N,)`` current tilts [rad].
        mu: Levenberg-Marquardt damping.
        reg: Tikhonov term relative to ``d``.
        w_post2: Squared posture weight.
        c_s: Stiffness step cost relative to ``d``.
        px: ``P`` values in CSC order (upper triangle of ``H`` column by column, then the
            stiffness diagonal), written in place.
        p_dense: ``(3N, 3N)`` dense ``P``, written in place.
        g: ``(3N,)`` linear term, written in place.

    Returns:
        ``(d, add)`` with ``add = mu + reg d + w_post^2`` the term added to the diagonal of
        the tilt block (``p_dense`` minus it is ``J_w^T J_w``).
    """
    m, nt = jac.shape
    nx = p_dense.shape[0]
    jw = np.empty((m, nt))
    for i in range(m):
        for j in range(nt):
            jw[i, j] = w[i] * jac[i, j]
    d = 1e-12
    for a in range(nt):
        for b in range(a, nt):
            acc = 0.0
            for i in range(m):
                acc += jw[i, a] * jw[i, b]
            p_dense[a, b] = acc
            p_dense[b, a] = acc
        d = max(d, p_dense[a, a])
    add = mu + reg * d + w_post2
    for a in range(nt):
        p_dense[a, a] += add
        acc = 0.0
        for i in range(m):
            acc += jw[i, a] * w[i] * err[i]
        g[a] = w_post2 * tilts[a] - acc
    k = 0
    for b in range(nt):
        for a in range(b + 1):
            px[k] = p_dense[a, b]
            k += 1
    for j in range(nt, nx):
        p_dense[j, j] = c_s * d
        px[k] = c_s * d
        g[j] = 0.0
        k += 1
    return d, add


@njit(cache=True)
def prepare_step(coeffs, centre, half, tilts, s, jac, w, err, mu, reg, w_post2, c_s, px,
                 p_dense, g, ax, p_now, dt, ds, tilt_lo, tilt_hi, step_tilt, s_lo, s_hi,
                 step_s, p_lo, p_hi, margin, lower, upper):  # pragma: no cover - compiled
    """Everything a resolver step writes into its QP before the solve, in one call.

    :func:`ff_evaluate` with derivatives at the iterate, :func:`assemble_cost`,
    :func:`pressure_rows` and :func:`fill_bounds` (see each for the arguments; ``tilts`` is
    ``(N, 2)``, ``p_now`` ``(N, 3)``, the limits flat as :func:`fill_bounds` takes them).

    Returns:
        ``add`` of :func:`assemble_cost`.
    """
    ff_evaluate(coeffs, centre, half, tilts, s, True, p_now, dt, ds)
    t = tilts.reshape(-1)
    _, add = assemble_cost(jac, w, err, t, mu, reg, w_post2, c_s, px, p_dense, g)
    pressure_rows(dt, ds, ax)
    fill_bounds(t, s, tilt_lo, tilt_hi, step_tilt, s_lo, s_hi, step_s, p_now.reshape(-1),
                p_lo, p_hi, margin, lower, upper)
    return add
