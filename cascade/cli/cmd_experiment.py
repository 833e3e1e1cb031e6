"""``cascade experiment``: the paper's experiments on the module twin (DESIGN 3.7)."""

from __future__ import annotations

import argparse
import json
import time
from pathlib import Path

from pneutrunk.cascade.cli import Subcommands
from pneutrunk.cascade.cli.output import format_table, print_json, progress_bar

CHOICES = ("step", "sine", "stiffness", "load", "gain", "all", "tune")
#: Seed of the plant a run uses unless told otherwise (DESIGN 3.3a: never the nominal twin).
DEFAULT_PLANT_SEED = 0


def register(subparsers: Subcommands) -> None:
    """Add ``experiment``."""
    parser = subparsers.add_parser(
        "experiment", help="reproduce the paper's experiments on the module twin",
        description="Run FFvI and its baselines on a module twin and write, per "
                    "experiment, a Markdown and CSV table (paper figures beside ours, and "
                    "where the paper's claim is not reproduced), PNG plots, and its section "
                    "of OUT/summary.json. The twin is a plant drawn around the profile "
                    "(--plant-seed); the controllers keep the nominal profile and the shipped "
                    "model. 'tune' re-derives FFvI's response_time_s on tuning plants and "
                    "levels that are never evaluated.")
    parser.add_argument("name", choices=CHOICES,
                        help="experiment to run ('all': every one; 'tune': identify FFvI's "
                             "response time)")
    parser.add_argument("--out", type=Path, default=Path("experiment-results"),
                        help="output directory (default: ./experiment-results)")
    parser.add_argument("--quick", action="store_true",
                        help="short runs (seconds; for tests, figures not meaningful)")
    parser.add_argument("--ff-model", type=Path, default=None,
                        help="feed-forward model JSON (default: the shipped model)")
    parser.add_argument("--profile", default="pneutrunk",
                        help="module profile the controllers declare (with its shipped model)")
    parser.add_argument("--plant-profile", default=None,
                        help="profile the plants are drawn around, e.g. an identified one "
                             "such as pneutrunk_table5 (default: --profile)")
    parser.add_argument("--json", action="store_true", help="print the checks as one JSON object")
    parser.add_argument("--strict", action="store_true",
                        help="exit 1 when a check is not met (on any plant)")
    parser.add_argument("--jobs", type=int, default=1,
                        help="with --plants: run this many plants at once, each in its own "
                             "process [processes]")
    plants = parser.add_mutually_exclusive_group()
    plants.add_argument("--plant-seed", type=int, default=DEFAULT_PLANT_SEED,
                        help="run on the plant drawn with this seed (default: 0) from the "
                             "plant profile (each "
                             "parameter within its documented spread, "
                             "pneutrunk.modules.twin.plant)")
    plants.add_argument("--plants", type=int, default=None,
                        help="run on this many plants (seeds 0..N-1, each in OUT/plant_K/) "
                             "and report the median and worst of the headline figures, FFvI "
                             "against its baseline (OUT/plants.md, OUT/plants.json) [plants]")
    plants.add_argument("--nominal-plant", action="store_true",
                        help="run on the plant profile itself, undrawn (without "
                             "--plant-profile: the controllers' own model, not an honest "
                             "plant, DESIGN 3.3a)")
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


def _plant_run(args: argparse.Namespace, profile_name: str, model_json: dict, seed: int,
               name: str) -> tuple[dict, dict, dict]:
    """One experiment on one plant of ``--plants`` (a ``--jobs`` worker: no progress bar)."""
    from pneutrunk.modules.calibration.feedforward import FeedForwardModel
    from pneutrunk.modules.experiments.common import Setup
    from pneutrunk.modules.profile.parameters import get_profile
    from pneutrunk.modules.twin.plant import plant_profiles

    profile = get_profile(profile_name)
    base = get_profile(args.plant_profile or profile_name)
    setup = Setup(profile=profile, ff_model=FeedForwardModel.from_dict(model_json),
                  plant=plant_profiles([base], seed)[0])
    quiet = argparse.Namespace(**{**vars(args), "json": True})
    return _run_once(quiet, setup, args.out / f"plant_{seed}", [name], f"plant {seed}")


