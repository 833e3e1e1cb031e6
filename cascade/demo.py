"""The scripted demo of ``cascade demo``: a sequence of end-effector goals on a chain.

The reachable goals are the tool poses of tilt sets inside every module's range (computed
with Pinocchio's forward kinematics of the chain at hand), so they are reachable by
construction; one goal lies far outside the workspace and must be flagged; one asks for a
stiffer chain at an unchanged pose. Each goal is resolved, driven in closed loop on the
twin until it settles, and measured on the chain.
"""

from __future__ import annotations

from collections.abc import Callable
from dataclasses import dataclass

import numpy as np
import pinocchio as pin

from pneutrunk.cascade.goals import AxisGoal, Goal, PoseGoal, PositionGoal
from pneutrunk.cascade.runtime.runtime import Chain, GoalOutcome


@dataclass(frozen=True)
class DemoGoal:
    """One scripted goal.

    Attributes:
        label: Short name for the table.
        goal: The goal.
        reachable: Whether the script expects it to be reachable.
    """

    label: str
    goal: Goal
    reachable: bool


@dataclass(frozen=True)
class DemoResult:
    """The outcome of every goal, and whether the demo met its expectations.

    Attributes:
        goals: The scripted goals.
        outcomes: One outcome per goal.
    """

    goals: tuple[DemoGoal, ...]
    outcomes: tuple[GoalOutcome, ...]

    @property
    def ok(self) -> bool:
        """Every reachable goal reached (or clamped) and every unreachable one flagged."""
        for g, o in zip(self.goals, self.outcomes, strict=True):
            if g.reachable and o.status not in ("reached", "clamped"):
                return False
            if not g.reachable and o.status != "unreachable":
                return False
        return True


def _tilt_set(n: int, pattern: tuple[tuple[float, float], ...], scale: float) -> np.ndarray:
    """Tilts ``(n, 2)`` [rad] cycling through ``pattern`` [deg], scaled for long chains."""
    return np.radians(np.array([pattern[k % len(pattern)] for k in range(n)]) * scale)


def demo_goals(chain: Chain) -> tuple[DemoGoal, ...]:
    """The scripted goals for ``chain`` (at least five; one unreachable, one stiffness)."""
    n = chain.module_count
    model = chain.built.model
    scale = min(1.0, 3.0 / n)  # keep long chains' tip inside their workspace
    base_stiffness = np.array(chain.built.stiffness_bar, dtype=float)
    # Stiffer by up to 3 bar, inside the calibrated range, never softer than configured.
    stiff = tuple(float(s) for s in np.maximum(base_stiffness, np.minimum(
        base_stiffness + 3.0, chain.built.p_agr_range_bar[:, 1] - 0.5)))
    t1 = model.tip_pose(_tilt_set(n, ((4.0, -3.0), (3.0, 2.0), (-2.0, 4.0)), scale))
    t2 = model.tip_pose(_tilt_set(n, ((-5.0, 2.0), (2.0, -4.0), (3.0, 3.0)), scale))
    t3 = model.tip_pose(_tilt_set(n, ((6.0, 0.0), (0.0, 5.0), (-3.0, -3.0)), scale))
    z3 = t3.rotation[:, 2]
    home = model.tip_pose(np.zeros((n, 2)))
    reach = float(home.translation[2])
    return (
        DemoGoal("position", PositionGoal(tuple(t1.translation)), True),
        DemoGoal("pose", PoseGoal.from_se3(t2), True),
        DemoGoal("axis", AxisGoal(tuple(t3.translation), axis=tuple(z3)), True),
        DemoGoal("stiffer", AxisGoal(tuple(t3.translation), axis=tuple(z3),
                                     stiffness_bar=stiff), True),
        DemoGoal("out of reach", PositionGoal((0.9 * reach, 0.0, 0.4 * reach)), False),
        DemoGoal("home", PoseGoal.from_se3(pin.SE3(np.eye(3), home.translation),
                                           stiffness_bar=tuple(base_stiffness)), True),
    )


def run_demo(chain: Chain, goals: tuple[DemoGoal, ...] | None = None,
             progress: Callable[[int, int, DemoGoal], None] | None = None,
             timeout_s: float = 15.0) -> DemoResult:
    """Home the chain, then drive it through ``goals`` (default :func:`demo_goals`).

    Args:
        chain: A chain (started here if it is not).
        goals: The goals.
        progress: Called before each goal with ``(index, total, goal)``.
        timeout_s: Settling time allowed per goal [s].
    """
    goals = demo_goals(chain) if goals is None else goals
    chain.home()
    outcomes = []
    for i, g in enumerate(goals):
        if progress is not None:
            progress(i, len(goals), g)
        outcomes.append(chain.move_to(g.goal, timeout_s=timeout_s, label=g.label))
    return DemoResult(goals=goals, outcomes=tuple(outcomes))


def outcome_dict(goal: DemoGoal | None, outcome: GoalOutcome) -> dict:
    """The JSON form of one goal's outcome."""
    out = {
        "status": outcome.status,
        "position_err_mm": round(outcome.position_err_mm, 4),
        "orientation_err_deg": None if outcome.orientation_err_deg is None
        else round(outcome.orientation_err_deg, 4),
        "stiffness_bar": [round(s, 3) for s in outcome.stiffness_bar],
        "measured_p_agr_bar": [round(s, 3) for s in outcome.measured_p_agr_bar],
        "commanded_pressures_bar": [[round(p, 4) for p in m]
                                    for m in outcome.commanded_pressures_bar],
        "measured_pressures_bar": [[round(p, 4) for p in m]
                                   for m in outcome.measured_pressures_bar],
        "resolver_status": outcome.resolver_status,
        "settled": outcome.settled,
        "duration_s": round(outcome.duration_s, 3),
        "pressure_min_bar": round(outcome.pressure_range_bar[0], 4),
        "pressure_max_bar": round(outcome.pressure_range_bar[1], 4),
        "faults": list(outcome.faults),
        "goal_position_m": [round(v, 6) for v in outcome.goal.position_m],
    }
    if goal is not None:
        out = {"label": goal.label, "expected_reachable": goal.reachable, **out}
    return out
