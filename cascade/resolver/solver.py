"""Cascade resolver: split an end-effector goal into per-module tilt and stiffness targets.

DESIGN 4.3. Each iteration linearises the goal error through the Pinocchio frame Jacobian
and every module's feed-forward model through its analytic derivatives, and solves one QP
in the tilt steps ``dq`` (2N) and aggregate-pressure steps ``ds`` (N) on a single
warm-started OSQP problem of fixed sparsity (:class:`~pneutrunk.cascade.resolver.qp.ResolverQP`,
updated in place, never rebuilt). Cost: weighted goal error, Levenberg-Marquardt damping
on ``dq``, a posture pull towards zero tilt, a pull of ``P_agr`` towards the requested
stiffness. Constraints: the calibrated tilt range, step bounds, the model's ``P_agr`` range,
the load-dependent minimum ``P_agr`` (:mod:`pneutrunk.cascade.resolver.load`) and every bellows
pressure inside its band through the linearised model.

Every accepted iterate is checked against the feed-forward model itself: a pressure that
the linearisation let slip out tightens that row and the QP is solved again; if that does
not help, the step is halved. The returned targets therefore never violate a tilt limit, a
``P_agr`` range or a bellows bound, and contain no NaN.

Status (:data:`STATUSES`): ``reached`` (the goal is met within the configured tolerances and
every module runs at its requested stiffness), ``clamped`` (met, but limits moved at least
one module's stiffness away from the request: the load rule, the ``P_agr`` range or the
pressure band), ``unreachable`` (not met; the targets are the closest feasible ones found
and the residual says how far off they are).

Example::

    from pneutrunk.cascade.config import default_config
    from pneutrunk.cascade.goals import PoseGoal, PositionGoal
    from pneutrunk.cascade.model import build_chain
    from pneutrunk.cascade.resolver.solver import Resolver

    resolver = Resolver(build_chain(default_config()))
    goal = PoseGoal.from_rpy((-0.0014, -0.0279, 0.4788), (0.0699, 0.0521, 0.0064))  # m, rad
    result = resolver.solve(goal)
    result.status, result.position_error_mm, result.modules[0].alpha_x_rad
    # the next goal of a trajectory, warm-started from the last targets:
    nearby = PositionGoal((0.0, -0.0279, 0.4788))
    resolver.solve(nearby, initial_tilts_rad=result.tilts_rad,
                   initial_stiffness_bar=result.stiffness_bar)
"""

from __future__ import annotations

import math
import time
from dataclasses import dataclass

import numpy as np
import pinocchio as pin

from pneutrunk.cascade.errors import CascadeError
from pneutrunk.cascade.goals import _POSITION_ROWS, ErrorTerm, Goal, GoalError, PositionGoal
from pneutrunk.cascade.model import BuiltChain
from pneutrunk.cascade.resolver.damping import LevenbergMarquardt
from pneutrunk.cascade.resolver.feedforward import (
    StackedFeedForward,
    candidate,
    clipped_start,
    toward_preference,
)
from pneutrunk.cascade.resolver.load import LoadRule, load_floor
from pneutrunk.cascade.resolver.qp import QPSettings, ResolverQP, fill_bounds, prepare_step
from pneutrunk.cascade.resolver.result import STATUSES, ModuleTarget, ResolverResult, Status

__all__ = ["STATUSES", "InfeasibleStartError", "ModuleTarget", "Resolver", "ResolverResult",
           "Status"]

_STIFFNESS_TOL_BAR = 1e-3
# The load minimum is re-evaluated (and ratchets) at every iterate, so P_agr trails it by
# one step; the final settle closes the gap where the bellows band allows.
_LOAD_TOL_BAR = 1e-3


class InfeasibleStartError(CascadeError):
    """No feasible stiffness exists for a module even at zero tilt (a broken model)."""


@dataclass
class _Iterate:
    tilts: np.ndarray
    stiffness: np.ndarray


@dataclass
class _Trial:
    """An accepted step, kept until the next iteration has judged it."""

    start: _Iterate
    merit: float
    predicted: float
    term: ErrorTerm
    weights: np.ndarray
    werr: np.ndarray
    q: np.ndarray
    pose: pin.SE3
    restoring: bool