def _plants_in_parallel(args: argparse.Namespace, profile, model, seeds: list[int],
                        names: list[str]) -> dict[tuple[int, str], tuple]:
    """Every experiment on every plant of ``--plants`` over ``--jobs`` processes.

    The cheapest experiments are queued first, on every plant, and ``plants.md`` is
    rewritten as they finish, so a run stopped early has them on all plants. Returns
    ``(seed, experiment) -> (checks, sections, elapsed)``.
    """
    import multiprocessing
    from concurrent.futures import ProcessPoolExecutor, as_completed

    from pneutrunk.modules.experiments import EXPERIMENTS

    tasks = [(seed, name) for name in sorted(names, key=lambda n: EXPERIMENTS[n])
             for seed in seeds]
    bar = progress_bar(len(tasks), "plants x experiments", enabled=not args.json)
    worker_args = argparse.Namespace(**{k: v for k, v in vars(args).items() if k != "func"})
    done: dict[tuple[int, str], tuple[dict, dict, dict]] = {}
    # spawn: a fresh interpreter per worker (no forked Numba/Pinocchio state).
    with ProcessPoolExecutor(max_workers=args.jobs,
                             mp_context=multiprocessing.get_context("spawn")) as pool:
        futures = {pool.submit(_plant_run, worker_args, profile.name, model.to_dict(), seed,
                               name): (seed, name) for seed, name in tasks}
        for future in as_completed(futures):
            done[futures[future]] = future.result()
            bar.update(1)
            if len(done) < len(tasks):  # what has finished so far, should the run stop
                _write_plants_report(args, profile, model, names, seeds, done,
                                     partial=True)
    bar.close()
    return done


def _write_plants_report(args: argparse.Namespace, profile, model, names: list[str],
                         seeds: list[int], done: dict[tuple[int, str], tuple],
                         partial: bool = False, total_s: float | None = None) -> dict:
    """Write ``plants.json`` and ``plants.md`` from the (seed, experiment) runs done.

    Each experiment is summarised over the plants it has finished on (all of them unless
    ``partial``); returns the ``plants.json`` content.
    """
    from pneutrunk.modules.experiments.over_plants import all_figures, robustness_rows
    from pneutrunk.modules.experiments.report import jsonable

    robustness, met, figures, plants_of, claims = [], {}, {}, {}, set()
    for name in names:
        finished = [seed for seed in seeds if (seed, name) in done]
        if not finished:
            continue
        plants_of[name] = finished
        checks = [done[seed, name][0][name] for seed in finished]
        sections = [done[seed, name][1][name] for seed in finished]
        robustness += robustness_rows(name, sections)
        met.update({f"{name}.{check}": sum(bool(c[check]) for c in checks)
                    for check in checks[0]})
        figures[name] = all_figures(sections)
        claims |= {line for c in checks for line in _not_reproduced({name: c})}
    info = {"experiments": names, "quick": args.quick, "plants": len(seeds),
            "plant_seeds": seeds, "partial": partial, "finished_plants": plants_of,
            "total_elapsed_s": total_s, "profile": profile.name,
            "plant_profile": args.plant_profile or profile.name,
            "ff_model_provenance": model.provenance, "checks_met_on_plants": met,
            "robustness": jsonable([vars(row) for row in robustness]),
            "not_reproduced_on_some_plant": sorted(claims), "figures_over_plants": figures}
    args.out.mkdir(parents=True, exist_ok=True)
    (args.out / "plants.json").write_text(json.dumps(info, indent=2) + "\n")
    counts = {key: (count, len(plants_of[key.split(".", 1)[0]])) for key, count in met.items()}
    (args.out / "plants.md").write_text(_plants_markdown(robustness, counts, len(seeds),
                                                         args.plant_profile or profile.name,
                                                         partial))
    return info


def _not_reproduced(checks: dict[str, dict[str, bool]]) -> list[str]:
    """The paper's claims behind the failed checks, one line each."""
    from pneutrunk.modules.experiments import experiment
    from pneutrunk.modules.experiments.report import not_reproduced

    return [f"{name}: {line}" for name, c in checks.items()
            for line in not_reproduced(c, experiment(name).CLAIMS)]


