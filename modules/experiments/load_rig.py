"""The paper's dynamic load rig (section 6) as a time-varying wrench on the top plate.

Two linear axes are stacked on the top plate, perpendicular to each other and aligned with
the module's tilt axes. The bottom axis moves the top axis (2,467 g, Table 7) and the load
(1,802 g) along the plate's x; the top axis moves the load along the plate's y. Travel is
0-330 mm centred on the module axis, i.e. -165..+165 mm.

The moving masses are not bodies of the twin: their gravity and inertial forces are summed
into one wrench at the top-plate origin, in world orientation, re-evaluated at every
physics step from the true tilt. The inertial part is the carriages' own acceleration
(``-m R a_local``); the terms from the plate's rotation are left out (the plate turns a few
deg/s, the carriages are within 0.2 m of its centre). Heights of the centres of mass
above the plate are not given in the paper; the defaults are estimates.

Motion: both axes start at the centre and traverse centre -> +end -> -end -> centre (the
top axis in the opposite direction, so the load moves along the diagonal), each leg a
trapezoidal velocity profile at the test speed.
"""

from __future__ import annotations

import math
from dataclasses import dataclass
from functools import cached_property

import numpy as np

from pneutrunk.modules.errors import InvalidInputError
from pneutrunk.modules.physics.dynamics import ExternalWrench

GRAVITY_M_S2 = 9.81


@dataclass(frozen=True)
class Traverse:
    """Back-and-forth motion through waypoints with trapezoidal velocity legs.

    Attributes:
        waypoints_m: Positions visited in order [m].
        speed_m_s: Cruise speed [m/s].
        accel_m_s2: Acceleration and deceleration [m/s^2].
    """

    waypoints_m: tuple[float, ...]
    speed_m_s: float
    accel_m_s2: float = 0.5

    def __post_init__(self) -> None:
        if not (self.speed_m_s > 0 and self.accel_m_s2 > 0):
            raise InvalidInputError("speed_m_s", "speed and acceleration must be > 0")
        if len(self.waypoints_m) < 2:
            raise InvalidInputError("waypoints_m", "need at least two waypoints")

    def _leg(self, distance: float) -> tuple[float, float, float]:
        """(cruise speed reached, ramp time, total time) of a leg of ``distance``."""
        v, a = self.speed_m_s, self.accel_m_s2
        if distance < v * v / a:  # triangular profile
            v = math.sqrt(distance * a)
        t_ramp = v / a
        return v, t_ramp, 2 * t_ramp + (distance - v * t_ramp) / v if v > 0 else 0.0

    @cached_property
    def _legs(self) -> tuple[tuple[float, float, float, float, float, float], ...]:
        """Per leg: start, end, direction, cruise speed, ramp time, duration."""
        legs = []
        for a, b in zip(self.waypoints_m[:-1], self.waypoints_m[1:], strict=True):
            v, t_ramp, total = self._leg(abs(b - a))
            legs.append((a, b, 1.0 if b >= a else -1.0, v, t_ramp, total))
        return tuple(legs)

    @property
    def duration_s(self) -> float:
        """Total time of the motion [s]."""
        return sum(leg[5] for leg in self._legs)

    def state(self, t_s: float) -> tuple[float, float]:
        """Position [m] and acceleration [m/s^2] at ``t_s`` [s] (held at the ends)."""
        t = max(t_s, 0.0)
        acc = self.accel_m_s2
        for a, b, sign, v, t_ramp, total in self._legs:
            if t <= total:
                if t < t_ramp:
                    return a + sign * 0.5 * acc * t * t, sign * acc
                if t <= total - t_ramp:
                    return a + sign * (0.5 * v * t_ramp + v * (t - t_ramp)), 0.0
                rest = total - t
                return b - sign * 0.5 * acc * rest * rest, -sign * acc
            t -= total
        return self.waypoints_m[-1], 0.0


