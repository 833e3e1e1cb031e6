"""Resolver benchmark: our OSQP resolver against pin-pink on the same chains and goals.

For each chain size N the same random reachable 6-D goals (tip poses of feasible targets,
:func:`pneutrunk.cascade.resolver.limits.sample_feasible_targets`) are solved from the zero-tilt
configuration by

* :class:`pneutrunk.cascade.resolver.solver.Resolver` (all its constraints: tilt ranges, P_agr
  ranges, load minimum, bellows band), and
* pin-pink (``solve_ik`` with OSQP, one :class:`pink.tasks.FrameTask` with the same
  position and orientation weights, :class:`pink.limits.ConfigurationLimit` on the same
  calibrated tilt ranges: tilt limits only, Pink has no pressure model), iterated with full
  steps (``dt = 1``) until the same tolerance as ours is met,

in the same process (by default each solver solves all goals as a block, twice, in swapped
order, keeping each goal's faster run; ``order="interleaved"`` alternates goal by goal).
Figures:
median and p95 wall time per goal [ms], median CPU time of the process per goal [ms] (less
sensitive to other load on the machine), worst position error [mm], converged fraction.

Run: ``cascade bench [--json]`` or ``python benchmarks/bench_resolver.py``. Needs
``pin-pink`` (``pip install pin-pink``) for the peer.
"""

from __future__ import annotations

import math
import time
from collections.abc import Callable, Sequence
from dataclasses import asdict, dataclass

import numpy as np
import pinocchio as pin

from pneutrunk.cascade.config import ChainConfig
from pneutrunk.cascade.errors import CascadeError
from pneutrunk.cascade.goals import PoseGoal
from pneutrunk.cascade.model import BuiltChain, build_chain
from pneutrunk.cascade.resolver.limits import sample_feasible_targets
from pneutrunk.cascade.resolver.solver import Resolver

PINK_MAX_ITERATIONS = 100
PINK_EPS = 1e-7


class PeerUnavailableError(CascadeError):
    """The comparison peer (pin-pink) is not installed."""


@dataclass(frozen=True)
class ResolverBenchRow:
    """Figures of one chain size (times per goal, from zero tilt, to convergence).

    ``solve_ms_*`` are wall times, ``cpu_ms_median`` the process CPU time; ``pink_*`` the
    same for pin-pink; ``converged`` the fraction within the tolerance; errors are worst
    cases over the goals.
    """

    modules: int
    goals: int
    solve_ms_median: float
    solve_ms_p95: float
    position_err_mm: float
    orientation_err_deg: float
    converged: float
    iterations_median: float
    pink_solve_ms_median: float
    pink_solve_ms_p95: float
    pink_position_err_mm: float
    pink_orientation_err_deg: float
    pink_converged: float
    pink_iterations_median: float
    speedup_median: float
    cpu_ms_median: float
    pink_cpu_ms_median: float


class PinkIK:
    """pin-pink on the same Pinocchio model, tilt limits only.

    Args:
        chain: The built chain (its calibrated tilt ranges become the model's limits).
        position_cost: Position weight [1/m].
        orientation_cost: Orientation weight [1/rad].
        tol_position_m: Convergence tolerance on the position [m].
        tol_orientation_rad: Convergence tolerance on the orientation [rad].
        eps: OSQP tolerances passed through Pink. Pink's QP is not scaled to the error, so
            it needs 1e-7 to converge to our 0.01 mm tolerance (1e-5 stalls at ~0.3 mm).
    """

    def __init__(self, chain: BuiltChain, position_cost: float, orientation_cost: float,
                 tol_position_m: float, tol_orientation_rad: float, eps: float) -> None:
        import warnings

        try:
            import pink
            import pink.exceptions
            from pink.limits import ConfigurationLimit
            from pink.tasks import FrameTask
        except ImportError as exc:
            raise PeerUnavailableError(
                f"the benchmark compares against pin-pink, which is not installed ({exc}); "
                "install it with: pip install pin-pink") from None

        self._pink = pink
        # qpsolvers converts Pink's dense matrices on every call and warns each time, and
        # calls OSQP's solve without raise_error (a pending-deprecation warning per call).
        warnings.filterwarnings("ignore", module="qpsolvers")
        warnings.filterwarnings("ignore", message="The default value of raise_error",
                                category=PendingDeprecationWarning)
        self.model = pin.Model(chain.model.model)
        idx = chain.model.tilt_q_index
        lo = self.model.lowerPositionLimit.copy()
        hi = self.model.upperPositionLimit.copy()
        lo[idx] = chain.tilt_limits_rad[:, :, 0]
        hi[idx] = chain.tilt_limits_rad[:, :, 1]
        self.model.lowerPositionLimit = lo
        self.model.upperPositionLimit = hi
        self.data = self.model.createData()
        self.task = FrameTask("tip", position_cost=position_cost,
                              orientation_cost=orientation_cost, lm_damping=1e-6)
        self.limits = [ConfigurationLimit(self.model)]
        self.tol_p, self.tol_o, self.eps = tol_position_m, tol_orientation_rad, eps

    def solve(self, target: pin.SE3) -> tuple[float, float, int]:
        """Iterate from zero tilt; (position error [m], orientation error [rad], iterations)."""
        pink = self._pink
        cfg = pink.Configuration(self.model, self.data, pin.neutral(self.model))
        self.task.set_target(target)
        err_p = err_o = math.inf
        for i in range(PINK_MAX_ITERATIONS):
            pose = cfg.get_transform_frame_to_world("tip")
            err_p = float(np.linalg.norm(pose.translation - target.translation))
            err_o = float(np.linalg.norm(pin.log3(target.rotation @ pose.rotation.T)))
            if err_p <= self.tol_p and err_o <= self.tol_o:
                return err_p, err_o, i
            try:
                v = pink.solve_ik(cfg, [self.task], 1.0, solver="osqp", limits=self.limits,
                                  safety_break=False, eps_abs=self.eps, eps_rel=self.eps,
                                  polishing=False)
            except pink.exceptions.NoSolutionFound:
                return err_p, err_o, PINK_MAX_ITERATIONS
            cfg.integrate_inplace(v, 1.0)
        return err_p, err_o, PINK_MAX_ITERATIONS


