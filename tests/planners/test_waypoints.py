"""Waypoints to segments: corners blended by tangent arcs, origins, approach, bad input."""

from __future__ import annotations

import math

import numpy as np
import pinocchio as pin
import pytest

from pneutrunk.planners.errors import PathError
from pneutrunk.planners.segments import Arc, Line
from pneutrunk.planners.waypoints import ArcMove, PathSpec, Waypoint, build_segments

HOME = pin.SE3(np.eye(3), np.array([0.0, 0.0, 0.48]))
NINE = np.full(3, 9.0)


def test_a_blended_corner_is_a_tangent_arc_that_cuts_the_corner() -> None:
    spec = PathSpec((Waypoint((0.02, 0.0, 0.0)), Waypoint((0.02, 0.02, 0.0), blend_m=0.005),
                     Waypoint((0.0, 0.02, 0.0))))
    first, second, blend, last = build_segments(spec, HOME, NINE)
    assert isinstance(first.curve, Line) and isinstance(blend.curve, Arc) and blend.blend
    assert blend.curve.radius_m == pytest.approx(0.005)
    corner = HOME.translation + [0.02, 0.02, 0.0]
    # Cut d = r tan(90 deg / 2) = r short of the corner on both lines, joined tangentially.
    np.testing.assert_allclose(second.curve.end_m, corner - [0.0, 0.005, 0.0], atol=1e-12)
    np.testing.assert_allclose(last.curve.start_m, corner - [0.005, 0.0, 0.0], atol=1e-12)
    np.testing.assert_allclose(blend.curve.position_m(0.0), second.curve.end_m, atol=1e-12)
    np.testing.assert_allclose(blend.curve.end_m, last.curve.start_m, atol=1e-12)
    np.testing.assert_allclose(blend.curve.direction(0.0), second.curve.direction(0.0),
                               atol=1e-9)
    np.testing.assert_allclose(blend.curve.direction(blend.curve.length_m),
                               last.curve.direction(0.0), atol=1e-9)
    closest = min(np.linalg.norm(blend.curve.position_m(s) - corner)
                  for s in np.linspace(0.0, blend.curve.length_m, 101))
    assert closest == pytest.approx(0.005 * (math.sqrt(2.0) - 1.0), rel=1e-3)


def test_a_blend_shrinks_to_half_the_shorter_line_and_reversals_are_not_blended() -> None:
    spec = PathSpec((Waypoint((0.004, 0.0, 0.0), blend_m=0.05), Waypoint((0.004, 0.02, 0.0)),
                     Waypoint((0.004, 0.0, 0.0), blend_m=0.01)))
    segments = build_segments(spec, HOME, NINE)
    arcs = [s for s in segments if s.blend]
    assert len(arcs) == 1    # the reversal at the second waypoint keeps its stop
    assert arcs[0].curve.radius_m == pytest.approx(0.002)   # d = r for 90 deg: half of 4 mm


def test_origin_start_is_relative_to_the_start_and_world_is_absolute() -> None:
    relative = PathSpec((Waypoint((0.01, 0.0, -0.002)),))
    world = PathSpec((Waypoint((0.01, 0.0, 0.47)),), origin="world")
    (a,), (b,) = build_segments(relative, HOME, NINE), build_segments(world, HOME, NINE)
    np.testing.assert_allclose(a.curve.end_m, [0.01, 0.0, 0.478])
    np.testing.assert_allclose(b.curve.end_m, [0.01, 0.0, 0.47])
    anchored = relative.anchored(HOME.translation)
    assert anchored.origin == "world"
    np.testing.assert_allclose(anchored.items[0].position_m, [0.01, 0.0, 0.478])


def test_stiffness_is_held_until_a_waypoint_changes_it() -> None:
    spec = PathSpec((Waypoint((0.01, 0.0, 0.0)), Waypoint((0.01, 0.0, 0.0), stiffness_bar=(10.5,)),
                     ArcMove((0.0, 0.0, 0.0), math.pi, stiffness_bar=(9.0, 9.5, 10.0))))
    line, still, arc = build_segments(spec, HOME, NINE)
    np.testing.assert_allclose(line.end.stiffness_bar, 9.0)
    assert not still.moves_tip
    np.testing.assert_allclose(still.end.stiffness_bar, 10.5)
    np.testing.assert_allclose(arc.start.stiffness_bar, 10.5)
    np.testing.assert_allclose(arc.end.stiffness_bar, [9.0, 9.5, 10.0])


def test_bad_paths_are_refused() -> None:
    with pytest.raises(PathError, match="does not move"):
        build_segments(PathSpec((Waypoint((0.0, 0.0, 0.0)),)), HOME, NINE)
    with pytest.raises(PathError, match="2 values for 3 modules"):
        build_segments(PathSpec((Waypoint((0.01, 0.0, 0.0), stiffness_bar=(9.0, 9.0)),)),
                       HOME, NINE)