@dataclass(frozen=True)
class LoadRig:
    """The two-axis load rig on the top plate.

    Attributes:
        axis_mass_kg: Moving mass of the top axis, carried by the bottom axis [kg].
        load_mass_kg: Load on the top axis [kg].
        half_travel_m: Half of the 330 mm travel [m].
        axis_height_m: Height of the top axis' centre of mass above the plate [m].
        load_height_m: Height of the load's centre of mass above the plate [m].
        speed_m_s: Speed of both axes [m/s].
        accel_m_s2: Acceleration of both axes [m/s^2].
        frame: Frame the wrench acts on (the module's top plate).
    """

    axis_mass_kg: float = 2.467
    load_mass_kg: float = 1.802
    half_travel_m: float = 0.165
    axis_height_m: float = 0.04
    load_height_m: float = 0.08
    speed_m_s: float = 0.01
    accel_m_s2: float = 0.5
    frame: str = "m1_top"

    def traverse(self, sign: float = 1.0) -> Traverse:
        """Centre -> ``sign`` end -> opposite end -> centre."""
        h = sign * self.half_travel_m
        return Traverse((0.0, h, -h, 0.0), self.speed_m_s, self.accel_m_s2)

    @cached_property
    def _traverses(self) -> tuple[Traverse, Traverse]:
        return self.traverse(1.0), self.traverse(-1.0)

    @property
    def duration_s(self) -> float:
        """Time of one full motion [s]."""
        return self._traverses[0].duration_s

    def carriage_positions(self, t_s: float) -> tuple[np.ndarray, np.ndarray,
                                                      np.ndarray, np.ndarray]:
        """Positions and accelerations in the plate frame of the axis and the load [m, m/s^2]."""
        x, ax = self._traverses[0].state(t_s)
        y, ay = self._traverses[1].state(t_s)
        axis_pos = np.array([x, 0.0, self.axis_height_m])
        load_pos = np.array([x, y, self.load_height_m])
        return axis_pos, np.array([ax, 0.0, 0.0]), load_pos, np.array([ax, ay, 0.0])

    def wrench(self, t_s: float, tilts_rad: np.ndarray) -> ExternalWrench:
        """Gravity and inertial wrench of the moving masses at the top-plate origin.

        Args:
            t_s: Time since the motion started [s].
            tilts_rad: Module tilts ``(alpha_x, alpha_y)`` [rad].

        Returns:
            The wrench in world orientation.
        """
        # Scalar arithmetic on purpose: this runs at every physics step (1 kHz), where
        # numpy's per-call overhead on 3-vectors costs more than the physics.
        x, ax = self._traverses[0].state(t_s)
        y, ay = self._traverses[1].state(t_s)
        cx, sx = math.cos(float(tilts_rad[0])), math.sin(float(tilts_rad[0]))
        cy, sy = math.cos(float(tilts_rad[1])), math.sin(float(tilts_rad[1]))
        r = ((cy, sy * sx, sy * cx), (0.0, cx, -sx), (-sy, cy * sx, cy * cx))  # Ry Rx
        fx = fy = fz = tx = ty = tz = 0.0
        for mass, pos, acc in ((self.axis_mass_kg, (x, 0.0, self.axis_height_m), (ax, 0.0)),
                               (self.load_mass_kg, (x, y, self.load_height_m), (ax, ay))):
            px = r[0][0] * pos[0] + r[0][1] * pos[1] + r[0][2] * pos[2]
            py = r[1][1] * pos[1] + r[1][2] * pos[2]
            pz = r[2][0] * pos[0] + r[2][1] * pos[1] + r[2][2] * pos[2]
            gx = -mass * (r[0][0] * acc[0] + r[0][1] * acc[1])
            gy = -mass * (r[1][1] * acc[1])
            gz = -mass * (GRAVITY_M_S2 + r[2][0] * acc[0] + r[2][1] * acc[1])
            fx, fy, fz = fx + gx, fy + gy, fz + gz
            tx += py * gz - pz * gy
            ty += pz * gx - px * gz
            tz += px * gy - py * gx
        return ExternalWrench(self.frame, (fx, fy, fz), (tx, ty, tz))

    def disturbance(self, start_s: float = 0.0):
        """A closed-loop disturbance callback with the motion starting at ``start_s``."""
        def wrenches(t_s: float, tilts_rad: np.ndarray) -> list[ExternalWrench]:
            return [self.wrench(t_s - start_s, tilts_rad)]
        return wrenches


def plate_rotation(alpha_x_rad: float, alpha_y_rad: float) -> np.ndarray:
    """Orientation ``Ry(alpha_y) Rx(alpha_x)`` of a module's top plate in its base frame."""
    cx, sx = math.cos(alpha_x_rad), math.sin(alpha_x_rad)
    cy, sy = math.cos(alpha_y_rad), math.sin(alpha_y_rad)
    ry = np.array([[cy, 0.0, sy], [0.0, 1.0, 0.0], [-sy, 0.0, cy]])
    rx = np.array([[1.0, 0.0, 0.0], [0.0, cx, -sx], [0.0, sx, cx]])
    return ry @ rx
