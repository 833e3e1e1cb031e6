"""Resolver benchmark: our OSQP resolver against mink and pin-pink on the same chains and goals.

For each chain size N the same random reachable 6-D goals (poses of the last moving body
``m<N>_upper`` at feasible targets,
:func:`pneutrunk.cascade.resolver.limits.sample_feasible_targets`) are solved from the
zero-tilt configuration by

* :class:`pneutrunk.cascade.resolver.solver.Resolver` with all its constraints (tilt ranges,
  P_agr ranges, load minimum, bellows band), and once more with the bellows band made
  unbounded (``nopress_*``: the share of the pressure rows in our time);
* mink, the strongest peer (:class:`MinkIK`: MuJoCo loads the chain's own URDF, which it
  merges into the bodies ``m<k>_cross``/``m<k>_upper``; :func:`mink.solve_ik` with daqp, one
  :class:`mink.FrameTask` on the body ``m<N>_upper`` with the same position and orientation
  weights, :class:`mink.ConfigurationLimit` on the same calibrated tilt ranges: tilt limits
  only, mink has no pressure model), and
* pin-pink (``solve_ik`` with OSQP, one :class:`pink.tasks.FrameTask` on the same frame with
  the same weights, :class:`pink.limits.ConfigurationLimit` on the same ranges),

both peers iterated with full steps (``dt = 1``) until our tolerances are met (at most
:data:`PEER_MAX_ITERATIONS` steps), in the same process (by default each solver solves all
goals as a block, twice, in rotated order, keeping each goal's faster run;
``order="interleaved"`` alternates goal by goal). The machine may be loaded by other work:
compare the ratios of one run, not absolute times across runs.

mink's settings (:data:`MINK_SETTINGS`) are the fastest of a small grid (task
``lm_damping`` 0 / 1e-6 / 1e-3, solver damping 1e-12 / 1e-6, limit gain 0.95 / 1) on goals
of another seed than the benchmark's (``benchmarks/bench_resolver.py --tune-mink``).

Figures: median and p95 wall time per goal [ms], median CPU time of the process per goal
[ms], worst position error [mm], converged fraction, iterations.

Run: ``cascade bench [--json]`` or ``python benchmarks/bench_resolver.py``. Needs
``pin-pink``, ``mink`` (with ``mujoco``) and ``daqp`` (the ``test`` extra) for the peers.
"""

from __future__ import annotations

import math
import time
from collections.abc import Callable, Sequence
from dataclasses import asdict, dataclass, fields

import numpy as np
import pinocchio as pin

from pneutrunk.cascade.config import ChainConfig
from pneutrunk.cascade.errors import CascadeError
from pneutrunk.cascade.goals import PoseGoal
from pneutrunk.cascade.model import BuiltChain, build_chain
from pneutrunk.cascade.resolver.limits import sample_feasible_targets
from pneutrunk.cascade.resolver.solver import Resolver

PEER_MAX_ITERATIONS = 100
PINK_MAX_ITERATIONS = PEER_MAX_ITERATIONS
PINK_EPS = 1e-7


@dataclass(frozen=True)
class MinkSettings:
    """mink's settings in the benchmark.

    Attributes:
        lm_damping: The frame task's Levenberg-Marquardt damping.
        solver_damping: ``damping`` of :func:`mink.solve_ik` (added to the QP's Hessian).
        limit_gain: Gain of :class:`mink.ConfigurationLimit` (1: a step may reach a limit).
        solver: The QP solver.
    """

    lm_damping: float = 1e-6
    solver_damping: float = 1e-6
    limit_gain: float = 1.0
    solver: str = "daqp"


#: mink's best settings found by ``benchmarks/bench_resolver.py --tune-mink`` (N = 10, 20
#: goals of seed 1, every setting converged on all): lm_damping 1e-6, solver damping 1e-6,
#: limit gain 1 (3.4 ms median there; the next best, solver damping 1e-12, 9.2 ms; gain
#: 0.95 stops steps short of a limit: 10.7 ms).
MINK_SETTINGS = MinkSettings()


class PeerUnavailableError(CascadeError):
    """A comparison peer (pin-pink, mink) is not installed."""