def _plants_markdown(rows: list, met: dict[str, tuple[int, int]], plants: int, profile: str,
                     partial: bool = False) -> str:
    """``plants.md``: the robustness table and the checks met per plant."""
    state = (" (PARTIAL: the run has not finished; each figure is over the plants in the "
             "'plants' column)" if partial else "")
    lines = [f"# Robustness over {plants} plants{state}", "",
             f"Plants drawn around '{profile}' with seeds 0..{plants - 1} "
             "(pneutrunk.modules.twin.plant); the controllers run on the nominal profile and "
             "the shipped feed-forward model, never the plant's parameters. Worst = largest "
             "over the plants (inf: some plant never settled in the window).", "",
             "| experiment | figure | controller | median | worst | plants |",
             "|---|---|---|---|---|---|"]
    lines += [f"| {r.experiment} | {r.figure} | {r.controller} | {r.median:.3f} | "
              f"{r.worst:.3f} | {r.plants} |" for r in rows]
    lines += ["", "| check | met on plants |", "|---|---|"]
    lines += [f"| {key} | {count}/{of} |" for key, (count, of) in met.items()]
    return "\n".join(lines) + "\n"


def _tune(args: argparse.Namespace, profile, model, plant_base) -> int:
    """``cascade experiment tune``: FFvI's response time from the tuning scenarios."""
    from pneutrunk.modules.control import FFvIConfig
    from pneutrunk.modules.experiments.common import Setup
    from pneutrunk.modules.experiments.report import jsonable
    from pneutrunk.modules.experiments.tuning import identify_response_time

    bar = progress_bar(1000, "tune", enabled=not args.json)

    def progress(fraction: float) -> None:
        target = int(1000 * min(max(fraction, 0.0), 1.0))
        if target > bar.n:
            bar.update(target - bar.n)

    fit = identify_response_time(profile, Setup(profile=profile, ff_model=model), progress,
                                 plant_base)
    bar.close()
    shipped = FFvIConfig().response_time_s
    # The default is the median rounded to 0.01 s; more digits than that the spread of the
    # fits (0.07-0.28 s in session 4) does not support.
    agrees = shipped is not None and abs(shipped - round(fit.response_time_s, 2)) < 1e-9
    info = jsonable({"plant_profile": plant_base.name,
                     "response_time_s": fit.response_time_s, "low_s": fit.low_s,
                     "high_s": fit.high_s, "fits": len(fit.fitted_s),
                     "fitted_s": list(fit.fitted_s), "plant_seeds": list(fit.plant_seeds),
                     "stiffness_bar": list(fit.stiffness_bar),
                     "steps_deg": [list(map(list, s)) for s in fit.steps_deg],
                     "shipped_default_s": shipped, "shipped_default_agrees": agrees})
    args.out.mkdir(parents=True, exist_ok=True)
    (args.out / "tuning.json").write_text(json.dumps(info, indent=2) + "\n")
    if args.json:
        print_json(info)
    else:
        print(f"response_time_s: median {fit.response_time_s:.3f} s of {len(fit.fitted_s)} "
              f"first-order fits ({fit.low_s:.3f}-{fit.high_s:.3f} s), feed-forward alone on "
              f"tuning plants {', '.join(map(str, fit.plant_seeds))} drawn around "
              f"'{plant_base.name}' at "
              f"{', '.join(f'{v:g}' for v in fit.stiffness_bar)} bar")
        print(f"shipped FFvIConfig.response_time_s = {shipped}: "
              f"{'agrees' if agrees else 'DIFFERS'} (median rounded to 0.01 s)")
    return 1 if (args.strict and not agrees) else 0


