"""How far ahead of the chain time the run loop resolves a motion: the modules' declared lag.

A module follows a moving tilt reference late, and the tip of a chain with it. The delay is
known on the controller side (DESIGN 3.3a: from what the controllers and the nominal
profiles declare, never from the plant):

- the run loop's I/O model: a command reaches the regulators one control cycle later
  (:mod:`pneutrunk.modules.hardware.output_latch`), plus the regulator's declared dead time;
- the response the module's FFvI controller expects its feed-forward to give, a first-order
  lag of ``FFvIConfig.response_time_s``: its integrator works against that expected
  response, so the lag is by design left uncorrected while tracking (the controller's
  docstring, "sine lag = tau");
- where the module's own response is slower than that and its integrator too weak to make
  up the difference (the loaded base of a long chain: its integral gain is scaled by
  ``sqrt(I_alone / I_k)``), the lag of the feed-forward alone: the regulators' (the mean of
  the fill and exhaust time constants: a tilt fills one side and exhausts the other) plus
  the joint's mechanical lag ``c / k`` (sway and joint damping over the tilt stiffness the
  gravity gradient leaves), the ramp lag of a damped spring.

The chain's lead is the largest module's, in whole task periods (the targets of a task
tick hold for one period, and the planned references store their goals on that grid, so a
tick only looks its goal up). The tip's lag is dominated by the base modules: they move the
longest lever. Per-module leads (each module's tilt extrapolated by its own lag, identified
on the plant) were tried on the 6-module training path
(``examples/paths/training_triangle.yaml``, plant seed 1) and did worse than the one lead:
tip RMS 2.32 mm against 1.94 mm (the modules' lags are coupled through the chain's dynamics).
Per-module leads from the declared lags (0.45 s for the base, 0.27 s, 0.2 s above; each
module's targets taken from the tick that resolved the path that much ahead) did worse too:
2.17 mm against 1.91 mm on the same training path.

What the one lead leaves on the 6-module chain is not lag but the base module's tilt error
while it moves: taking each module's measured tilt in turn into the planned tilts, the base
alone puts 1.46 mm RMS of the tip's 1.92 mm off the training triangle (1.71 of 2.41 mm on the
40 mm square), most of it an error that grows with the base's tilt change (about 10 % of it:
its feed-forward and load compensation overshoot the tilt and its weak integrator catches
up only when the motion stops), the same on the nominal plant (1.49 mm) as on plant seed 1.
No timing of the reference removes it; feedback of the tip error does (an integral of the
measured tilts' tool position against the reference on every goal, 1/s: training triangle
1.93 -> 1.63 mm, the 6-module square 2.41 -> 2.08 mm), but it was not kept: a 20 mm line
after an approach tracked worse with it (1.43 -> 2.22 mm) and it needs its own handling of
``command_pose`` streams (whose goals are already extrapolated by the lead).
"""

from __future__ import annotations

import math
from collections.abc import Sequence
from dataclasses import dataclass

import numpy as np

from pneutrunk.modules.profile.parameters import ModuleProfile


@dataclass(frozen=True)
class ReferenceLead:
    """The lead of a chain and where it comes from.

    Attributes:
        module_lag_s: ``(N,)`` each module's expected lag behind a moving reference [s].
        lead_s: The chain's lead: the largest lag in whole task periods [s].
    """

    module_lag_s: np.ndarray
    lead_s: float


def module_lags_s(profiles: Sequence[ModuleProfile],
                  response_time_s: Sequence[float | None], damping_nm_s_per_rad: np.ndarray,
                  tilt_stiffness_nm_per_rad: np.ndarray, control_period_s: float) -> np.ndarray:
    """Each module's expected lag behind a moving tilt reference ``(N,)`` [s].

    Args:
        profiles: The modules' declared (nominal) profiles, base to tip.
        response_time_s: Each FFvI's expected-response time constant [s] (``None``: the
            controller integrates the raw reference error, no lag by design).
        damping_nm_s_per_rad: ``(N,)`` the sway damping the runtime adds [N m s/rad].
        tilt_stiffness_nm_per_rad: ``(N,)`` tilt stiffness with the gravity gradient of the
            chain above [N m/rad] (nominal chain and models).
        control_period_s: The control period: the I/O model's one cycle [s].
    """
    lags = np.empty(len(profiles))
    for k, profile in enumerate(profiles):
        regulator = profile.regulator
        dead_s = regulator.dead_time_s      # Table 5's transport delay (0 by default)
        regulator_s = 0.5 * (regulator.fill_time_constant_s + regulator.exhaust_time_constant_s)
        damping = float(damping_nm_s_per_rad[k]) + profile.joint_damping_nm_s_per_rad
        stiffness = float(tilt_stiffness_nm_per_rad[k])
        mechanical_s = damping / stiffness if stiffness > 0.0 else math.inf
        expected = response_time_s[k]
        own_s = regulator_s + mechanical_s
        lags[k] = control_period_s + dead_s + (own_s if expected is None else max(expected, own_s))
    return lags


def reference_lead(module_lag_s: np.ndarray, task_period_s: float) -> ReferenceLead:
    """The chain's lead from its modules' lags (the largest, rounded to task periods)."""
    lags = np.asarray(module_lag_s, dtype=float)
    worst = float(lags.max(initial=0.0))
    if not math.isfinite(worst):
        worst = 0.0     # a module that cannot stand is refused at load; no lead then
    periods = round(worst / task_period_s)
    return ReferenceLead(lags, periods * task_period_s)


__all__ = ["ReferenceLead", "module_lags_s", "reference_lead"]
