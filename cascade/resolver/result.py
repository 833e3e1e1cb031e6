"""What the resolver returns: per-module targets, residual, timing and a status."""

from __future__ import annotations

import functools
import math
from dataclasses import dataclass
from typing import Literal

import numpy as np

Status = Literal["reached", "clamped", "overloaded", "unreachable", "timed_out"]
STATUSES: tuple[str, ...] = ("reached", "clamped", "overloaded", "unreachable", "timed_out")


@dataclass(frozen=True)
class ModuleTarget:
    """Targets of one module.

    Attributes:
        alpha_x_rad: Tilt about x [rad].
        alpha_y_rad: Tilt about y [rad].
        stiffness_bar: Aggregate pressure ``P_agr`` [bar].
        pressures_bar: Bellows pressures 1, 2, 3 predicted by the module's feed-forward model
            at these targets [bar].
        min_stiffness_bar: Load-dependent minimum ``P_agr`` at these tilts [bar]
            (``inf`` if no ``P_agr`` in range carries the load).
        stiffness_clamped: True if limits moved ``P_agr`` away from the request.
    """

    alpha_x_rad: float
    alpha_y_rad: float
    stiffness_bar: float
    pressures_bar: tuple[float, float, float]
    min_stiffness_bar: float
    stiffness_clamped: bool

    @property
    def alpha_x_deg(self) -> float:
        """Tilt about x [deg]."""
        return math.degrees(self.alpha_x_rad)

    @property
    def alpha_y_deg(self) -> float:
        """Tilt about y [deg]."""
        return math.degrees(self.alpha_y_rad)


@dataclass(frozen=True)
class ResolverResult:
    """Outcome of :meth:`Resolver.solve`.

    Attributes:
        status: ``reached``, ``clamped``, ``overloaded`` (the goal is met, but at these
            tilts at least one module's load is carried by no ``P_agr`` of its model's range
            within the sag limit: :attr:`overloaded_modules`; the closed loop may sag
            there), ``unreachable`` or ``timed_out`` (the time budget ran out before the
            goal was met or found out of reach: the targets are the best feasible iterate
            so far, the residual says how far off it is); see
            :mod:`pneutrunk.cascade.resolver.solver`.
        tilts_rad: ``(N, 2)`` tilts ``(alpha_x, alpha_y)`` [rad].
        stiffness_bar: ``(N,)`` aggregate pressures [bar].
        pressures_bar: ``(N, 3)`` feed-forward bellows pressures [bar].
        min_stiffness_bar: ``(N,)`` load-dependent minimum ``P_agr`` at the tilts [bar]
            (``inf`` where no ``P_agr`` in range carries the load).
        stiffness_clamped: ``(N,)`` True where limits moved ``P_agr`` off the request.
        position_error_m: Remaining position error [m].
        orientation_error_rad: Remaining orientation error [rad] (``None``: position goal).
        tip_position_m: Achieved position of the goal frame [m].
        tip_rotation: Achieved orientation ``R_world_frame`` (3 x 3).
        iterations: Resolver iterations.
        qp_solves: OSQP solves (including re-solves after tightening).
        unconstrained_steps: Iterations whose QP solution was the unconstrained minimiser
            (feasible for every constraint, so OSQP was not needed).
        qp_failures: Solves whose status was not usable (their step was discarded).
        solve_time_s: Wall time of the call [s].
        restarts: Restarts from other starts after a stall short of the goal.
        out_of_reach: The goal lies outside a provable bound of the chain's reach
            (:mod:`pneutrunk.cascade.resolver.reach`): it is unreachable, and was not searched
            for with restarts.
    """

    status: Status
    tilts_rad: np.ndarray
    stiffness_bar: np.ndarray
    pressures_bar: np.ndarray
    min_stiffness_bar: np.ndarray
    stiffness_clamped: np.ndarray
    position_error_m: float
    orientation_error_rad: float | None
    tip_position_m: np.ndarray
    tip_rotation: np.ndarray
    iterations: int
    qp_solves: int
    unconstrained_steps: int
    qp_failures: int
    solve_time_s: float
    restarts: int = 0
    out_of_reach: bool = False

    @functools.cached_property
    def modules(self) -> tuple[ModuleTarget, ...]:
        """Per-module targets, base to tip."""
        return tuple(
            ModuleTarget(float(t[0]), float(t[1]), float(s), tuple(float(v) for v in p),
                         float(s_min), bool(c))
            for t, s, p, s_min, c in zip(self.tilts_rad, self.stiffness_bar,
                                         self.pressures_bar, self.min_stiffness_bar,
                                         self.stiffness_clamped, strict=True))

    @property
    def overloaded_modules(self) -> tuple[int, ...]:
        """Indices (from 0 at the base) of the modules whose load no ``P_agr`` in range carries."""
        return tuple(int(k) for k in np.flatnonzero(np.isinf(self.min_stiffness_bar)))

    @property
    def position_error_mm(self) -> float:
        """Remaining position error [mm]."""
        return self.position_error_m * 1e3

    @property
    def orientation_error_deg(self) -> float | None:
        """Remaining orientation error [deg] (``None`` for a position goal)."""
        e = self.orientation_error_rad
        return None if e is None else math.degrees(e)
