"""``cascade experiment``: the paper's experiments on the module twin (DESIGN 3.7)."""

from __future__ import annotations

import argparse
import json
import math
import time
from pathlib import Path

import numpy as np

from pneutrunk.cascade.cli import Subcommands
from pneutrunk.cascade.cli.output import format_table, print_json, progress_bar

CHOICES = ("step", "sine", "stiffness", "load", "gain", "all")


def register(subparsers: Subcommands) -> None:
    """Add ``experiment``."""
    parser = subparsers.add_parser(
        "experiment", help="reproduce the paper's experiments on the module twin",
        description="Run FFvI and its baselines on the module twin and write, per "
                    "experiment, a Markdown and CSV table (paper figures beside ours), PNG "
                    "plots, and its section of OUT/summary.json.")
    parser.add_argument("name", choices=CHOICES, help="experiment to run ('all': every one)")
    parser.add_argument("--out", type=Path, default=Path("experiment-results"),
                        help="output directory (default: ./experiment-results)")
    parser.add_argument("--quick", action="store_true",
                        help="short runs (seconds; for tests, figures not meaningful)")
    parser.add_argument("--ff-model", type=Path, default=None,
                        help="feed-forward model JSON (default: the shipped model)")
    parser.add_argument("--profile", default="pneutrunk", help="module profile name")
    parser.add_argument("--json", action="store_true", help="print the checks as one JSON object")
    parser.add_argument("--strict", action="store_true",
                        help="exit 1 when a check is not met (on any plant)")
    plants = parser.add_mutually_exclusive_group()
    plants.add_argument("--plant-seed", type=int, default=None,
                        help="run on a plant drawn with this seed from the profile (each "
                             "parameter within its documented spread, "
                             "pneutrunk.modules.twin.plant); the controllers keep the "
                             "nominal profile and the shipped model")
    plants.add_argument("--plants", type=int, default=None,
                        help="run on this many plants (seeds 0..N-1, each in OUT/plant_K/) "
                             "and report every figure's median and range over them "
                             "[plants]")
    parser.set_defaults(func=run_experiment)


def _run_once(args: argparse.Namespace, setup, out_dir: Path, names: list[str],
              label: str) -> tuple[dict, dict, dict]:
    """Every experiment of ``names`` on one setup; returns checks, sections and timings."""
    from pneutrunk.modules.experiments import EXPERIMENTS, experiment

    weights = [EXPERIMENTS[n] for n in names]
    scale = 1000
    bar = progress_bar(scale, label, enabled=not args.json)
    checks: dict[str, dict[str, bool]] = {}
    sections: dict[str, dict] = {}
    elapsed: dict[str, float] = {}
    done = 0.0
    for name, weight in zip(names, weights, strict=True):
        module = experiment(name)
        bar.set_description(f"{label} {name}".strip())
        base = done

        def progress(fraction: float, base: float = base, weight: float = weight) -> None:
            target = int(scale * (base + weight * min(max(fraction, 0.0), 1.0)) / sum(weights))
            if target > bar.n:
                bar.update(target - bar.n)  # update() throttles redraws, refresh() does not

        start = time.perf_counter()
        sections[name] = module.run(out_dir, quick=args.quick, setup=setup, progress=progress)
        elapsed[name] = time.perf_counter() - start
        checks[name] = module.evaluate_checks(sections[name])
        done += weight
    bar.close()
    return checks, sections, elapsed


def _numbers(value: object, prefix: str = "") -> dict[str, float]:
    """Every finite number of a (nested) summary section by its dotted path."""
    out: dict[str, float] = {}
    if isinstance(value, dict):
        for key, item in value.items():
            out.update(_numbers(item, f"{prefix}.{key}" if prefix else str(key)))
    elif isinstance(value, list | tuple):
        for i, item in enumerate(value):
            out.update(_numbers(item, f"{prefix}[{i}]"))
    elif isinstance(value, int | float) and not isinstance(value, bool) and math.isfinite(value):
        out[prefix] = float(value)
    return out


def _over_plants(per_plant: list[dict]) -> dict[str, dict[str, float]]:
    """Median, min and max of every figure present on every plant."""
    keys = set(per_plant[0])
    for figures in per_plant[1:]:
        keys &= set(figures)
    return {k: {"median": float(np.median([f[k] for f in per_plant])),
                "min": float(min(f[k] for f in per_plant)),
                "max": float(max(f[k] for f in per_plant))} for k in sorted(keys)}


def run_experiment(args: argparse.Namespace) -> int:
    """Run ``cascade experiment``."""
    from pneutrunk.modules.calibration.feedforward import FeedForwardModel, load_default_model
    from pneutrunk.modules.errors import InvalidInputError
    from pneutrunk.modules.experiments import EXPERIMENTS
    from pneutrunk.modules.experiments.common import Setup
    from pneutrunk.modules.profile.parameters import get_profile
    from pneutrunk.modules.twin.plant import plant_profiles

    profile = get_profile(args.profile)
    model = (FeedForwardModel.load(args.ff_model) if args.ff_model is not None
             else load_default_model(profile.name))
    names = list(EXPERIMENTS) if args.name == "all" else [args.name]
    if args.plants is not None and args.plants < 1:
        raise InvalidInputError("--plants", f"must be >= 1, got {args.plants}")
    seeds: list[int | None] = ([args.plant_seed] if args.plants is None
                               else list(range(args.plants)))
    start_all = time.perf_counter()
    runs = []
    for seed in seeds:
        plant = None if seed is None else plant_profiles([profile], seed)[0]
        setup = Setup(profile=profile, ff_model=model, plant=plant)
        out_dir = args.out if args.plants is None else args.out / f"plant_{seed}"
        label = "experiment" if args.plants is None else f"plant {seed}"
        runs.append((seed, out_dir, *_run_once(args, setup, out_dir, names, label)))
    total_s = time.perf_counter() - start_all
    args.out.mkdir(parents=True, exist_ok=True)
    if args.plants is None:
        seed, _, checks, _, elapsed = runs[0]
        info = {"experiments": names, "quick": args.quick, "elapsed_s": elapsed,
                "total_elapsed_s": total_s, "profile": profile.name, "plant_seed": seed,
                "ff_model_provenance": model.provenance, "checks": checks}
        (args.out / "run.json").write_text(json.dumps(info, indent=2) + "\n")
        rows = [(name, check, "yes" if ok else "NO") for name, c in checks.items()
                for check, ok in c.items()]
        failed = not all(ok for c in checks.values() for ok in c.values())
    else:
        met = {f"{name}.{check}": sum(bool(r[2][name][check]) for r in runs)
               for name in names for check in runs[0][2][name]}
        figures = {name: _over_plants([_numbers(r[3][name]) for r in runs]) for name in names}
        info = {"experiments": names, "quick": args.quick, "plants": len(runs),
                "plant_seeds": [r[0] for r in runs], "total_elapsed_s": total_s,
                "profile": profile.name, "ff_model_provenance": model.provenance,
                "checks_met_on_plants": met, "figures_over_plants": figures}
        (args.out / "plants.json").write_text(json.dumps(info, indent=2) + "\n")
        rows = [(*key.split(".", 1), f"{count}/{len(runs)}") for key, count in met.items()]
        failed = any(count < len(runs) for count in met.values())
    if args.json:
        print_json(info)
    else:
        print(format_table(("experiment", "check", "met"), rows))
        where = "run.json" if args.plants is None else "plants.json, plant_K/"
        print(f"\nwrote {args.out}/ (tables, plots, summary.json, {where}) in {total_s:.1f} s")
    return 1 if (args.strict and failed) else 0
