"""plan(): limits through the Jacobian, the resolved check of every sample, refusals."""

from __future__ import annotations

import dataclasses
import math
from pathlib import Path

import numpy as np
import pinocchio as pin
import pytest

from pneutrunk.cascade.config import ChainConfig
from pneutrunk.cascade.model import build_chain
from pneutrunk.cascade.resolver.solver import Resolver
from pneutrunk.planners.limits import MotionLimits, regulator_p_agr_rates
from pneutrunk.planners.path_file import load_path
from pneutrunk.planners.plan import CENTRIPETAL_SHARE, RATE_TOLERANCE, Plan, plan
from pneutrunk.planners.waypoints import PathSpec, Waypoint

EXAMPLES = Path(__file__).resolve().parents[2] / "examples" / "paths"
PERIOD_S = 0.02


@pytest.fixture(scope="module")
def resolver() -> Resolver:
    return Resolver(build_chain(ChainConfig(name="c3", module_count=3)))


def _plan(resolver: Resolver, spec: PathSpec) -> Plan:
    n = resolver.module_count
    return plan(spec, resolver, np.zeros((n, 2)), np.full(n, 9.0), PERIOD_S)


def _dense_tip_motion(planned: Plan) -> tuple[float, float]:
    """Peak tip speed and acceleration of the timed path, from 1 ms finite differences."""
    times = np.arange(0.0, planned.duration_s, 1e-3)
    p = np.array([planned.timed.evaluate(float(t)).position_m for t in times])
    v = np.diff(p, axis=0) / 1e-3
    a = np.diff(v, axis=0) / 1e-3
    return float(np.linalg.norm(v, axis=1).max()), float(np.linalg.norm(a, axis=1).max())


def _resolved_rates(planned: Plan) -> tuple[np.ndarray, np.ndarray]:
    """Tilt rate [rad/s] and P_agr rate [bar/s] of the resolved task-period samples."""
    grid = planned.samples.on_grid
    tilts, stiffness = planned.samples.tilts_rad[grid], planned.samples.stiffness_bar[grid]
    return (np.linalg.norm(np.diff(tilts, axis=0), axis=2) / PERIOD_S,
            np.diff(stiffness, axis=0) / PERIOD_S)


@pytest.mark.parametrize("name", ["square_40mm.yaml", "circle_30mm.yaml"])
def test_examples_are_feasible_within_every_limit(resolver: Resolver, name: str) -> None:
    spec = load_path(EXAMPLES / name)
    planned = _plan(resolver, spec)
    assert planned.feasible and planned.approach is not None
    limits = planned.limits
    speed, acceleration = _dense_tip_motion(planned)
    assert speed <= limits.tip_speed_m_s * (1 + 1e-6)
    assert acceleration <= limits.tip_acceleration_m_s2 * 1.05   # 1 ms differences
    tilt_rate, p_rate = _resolved_rates(planned)
    assert tilt_rate.max() <= limits.tilt_rate_rad_s * (1 + RATE_TOLERANCE)
    assert np.abs(p_rate).max() < 1e-6      # no stiffness change on these paths
    assert planned.peaks.tip_speed_m_s == pytest.approx(speed, rel=0.01)
    assert len(planned.timed.grid_goals) == int(planned.samples.on_grid.sum())


def test_a_tight_tilt_rate_slows_the_path_and_holds(resolver: Resolver) -> None:
    spec = load_path(EXAMPLES / "square_40mm.yaml")
    tight = dataclasses.replace(spec, limits=dataclasses.replace(
        spec.limits, tilt_rate_rad_s=math.radians(1.0)))
    free, slow = _plan(resolver, spec), _plan(resolver, tight)
    assert slow.feasible and slow.duration_s > 1.5 * free.duration_s
    tilt_rate, _ = _resolved_rates(slow)
    assert tilt_rate.max() <= math.radians(1.0) * (1 + RATE_TOLERANCE)


