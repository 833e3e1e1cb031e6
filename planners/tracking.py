"""How a chain followed a timed reference: its lag, and the stream of goals ``command_pose`` gets.

- :func:`tracking_lag_s`: the delay of the tip behind the reference that best explains a
  :class:`~pneutrunk.cascade.runtime.runtime.FollowOutcome`'s trace (the same estimator as the
  paper's sine experiment, :func:`pneutrunk.modules.experiments.metrics.response_lag_s`). By
  default the runtime resolves every motion ahead by the lag its modules declare
  (``Chain.reference_lead``), so what this measures is the lag left over; with
  ``RuntimeOptions(reference_lead_s=0)`` it is the closed loop's own.
- :func:`stream`: send a timed reference to ``Chain.command_pose`` one goal per task tick, as a
  user streaming poses at the task rate would, and measure the tip against the reference
  the same way ``Chain.follow`` does.
"""

from __future__ import annotations

import numpy as np

from pneutrunk.cascade.runtime.runtime import Chain, FollowOutcome, TaskReference
from pneutrunk.modules.experiments.metrics import response_lag_s


def tracking_lag_s(outcome: FollowOutcome) -> float:
    """Delay of the tip behind the reference [s] (``rms(tip(t) - ref(t - L))`` least)."""
    return response_lag_s(outcome.time_s, outcome.reference_position_m, outcome.tip_position_m)


def stream(chain: Chain, reference: TaskReference) -> tuple[float, float]:
    """Stream ``reference`` to ``chain.command_pose`` at the task rate; the tip's tracking.

    At every task tick the goal of the reference at that time is commanded (nothing about
    later goals is known to the chain), then the loop runs one task period.

    Returns:
        ``(rms, max)`` of the tip's distance to the reference at every control cycle [mm].
    """
    chain.start()
    t0 = chain.time_s
    errors_m = []
    while chain.time_s - t0 < reference.duration_s - 1e-9:
        chain.command_pose(reference(chain.time_s - t0))
        for _ in range(chain.task_every):
            chain.step()
            errors_m.append(reference(chain.time_s - t0).position_error_m(chain.tip_pose()))
    errors = np.asarray(errors_m) * 1e3
    return float(np.sqrt(np.mean(errors ** 2))), float(errors.max(initial=0.0))


__all__ = ["stream", "tracking_lag_s"]
