"""Tuning FFvI's expected-response time constant on scenarios that are never evaluated.

:attr:`~pneutrunk.modules.control.ffvi.FFvIConfig.response_time_s` is the time constant of
the response the feed-forward is expected to give on its own. It is identified here from
open-loop data, the feed-forward alone (no integral), as one would on a bench:

- on *tuning plants*: modules drawn with seeds :data:`TUNING_PLANT_SEEDS` (from 1000 on),
  never among the plants the experiments are evaluated on (``--plants N`` uses 0..N-1, a
  single run seed 0 unless told otherwise);
- at aggregate pressures :data:`TUNING_STIFFNESS_BAR` (5 and 11 bar): the evaluated
  experiments run at 9 bar (step, sine, gain) and hold (10, 5) deg or (0, 0) deg elsewhere;
- on steps between random tilts (seeded, :data:`TUNING_STEP_SEED`), none of them the
  experiments' (-8, 10) <-> (8, -10), (0, 0) -> (2, -2) or (0, 0) -> (3, -3) deg.

Each axis' response is fitted with ``A (1 - exp(-t/tau))``, its own end value ``A`` free
(the feed-forward alone leaves a residual, which is the integrator's job, not the lag's), by
least squares (:func:`scipy.optimize.least_squares`); ``tau`` is the median over all fits.
No acceptance threshold enters: the figure is what the fits say. ``cascade experiment tune``
runs it and says whether the shipped default agrees (the median rounded to 0.01 s).
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np
from scipy.optimize import least_squares

from pneutrunk.modules.experiments.common import Progress, Setup, scaled
from pneutrunk.modules.profile.parameters import ModuleProfile
from pneutrunk.modules.twin.plant import plant_profiles

TUNING_PLANT_SEEDS: tuple[int, ...] = (1000, 1001, 1002)
TUNING_STIFFNESS_BAR: tuple[float, ...] = (5.0, 11.0)
TUNING_STEP_SEED = 7
TUNING_STEPS = 4
#: Smallest change on an axis that is fitted [deg] (below it the sensor noise and the
#: bellows' creep dominate the normalised response).
MIN_FITTED_STEP_DEG = 3.0
#: Largest tilt of a step's ends [deg] (held at every tuning level).
MAX_TILT_DEG = 8.0
WARMUP_S = 4.0
RECORD_S = 3.0


@dataclass(frozen=True)
class ResponseTimeFit:
    """The identified time constant and the fits it comes from.

    Attributes:
        response_time_s: Median of the fitted time constants [s].
        fitted_s: Every fitted time constant [s].
        low_s: Smallest fitted time constant [s].
        high_s: Largest fitted time constant [s].
        plant_seeds: Seeds of the tuning plants.
        stiffness_bar: Aggregate pressures of the tuning runs [bar].
        steps_deg: The steps ``((from_x, from_y), (to_x, to_y))`` [deg].
    """

    response_time_s: float
    fitted_s: tuple[float, ...]
    low_s: float
    high_s: float
    plant_seeds: tuple[int, ...]
    stiffness_bar: tuple[float, ...]
    steps_deg: tuple[tuple[tuple[float, float], tuple[float, float]], ...]


def tuning_steps(count: int = TUNING_STEPS, seed: int = TUNING_STEP_SEED
                 ) -> tuple[tuple[tuple[float, float], tuple[float, float]], ...]:
    """Random steps between tilts within +-``MAX_TILT_DEG`` (each axis moves >= 3 deg)."""
    rng = np.random.default_rng(seed)
    steps = []
    while len(steps) < count:
        a, b = rng.uniform(-MAX_TILT_DEG, MAX_TILT_DEG, (2, 2)).round(1)
        if np.all(np.abs(b - a) >= MIN_FITTED_STEP_DEG):
            steps.append(((float(a[0]), float(a[1])), (float(b[0]), float(b[1]))))
    return tuple(steps)


def fit_time_constant_s(time_s: np.ndarray, response: np.ndarray, start: float) -> float:
    """``tau`` of ``start + A (1 - exp(-t/tau))`` fitted to a step response [s].

    The end value ``A`` is fitted too (started at the mean of the record's last half
    second), so a record that stops before the response has settled is not read as a
    faster one.
    """
    t = np.asarray(time_s, float) - float(time_s[0])
    y = np.asarray(response, float)
    final = float(np.mean(y[t >= t[-1] - 0.5])) - start

    def residual(x: np.ndarray) -> np.ndarray:
        return (y - start) / final - x[1] * (1.0 - np.exp(-t / math.exp(x[0])))

    fit = least_squares(residual, x0=[math.log(0.2), 1.0])
    return float(math.exp(fit.x[0]))


def identify_response_time(profile: ModuleProfile, setup: Setup | None = None,
                           progress: Progress | None = None,
                           plant_profile: ModuleProfile | None = None) -> ResponseTimeFit:
    """Fit the feed-forward's own response time on the tuning plants, levels and steps.

    Args:
        profile: The nominal profile (what the controller declares).
        setup: The controllers' side (feed-forward model); its ``plant`` is ignored.
        progress: Called with the fraction done.
        plant_profile: The profile the tuning plants are drawn around (default: ``profile``;
            an identified profile tunes for the plants it stands for).
    """
    base = setup or Setup(profile=profile)
    steps = tuning_steps()
    runs = [(seed, level, step) for seed in TUNING_PLANT_SEEDS for level in TUNING_STIFFNESS_BAR
            for step in steps]
    fitted = []
    for i, (seed, level, (start, end)) in enumerate(runs):
        plant = plant_profiles([plant_profile or profile], seed)[0]
        setup_i = Setup(profile=profile, ff_model=base.model(), loop=base.loop, seed=base.seed,
                        plant=plant)
        loop = setup_i.loop_for(setup_i.controller("ff", level), 900 + i)
        part = scaled(progress, i / len(runs), 1 / len(runs))
        loop.run(WARMUP_S, lambda t, s=start: s, progress=scaled(part, 0.0, 0.5))
        record = loop.run(RECORD_S, lambda t, e=end: e, progress=scaled(part, 0.5, 0.5))
        for axis in (0, 1):
            fitted.append(fit_time_constant_s(record.time_s, record.tilt_deg[:, axis],
                                              float(record.tilt_deg[0, axis])))
    values = tuple(fitted)
    return ResponseTimeFit(response_time_s=float(np.median(values)), fitted_s=values,
                           low_s=min(values), high_s=max(values),
                           plant_seeds=TUNING_PLANT_SEEDS, stiffness_bar=TUNING_STIFFNESS_BAR,
                           steps_deg=steps)