def _goals(resolver: Resolver, count: int, seed: int) -> list[pin.SE3]:
    rng = np.random.default_rng(seed)
    out = []
    for _ in range(count):
        tilts, _ = sample_feasible_targets(resolver, rng)
        out.append(resolver.chain.model.tip_pose(tilts))
    return out


def bench_size(n: int, goals: int = 40, seed: int = 0, warmup: int = 3,
               order: str = "blocks") -> ResolverBenchRow:
    """Benchmark one chain size (the same goals for both solvers, in the same process).

    Args:
        n: Module count.
        goals: Timed goals.
        seed: Seed of the random goals.
        warmup: Untimed goals first (compilation, caches).
        order: ``"blocks"``: each solver solves every goal in turn, twice, in swapped
            order, and each goal keeps its faster run (same for both solvers);
            ``"interleaved"``: goal by goal, alternating solvers (each pollutes the other's
            caches; about 20-40 % slower for ours, 10 % for Pink, measured).
    """
    chain = build_chain(ChainConfig(name=f"bench_{n}", module_count=n))
    resolver = Resolver(chain)
    cfg = chain.config.resolver
    tol_p, tol_o = cfg.position_tolerance_mm * 1e-3, math.radians(cfg.orientation_tolerance_deg)
    pink = PinkIK(chain, cfg.weights.position_per_m, cfg.weights.orientation_per_rad, tol_p,
                  tol_o, PINK_EPS)
    targets = _goals(resolver, goals + warmup, seed)

    def run_ours(target: pin.SE3) -> tuple:
        t0, c0 = time.perf_counter(), time.process_time()
        res = resolver.solve(PoseGoal.from_se3(target))
        t1, c1 = time.perf_counter(), time.process_time()
        return (t1 - t0, res.position_error_m, res.orientation_error_rad or 0.0,
                res.status != "unreachable", res.iterations, c1 - c0)

    def run_pink(target: pin.SE3) -> tuple:
        t0, c0 = time.perf_counter(), time.process_time()
        err_p, err_o, iterations = pink.solve(target)
        t1, c1 = time.perf_counter(), time.process_time()
        return (t1 - t0, err_p, err_o, err_p <= tol_p and err_o <= tol_o, iterations, c1 - c0)

    for target in targets[:warmup]:
        run_ours(target)
        run_pink(target)
    timed = targets[warmup:]
    if order == "interleaved":
        ours, theirs = [], []
        for target in timed:
            ours.append(run_ours(target))
            theirs.append(run_pink(target))
    elif order == "blocks":
        # Each solver runs all goals in a block (its own caches warm, as in a loop that only
        # runs it); two rounds in swapped order spread drifts of the machine over both.
        first_ours = [run_ours(t) for t in timed]
        first_pink = [run_pink(t) for t in timed]
        second_pink = [run_pink(t) for t in timed]
        second_ours = [run_ours(t) for t in timed]
        ours = [min(x, y) for x, y in zip(first_ours, second_ours, strict=True)]
        theirs = [min(x, y) for x, y in zip(first_pink, second_pink, strict=True)]
    else:
        raise ValueError(f"order must be 'blocks' or 'interleaved', got {order!r}")
    a, b = np.array(ours, dtype=float), np.array(theirs, dtype=float)
    ms_a, ms_b = a[:, 0] * 1e3, b[:, 0] * 1e3
    return ResolverBenchRow(
        modules=n, goals=goals,
        solve_ms_median=float(np.median(ms_a)), solve_ms_p95=float(np.percentile(ms_a, 95)),
        position_err_mm=float(a[:, 1].max() * 1e3),
        orientation_err_deg=float(np.degrees(a[:, 2].max())),
        converged=float(a[:, 3].mean()), iterations_median=float(np.median(a[:, 4])),
        pink_solve_ms_median=float(np.median(ms_b)),
        pink_solve_ms_p95=float(np.percentile(ms_b, 95)),
        pink_position_err_mm=float(b[:, 1].max() * 1e3),
        pink_orientation_err_deg=float(np.degrees(b[:, 2].max())),
        pink_converged=float(b[:, 3].mean()), pink_iterations_median=float(np.median(b[:, 4])),
        speedup_median=float(np.median(ms_b) / np.median(ms_a)),
        cpu_ms_median=float(np.median(a[:, 5]) * 1e3),
        pink_cpu_ms_median=float(np.median(b[:, 5]) * 1e3))


def run(sizes: Sequence[int] = (3, 10, 20), goals: int = 40, seed: int = 0,
        progress: Callable[[int, int], None] | None = None,
        order: str = "blocks") -> list[dict]:
    """Benchmark every size; rows as dictionaries (JSON-ready)."""
    rows = []
    for i, n in enumerate(sizes):
        rows.append(asdict(bench_size(n, goals, seed, order=order)))
        if progress is not None:
            progress(i + 1, len(sizes))
    return rows