def run_experiment(args: argparse.Namespace) -> int:
    """Run ``cascade experiment``."""
    from pneutrunk.modules.calibration.feedforward import FeedForwardModel, load_default_model
    from pneutrunk.modules.errors import InvalidInputError
    from pneutrunk.modules.experiments import EXPERIMENTS
    from pneutrunk.modules.experiments.common import Setup
    from pneutrunk.modules.experiments.over_plants import robustness_rows
    from pneutrunk.modules.profile.parameters import get_profile
    from pneutrunk.modules.twin.plant import plant_profiles

    profile = get_profile(args.profile)
    plant_base = get_profile(args.plant_profile or args.profile)
    model = (FeedForwardModel.load(args.ff_model) if args.ff_model is not None
             else load_default_model(profile.name))
    if args.name == "tune":
        return _tune(args, profile, model, plant_base)
    names = list(EXPERIMENTS) if args.name == "all" else [args.name]
    if args.plants is not None and args.plants < 1:
        raise InvalidInputError("--plants", f"must be >= 1, got {args.plants}")
    if args.jobs < 1:
        raise InvalidInputError("--jobs", f"must be >= 1, got {args.jobs}")
    seeds: list[int | None]
    if args.plants is not None:
        seeds = list(range(args.plants))
    else:
        seeds = [None if args.nominal_plant else args.plant_seed]
    start_all = time.perf_counter()
    if args.plants is not None:
        if args.jobs > 1:
            done = _plants_in_parallel(args, profile, model, seeds, names)  # type: ignore[arg-type]
        else:
            done = {}
            for seed in seeds:
                setup = Setup(profile=profile, ff_model=model,
                              plant=plant_profiles([plant_base], seed)[0])
                checks, sections, elapsed = _run_once(args, setup, args.out / f"plant_{seed}",
                                                      names, f"plant {seed}")
                for name in names:
                    done[seed, name] = ({name: checks[name]}, {name: sections[name]},
                                        {name: elapsed[name]})
                if seed != seeds[-1]:
                    _write_plants_report(args, profile, model, names, seeds, done, partial=True)
        total_s = time.perf_counter() - start_all
        info = _write_plants_report(args, profile, model, names, seeds, done,  # type: ignore[arg-type]
                                    total_s=total_s)
        met = info["checks_met_on_plants"]
        robustness = [r for name in names
                      for r in robustness_rows(name, [done[seed, name][1][name]
                                                      for seed in seeds])]
        rows = [(*key.split(".", 1), f"{count}/{len(seeds)}") for key, count in met.items()]
        failed = any(count < len(seeds) for count in met.values())
        claims = info["not_reproduced_on_some_plant"]
    else:
        seed = seeds[0]
        # --nominal-plant: the plant profile itself, undrawn (with --profile alone, the
        # controllers' own model).
        plant = plant_base if seed is None else plant_profiles([plant_base], seed)[0]
        checks, _, elapsed = _run_once(args, Setup(profile=profile, ff_model=model, plant=plant),
                                       args.out, names, "experiment")
        total_s = time.perf_counter() - start_all
        info = {"experiments": names, "quick": args.quick, "elapsed_s": elapsed,
                "total_elapsed_s": total_s, "profile": profile.name,
                "plant_profile": plant_base.name, "plant_seed": seed,
                "ff_model_provenance": model.provenance, "checks": checks,
                "not_reproduced": _not_reproduced(checks)}
        args.out.mkdir(parents=True, exist_ok=True)
        (args.out / "run.json").write_text(json.dumps(info, indent=2) + "\n")
        rows = [(name, check, "yes" if ok else "NO") for name, c in checks.items()
                for check, ok in c.items()]
        failed = not all(ok for c in checks.values() for ok in c.values())
        claims = info["not_reproduced"]
    if seeds == [None]:
        plant_text = ("the nominal profile (the controllers' own model)"
                      if plant_base.name == profile.name else f"profile '{plant_base.name}'")
    else:
        plant_text = (f"plant(s) drawn around '{plant_base.name}', seed(s) {seeds[0]}"
                      + (f"..{seeds[-1]}" if len(seeds) > 1 else ""))
    if args.json:
        print_json(info)
    else:
        if args.plants is not None:
            print(format_table(("experiment", "figure", "controller", "median", "worst"),
                               [(r.experiment, r.figure, r.controller, r.median, r.worst)
                                for r in robustness]))
            print()
        print(format_table(("experiment", "check", "met"), rows))
        for line in claims:
            print(line)
        where = "run.json" if args.plants is None else "plants.md, plants.json, plant_K/"
        print(f"\nran on {plant_text}; wrote {args.out}/ (tables, plots, summary.json, "
              f"{where}) in {total_s:.1f} s")
    return 1 if (args.strict and failed) else 0
