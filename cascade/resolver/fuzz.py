"""Random goals for fuzzing the resolver: reachable ones, near misses and arbitrary ones.

Shared by the seeded property test and ``benchmarks/bench_resolver_fuzz.py``. Every goal
comes with the family it was drawn from, so a report can hold the resolver to what it owes
each family:

* ``reachable``: the tool pose (position, pose or pointing axis) of random feasible targets
  (:func:`~pneutrunk.cascade.resolver.limits.sample_feasible_targets`): the resolver must
  reach it (``unreachable`` there is a miss);
* ``nearby``: a reachable pose moved by up to 10 mm and 5 deg: often just out of reach, the
  goals that stall closest to the workspace boundary;
* ``arbitrary``: a position anywhere in a box around the chain, with a random orientation or
  none, and a random stiffness request.
"""

from __future__ import annotations

from dataclasses import dataclass
from typing import Literal

import numpy as np
import pinocchio as pin

from pneutrunk.cascade.goals import AxisGoal, Goal, PoseGoal, PositionGoal
from pneutrunk.cascade.resolver.limits import sample_feasible_targets
from pneutrunk.cascade.resolver.solver import Resolver

Family = Literal["reachable", "nearby", "arbitrary"]
FAMILIES: tuple[Family, ...] = ("reachable", "nearby", "arbitrary")


@dataclass(frozen=True)
class FuzzGoal:
    """A fuzzed goal and the family it comes from.

    Attributes:
        goal: The goal.
        family: ``reachable``, ``nearby`` or ``arbitrary`` (see the module docstring).
    """

    goal: Goal
    family: Family


def _goal_of_pose(pose: pin.SE3, kind: int, stiffness: tuple[float, ...] | None) -> Goal:
    position = tuple(float(v) for v in pose.translation)
    if kind == 0:
        return PositionGoal(position, stiffness_bar=stiffness)
    if kind == 1:
        return PoseGoal.from_se3(pose, stiffness_bar=stiffness)
    return AxisGoal(position, axis=tuple(pose.rotation[:, 2]), stiffness_bar=stiffness)


def fuzz_goal(resolver: Resolver, rng: np.random.Generator,
              family: Family | None = None) -> FuzzGoal:
    """One random goal for ``resolver``'s chain (the family drawn too unless given).

    Args:
        resolver: The resolver (its chain's limits and reach).
        rng: The random generator (the same seed gives the same goals).
        family: The family to draw from (default: reachable 1/2, nearby and arbitrary 1/4).
    """
    if family is None:
        family = FAMILIES[int(rng.choice(3, p=(0.5, 0.25, 0.25)))]
    n = resolver.module_count
    lo, hi = resolver.p_agr_range_bar[:, 0], resolver.p_agr_range_bar[:, 1]
    stiffness = None if rng.random() < 0.5 else tuple(float(v) for v in rng.uniform(lo, hi))
    kind = int(rng.integers(3))
    if family == "arbitrary":
        tip = resolver.chain.model.tip_pose(np.zeros((n, 2))).translation
        reach = float(np.linalg.norm(tip))
        position = tuple(float(v) for v in rng.uniform((-reach, -reach, -0.2 * reach),
                                                       (reach, reach, 1.2 * reach)))
        if kind == 0:
            return FuzzGoal(PositionGoal(position, stiffness_bar=stiffness), family)
        rotation = pin.rpy.rpyToMatrix(*rng.uniform(-1.0, 1.0, 3))
        pose = pin.SE3(rotation, np.array(position))
        return FuzzGoal(_goal_of_pose(pose, kind, stiffness), family)
    tilts, _ = sample_feasible_targets(resolver, rng)
    pose = resolver.chain.model.tip_pose(tilts)
    if family == "nearby":
        shift = rng.normal(size=3)
        shift *= rng.uniform(0.0, 0.01) / max(float(np.linalg.norm(shift)), 1e-12)
        turn = rng.normal(size=3)
        turn *= np.radians(rng.uniform(0.0, 5.0)) / max(float(np.linalg.norm(turn)), 1e-12)
        pose = pin.SE3(pin.exp3(turn) @ pose.rotation, pose.translation + shift)
    return FuzzGoal(_goal_of_pose(pose, kind, stiffness), family)