@dataclass
class _Best:
    """The best local minimum seen before a restart."""

    merit: float
    iterate: _Iterate
    pos_err: float
    ori_err: float | None
    s_lo: np.ndarray


class Resolver:
    """OSQP cascade resolver on a built chain.

    Args:
        chain: The chain (from :func:`pneutrunk.cascade.model.build_chain`); weights, limits and
            tolerances come from ``chain.config.resolver``.
        qp_settings: OSQP settings.
    """

    def __init__(self, chain: BuiltChain, qp_settings: QPSettings | None = None) -> None:
        self.chain = chain
        cfg = chain.config.resolver
        self.settings = cfg
        self._model = chain.model.model
        self._data = self._model.createData()
        self._q_of_tilt = chain.model.tilt_q_index.reshape(-1)
        n = chain.module_count
        self.module_count = n
        self.ff = StackedFeedForward(chain.feedforward)
        lim = cfg.limits
        self.load = LoadRule(chain, self.ff, math.radians(lim.max_gravity_sag_deg))
        self.qp = ResolverQP(n, qp_settings or QPSettings())
        self._tilt_lo = chain.tilt_limits_rad[:, :, 0].copy()
        self._tilt_hi = chain.tilt_limits_rad[:, :, 1].copy()
        self._tilt_lo_flat = self._tilt_lo.reshape(-1)
        self._tilt_hi_flat = self._tilt_hi.reshape(-1)
        self._s_lo = chain.p_agr_range_bar[:, 0].copy()
        self._s_hi = chain.p_agr_range_bar[:, 1].copy()
        max_bar = np.array([min(lim.pressure_max_bar, p.pressure_max_bar)
                            for p in chain.profiles])
        self._p_lo = np.full((n, 3), lim.pressure_min_bar)
        self._p_hi = np.repeat(max_bar[:, None], 3, axis=1)
        self._p_lo_flat = self._p_lo.reshape(-1)
        self._p_hi_flat = self._p_hi.reshape(-1)
        self._step_tilt = math.radians(lim.max_step_tilt_deg)
        self._step_s = lim.max_step_stiffness_bar
        w = cfg.weights
        self._w_pos, self._w_ori = w.position_per_m, w.orientation_per_rad
        self._w_post2 = w.posture_per_rad ** 2
        self._c_s = w.stiffness_step
        self._reg = w.regularisation
        self._damping = w.damping
        self._tol_pos = cfg.position_tolerance_mm * 1e-3
        self._tol_ori = math.radians(cfg.orientation_tolerance_deg)
        self._restart_spread = cfg.restart_spread
        self._restart_below_m = cfg.restart_below_mm * 1e-3
        self._restart_below_rad = math.radians(cfg.restart_below_deg)
        self._frame_cache: dict[str, int] = {}
        self._eye = np.eye(2 * n)
        # Linearisation buffers of a step (rewritten by every step).
        self._p_now = np.empty((n, 3))
        self._dp_dtilt = np.empty((n, 3, 2))
        self._dp_ds = np.empty((n, 3))
        self._margin = np.empty(3 * n)
        self._viol = np.empty((n, 3))

    # -- limits (read-only views) -------------------------------------------------------------
    @property
    def tilt_limits_rad(self) -> np.ndarray:
        """Calibrated tilt range ``(N, 2, 2)``: module, axis (x, y), (min, max) [rad]."""
        return self.chain.tilt_limits_rad.copy()

    @property
    def p_agr_range_bar(self) -> np.ndarray:
        """``P_agr`` range of every module's model ``(N, 2)`` [bar]."""
        return self.chain.p_agr_range_bar.copy()

    @property
    def pressure_band_bar(self) -> tuple[np.ndarray, np.ndarray]:
        """Lowest and highest allowed bellows pressure, each ``(N, 3)`` [bar]."""
        return self._p_lo.copy(), self._p_hi.copy()

    def minimum_stiffness_bar(self, tilts_rad: np.ndarray) -> np.ndarray:
        """Load-dependent minimum ``P_agr`` ``(N,)`` at the given tilts [bar].

        ``inf`` marks a module whose load no ``P_agr`` in its model's range carries.
        """
        tilts = np.asarray(tilts_rad, dtype=float).reshape(self.module_count, 2)
        return self.load.minimum_bar(tilts, self.chain.model.tilts_to_q(tilts))

    # -- helpers ------------------------------------------------------------------------------
    def _frame(self, name: str) -> int:
        if name not in self._frame_cache:
            self._frame_cache[name] = self.chain.frame_id(name)
        return self._frame_cache[name]

    def _kinematics(self, tilts: np.ndarray, frame: int) -> tuple[np.ndarray, pin.SE3,
                                                                   np.ndarray]:
        q = np.empty(self._model.nq)
        q[self._q_of_tilt] = tilts.reshape(-1)
        pin.computeJointJacobians(self._model, self._data, q)
        pin.updateFramePlacement(self._model, self._data, frame)
        jac = pin.getFrameJacobian(self._model, self._data, frame,
                                   pin.ReferenceFrame.LOCAL_WORLD_ALIGNED)
        return q, self._data.oMf[frame], jac[:, self._q_of_tilt]

    def _pressure_violation(self, pressures: np.ndarray) -> np.ndarray:
        return np.maximum(pressures - self._p_hi, self._p_lo - pressures)

    def _feasible_stiffness(self, tilts: np.ndarray, wanted: np.ndarray) -> np.ndarray | None:
        """Per module the feasible ``P_agr`` nearest ``wanted`` at ``tilts``, or None."""
        grid = self.load.grid_bar
        out = np.empty(self.module_count)
        for k in range(self.module_count):
            cand = np.r_[wanted[k], grid[k]]
            t = np.repeat(tilts[k:k + 1], cand.size, axis=0)
            ff = StackedFeedForward([self.chain.feedforward[k]] * cand.size)
            p = ff.pressures(t, cand)
            ok = np.all((p >= self._p_lo[k]) & (p <= self._p_hi[k]), axis=1)
            if not ok.any():
                return None
            cand = cand[ok]
            out[k] = cand[np.argmin(np.abs(cand - wanted[k]))]
        return out

    def _start(self, tilts: np.ndarray, stiffness: np.ndarray) -> _Iterate:
        """Clip the start into the boxes and make its pressures feasible."""
        n, ff = self.module_count, self.ff
        clipped, s_clipped, bad = np.empty((n, 2)), np.empty(n), np.empty(n, dtype=np.bool_)
        # The common case (a feasible start) in one compiled pass.
        if not clipped_start(np.ascontiguousarray(tilts, dtype=float),
                             np.ascontiguousarray(stiffness, dtype=float), self._tilt_lo,
                             self._tilt_hi, self._s_lo, self._s_hi, ff.coefficients,
                             ff.centre_bar, ff.half_span_bar, self._p_lo, self._p_hi, clipped,
                             s_clipped, bad):
            return _Iterate(clipped, s_clipped)
        tilts, stiffness = clipped, s_clipped
        for _ in range(40):
            if not bad.any():
                return _Iterate(tilts, stiffness)
            found = self._feasible_stiffness(tilts, stiffness)
            if found is not None:
                stiffness = np.where(bad, found, stiffness)
            else:
                tilts = np.where(bad[:, None], 0.7 * tilts, tilts)
                if np.all(np.abs(tilts[bad]) < 1e-6):
                    tilts = np.where(bad[:, None], 0.0, tilts)
            p = self.ff.pressures(tilts, stiffness)
            bad = np.any(self._pressure_violation(p) > 0.0, axis=1)
        raise InfeasibleStartError(
            "no P_agr in the models' range keeps every bellows pressure in its band at zero "
            f"tilt for modules {list(np.flatnonzero(bad) + 1)}; check the feed-forward models")

    def _weights(self, goal: Goal, rows_position: np.ndarray) -> np.ndarray:
        wp = self._w_pos if goal.position_weight_per_m is None else goal.position_weight_per_m
        wo = self._w_ori if goal.orientation_weight_per_rad is None \
            else goal.orientation_weight_per_rad
        return np.where(rows_position, wp, wo)

    def _preferred_stiffness(self, goal: Goal) -> np.ndarray:
        if goal.stiffness_bar is None:
            return self.chain.stiffness_bar.copy()
        s = np.asarray(goal.stiffness_bar, dtype=float)
        if s.shape != (self.module_count,):
            raise GoalError(f"stiffness_bar needs {self.module_count} values, got {s.size}")
        return s

    def _merit(self, werr: np.ndarray, tilts: np.ndarray) -> float:
        t = tilts.reshape(-1)
        return float(werr @ werr + self._w_post2 * (t @ t))

    def _toward_preference(self, tilts: np.ndarray, stiffness: np.ndarray, wanted: np.ndarray,
                           lo: np.ndarray, hi: np.ndarray) -> np.ndarray:
        """Move every ``P_agr`` towards ``clip(wanted, lo, hi)`` as far as the band allows.

        Per module (its pressures depend on its own tilt and ``P_agr`` only) the largest
        fraction of the way in ``1, 1/2, ..., 1/64`` whose pressures stay in the band.
        """
        out = np.empty(self.module_count)
        ff = self.ff
        toward_preference(tilts, stiffness, wanted, lo, hi, ff.coefficients, ff.centre_bar,
                          ff.half_span_bar, self._p_lo, self._p_hi, out)
        return out

    # -- the solve ----------------------------------------------------------------------------
    def solve(self, goal: Goal, initial_tilts_rad: np.ndarray | None = None,
              initial_stiffness_bar: np.ndarray | None = None) -> ResolverResult:
        """Resolve one goal.

        Args:
            goal: A :class:`~pneutrunk.cascade.goals.PositionGoal`,
            :class:`~pneutrunk.cascade.goals.PoseGoal` or
                :class:`~pneutrunk.cascade.goals.AxisGoal`.
            initial_tilts_rad: Start ``(N, 2)`` [rad] (default zero tilt), e.g. the previous
                targets or the measured tilts.
            initial_stiffness_bar: Start ``(N,)`` [bar] (default the requested stiffness).

        Returns:
            The targets, predicted pressures, residual, iteration count, time and status.

        Raises:
            GoalError: If the goal or the start has the wrong size or is not finite.
        """
        t_start = time.perf_counter()
        n = self.module_count
        frame = self._frame(goal.frame)
        pref = self._preferred_stiffness(goal)
        tilts0 = np.zeros((n, 2)) if initial_tilts_rad is None else \
            np.array(initial_tilts_rad, dtype=float).reshape(-1)
        s0 = pref.copy() if initial_stiffness_bar is None else \
            np.array(initial_stiffness_bar, dtype=float).reshape(-1)
        if tilts0.size != 2 * n or s0.size != n or not (np.all(np.isfinite(tilts0))
                                                        and np.all(np.isfinite(s0))):
            raise GoalError(f"initial tilts need {2 * n} and stiffness {n} finite values")
        it = self._start(tilts0.reshape(n, 2), s0)
        pref_in_range = np.clip(pref, self._s_lo, self._s_hi)

        self.qp.reset_warm_start()
        solves0, failures, iterations, stalls, restarts = self.qp.solves, 0, 0, 0, 0
        shortcuts0 = self.qp.unconstrained_steps
        lm = LevenbergMarquardt(self._damping)
        prev: _Trial | None = None
        best: _Best | None = None
        run_best = math.inf
        s_floor = self._s_lo
        weights = self._weights(goal, _POSITION_ROWS[:3] if isinstance(goal, PositionGoal)
                                else _POSITION_ROWS)
        max_iter = self.settings.max_iterations
        while True:
            q, pose, jac6 = self._kinematics(it.tilts, frame)
            term = goal.error_term(pose, jac6)
            w = weights if term.error.size == weights.size else self._weights(
                goal, term.row_is_position)
            werr = w * term.error
            merit = self._merit(werr, it.tilts)
            if prev is not None:
                if merit > prev.merit and not prev.restoring:
                    # The step made things worse: go back and damp harder (Levenberg-Marquardt).
                    lm.reject()
                    it, merit, term, w, werr, q, pose = (prev.start, prev.merit, prev.term,
                                                         prev.weights, prev.werr, prev.q,
                                                         prev.pose)
                else:
                    lm.accept((prev.merit - merit) / max(prev.predicted, 1e-300))
            # Progress test over accepted and rejected steps alike.
            if merit < run_best * (1.0 - 1e-6):
                run_best, stalls = merit, 0
            else:
                stalls += 1
            # The load minimum only ratchets up within a run: the problem stops changing
            # once the load is carried, and the final P_agr covers the final tilts' minimum.
            s_lo = np.empty(n)      # a new array: _Best and the next floor keep this one
            minimum = self.load.minimum_bar(it.tilts, q)
            last_minimum = (it.tilts, minimum)   # the result reuses it at the same tilts
            load_ok = load_floor(minimum, s_floor, self._s_hi, it.stiffness, _LOAD_TOL_BAR,
                                 s_lo)
            s_floor = s_lo
            pos_err, ori_err = term.position_error_m, term.orientation_error_rad
            met = pos_err <= self._tol_pos and (ori_err is None or ori_err <= self._tol_ori)
            stuck = (load_ok and stalls >= 4) or lm.exhausted
            if (load_ok and met) or iterations >= max_iter or stuck:
                near = (pos_err <= self._restart_below_m and (
                    ori_err is None or ori_err <= self._restart_below_rad)) or (
                    best is not None and best.pos_err <= self._restart_below_m and (
                        best.ori_err is None or best.ori_err <= self._restart_below_rad))
                if met or not stuck or restarts >= self.settings.restarts or not near:
                    break
                # A local minimum short of the goal (typically a singular configuration of
                # the chain): remember it and restart from a deterministic perturbation.
                if best is None or merit < best.merit:
                    best = _Best(merit, _Iterate(it.tilts.copy(), it.stiffness.copy()),
                                 pos_err, ori_err, s_lo)
                restarts += 1
                # Restart from a deterministic random point of the tilt box (kicks around
                # the minimum fall back into it): the inner part, the whole, a corner.
                u = np.random.default_rng(restarts).uniform(-1.0, 1.0, it.tilts.shape)
                mid, half = 0.5 * (self._tilt_hi + self._tilt_lo), 0.5 * (self._tilt_hi -
                                                                         self._tilt_lo)
                if restarts % 3 == 0:       # a corner of the box: limit-bound solutions
                    u, spread = np.sign(u), 0.9
                else:
                    spread = self._restart_spread if restarts % 3 == 1 else 1.0
                it = self._start(mid + spread * half * u, it.stiffness)
                lm, prev, stalls, run_best = LevenbergMarquardt(self._damping), None, 0, math.inf
                s_floor = self._s_lo
                continue
            iterations += 1
            if lm.mu is None:
                lm.start(term.jacobian * w[:, None])
            step = self._step(it, term, w, werr, s_lo, lm.mu)
            if step is None:
                failures += 1
                lm.reject()
                prev = None
                continue
            cand, predicted = step
            cand.stiffness = self._toward_preference(cand.tilts, cand.stiffness,
                                                     pref_in_range, s_lo, self._s_hi)
            # A step that raised P_agr to the load minimum restores feasibility: the bellows
            # band at the higher P_agr may force tilts away from the goal, so it is not
            # judged by the merit.
            prev = _Trial(it, merit, predicted, term, w, werr, q, pose.copy(), not load_ok)
            it = cand
        if not met and best is not None and best.merit < merit:
            it, pos_err, ori_err, s_lo = best.iterate, best.pos_err, best.ori_err, best.s_lo
        # The goal is as good as it gets: settle every P_agr as close to its request as the
        # band allows at the final tilts (the goal does not depend on P_agr).
        it.stiffness = self._toward_preference(it.tilts, it.stiffness, pref_in_range, s_lo,
                                               self._s_hi)
        return self._result(goal, it, pref, pos_err, ori_err, met, iterations,
                            (self.qp.solves - solves0,
                             self.qp.unconstrained_steps - shortcuts0), failures, t_start,
                            last_minimum[1] if last_minimum[0] is it.tilts else None)

    def _step(self, it: _Iterate, term: ErrorTerm, w: np.ndarray, werr: np.ndarray,
              s_lo: np.ndarray, mu: float) -> tuple[_Iterate, float] | None:
        """One QP step from feasible ``it``.

        Returns:
            The next feasible iterate and the merit decrease the linear model predicts for
            it, or ``None`` if the QP was not solved.
        """
        n, nt, qp, ff = self.module_count, 2 * self.module_count, self.qp, self.ff
        t = it.tilts.reshape(-1)
        p_now, margin = self._p_now, self._margin
        margin[:] = 0.0
        # Linearise the model, build the cost, the pressure rows and the bounds in one call.
        add = prepare_step(ff.coefficients, ff.centre_bar, ff.half_span_bar, it.tilts,
                           it.stiffness, np.ascontiguousarray(term.jacobian), w, term.error, mu,
                           self._reg, self._w_post2, self._c_s, qp._px, qp._p_dense, qp.g,
                           qp._ax, p_now, self._dp_dtilt, self._dp_ds, self._tilt_lo_flat,
                           self._tilt_hi_flat, self._step_tilt, s_lo, self._s_hi, self._step_s,
                           self._p_lo_flat, self._p_hi_flat, margin, qp.l, qp.u)
        qp.cost_and_rows_written()
        g_t = qp.g[:nt].copy()
        p_now = p_now.reshape(-1)
        viol = self._viol
        cand = None
        for attempt in range(4):
            if attempt:
                fill_bounds(t, it.stiffness, self._tilt_lo_flat, self._tilt_hi_flat,
                            self._step_tilt, s_lo, self._s_hi, self._step_s, p_now,
                            self._p_lo_flat, self._p_hi_flat, margin, qp.l, qp.u)
            sol = qp.solve()
            if not sol.ok:
                return None
            cand = _Iterate(np.empty((n, 2)), np.empty(n))
            # Clip into the boxes and check every pressure against the model in one pass.
            if candidate(it.tilts, sol.dq, self._tilt_lo, self._tilt_hi, it.stiffness,
                         sol.ds, s_lo, self._s_hi, ff.coefficients, ff.centre_bar,
                         ff.half_span_bar, self._p_lo, self._p_hi, cand.tilts,
                         cand.stiffness, viol) <= 0.0:
                break
            if attempt < 3:
                # The linearisation let these pressures slip out: tighten their rows.
                margin += np.where(viol > 0.0, viol * 1.5 + 1e-6, 0.0).reshape(-1)
            else:
                cand = self._backtrack(it, cand)
        dq = (cand.tilts - it.tilts).reshape(-1)
        # Merit decrease the undamped Gauss-Newton model predicts for the taken step
        # (the tilt block minus the damping and regularisation is J_w^T J_w + w_post^2 I).
        h_gn = qp.tilt_block()
        predicted = -float(2.0 * g_t @ dq + dq @ h_gn @ dq - (add - self._w_post2) * (dq @ dq))
        return cand, predicted

    def _backtrack(self, it: _Iterate, cand: _Iterate) -> _Iterate:
        """Halve the step from feasible ``it`` towards ``cand`` until feasible."""
        alpha = 0.5
        for _ in range(30):
            trial = _Iterate(it.tilts + alpha * (cand.tilts - it.tilts),
                             it.stiffness + alpha * (cand.stiffness - it.stiffness))
            viol = self._pressure_violation(self.ff.pressures(trial.tilts, trial.stiffness))
            if np.all(viol <= 0.0):
                return trial
            alpha *= 0.5
        return _Iterate(it.tilts.copy(), it.stiffness.copy())

    def _result(self, goal: Goal, it: _Iterate, pref: np.ndarray, pos_err: float,
                ori_err: float | None, met: bool, iterations: int, solves: tuple[int, int],
                failures: int, t_start: float,
                s_min: np.ndarray | None = None) -> ResolverResult:
        q = self.chain.model.tilts_to_q(it.tilts)
        pressures = self.ff.pressures(it.tilts, it.stiffness)
        if s_min is None:   # not already evaluated at these tilts by the last iterate
            s_min = self.load.minimum_bar(it.tilts, q)
        pin.framesForwardKinematics(self._model, self._data, q)
        pose = self._data.oMf[self._frame(goal.frame)]
        clamped = np.abs(it.stiffness - pref) > _STIFFNESS_TOL_BAR
        if not met:
            status: Status = "unreachable"
        elif np.any(clamped):
            status = "clamped"
        else:
            status = "reached"
        return ResolverResult(status=status, tilts_rad=it.tilts.copy(),
                              stiffness_bar=it.stiffness.copy(), pressures_bar=pressures,
                              min_stiffness_bar=s_min, stiffness_clamped=clamped,
                              position_error_m=float(pos_err), orientation_error_rad=ori_err,
                              tip_position_m=pose.translation.copy(),
                              tip_rotation=pose.rotation.copy(), iterations=iterations,
                              qp_solves=solves[0], unconstrained_steps=solves[1],
                              qp_failures=failures,
                              solve_time_s=time.perf_counter() - t_start)