@dataclass(frozen=True)
class ResolverBenchRow:
    """Figures of one chain size (times per goal, from zero tilt, to convergence).

    Unprefixed: our resolver with every constraint; ``nopress_``: the same without bellows
    band (pressure rows that never bind); ``mink_`` and ``pink_``: the peers. Per solver:
    median and p95 wall time [ms], worst position [mm] and orientation [deg] errors,
    converged fraction (within the tolerances), median iterations and median process CPU
    time [ms]. ``speedup_median`` and ``mink_speedup_median``: the peer's median over ours.
    """

    modules: int
    goals: int
    frame: str
    solve_ms_median: float
    solve_ms_p95: float
    position_err_mm: float
    orientation_err_deg: float
    converged: float
    iterations_median: float
    cpu_ms_median: float
    nopress_solve_ms_median: float
    nopress_solve_ms_p95: float
    nopress_position_err_mm: float
    nopress_orientation_err_deg: float
    nopress_converged: float
    nopress_iterations_median: float
    nopress_cpu_ms_median: float
    mink_solve_ms_median: float
    mink_solve_ms_p95: float
    mink_position_err_mm: float
    mink_orientation_err_deg: float
    mink_converged: float
    mink_iterations_median: float
    mink_cpu_ms_median: float
    pink_solve_ms_median: float
    pink_solve_ms_p95: float
    pink_position_err_mm: float
    pink_orientation_err_deg: float
    pink_converged: float
    pink_iterations_median: float
    pink_cpu_ms_median: float
    speedup_median: float
    mink_speedup_median: float


_ROW_FIELDS = frozenset(f.name for f in fields(ResolverBenchRow))


