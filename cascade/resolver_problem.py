"""The resolver's QP: one OSQP problem of fixed sparsity, built once, updated in place.

Variables ``x = [dq (2N: alpha_x, alpha_y per module), ds (N: P_agr per module)]``.

Cost ``1/2 x^T P x + g^T x`` with ``P = [[H, 0], [0, diag(h_s)]]``: ``H`` is the dense tilt
block (task Hessian, damping, posture), ``h_s`` the stiffness preference. ``P`` is stored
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
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np
import osqp
from scipy import sparse

from cascade.resolver_kernels import tilt_step_feasible

SOLVED = osqp.SolverStatus.OSQP_SOLVED
SOLVED_INACCURATE = osqp.SolverStatus.OSQP_SOLVED_INACCURATE
# A step is only a proposal: the resolver clips it into the boxes and checks every pressure
# against the feed-forward model itself, so an ADMM iterate stopped by the iteration cap is
# still usable; infeasible, non-convex and unsolved outcomes are not.
_USABLE = (SOLVED, SOLVED_INACCURATE, osqp.SolverStatus.OSQP_MAX_ITER_REACHED)


@dataclass(frozen=True)
class QPSettings:
    """OSQP settings of the resolver QP.

    Attributes:
        eps_abs: Absolute tolerance.
        eps_rel: Relative tolerance.
        max_iter: ADMM iteration cap per solve.
        polishing: Polish the active set after ADMM.
        unconstrained_first: Before calling OSQP, solve the QP's unconstrained minimiser in
            closed form (Cholesky of the tilt block; the stiffness steps have no linear term,
            so theirs is zero) and take it when it satisfies every constraint: it is then the
            QP's solution. Most iterations of a goal inside the workspace end here.
    """

    eps_abs: float = 1e-7
    eps_rel: float = 1e-7
    max_iter: int = 4000
    polishing: bool = False
    unconstrained_first: bool = True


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
                           warm_starting=True, adaptive_rho=True, check_termination=5)
        self.solves = 0
        self.unconstrained_steps = 0
        self._hess = np.eye(self.nt)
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
        self._px[:self._p_nnz_tilt] = tilt_hessian[self._tri_rows, self._tri_cols]
        self._px[self._p_nnz_tilt:] = stiffness_curvature
        self.g[:self.nt] = tilt_gradient
        self.g[self.nt:] = 0.0

    def set_pressure_rows(self, dp_dtilt: np.ndarray, dp_ds: np.ndarray) -> None:
        """Set the linearised pressure rows' coefficients.

        The bounds live in :attr:`l` and :attr:`u` (``(6N,)``: variable rows, then pressure
        rows), which the caller writes in place before :meth:`solve`.

        Args:
            dp_dtilt: ``(N, 3, 2)`` pressure derivatives per tilt [bar/rad].
            dp_ds: ``(N, 3)`` pressure derivatives per ``P_agr`` [1].
        """
        self._ax[:self.nt, 1:] = np.swapaxes(dp_dtilt, 1, 2).reshape(self.nt, 3)
        self._ax[self.nt:, 1:] = dp_ds

    def reset_warm_start(self) -> None:
        """Start the next solve from zero primal and dual iterates."""
        self._solver.warm_start(x=np.zeros(self.nx), y=np.zeros(self.l.size))

    def _unconstrained(self) -> QPSolution | None:
        """The unconstrained minimiser if it satisfies every constraint, else None."""
        n = self.module_count
        try:
            dq = np.linalg.solve(self._hess, -self.g[:self.nt])
        except np.linalg.LinAlgError:  # pragma: no cover - H is positive definite
            return None
        if not tilt_step_feasible(dq, self._ax, self.l, self.u, n):
            return None
        self.unconstrained_steps += 1
        return QPSolution(True, "unconstrained optimum", dq.reshape(n, 2), np.zeros(n), 0)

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
        ext = self._ext
        if ext is not None:
            # The compiled solver behind ``osqp.OSQP``: the same update and solve without
            # the Python wrapper's per-call copies, clipping and result namespaces (about
            # half of a warm solve's time on this problem size).
            ext.update_data_vec(q=self.g, l=self.l, u=self.u)
            ext.update_data_mat(P_x=self._px, P_i=None, A_x=self._ax_flat, A_i=None)
            ext.solve()
            info, x = ext.info, ext.solution.x
            status_val, status, admm = info.status_val, info.status, info.iter
        else:  # pragma: no cover - other osqp builds
            self._solver.update(q=self.g, l=self.l, u=self.u, Px=self._px, Ax=self._ax_flat)
            result = self._solver.solve(raise_error=False)
            status_val, status, admm = (result.info.status_val, result.info.status,
                                        result.info.iter)
            x = result.x
        self.solves += 1
        n = self.module_count
        ok = status_val in _USABLE and x is not None and bool(np.all(np.isfinite(x)))
        if not ok:
            return QPSolution(False, str(status), np.zeros((n, 2)), np.zeros(n), int(admm))
        return QPSolution(True, str(status), x[:self.nt].reshape(n, 2).copy(),
                          x[self.nt:].copy(), int(admm))