def test_a_stiffness_change_is_planned_within_the_regulators_rates(resolver: Resolver) -> None:
    spec = load_path(EXAMPLES / "pick_and_place.yaml")
    planned = _plan(resolver, spec)
    assert planned.feasible
    rise, fall = regulator_p_agr_rates(resolver.chain.profiles)
    _, p_rate = _resolved_rates(planned)
    assert p_rate.max() <= rise * (1 + RATE_TOLERANCE)
    assert -p_rate.min() <= fall * (1 + RATE_TOLERANCE)
    assert planned.samples.stiffness_bar.max() == pytest.approx(10.5, abs=1e-6)
    # The same change with a tight P_agr rate and no duration takes as long as the rate says.
    tight = PathSpec((Waypoint((0.0, 0.0, 0.0), stiffness_bar=(10.5,)),),
                     limits=MotionLimits(p_agr_rise_rate_bar_s=0.5, p_agr_fall_rate_bar_s=0.5))
    ramp = _plan(resolver, tight)
    _, p_rate = _resolved_rates(ramp)
    assert ramp.feasible and ramp.duration_s >= 1.5 / 0.5
    assert p_rate.max() <= 0.5 * (1 + RATE_TOLERANCE)


def test_an_arc_is_timed_within_the_centripetal_share(resolver: Resolver) -> None:
    spec = load_path(EXAMPLES / "circle_30mm.yaml")
    fast = dataclasses.replace(spec, limits=dataclasses.replace(spec.limits,
                                                                tip_speed_m_s=0.05))
    planned = _plan(resolver, fast)
    bound = math.sqrt(CENTRIPETAL_SHARE * fast.limits.tip_acceleration_m_s2 * 0.015)
    assert planned.peaks.tip_speed_m_s == pytest.approx(bound, rel=1e-3)


def test_a_waypoint_out_of_reach_is_refused_naming_it(resolver: Resolver) -> None:
    spec = PathSpec((Waypoint((0.02, 0.0, -0.003), line=4), Waypoint((0.25, 0.0, -0.003), line=5),
                     Waypoint((0.0, 0.0, -0.003), line=6)),
                    start=Waypoint((0.0, 0.02, -0.003), line=3), source="reach.yaml")
    planned = _plan(resolver, spec)
    refused = planned.infeasible
    assert not planned.feasible and planned.reference is None
    assert refused.waypoint_index == 1 and refused.waypoint == "waypoint 2 (reach.yaml:5)"
    assert refused.status == "unreachable"
    assert refused.position_residual_mm > spec.tolerance_mm
    starts = planned.timed.start_times_s
    assert starts[1] <= refused.time_s <= starts[2]
    assert planned.samples.time_s.max() < refused.time_s   # nothing resolved after it


def test_after_the_approach_the_path_starts_where_the_chain_is(resolver: Resolver) -> None:
    spec = load_path(EXAMPLES / "circle_30mm.yaml")
    first = _plan(resolver, spec)
    again = plan(first.spec, resolver, first.start_tilts_rad, np.full(3, 9.0), PERIOD_S)
    assert first.approach is not None and again.approach is None and again.feasible
    assert again.duration_s == pytest.approx(first.duration_s, rel=1e-6)


@pytest.mark.parametrize("kind", ["pose", "axis"])
def test_pose_and_axis_paths_turn_the_tool_within_the_tilt_rate(resolver: Resolver,
                                                               kind: str) -> None:
    model = resolver.chain.model
    a = model.tip_pose(np.radians([[3.0, -2.0], [-1.5, 2.5], [2.0, 1.0]]))
    b = model.tip_pose(np.radians([[-2.0, 3.0], [2.5, -1.0], [1.0, -2.0]]))

    def waypoint(pose, line):
        if kind == "pose":
            return Waypoint(tuple(pose.translation), "pose", rotation=pose.rotation, line=line)
        return Waypoint(tuple(pose.translation), "axis", axis=tuple(pose.rotation[:, 2]),
                        line=line)

    spec = PathSpec((waypoint(b, 2),), start=waypoint(a, 1), origin="world",
                    limits=MotionLimits(tilt_rate_rad_s=math.radians(5.0)))
    planned = _plan(resolver, spec)
    assert planned.feasible
    tilt_rate, _ = _resolved_rates(planned)
    assert tilt_rate.max() <= math.radians(5.0) * (1 + RATE_TOLERANCE)
    end = model.tip_pose(planned.samples.tilts_rad[-1])
    if kind == "pose":
        assert np.linalg.norm(pin.log3(end.rotation.T @ b.rotation)) < math.radians(0.1)
    else:
        assert np.degrees(np.arccos(np.clip(end.rotation[:, 2] @ b.rotation[:, 2], -1, 1))) < 0.1
    assert np.linalg.norm(end.translation - b.translation) < 1e-4