class PinkIK:
    """pin-pink on the same Pinocchio model, tilt limits only.

    Args:
        chain: The built chain (its calibrated tilt ranges become the model's limits).
        frame: The frame of the goals.
        position_cost: Position weight [1/m].
        orientation_cost: Orientation weight [1/rad].
        tol_position_m: Convergence tolerance on the position [m].
        tol_orientation_rad: Convergence tolerance on the orientation [rad].
        eps: OSQP tolerances passed through Pink. Pink's QP is not scaled to the error, so
            it needs 1e-7 to converge to our 0.01 mm tolerance (1e-5 stalls at ~0.3 mm).
    """

    def __init__(self, chain: BuiltChain, frame: str, position_cost: float,
                 orientation_cost: float, tol_position_m: float, tol_orientation_rad: float,
                 eps: float) -> None:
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
        self.frame = frame
        self.task = FrameTask(frame, position_cost=position_cost,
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
            pose = cfg.get_transform_frame_to_world(self.frame)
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


class MinkIK:
    """mink on MuJoCo's import of the chain's own URDF, tilt limits only.

    Args:
        chain: The built chain (its URDF; its calibrated tilt ranges become the joints').
        frame: The body of the goals (MuJoCo merges the fixed links into the moving ones).
        position_cost: Position weight [1/m].
        orientation_cost: Orientation weight [1/rad].
        tol_position_m: Convergence tolerance on the position [m].
        tol_orientation_rad: Convergence tolerance on the orientation [rad].
        settings: mink's settings.
    """

    def __init__(self, chain: BuiltChain, frame: str, position_cost: float,
                 orientation_cost: float, tol_position_m: float, tol_orientation_rad: float,
                 settings: MinkSettings = MINK_SETTINGS) -> None:
        try:
            import mink
            import mujoco
        except ImportError as exc:
            raise PeerUnavailableError(
                f"the benchmark compares against mink, which is not installed ({exc}); "
                "install it with: pip install mink mujoco daqp") from None
        self._mink = mink
        self.model = mujoco.MjModel.from_xml_string(chain.urdf)
        # The calibrated ranges, by joint name (MuJoCo's joint order need not be ours).
        limits = {}
        for k in range(chain.module_count):
            limits[f"m{k + 1}_rx"] = chain.tilt_limits_rad[k, 0]
            limits[f"m{k + 1}_ry"] = chain.tilt_limits_rad[k, 1]
        for j in range(self.model.njnt):
            self.model.jnt_range[j] = limits[self.model.joint(j).name]
            self.model.jnt_limited[j] = 1
        self.frame = frame
        self.settings = settings
        self.configuration = mink.Configuration(self.model)
        self.task = mink.FrameTask(frame, "body", position_cost=position_cost,
                                   orientation_cost=orientation_cost,
                                   lm_damping=settings.lm_damping)
        self.limits = [mink.ConfigurationLimit(self.model, gain=settings.limit_gain)]
        self.tol_p, self.tol_o = tol_position_m, tol_orientation_rad
        self._zero = np.zeros(self.model.nq)

    def solve(self, target: pin.SE3) -> tuple[float, float, int]:
        """Iterate from zero tilt; (position error [m], orientation error [rad], iterations)."""
        mink, cfg, s = self._mink, self.configuration, self.settings
        cfg.update(self._zero)
        goal = mink.SE3.from_rotation_and_translation(
            mink.SO3.from_matrix(target.rotation), target.translation)
        self.task.set_target(goal)
        err_p = err_o = math.inf
        for i in range(PEER_MAX_ITERATIONS):
            pose = cfg.get_transform_frame_to_world(self.frame, "body")
            err_p = float(np.linalg.norm(pose.translation() - target.translation))
            err_o = float(np.linalg.norm(pin.log3(target.rotation
                                                  @ pose.rotation().as_matrix().T)))
            if err_p <= self.tol_p and err_o <= self.tol_o:
                return err_p, err_o, i
            v = mink.solve_ik(cfg, [self.task], 1.0, s.solver, damping=s.solver_damping,
                              limits=self.limits)
            cfg.integrate_inplace(v, 1.0)
        return err_p, err_o, PEER_MAX_ITERATIONS


def _goals(resolver: Resolver, frame: str, count: int, seed: int) -> list[pin.SE3]:
    rng = np.random.default_rng(seed)
    model, data = resolver.chain.model.model, resolver.chain.model.model.createData()
    frame_id = resolver.chain.frame_id(frame)
    out = []
    for _ in range(count):
        tilts, _ = sample_feasible_targets(resolver, rng)
        pin.framesForwardKinematics(model, data, resolver.chain.model.tilts_to_q(tilts))
        out.append(data.oMf[frame_id].copy())
    return out


def _without_pressure_band(chain: BuiltChain) -> Resolver:
    """The same resolver with every bellows band unbounded: its pressure rows never bind."""
    resolver = Resolver(chain)
    resolver.set_pressure_band(np.full((chain.module_count, 3), -1e6),
                               np.full((chain.module_count, 3), 1e6))
    return resolver


def _time_blocks(solvers: dict[str, Callable[[pin.SE3], tuple]], targets: list[pin.SE3],
                 order: str) -> dict[str, list[tuple]]:
    """Each solver's runs of every target, the faster of two per target."""
    names = list(solvers)
    if order == "interleaved":
        runs = {name: [] for name in names}
        for target in targets:
            for name in names:
                runs[name].append(solvers[name](target))
        return runs
    if order != "blocks":
        raise ValueError(f"order must be 'blocks' or 'interleaved', got {order!r}")
    # Each solver runs all goals in a block (its own caches warm, as in a loop that only
    # runs it); a second round in reversed order spreads drifts of the machine over all.
    first = {name: [solvers[name](t) for t in targets] for name in names}
    second = {name: [solvers[name](t) for t in targets] for name in reversed(names)}
    return {name: [min(x, y) for x, y in zip(first[name], second[name], strict=True)]
            for name in names}


def _figures(prefix: str, runs: list[tuple]) -> dict[str, float]:
    a = np.array(runs, dtype=float)
    ms = a[:, 0] * 1e3
    return {f"{prefix}solve_ms_median": float(np.median(ms)),
            f"{prefix}solve_ms_p95": float(np.percentile(ms, 95)),
            f"{prefix}position_err_mm": float(a[:, 1].max() * 1e3),
            f"{prefix}orientation_err_deg": float(np.degrees(a[:, 2].max())),
            f"{prefix}converged": float(a[:, 3].mean()),
            f"{prefix}iterations_median": float(np.median(a[:, 4])),
            f"{prefix}cpu_ms_median": float(np.median(a[:, 5]) * 1e3)}


def bench_size(n: int, goals: int = 40, seed: int = 0, warmup: int = 3,
               order: str = "blocks") -> ResolverBenchRow:
    """Benchmark one chain size (the same goals for every solver, in the same process).

    Args:
        n: Module count.
        goals: Timed goals.
        seed: Seed of the random goals.
        warmup: Untimed goals first (compilation, caches).
        order: ``"blocks"``: each solver solves every goal in turn, twice (the second
            round in reversed solver order), and each goal keeps its faster run;
            ``"interleaved"``: goal by goal, alternating solvers (each pollutes the others'
            caches).
    """
    chain = build_chain(ChainConfig(name=f"bench_{n}", module_count=n))
    resolver = Resolver(chain)
    bare = _without_pressure_band(chain)
    cfg = chain.config.resolver
    frame = f"m{n}_upper"
    tol_p, tol_o = cfg.position_tolerance_mm * 1e-3, math.radians(cfg.orientation_tolerance_deg)
    weights = cfg.weights.position_per_m, cfg.weights.orientation_per_rad
    pink = PinkIK(chain, frame, *weights, tol_p, tol_o, PINK_EPS)
    mink_ik = MinkIK(chain, frame, *weights, tol_p, tol_o)
    targets = _goals(resolver, frame, goals + warmup, seed)

    def ours(solver: Resolver) -> Callable[[pin.SE3], tuple]:
        def run(target: pin.SE3) -> tuple:
            goal = PoseGoal.from_se3(target, frame=frame)
            t0, c0 = time.perf_counter(), time.process_time()
            res = solver.solve(goal)
            t1, c1 = time.perf_counter(), time.process_time()
            return (t1 - t0, res.position_error_m, res.orientation_error_rad or 0.0,
                    res.status != "unreachable", res.iterations, c1 - c0)
        return run

    def peer(ik: PinkIK | MinkIK) -> Callable[[pin.SE3], tuple]:
        def run(target: pin.SE3) -> tuple:
            t0, c0 = time.perf_counter(), time.process_time()
            err_p, err_o, iterations = ik.solve(target)
            t1, c1 = time.perf_counter(), time.process_time()
            return (t1 - t0, err_p, err_o, err_p <= tol_p and err_o <= tol_o, iterations,
                    c1 - c0)
        return run

    solvers = {"": ours(resolver), "nopress_": ours(bare), "mink_": peer(mink_ik),
               "pink_": peer(pink)}
    for target in targets[:warmup]:
        for run in solvers.values():
            run(target)
    runs = _time_blocks(solvers, targets[warmup:], order)
    figures: dict[str, float] = {}
    for prefix, result in runs.items():
        figures.update(_figures(prefix, result))
    median = figures["solve_ms_median"]
    return ResolverBenchRow(
        modules=n, goals=goals, frame=frame,
        **{k: v for k, v in figures.items() if k in _ROW_FIELDS},
        speedup_median=figures["pink_solve_ms_median"] / median,
        mink_speedup_median=figures["mink_solve_ms_median"] / median)


def tune_mink(n: int = 10, goals: int = 20, seed: int = 1) -> list[dict]:
    """The median time to convergence of mink for each setting of the grid, fastest first.

    On goals of ``seed`` (not the benchmark's seed 0), the same frame and tolerances; a
    setting that does not converge on every goal is listed but ranked last.
    """
    import itertools

    chain = build_chain(ChainConfig(name=f"tune_{n}", module_count=n))
    resolver = Resolver(chain)
    cfg = chain.config.resolver
    frame = f"m{n}_upper"
    tol_p, tol_o = cfg.position_tolerance_mm * 1e-3, math.radians(cfg.orientation_tolerance_deg)
    targets = _goals(resolver, frame, goals, seed)
    rows = []
    for lm, damping, gain in itertools.product((0.0, 1e-6, 1e-3), (1e-12, 1e-6), (0.95, 1.0)):
        settings = MinkSettings(lm_damping=lm, solver_damping=damping, limit_gain=gain)
        ik = MinkIK(chain, frame, cfg.weights.position_per_m, cfg.weights.orientation_per_rad,
                    tol_p, tol_o, settings)
        ik.solve(targets[0])
        times, converged = [], 0
        for target in targets:
            t0 = time.perf_counter()
            err_p, err_o, _ = ik.solve(target)
            times.append(time.perf_counter() - t0)
            converged += err_p <= tol_p and err_o <= tol_o
        rows.append({**asdict(settings), "solve_ms_median": float(np.median(times) * 1e3),
                     "converged": converged / len(targets)})
    return sorted(rows, key=lambda r: (r["converged"] < 1.0, r["solve_ms_median"]))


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
