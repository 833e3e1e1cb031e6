"""Tracking of the example paths on the twin, closed loop: the figures of issue 10.

For each chain (the default 3 modules, and 6), on the 40 mm square at 20 mm/s and the 30 mm
circle at 10 mm/s: the tip's distance to the timed reference, RMS and max over every control
cycle, (a) as the runtime follows it by default (resolved ahead by the lag the controllers
and the nominal profiles declare, ``Chain.reference_lead``) and (b) with no lead; and the
circle streamed to ``command_pose`` at the task rate (50 Hz) against ``follow()``. The
training path (``training_triangle.yaml``, on which the lead's mechanism was chosen) is
reported beside them with ``--training``.

The twin runs a plant drawn from the profiles with ``--plant-seed`` (DESIGN 3.3a: the
controller side keeps the nominal profile and the calibrated model; ``-1``: the nominal twin).

Run: ``python examples/paths/track.py [--plant-seed 1] [--json]`` (minutes on the twin).
"""

from __future__ import annotations

import argparse
import json
from pathlib import Path

from pneutrunk.cascade.config import ChainConfig
from pneutrunk.cascade.runtime.runtime import Chain, FollowOutcome, RuntimeOptions
from pneutrunk.planners.path_file import load_path
from pneutrunk.planners.plan import plan
from pneutrunk.planners.tracking import stream, tracking_lag_s

HERE = Path(__file__).resolve().parent
EVALUATED = ("square_40mm.yaml", "circle_30mm.yaml")
TRAINING = "training_triangle.yaml"
#: ``reference_lead_s`` that means the runtime's default: the lead the modules declare.
DECLARED = None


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


def _options(plant_seed: int, lead_s: float | None = DECLARED) -> RuntimeOptions:
    return RuntimeOptions(reference_lead_s=lead_s,
                          plant_seed=None if plant_seed < 0 else plant_seed)


def follow(modules: int, name: str, plant_seed: int,
           lead_s: float | None = DECLARED) -> tuple[FollowOutcome, float]:
    """Follow one example path on a fresh twin chain; the outcome and the lead used [s]."""
    options = _options(plant_seed, lead_s)
    with Chain(ChainConfig(name=f"chain_{modules}", module_count=modules),
               options=options) as chain:
        chain.home()
        planned = _planned(chain, load_path(HERE / name))
        return chain.follow(planned.reference), chain.reference_lead.lead_s


def streamed(modules: int, name: str, plant_seed: int) -> tuple[float, float]:
    """Stream one example path to ``command_pose`` at the task rate on a fresh twin chain."""
    with Chain(ChainConfig(name=f"chain_{modules}", module_count=modules),
               options=_options(plant_seed)) as chain:
        chain.home()
        planned = _planned(chain, load_path(HERE / name))
        return stream(chain, planned.reference)


def _row(modules: int, name: str, seed: int) -> dict:
    led, lead = follow(modules, name, seed)
    plain, _ = follow(modules, name, seed, 0.0)
    row = {"modules": modules, "path": name, "plant_seed": seed, "lead_s": round(lead, 3),
           "rms_mm": round(led.tracking_rms_mm, 3), "max_mm": round(led.tracking_max_mm, 3),
           "lag_s": round(tracking_lag_s(led), 3),
           "rms_no_lead_mm": round(plain.tracking_rms_mm, 3),
           "max_no_lead_mm": round(plain.tracking_max_mm, 3),
           "peak_tip_speed_mm_s": round(led.peak_tip_speed_mm_s, 2), "status": led.status}
    if name.startswith("circle"):
        rms, worst = streamed(modules, name, seed)
        row.update(stream_rms_mm=round(rms, 3), stream_max_mm=round(worst, 3),
                   stream_over_follow=round(rms / led.tracking_rms_mm, 3))
    return row


def main() -> None:
    """Measure and print the figures."""
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--json", action="store_true", help="print one JSON object")
    parser.add_argument("--modules", type=int, nargs="+", default=[3, 6])
    parser.add_argument("--plant-seed", type=int, default=1)
    parser.add_argument("--training", action="store_true",
                        help="also the training path the lead's mechanism was chosen on")
    parser.add_argument("--paths", nargs="+", default=None,
                        help="only these example paths (file names in examples/paths)")
    args = parser.parse_args()
    names = tuple(args.paths) if args.paths else ((TRAINING,) if args.training else ()) + EVALUATED
    rows = []
    for n in args.modules:
        for name in names:
            rows.append(_row(n, name, args.plant_seed))
            if not args.json:
                print(rows[-1], flush=True)
    if args.json:
        print(json.dumps(rows, indent=2))


if __name__ == "__main__":
    main()
