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

A goal met where some module's load is carried by no ``P_agr`` of its range is not the end
of the search: the chain is redundant, so the search goes on with that module's excess
gravity torque as extra error rows (Pinocchio's generalised gravity and its derivatives)
until a solution carries every load with the goal met, or gives up and keeps the met one.

Every accepted iterate is checked against the feed-forward model itself: a pressure that
the linearisation let slip out tightens that row and the QP is solved again; if that does
not help, the step is halved. The returned targets therefore never violate a tilt limit, a
``P_agr`` range or a bellows bound, and contain no NaN.

Status (:data:`STATUSES`): ``reached`` (the goal is met within the configured tolerances and
every module runs at its requested stiffness), ``clamped`` (met, but limits moved at least
one module's stiffness away from the request: the load rule, the ``P_agr`` range or the
pressure band), ``overloaded`` (met, but at least one module's load is carried by no
``P_agr`` of its model's range within the sag limit, and the relief found no solution that
carries it: it is held at the top of its range and the closed loop may sag there),
``unreachable`` (not met; the targets are the closest feasible ones found and the residual
says how far off they are), ``timed_out`` (the time budget of the call ran out first; the
targets are the best feasible iterate so far, with its residual).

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
from collections.abc import Callable
from dataclasses import dataclass

import numpy as np
import pinocchio as pin

from pneutrunk.cascade.errors import CascadeError
from pneutrunk.cascade.goals import ErrorTerm, Goal, GoalError
from pneutrunk.cascade.model import BuiltChain
from pneutrunk.cascade.resolver.damping import LevenbergMarquardt
from pneutrunk.cascade.resolver.feedforward import (
    StackedFeedForward,
    band_records,
    clip_into_band,
    toward_preference,
)
from pneutrunk.cascade.resolver.load import LoadRule, load_floor
from pneutrunk.cascade.resolver.qp import (
    CostWeights,
    GoalLinearisation,
    QPSettings,
    QPSolution,
    ResolverQP,
    StepLimits,
    StepStart,
)
from pneutrunk.cascade.resolver.reach import ReachBounds
from pneutrunk.cascade.resolver.result import STATUSES, ModuleTarget, ResolverResult, Status
from pneutrunk.modules.calibration.validity import ChainRegions

__all__ = ["STATUSES", "InfeasibleStartError", "ModuleTarget", "Resolver", "ResolverResult",
           "Status"]

_STIFFNESS_TOL_BAR = 1e-3
# The load minimum is re-evaluated (and ratchets) at every iterate, so P_agr trails it by
# one step; the final settle closes the gap where the bellows band allows.
_LOAD_TOL_BAR = 1e-3
# Re-solves of a step's QP with tightened pressure rows before the step is halved instead.
_TIGHTENINGS = 3
# Weight of the first pull of overloaded modules towards zero tilt [1/rad] (goal: 1/m).
_LOAD_RELIEF_PER_RAD = 0.01
# Steps in a row that cannot reach the load minimum before the run counts as stuck.
_LOAD_STALLS = 12
# A run whose best residual gains less than this fraction of the tolerance over this many
# iterations creeps along a limit (the closest point of a goal out of reach) and is stuck:
# the merit test alone lets it creep until the iteration cap or the budget.
_CREEP_FRACTION = 0.1
_CREEP_WINDOW = 4
# Relief of an overloaded solution: when the goal is met at tilts where some module's load is
# carried by no P_agr of its range, the search goes on with that module's gravity torque in
# the cost at this weight [1/(N m)] (the goal weighs 1/m): the chain's redundancy then moves
# it towards a solution that carries its load, the goal held. At most this many iterations;
# if none is found, the met, overloaded solution is returned.
_RELIEF_PER_NM = 3e-3
# The torque the relief aims at: what gives this fraction of the sag limit at the top level.
_RELIEF_SAG_FRACTION = 0.95
_RELIEF_ITERATIONS = 30
# Weight of a new measurement in the running estimates of an iteration's cost.
_COST_SMOOTHING = 0.2
# An iteration longer than this says nothing of the next one's cost [s].
_COST_OUTLIER_S = 0.05


class InfeasibleStartError(CascadeError):
    """No feasible stiffness exists for a module even at zero tilt (a broken model)."""


@dataclass
class _Iterate:
    tilts: np.ndarray
    stiffness: np.ndarray


@dataclass
class _TakenStep:
    """A step taken, kept until the next iteration has judged it (kept or undone)."""

    start: _Iterate
    merit: float
    predicted_decrease: float
    term: ErrorTerm
    row_weights: np.ndarray
    weighted_error: np.ndarray
    q: np.ndarray
    pose: pin.SE3
    restores_load: bool


@dataclass
class _LocalMinimum:
    """The best local minimum seen before a restart."""

    merit: float
    iterate: _Iterate
    position_error_m: float
    orientation_error_rad: float | None
    stiffness_floor_bar: np.ndarray


class _Progress:
    """A run's best residuals so far, iteration by iteration (the creep test)."""

    def __init__(self, position_tolerance_m: float, orientation_tolerance_rad: float) -> None:
        self._gain_m = _CREEP_FRACTION * position_tolerance_m
        self._gain_rad = _CREEP_FRACTION * orientation_tolerance_rad
        self._best: list[tuple[float, float]] = []

    def add(self, position_error_m: float, orientation_error_rad: float | None) -> None:
        ori = 0.0 if orientation_error_rad is None else orientation_error_rad
        if self._best:
            p, o = self._best[-1]
            position_error_m, ori = min(p, position_error_m), min(o, ori)
        self._best.append((position_error_m, ori))

    def creeping(self) -> bool:
        """Whether the last :data:`_CREEP_WINDOW` iterations gained less than the threshold."""
        if len(self._best) <= _CREEP_WINDOW:
            return False
        (p0, o0), (p1, o1) = self._best[-1 - _CREEP_WINDOW], self._best[-1]
        return p0 - p1 < self._gain_m and o0 - o1 < self._gain_rad

    def reset(self) -> None:
        self._best.clear()


@dataclass
class _Outcome:
    """What :meth:`Resolver.solve` hands to :meth:`Resolver._result`."""

    goal: Goal
    iterate: _Iterate
    preferred_stiffness_bar: np.ndarray
    position_error_m: float
    orientation_error_rad: float | None
    met: bool
    iterations: int
    qp_solves: int
    unconstrained_steps: int
    qp_failures: int
    started_s: float
    min_stiffness_bar: np.ndarray | None
    timed_out: bool
    out_of_reach: bool
    restarts: int


class Resolver:
    """OSQP cascade resolver on a built chain.

    Args:
        chain: The chain (from :func:`pneutrunk.cascade.model.build_chain`); weights, limits and
            tolerances come from ``chain.config.resolver``.
        qp_settings: OSQP settings.
        clock: The clock of the time budget [s] (default the wall clock,
            ``time.perf_counter``; ``time.thread_time`` measures the solver's own CPU time,
            for benchmarks on a machine shared with other work).
    """

    def __init__(self, chain: BuiltChain, qp_settings: QPSettings | None = None,
                 clock: Callable[[], float] = time.perf_counter) -> None:
        self.chain = chain
        cfg = chain.config.resolver
        self.settings = cfg
        self._model = chain.model.model
        self._data = self._model.createData()
        self._q_of_tilt = chain.model.tilt_q_index.reshape(-1)
        n = chain.module_count
        self.module_count = n
        self.ff = StackedFeedForward(chain.feedforward)
        # Each module's measured tilt region per P_agr (models of format 2): iterates are
        # pulled into it before the box clip and P_agr moves that would leave it are undone.
        self._regions = ChainRegions(chain.tilt_regions)
        lim = cfg.limits
        self.load = LoadRule(chain, self.ff, math.radians(lim.max_gravity_sag_deg))
        self.clock = clock
        self.qp = ResolverQP(n, qp_settings or QPSettings(), clock=clock)
        self._tilt_lower_rad = chain.tilt_limits_rad[:, :, 0].copy()
        self._tilt_upper_rad = chain.tilt_limits_rad[:, :, 1].copy()
        self._stiffness_lower_bar = chain.p_agr_range_bar[:, 0].copy()
        self._stiffness_upper_bar = chain.p_agr_range_bar[:, 1].copy()
        max_bar = np.array([min(lim.pressure_max_bar, p.pressure_max_bar)
                            for p in chain.profiles])
        self._pressure_lower_bar = np.full((n, 3), lim.pressure_min_bar)
        self._pressure_upper_bar = np.repeat(max_bar[:, None], 3, axis=1)
        self._band = band_records(self._tilt_lower_rad, self._tilt_upper_rad,
                                  self._stiffness_upper_bar, self._pressure_lower_bar,
                                  self._pressure_upper_bar)
        self._limits = StepLimits(self._band, math.radians(lim.max_step_tilt_deg),
                                  float(lim.max_step_stiffness_bar))
        w = cfg.weights
        self._position_weight, self._orientation_weight = w.position_per_m, w.orientation_per_rad
        self._posture_weight_squared = w.posture_per_rad ** 2
        self._stiffness_step_cost = w.stiffness_step
        self._regularisation = w.regularisation
        self._damping = w.damping
        self._position_tolerance_m = cfg.position_tolerance_mm * 1e-3
        self._orientation_tolerance_rad = math.radians(cfg.orientation_tolerance_deg)
        self._restart_spread = cfg.restart_spread
        self._restart_below_m = cfg.restart_below_mm * 1e-3
        self._restart_below_rad = math.radians(cfg.restart_below_deg)
        self._frame_cache: dict[str, int] = {}
        self.reach = ReachBounds(chain)
        #: Running estimates [s of :attr:`clock`] of one iteration and of its part outside
        #: the QP solve, from the iterations of earlier solves. Under a budget, an iteration
        #: is only started when its estimate fits in the time left, and the QP only gets
        #: the time left after the rest of its iteration: the solve then ends within its
        #: budget in the common case, not one iteration after it.
        self.iteration_estimate_s = 0.0
        self.overhead_estimate_s = 0.0
        self._qp_time_s = 0.0
        # Buffers of a step (rewritten by every step).
        self._margin = np.empty((n, 3))
        self._violation = np.empty((n, 3))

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
        return self._pressure_lower_bar.copy(), self._pressure_upper_bar.copy()

    def set_pressure_band(self, lower_bar: np.ndarray, upper_bar: np.ndarray) -> None:
        """Replace every bellows pressure band (e.g. unbounded, to time the pressure rows).

        Args:
            lower_bar: ``(N, 3)`` lowest allowed pressures [bar].
            upper_bar: ``(N, 3)`` highest allowed pressures [bar].

        Raises:
            GoalError: If the shapes are wrong or a lower bound is not below its upper one.
        """
        n = self.module_count
        lower = np.array(lower_bar, dtype=float)
        upper = np.array(upper_bar, dtype=float)
        if lower.shape != (n, 3) or upper.shape != (n, 3) or not np.all(lower < upper):
            raise GoalError(f"pressure band needs (N, 3) = ({n}, 3) bounds with lower < upper")
        self._pressure_lower_bar, self._pressure_upper_bar = lower, upper
        self._band = band_records(self._tilt_lower_rad, self._tilt_upper_rad,
                                  self._stiffness_upper_bar, lower, upper)
        self._limits = StepLimits(self._band, self._limits.max_tilt_step_rad,
                                  self._limits.max_stiffness_step_bar)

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
        # take: the same columns as fancy indexing, a third of its cost on a (6, 2N) array.
        return q, self._data.oMf[frame], jac.take(self._q_of_tilt, axis=1)

    def _pressure_violation(self, pressures: np.ndarray) -> np.ndarray:
        return np.maximum(pressures - self._pressure_upper_bar,
                          self._pressure_lower_bar - pressures)

    def _feasible_stiffness(self, tilts: np.ndarray, wanted: np.ndarray) -> np.ndarray | None:
        """Per module the feasible ``P_agr`` nearest ``wanted`` at ``tilts``, or None."""
        grid = self.load.grid_bar
        out = np.empty(self.module_count)
        for k in range(self.module_count):
            levels = np.r_[wanted[k], grid[k]]
            t = np.repeat(tilts[k:k + 1], levels.size, axis=0)
            ff = StackedFeedForward([self.chain.feedforward[k]] * levels.size)
            p = ff.pressures(t, levels)
            ok = np.all((p >= self._pressure_lower_bar[k]) & (p <= self._pressure_upper_bar[k]),
                        axis=1)
            if not ok.any():
                return None
            levels = levels[ok]
            out[k] = levels[np.argmin(np.abs(levels - wanted[k]))]
        return out

    def _clip_start(self, tilts: np.ndarray, stiffness: np.ndarray
                    ) -> tuple[_Iterate, np.ndarray | None]:
        """The start clipped into the boxes, and which modules leave the band (None: none)."""
        if self._regions:
            tilts = self._regions.pull_inside(tilts, stiffness)
        clipped = _Iterate(np.array(tilts, dtype=float), np.array(stiffness, dtype=float))
        excess = np.empty((self.module_count, 3))
        if clip_into_band(self.ff.records, self._band, self._stiffness_lower_bar, clipped.tilts,
                          clipped.stiffness, excess) > 0.0:
            return clipped, np.any(excess > 0.0, axis=1)
        return clipped, None

    def _start(self, tilts: np.ndarray, stiffness: np.ndarray) -> _Iterate:
        """Clip the start into the boxes and make its pressures feasible."""
        clipped, bad = self._clip_start(tilts, stiffness)
        if bad is None:         # the common case: a feasible start
            return clipped
        tilts, stiffness = clipped.tilts, clipped.stiffness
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
        wp = self._position_weight if goal.position_weight_per_m is None \
            else goal.position_weight_per_m
        wo = self._orientation_weight if goal.orientation_weight_per_rad is None \
            else goal.orientation_weight_per_rad
        return np.where(rows_position, wp, wo)

    def _preferred_stiffness(self, goal: Goal) -> np.ndarray:
        if goal.stiffness_bar is None:
            return self.chain.stiffness_bar.copy()
        s = np.asarray(goal.stiffness_bar, dtype=float)
        if s.shape != (self.module_count,):
            raise GoalError(f"stiffness_bar needs {self.module_count} values, got {s.size}")
        return s

    def _merit(self, weighted_error: np.ndarray, tilts: np.ndarray) -> float:
        t = tilts.reshape(-1)
        return float(weighted_error @ weighted_error + self._posture_weight_squared * (t @ t))

    def _stiffness_floor(self, minimum: np.ndarray, floor: np.ndarray,
                         stiffness: np.ndarray) -> tuple[np.ndarray, bool]:
        """The ``P_agr`` floor ``max(floor, min(minimum, upper limit))`` and whether it holds.

        Returns:
            A new ``(N,)`` floor [bar] and whether every ``P_agr`` is on or above it.
        """
        new_floor = np.empty(self.module_count)
        held = load_floor(minimum, floor, self._stiffness_upper_bar, stiffness, _LOAD_TOL_BAR,
                          new_floor)
        return new_floor, held

    def _toward_preference(self, tilts: np.ndarray, stiffness: np.ndarray, wanted: np.ndarray,
                           lo: np.ndarray, hi: np.ndarray) -> np.ndarray:
        """Move every ``P_agr`` towards ``clip(wanted, lo, hi)`` as far as the band allows.

        Per module (its pressures depend on its own tilt and ``P_agr`` only) the largest
        fraction of the way in ``1, 1/2, ..., 1/64`` whose pressures stay in the band.
        """
        out = np.empty(self.module_count)
        toward_preference(self.ff.records, self._band, tilts, stiffness, wanted, lo, hi, out)
        if self._regions:
            leaves = self._regions.excess_deg(tilts, out) > 0.0
            out[leaves] = stiffness[leaves]
        return out

    def _clip_step(self, iterate: _Iterate, step: QPSolution, stiffness_floor: np.ndarray,
                   proposal: _Iterate) -> float:
        """``iterate`` plus the QP's step, clipped into the boxes, into ``proposal``.

        Returns:
            The largest excursion of a bellows pressure beyond its band there [bar]
            (``<= 0``: inside); each one is left in ``self._violation``.
        """
        np.add(iterate.tilts, step.dq, out=proposal.tilts)
        np.add(iterate.stiffness, step.ds, out=proposal.stiffness)
        if self._regions:
            proposal.tilts[:] = self._regions.pull_inside(proposal.tilts, proposal.stiffness)
        return clip_into_band(self.ff.records, self._band, stiffness_floor, proposal.tilts,
                              proposal.stiffness, self._violation)

    # -- the solve ----------------------------------------------------------------------------
    def solve(self, goal: Goal, initial_tilts_rad: np.ndarray | None = None,
              initial_stiffness_bar: np.ndarray | None = None,
              budget_s: float | None = None) -> ResolverResult:
        """Resolve one goal.

        Restarts (from other starts, when the iteration stalls close to the goal) are for
        cold solves: not when the goal is provably out of reach
        (:class:`~pneutrunk.cascade.resolver.reach.ReachBounds`), nor when the solve is
        warm-started near the goal (the start within ``restart_below_mm`` and
        ``restart_below_deg`` of it, e.g. the last targets of a trajectory).

        Args:
            goal: A :class:`~pneutrunk.cascade.goals.PositionGoal`,
                :class:`~pneutrunk.cascade.goals.PoseGoal` or
                :class:`~pneutrunk.cascade.goals.AxisGoal`.
            initial_tilts_rad: Start ``(N, 2)`` [rad] (default zero tilt), e.g. the previous
                targets or the measured tilts.
            initial_stiffness_bar: Start ``(N,)`` [bar] (default the requested stiffness).
            budget_s: Time budget [s] (``None``: none). The solve returns within it plus
                one iteration: if the goal is not met by then, with status ``timed_out``
                and the best iterate found (feasible like every iterate) and its residual.
                Once earlier solves have measured an iteration's cost
                (:attr:`iteration_estimate_s`), an iteration after the first is only
                started when it fits in the time left, and the QP gets what the rest of its
                iteration leaves: the solve then ends within the budget itself.

        Returns:
            The targets, predicted pressures, residual, iteration count, time and status.

        Raises:
            GoalError: If the goal or the start has the wrong size or is not finite, or the
                budget is not a positive number.
        """
        started_s = time.perf_counter()
        budget_start_s = self.clock()
        if budget_s is not None and not (budget_s > 0.0 and math.isfinite(budget_s)):
            raise GoalError(f"budget_s must be a positive number of seconds, got {budget_s}")
        deadline_s = math.inf if budget_s is None else budget_start_s + budget_s
        n = self.module_count
        frame = self._frame(goal.frame)
        preferred = self._preferred_stiffness(goal)
        tilts0 = np.zeros((n, 2)) if initial_tilts_rad is None else \
            np.array(initial_tilts_rad, dtype=float).reshape(-1)
        s0 = preferred.copy() if initial_stiffness_bar is None else \
            np.array(initial_stiffness_bar, dtype=float).reshape(-1)
        if tilts0.size != 2 * n or s0.size != n or not (np.all(np.isfinite(tilts0))
                                                        and np.all(np.isfinite(s0))):
            raise GoalError(f"initial tilts need {2 * n} and stiffness {n} finite values")
        current = self._start(tilts0.reshape(n, 2), s0)
        out_of_reach = self.reach.out_of_reach(goal, frame, self._position_tolerance_m,
                                               self._orientation_tolerance_rad)
        allowed_restarts = 0 if out_of_reach else self.settings.restarts
        warm = initial_tilts_rad is not None
        timed_out = False
        preferred_in_range = np.clip(preferred, self._stiffness_lower_bar,
                                     self._stiffness_upper_bar)

        self.qp.reset_warm_start()
        solves0, failures, iterations, stalls, restarts = self.qp.solves, 0, 0, 0, 0
        shortcuts0 = self.qp.unconstrained_steps
        damping = LevenbergMarquardt(self._damping)
        taken: _TakenStep | None = None
        best: _LocalMinimum | None = None
        # The best iterate that carried its load, for an end at one that does not (a budget
        # that runs out, or tilts whose load minimum the bellows band does not let P_agr
        # reach): the result never breaks the load rule.
        carried: _LocalMinimum | None = None
        # Steps in a row that could not raise P_agr to the load minimum.
        load_stalls = 0
        run_best = math.inf
        progress = _Progress(self._position_tolerance_m, self._orientation_tolerance_rad)
        stiffness_floor = self._stiffness_lower_bar
        goal_weights: np.ndarray | None = None
        max_iter = self.settings.max_iterations
        iteration_started_s: float | None = None
        # The relief of an overloaded solution (see _RELIEF_PER_NM): the modules relieved,
        # the met solution to fall back on, and the iterations spent.
        relieved: np.ndarray | None = None
        fallback: _LocalMinimum | None = None
        relief_iterations = 0
        while True:
            q, pose, jac6 = self._kinematics(current.tilts, frame)
            term = goal.error_term(pose, jac6)
            if relieved is not None:
                term = self._with_torque_relief(term, q, relieved)
            if warm:   # the first iterate is the start: is it near the goal?
                warm = False
                if self._near(term.position_error_m, term.orientation_error_rad):
                    allowed_restarts = 0
            if goal_weights is None or goal_weights.size != term.error.size:
                goal_weights = self._weights(goal, term.row_is_position)
                if relieved is not None:   # the torque rows come last
                    goal_weights[-2 * relieved.size:] = _RELIEF_PER_NM
            row_weights = goal_weights
            weighted_error = row_weights * term.error
            merit = self._merit(weighted_error, current.tilts)
            if taken is not None:
                if merit > taken.merit and not taken.restores_load:
                    # The step made things worse: go back and damp harder (Levenberg-Marquardt).
                    damping.reject()
                    current, merit, term, q, pose = (taken.start, taken.merit, taken.term,
                                                     taken.q, taken.pose)
                    row_weights, weighted_error = taken.row_weights, taken.weighted_error
                else:
                    damping.accept((taken.merit - merit)
                                   / max(taken.predicted_decrease, 1e-300))
            # Progress test over accepted and rejected steps alike.
            if merit < run_best * (1.0 - 1e-6):
                run_best, stalls = merit, 0
            else:
                stalls += 1
            # The load minimum only ratchets up within a run: the problem stops changing
            # once the load is carried, and the final P_agr covers the final tilts' minimum.
            # (A new floor array each time: _LocalMinimum keeps the one it saw.)
            minimum = self.load.minimum_bar(current.tilts, q)
            last_minimum = (current.tilts, minimum)   # the result reuses it at the same tilts
            stiffness_floor, load_ok = self._stiffness_floor(minimum, stiffness_floor,
                                                             current.stiffness)
            pos_err, ori_err = term.position_error_m, term.orientation_error_rad
            met = pos_err <= self._position_tolerance_m and (
                ori_err is None or ori_err <= self._orientation_tolerance_rad)
            if load_ok:
                if load_stalls:   # the load is carried again: progress is measured afresh
                    run_best, stalls = merit, 0
                    progress.reset()
                load_stalls = 0
                progress.add(pos_err, ori_err)
                if carried is None or merit < carried.merit:
                    carried = _LocalMinimum(merit, current, pos_err, ori_err, stiffness_floor)
            stuck = (load_ok and (stalls >= 4 or (not met and progress.creeping()))) \
                or damping.exhausted or load_stalls >= _LOAD_STALLS
            now_s = self.clock()
            if iteration_started_s is not None:   # one whole iteration since the last check
                self._learn_iteration_cost(now_s - iteration_started_s)
                iteration_started_s = None
            # The first iteration of a solve always runs (the budget's "plus one iteration").
            out_of_time = now_s >= deadline_s or (
                iterations > 0 and now_s + self.iteration_estimate_s >= deadline_s)
            overloaded = load_ok and met and bool(np.isinf(minimum).any())
            if overloaded and relieved is None and not out_of_time and iterations < max_iter:
                # Met, but a module's load is carried nowhere in its range: look for
                # another of the chain's solutions, with that module's torque in the cost.
                relieved = np.flatnonzero(np.isinf(minimum))
                fallback = _LocalMinimum(merit, _Iterate(current.tilts.copy(),
                                                         current.stiffness.copy()),
                                         pos_err, ori_err, stiffness_floor)
                goal_weights, taken, stalls, run_best = None, None, 0, math.inf
                damping = LevenbergMarquardt(self._damping)
                progress.reset()
                continue
            if relieved is not None:
                # No creep test: the relief moves the tip off the goal before the goal pulls
                # it back, so the best residual of the run does not improve meanwhile.
                relief_stuck = damping.exhausted or load_stalls >= _LOAD_STALLS or (
                    load_ok and stalls >= 4)
                if (load_ok and met and not overloaded) or relief_stuck or out_of_time \
                        or relief_iterations >= _RELIEF_ITERATIONS or iterations >= max_iter:
                    break
                relief_iterations += 1
            elif (load_ok and met) or iterations >= max_iter or stuck:
                near = self._near(pos_err, ori_err) or (
                    best is not None and self._near(best.position_error_m,
                                                    best.orientation_error_rad))
                # A run that stalls on the load rule is no sign of a far goal.
                near = near or load_stalls >= _LOAD_STALLS
                if (met and load_ok) or not stuck or restarts >= allowed_restarts or not near:
                    break
                if out_of_time:   # a restart would be next
                    timed_out = True
                    break
                # A local minimum short of the goal (typically a singular configuration of
                # the chain): remember it and restart from a deterministic perturbation.
                if load_ok and (best is None or merit < best.merit):
                    best = _LocalMinimum(merit, _Iterate(current.tilts.copy(),
                                                         current.stiffness.copy()),
                                         pos_err, ori_err, stiffness_floor)
                restarts += 1
                current = self._restart_point(restarts, current.stiffness)
                damping, taken, stalls = LevenbergMarquardt(self._damping), None, 0
                run_best, load_stalls = math.inf, 0
                progress.reset()
                stiffness_floor = self._stiffness_lower_bar
                continue
            if out_of_time:
                timed_out = True
                break
            iterations += 1
            iteration_started_s, self._qp_time_s = now_s, 0.0
            if damping.mu is None:
                damping.start(term.jacobian * row_weights[:, None])
            linearised = GoalLinearisation(np.ascontiguousarray(term.jacobian), row_weights,
                                           term.error)
            if load_stalls:
                linearised = self._with_load_relief(linearised, current, minimum, load_stalls)
            # The QP gets the time the rest of the iteration leaves.
            qp_deadline_s = deadline_s - self.overhead_estimate_s
            step = self._step(current, linearised, stiffness_floor, damping.mu, qp_deadline_s)
            if step is None and not load_ok:
                # The load minimum raised the P_agr floor where the bellows band leaves no
                # step that meets it (tilts the load cannot be carried at): step from the
                # current P_agr instead (the zero step is feasible), tilts away from there
                # and P_agr towards the floor as far as the band allows.
                step = self._step(current, linearised,
                                  np.minimum(stiffness_floor, current.stiffness), damping.mu,
                                  qp_deadline_s)
                load_stalls += 1
            if step is None:
                failures += 1
                damping.reject()
                taken = None
                continue
            proposal, predicted = step
            proposal.stiffness = self._toward_preference(
                proposal.tilts, proposal.stiffness, preferred_in_range, stiffness_floor,
                self._stiffness_upper_bar)
            # A step that raised P_agr to the load minimum restores feasibility: the bellows
            # band at the higher P_agr may force tilts away from the goal, so it is not
            # judged by the merit.
            taken = _TakenStep(current, merit, predicted, term, row_weights, weighted_error, q,
                               pose.copy(), not load_ok)
            current = proposal
        met = met and load_ok
        if relieved is not None and fallback is not None and not (
                met and not np.isinf(last_minimum[1]).any()):
            # No carried solution found: the met, overloaded one stands.
            current, pos_err, ori_err, merit = fallback.iterate, fallback.position_error_m, \
                fallback.orientation_error_rad, fallback.merit
            stiffness_floor, met, carried, best = fallback.stiffness_floor_bar, True, None, None
            last_minimum = (None, None)
        if not load_ok and carried is not None:
            current, pos_err, ori_err, merit = carried.iterate, carried.position_error_m, \
                carried.orientation_error_rad, carried.merit
            stiffness_floor, met = carried.stiffness_floor_bar, False
        if not met and best is not None and best.merit < merit:
            current, pos_err, ori_err = best.iterate, best.position_error_m, \
                best.orientation_error_rad
            stiffness_floor = best.stiffness_floor_bar
        # The goal is as good as it gets: settle every P_agr as close to its request as the
        # band allows at the final tilts (the goal does not depend on P_agr).
        current.stiffness = self._toward_preference(current.tilts, current.stiffness,
                                                    preferred_in_range, stiffness_floor,
                                                    self._stiffness_upper_bar)
        return self._result(_Outcome(
            goal, current, preferred, pos_err, ori_err, met, iterations,
            self.qp.solves - solves0, self.qp.unconstrained_steps - shortcuts0, failures,
            started_s, last_minimum[1] if last_minimum[0] is current.tilts else None,
            timed_out, out_of_reach, restarts))

    def _with_load_relief(self, goal: GoalLinearisation, current: _Iterate,
                          minimum: np.ndarray, stalls: int) -> GoalLinearisation:
        """The goal's linearisation plus a pull of the overloaded modules towards zero tilt.

        The pulled modules: from the lowest one short of its load minimum up to the tip.
        Used after steps that could not raise P_agr to the load minimum: the bellows band
        forbids the needed P_agr at these tilts, and the goal alone does not say which of
        the chain's redundant solutions carries its load. Less tilt from that module up
        lowers the gravity torque and widens the band; the goal is then recovered by the
        other modules. The pull's weight doubles with every such step [1/rad].
        """
        short = np.flatnonzero(current.stiffness < minimum - _LOAD_TOL_BAR)
        if short.size == 0:
            return goal
        columns = np.arange(2 * int(short[0]), 2 * self.module_count)
        rows = np.zeros((columns.size, 2 * self.module_count))
        rows[np.arange(columns.size), columns] = 1.0
        weight = _LOAD_RELIEF_PER_RAD * 2.0 ** min(stalls, 10)
        return GoalLinearisation(
            np.ascontiguousarray(np.vstack((goal.jacobian, rows))),
            np.r_[goal.row_weights, np.full(columns.size, weight)],
            np.r_[goal.error, -current.tilts.reshape(-1)[columns]])

    def _with_torque_relief(self, term: ErrorTerm, q: np.ndarray,
                            modules: np.ndarray) -> ErrorTerm:
        """The goal's error term plus the excess gravity torque of ``modules`` as error rows.

        A module's excess is the part of its torque ``tau_k`` [N m] beyond what its
        stiffest level carries within :data:`_RELIEF_SAG_FRACTION` of the sag limit (the sag
        scales with the torque): ``tau_k (1 - min(1, f s_max / s_top))``, zero once carried.
        Its Jacobian is ``-dtau_k/dalpha`` (Pinocchio's
        ``computeGeneralizedGravityDerivatives``), the target held fixed; the rows are
        weighted by :data:`_RELIEF_PER_NM`. Goal and relief can then both be met exactly, in
        the chain's redundancy.
        """
        tilts = q[self._q_of_tilt].reshape(self.module_count, 2)
        # The load rule's own gravity torques and sag scan (one implementation of both).
        tau = self.load.gravity_torques(q)[modules].reshape(-1)
        sag_at_top = self.load.sag_rad(tilts, q)[modules, -1]
        kept = np.minimum(1.0, _RELIEF_SAG_FRACTION * self.load.max_sag_rad
                          / np.maximum(sag_at_top, 1e-300))
        dtau_dq = pin.computeGeneralizedGravityDerivatives(self._model, self._data, q)
        rows = self.chain.model.tilt_q_index[modules].reshape(-1)
        jacobian = -dtau_dq[rows][:, self._q_of_tilt]
        excess = tau * np.repeat(1.0 - kept, 2)
        return ErrorTerm(error=np.r_[term.error, excess],
                         jacobian=np.vstack((term.jacobian, jacobian)),
                         row_is_position=np.r_[term.row_is_position,
                                               np.zeros(rows.size, dtype=bool)],
                         position_error_m=term.position_error_m,
                         orientation_error_rad=term.orientation_error_rad)

    def _near(self, position_error_m: float, orientation_error_rad: float | None) -> bool:
        """Whether a residual is small enough for a restart to be worth it."""
        return position_error_m <= self._restart_below_m and (
            orientation_error_rad is None or orientation_error_rad <= self._restart_below_rad)

    def _restart_point(self, restarts: int, stiffness: np.ndarray) -> _Iterate:
        """A deterministic random start in the tilt box for restart number ``restarts``.

        Kicks around the minimum fall back into it, so the start is drawn from the inner
        part of the box, the whole box or a corner (for limit-bound solutions), in turn.
        """
        u = np.random.default_rng(restarts).uniform(-1.0, 1.0, self._tilt_lower_rad.shape)
        mid = 0.5 * (self._tilt_upper_rad + self._tilt_lower_rad)
        half = 0.5 * (self._tilt_upper_rad - self._tilt_lower_rad)
        if restarts % 3 == 0:
            u, spread = np.sign(u), 0.9
        else:
            spread = self._restart_spread if restarts % 3 == 1 else 1.0
        return self._start(mid + spread * half * u, stiffness)

    def _step(self, iterate: _Iterate, goal: GoalLinearisation, stiffness_floor: np.ndarray,
              mu: float, deadline_s: float) -> tuple[_Iterate, float] | None:
        """One QP step from feasible ``iterate``.

        Args:
            iterate: The feasible start.
            goal: The goal error linearised there.
            stiffness_floor: ``(N,)`` lowest ``P_agr`` allowed [bar].
            mu: Levenberg-Marquardt damping.
            deadline_s: Time of :attr:`clock` by which the QP must be solved.

        Returns:
            The next feasible iterate and the merit decrease the linear model predicts for
            it, or ``None`` if the QP was not solved.
        """
        n, qp = self.module_count, self.qp
        margin = self._margin
        margin[:] = 0.0
        start = StepStart(iterate.tilts, iterate.stiffness, stiffness_floor, margin)
        weights = CostWeights(damping=mu, regularisation=self._regularisation,
                              posture_squared=self._posture_weight_squared,
                              stiffness_step=self._stiffness_step_cost)
        added = qp.linearise_and_fill(self.ff.records, goal, weights, start, self._limits)
        tilt_gradient = qp.tilt_gradient()
        violation = self._violation
        proposal = _Iterate(np.empty((n, 2)), np.empty(n))
        for tightenings in range(_TIGHTENINGS + 1):
            if tightenings:
                qp.refill_bounds(start, self._limits)
            solve_started_s = self.clock()
            solution = qp.solve(deadline_s)
            self._qp_time_s += self.clock() - solve_started_s
            if not solution.ok:
                return None
            # Clip into the boxes and check every pressure against the model in one pass.
            if self._clip_step(iterate, solution, stiffness_floor, proposal) <= 0.0:
                break
            if tightenings < _TIGHTENINGS and self.clock() < deadline_s:
                # The linearisation let these pressures slip out: tighten their rows.
                margin += np.where(violation > 0.0, violation * 1.5 + 1e-6, 0.0)
            else:   # out of tightenings or of time: halve the step until feasible
                proposal = self._backtrack(iterate, proposal, deadline_s)
                break
        dq = (proposal.tilts - iterate.tilts).reshape(-1)
        # Merit decrease the undamped Gauss-Newton model predicts for the taken step
        # (the tilt block minus the damping and regularisation is J_w^T J_w + w_post^2 I).
        tilt_block = qp.tilt_block()
        predicted = -float(2.0 * tilt_gradient @ dq + dq @ tilt_block @ dq
                           - (added - self._posture_weight_squared) * (dq @ dq))
        return proposal, predicted

    def _backtrack(self, iterate: _Iterate, proposal: _Iterate, deadline_s: float) -> _Iterate:
        """Halve the step from feasible ``iterate`` towards ``proposal`` until feasible.

        Past ``deadline_s`` (of :attr:`clock`) the zero step (``iterate`` itself) is taken.
        """
        alpha = 0.5
        for _ in range(30):
            if self.clock() >= deadline_s:
                break
            trial = _Iterate(iterate.tilts + alpha * (proposal.tilts - iterate.tilts),
                             iterate.stiffness + alpha * (proposal.stiffness
                                                          - iterate.stiffness))
            violation = self._pressure_violation(self.ff.pressures(trial.tilts,
                                                                   trial.stiffness))
            if np.all(violation <= 0.0):
                return trial
            alpha *= 0.5
        return _Iterate(iterate.tilts.copy(), iterate.stiffness.copy())

    def _learn_iteration_cost(self, elapsed_s: float) -> None:
        """Update the running estimates with one iteration's cost [s of :attr:`clock`]."""
        if elapsed_s > _COST_OUTLIER_S:   # a first call's compile, or a preempted thread
            return
        overhead_s = max(elapsed_s - self._qp_time_s, 0.0)
        if self.iteration_estimate_s == 0.0:   # the first measurement
            self.iteration_estimate_s, self.overhead_estimate_s = elapsed_s, overhead_s
            return
        self.iteration_estimate_s += _COST_SMOOTHING * (elapsed_s - self.iteration_estimate_s)
        self.overhead_estimate_s += _COST_SMOOTHING * (overhead_s - self.overhead_estimate_s)

    def _result(self, outcome: _Outcome) -> ResolverResult:
        it = outcome.iterate
        q = self.chain.model.tilts_to_q(it.tilts)
        pressures = self.ff.pressures(it.tilts, it.stiffness)
        s_min = outcome.min_stiffness_bar
        if s_min is None:   # not already evaluated at these tilts by the last iterate
            s_min = self.load.minimum_bar(it.tilts, q)
        frame = self._frame(outcome.goal.frame)
        pin.forwardKinematics(self._model, self._data, q)
        pose = pin.updateFramePlacement(self._model, self._data, frame)
        clamped = np.abs(it.stiffness - outcome.preferred_stiffness_bar) > _STIFFNESS_TOL_BAR
        if not outcome.met:
            status: Status = "timed_out" if outcome.timed_out else "unreachable"
        elif np.any(np.isinf(s_min)):
            # Met, but a module's load exceeds what its model's P_agr range carries (the
            # search held it at the top of the range): not a clean success.
            status = "overloaded"
        elif np.any(clamped):
            status = "clamped"
        else:
            status = "reached"
        return ResolverResult(status=status, tilts_rad=it.tilts.copy(),
                              stiffness_bar=it.stiffness.copy(), pressures_bar=pressures,
                              min_stiffness_bar=s_min, stiffness_clamped=clamped,
                              position_error_m=float(outcome.position_error_m),
                              orientation_error_rad=outcome.orientation_error_rad,
                              tip_position_m=pose.translation.copy(),
                              tip_rotation=pose.rotation.copy(),
                              iterations=outcome.iterations, qp_solves=outcome.qp_solves,
                              unconstrained_steps=outcome.unconstrained_steps,
                              qp_failures=outcome.qp_failures,
                              restarts=outcome.restarts, out_of_reach=outcome.out_of_reach,
                              solve_time_s=time.perf_counter() - outcome.started_s)
