"""Measure a module profile's twin against the paper's facts (Table 1, Fig. 5, hysteresis)."""

from __future__ import annotations

from collections.abc import Callable
from dataclasses import asdict, dataclass

import numpy as np

from pneutrunk.modules.physics import bellows
from pneutrunk.modules.physics.free_bellows import FreeBellows
from pneutrunk.modules.physics.multibody import ChainModel
from pneutrunk.modules.physics.statics import StaticSolver
from pneutrunk.modules.profile.parameters import ModuleProfile

#: Paper values the report is compared with (Table 1 and section 3).
PAPER_TILT_EXTREMES_DEG = {"x_min": -24.4, "x_max": 16.6, "y_min": -21.2, "y_max": 20.0}


@dataclass(frozen=True)
class TiltExtremes:
    """Static tilt extremes over the pressure grid [deg]."""

    x_min: float
    x_max: float
    y_min: float
    y_max: float


@dataclass(frozen=True)
class TwinReport:
    """What the twin does, measured.

    Attributes:
        profile: Profile name.
        tilt_extremes_deg: Static tilt extremes over every pressure combination in 0-5 bar.
        pressure_grid_step_bar: Grid step of that search [bar].
        step_rise_s: Free bellows, 0 -> 5 bar step: time to 95 % of the final extension [s].
        step_overshoot_pct: Overshoot of that step over its final extension [%].
        return_residual_8s_mm: 5 -> 0 bar: distance from the original height 8 s later [mm].
        hysteresis_width_mm: Free height at 0 bar after inflating (5 bar, vented) minus after
            deflating (pushed 20 mm shorter by the other bellows' force, released) [mm].
    """

    profile: str
    tilt_extremes_deg: TiltExtremes
    pressure_grid_step_bar: float
    step_rise_s: float
    step_overshoot_pct: float
    return_residual_8s_mm: float
    hysteresis_width_mm: float

    def to_dict(self) -> dict:
        """JSON-ready dictionary."""
        return asdict(self)


def tilt_extremes(profile: ModuleProfile, step_bar: float = 0.25,
                  progress: Callable[[int, int], None] | None = None) -> TiltExtremes:
    """Static tilt extremes over the full pressure grid ``0..P_max`` in ``step_bar`` steps."""
    solver = StaticSolver(ChainModel([profile]))
    levels = np.arange(0.0, profile.pressure_max_bar + 1e-9, step_bar)
    tilts = []
    total = len(levels) ** 2
    for k, p3 in enumerate(levels):
        for j, p2 in enumerate(levels):
            start = None
            for p1 in levels:
                eq = solver.solve(np.array([[p1, p2, p3]]), initial_tilts_rad=start)
                start = eq.tilts_rad
                tilts.append(eq.tilts_rad[0])
            if progress is not None:
                progress(k * len(levels) + j + 1, total)
    t = np.degrees(np.array(tilts))
    return TiltExtremes(float(t[:, 0].min()), float(t[:, 0].max()),
                        float(t[:, 1].min()), float(t[:, 1].max()))


def free_bellows_step(profile: ModuleProfile, dt_s: float = 1e-3) -> tuple[float, float, float]:
    """The paper's Fig. 5 on the twin: a free bellows stepped 0 -> 5 bar, then vented.

    Returns:
        Rise time to 95 % of the final extension [s], overshoot [%] and the distance from
        the original height 8 s after venting [mm].
    """
    bench = FreeBellows(profile.bellows, profile.regulator, dt_s)
    z0 = bench.height_m
    p_max = profile.pressure_max_bar
    bench.set_pressure(p_max)
    heights = bench.run(3.0, record=True)
    # Final extension: the static free height at P_max (creep relaxed) with the hysteresis
    # offset the move leaves behind; taking the last sample instead would hide slow creep.
    k = float(bellows.stiffness_n_per_m(profile.bellows, p_max, heights[-1]))
    kh = profile.bellows.friction_presliding_n_per_m
    final = (float(bellows.free_length_m(profile.bellows, p_max)) * k
             + kh * bench.slider_m) / (k + kh)
    final = min(final, float(bellows.free_length_m(profile.bellows, p_max)))
    final_ext = final - z0
    rise_index = int(np.argmax(heights - z0 >= 0.95 * final_ext))
    rise_s = (rise_index + 1) * dt_s if heights[rise_index] - z0 >= 0.95 * final_ext else np.inf
    overshoot = max(0.0, float(heights.max() - z0 - final_ext)) / final_ext * 100.0
    bench.set_pressure(0.0)
    bench.run(8.0)
    residual_mm = abs(bench.height_m - z0) * 1e3
    return float(rise_s), float(overshoot), float(residual_mm)


def _hysteresis_width(profile: ModuleProfile, dt_s: float) -> float:
    """Free height at 0 bar after inflating minus after being compressed [mm]."""
    inflated = FreeBellows(profile.bellows, profile.regulator, dt_s)
    inflated.set_pressure(profile.pressure_max_bar)
    inflated.run(3.0)
    inflated.set_pressure(0.0)
    inflated.run(60.0)
    compressed = FreeBellows(profile.bellows, profile.regulator, dt_s)
    k0 = float(bellows.stiffness_n_per_m(profile.bellows, 0.0, compressed.height_m))
    compressed.external_force_n = -k0 * 0.020
    compressed.run(3.0)
    compressed.external_force_n = 0.0
    compressed.run(60.0)
    return (inflated.height_m - compressed.height_m) * 1e3


def measure_twin(profile: ModuleProfile, grid_step_bar: float = 0.25, dt_s: float = 1e-3,
                 progress: Callable[[int, int], None] | None = None) -> TwinReport:
    """Measure every figure of :class:`TwinReport` on the twin of ``profile``."""
    extremes = tilt_extremes(profile, grid_step_bar, progress)
    rise, overshoot, residual = free_bellows_step(profile, dt_s)
    width = _hysteresis_width(profile, dt_s)
    return TwinReport(profile.name, extremes, grid_step_bar, rise, overshoot, residual, width)
