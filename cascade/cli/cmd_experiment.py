"""``cascade experiment``: the paper's experiments on the module twin (DESIGN 3.7)."""

from __future__ import annotations

import argparse
import json
import time
from pathlib import Path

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
    parser.set_defaults(func=run_experiment)


def run_experiment(args: argparse.Namespace) -> int:
    """Run ``cascade experiment``."""
    from pneutrunk.modules.calibration.feedforward import FeedForwardModel, load_default_model
    from pneutrunk.modules.experiments import EXPERIMENTS, experiment
    from pneutrunk.modules.experiments.common import Setup
    from pneutrunk.modules.profile.parameters import get_profile

    profile = get_profile(args.profile)
    model = (FeedForwardModel.load(args.ff_model) if args.ff_model is not None
             else load_default_model(profile.name))
    setup = Setup(profile=profile, ff_model=model)
    names = list(EXPERIMENTS) if args.name == "all" else [args.name]
    weights = [EXPERIMENTS[n] for n in names]
    scale = 1000
    bar = progress_bar(scale, "experiment", enabled=not args.json)
    checks: dict[str, dict[str, bool]] = {}
    elapsed: dict[str, float] = {}
    done = 0.0
    start_all = time.perf_counter()
    for name, weight in zip(names, weights, strict=True):
        module = experiment(name)
        bar.set_description(name)
        base = done

        def progress(fraction: float, base: float = base, weight: float = weight) -> None:
            target = int(scale * (base + weight * min(max(fraction, 0.0), 1.0)) / sum(weights))
            if target > bar.n:
                bar.update(target - bar.n)  # update() throttles redraws, refresh() does not

        start = time.perf_counter()
        section = module.run(args.out, quick=args.quick, setup=setup, progress=progress)
        elapsed[name] = time.perf_counter() - start
        checks[name] = module.evaluate_checks(section)
        done += weight
    bar.close()
    total_s = time.perf_counter() - start_all
    info = {"experiments": names, "quick": args.quick, "elapsed_s": elapsed,
            "total_elapsed_s": total_s, "profile": profile.name,
            "ff_model_provenance": model.provenance, "checks": checks}
    args.out.mkdir(parents=True, exist_ok=True)
    (args.out / "run.json").write_text(json.dumps(info, indent=2) + "\n")
    if args.json:
        print_json(info)
        return 0
    rows = [(name, check, "yes" if ok else "NO") for name, c in checks.items()
            for check, ok in c.items()]
    print(format_table(("experiment", "check", "met"), rows))
    print(f"\nwrote {args.out}/ (tables, plots, summary.json, run.json) in {total_s:.1f} s")
    return 0
