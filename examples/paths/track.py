"""Tracking of the example paths on the twin, closed loop: the figures of issue 10.

For each chain (the default 3 modules, and 6), on the 40 mm square at 20 mm/s and the 30 mm
circle at 10 mm/s: the tip's distance to the timed reference, RMS and max over every control
cycle, (a) as the runtime follows it by default and (b) with the reference lead identified on
another path (``training_triangle.yaml``: the tip's lag behind the reference there); and the
circle streamed to ``command_pose`` at the task rate (50 Hz) against ``follow()``.

The twin runs a plant drawn from the profiles with ``--plant-seed`` (DESIGN 3.3a: the
controller side keeps the nominal profile and the calibrated model; ``-1``: the nominal twin).

Run: ``python examples/paths/track.py [--plant-seed 1] [--json]`` (minutes on the twin).
"""

from __future__ import annotations

import argparse
import json
from pathlib import Path

from pneutrunk.cascade.config import ChainConfig
from pneutrunk.cascade.runtime.runtime import Chain, RuntimeOptions
from pneutrunk.planners.path_file import load_path
from pneutrunk.planners.plan import plan
from pneutrunk.planners.tracking import stream, tracking_lag_s

HERE = Path(__file__).resolve().parent
EVALUATED = ("square_40mm.yaml", "circle_30mm.yaml")
TRAINING = "training_triangle.yaml"


def _planned(chain: Chain, spec):  # noqa: ANN001, ANN202
    period = chain.task_every * chain.control_period_s
    first = plan(spec, chain.resolver, chain.reference_tilts_rad, chain.stiffness_target_bar,
                 period)
    if not first.feasible:
        raise SystemExit(f"{spec.name}: refused: {first.infeasible.detail}")
    if first.approach is not None:
        chain.move_to(first.approach)
    again = plan(first.spec, chain.resolver, chain.reference_tilts_rad,
                 chain.stiffness_target_bar, period)
    if not again.feasible:
        raise SystemExit(f"{spec.name}: refused after the approach: {again.infeasible.detail}")
    return again


def _options(plant_seed: int, lead_s: float = 0.0) -> RuntimeOptions:
    return RuntimeOptions(reference_lead_s=lead_s,
                          plant_seed=None if plant_seed < 0 else plant_seed)


def follow(modules: int, name: str, plant_seed: int,
           lead_s: float = 0.0):  # noqa: ANN201 - a FollowOutcome
    """Follow one example path on a fresh twin chain."""
    options = _options(plant_seed, lead_s)
    with Chain(ChainConfig(name=f"chain_{modules}", module_count=modules),
               options=options) as chain:
        chain.home()
        planned = _planned(chain, load_path(HERE / name))
        return chain.follow(planned.reference)


def streamed(modules: int, name: str, plant_seed: int) -> tuple[float, float]:
    """Stream one example path to ``command_pose`` at the task rate on a fresh twin chain."""
    with Chain(ChainConfig(name=f"chain_{modules}", module_count=modules),
               options=_options(plant_seed)) as chain:
        chain.home()
        planned = _planned(chain, load_path(HERE / name))
        return stream(chain, planned.reference)


def main() -> None:
    """Measure and print the figures."""
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--json", action="store_true", help="print one JSON object")
    parser.add_argument("--modules", type=int, nargs="+", default=[3, 6])
    parser.add_argument("--plant-seed", type=int, default=1)
    args = parser.parse_args()
    seed = args.plant_seed
    rows = []
    for n in args.modules:
        lead = tracking_lag_s(follow(n, TRAINING, seed))
        for name in EVALUATED:
            plain, led = follow(n, name, seed), follow(n, name, seed, lead)
            row = {"modules": n, "path": name, "plant_seed": seed, "lead_s": round(lead, 3),
                   "rms_mm": round(plain.tracking_rms_mm, 3),
                   "max_mm": round(plain.tracking_max_mm, 3),
                   "rms_lead_mm": round(led.tracking_rms_mm, 3),
                   "max_lead_mm": round(led.tracking_max_mm, 3),
                   "peak_tip_speed_mm_s": round(plain.peak_tip_speed_mm_s, 2)}
            if name.startswith("circle"):
                rms, worst = streamed(n, name, seed)
                row.update(stream_rms_mm=round(rms, 3), stream_max_mm=round(worst, 3),
                           stream_over_follow=round(rms / plain.tracking_rms_mm, 3))
            rows.append(row)
            if not args.json:
                print(row, flush=True)
    if args.json:
        print(json.dumps(rows, indent=2))


if __name__ == "__main__":
    main()
