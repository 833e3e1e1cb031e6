"""The calibration sweep on the twin: every pressure triple of a grid, settled tilt measured.

A rig applies the triples in order with P1 varying fastest (as in the lab's files), waits
for the tilt to settle and reads the potentiometers. The twin does the same quasi-statically:
each equilibrium is solved from the previous one (warm start) and carries the bellows'
hysteresis memory forward, so the cloud shows the hysteresis of the order the rig used; the
settled tilt is read through the profile's :class:`~pneutrunk.modules.physics.sensors.TiltSensor`
(noise, ADC steps, saturation).
"""

from __future__ import annotations

from collections.abc import Callable
from dataclasses import dataclass

import numpy as np

from pneutrunk.modules.calibration.pointcloud import PointCloud
from pneutrunk.modules.errors import InvalidInputError
from pneutrunk.modules.physics.multibody import ChainModel
from pneutrunk.modules.physics.sensors import TiltSensor
from pneutrunk.modules.physics.statics import StaticSolver
from pneutrunk.modules.profile.parameters import ModuleProfile

ProgressCallback = Callable[[int, int], None]
_RESIDUAL_LIMIT_NM = 1e-5  # an equilibrium with a larger torque residual did not converge


@dataclass(frozen=True)
class SweepResult:
    """A twin sweep.

    Attributes:
        cloud: The measured cloud (tilts as the sensors read them, commanded pressures).
        true_tilts_deg: ``(M, 2)`` noise-free equilibrium tilts [deg].
        profile_name: Module profile swept.
        step_bar: Pressure grid step [bar].
        seed: Seed of the sensor noise.
        max_residual_nm: Largest equilibrium torque residual of the sweep [N m].
    """

    cloud: PointCloud
    true_tilts_deg: np.ndarray
    profile_name: str
    step_bar: float
    seed: int
    max_residual_nm: float


def pressure_grid(step_bar: float, max_bar: float) -> np.ndarray:
    """Every triple of ``0, step, ..., max`` per bellows, P1 fastest, ``(K^3, 3)`` [bar].

    Raises:
        InvalidInputError: If the step does not divide the range into 1..100 intervals.
    """
    if not (np.isfinite(step_bar) and step_bar > 0 and np.isfinite(max_bar) and max_bar > 0):
        raise InvalidInputError("step_bar", "step and maximum must be finite and > 0")
    intervals = max_bar / step_bar
    count = int(round(intervals))
    if abs(intervals - count) > 1e-6 or not 1 <= count <= 100:
        raise InvalidInputError("step_bar", f"{step_bar:g} bar must divide 0..{max_bar:g} bar "
                                "into a whole number (1..100) of steps")
    levels = np.round(np.arange(count + 1) * step_bar, 10)
    p3, p2, p1 = np.meshgrid(levels, levels, levels, indexing="ij")
    return np.c_[p1.ravel(), p2.ravel(), p3.ravel()]


def sweep_twin(profile: ModuleProfile, step_bar: float = 0.2, seed: int = 0,
               progress: ProgressCallback | None = None) -> SweepResult:
    """Sweep the twin over the full 0..working-max pressure grid.

    Args:
        profile: Module profile.
        step_bar: Grid step per bellows [bar] (0.2 gives 26^3 = 17,576 triples).
        seed: Seed of the sensor noise (the sweep is deterministic for a seed).
        progress: Called as ``progress(done, total)`` every few hundred points.

    Returns:
        The sweep, with the cloud in the paper's ``[alpha_x, alpha_y, P1, P2, P3]`` layout.

    Raises:
        InvalidInputError: On a bad step, or if an equilibrium does not converge.
    """
    grid = pressure_grid(step_bar, profile.pressure_max_bar)
    solver = StaticSolver(ChainModel([profile]))
    sensor = TiltSensor(profile.sensor, np.random.default_rng(seed))
    # The rig starts vented with relaxed bellows.
    start = solver.solve(np.zeros((1, 3)))
    tilts = start.tilts_rad
    slider = solver.relaxed_slider(tilts)
    true_tilts = np.empty((grid.shape[0], 2))
    worst = 0.0
    total = grid.shape[0]
    for i, triple in enumerate(grid):
        eq = solver.solve(triple.reshape(1, 3), tilts, slider)
        if not eq.residual_nm < _RESIDUAL_LIMIT_NM:
            raise InvalidInputError("pressures_bar", f"equilibrium at {triple.tolist()} bar did "
                                    f"not converge (residual {eq.residual_nm:.2e} N m)")
        tilts, slider = eq.tilts_rad, eq.slider_m
        true_tilts[i] = np.degrees(tilts[0])
        worst = max(worst, eq.residual_nm)
        if progress is not None and (i % 250 == 0 or i == total - 1):
            progress(i + 1, total)
    measured = sensor.measure_deg(true_tilts)
    source = f"twin sweep: profile={profile.name} step_bar={step_bar:g} seed={seed}"
    cloud = PointCloud.from_arrays(measured, grid, source)
    return SweepResult(cloud, true_tilts, profile.name, float(step_bar), int(seed), worst)
