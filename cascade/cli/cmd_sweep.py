"""``cascade sweep``: the calibration sweep -> point-cloud CSV.

Two forms:

* ``cascade sweep --config CHAIN.yaml --module K -o cloud.csv``: the sweep on a rig, through
  module K's configured adapter (the ``sim`` twin, or a PLC over OPC UA / UDP) and its safety
  layer: a safe ramp between points, settle, the mean and spread of M readings, vent and stop
  on any fault, one fsynced row per point and a manifest beside the cloud; ``--resume``
  continues an interrupted sweep (:mod:`pneutrunk.modules.calibration.rig_sweep`). The other
  modules of the chain hold a third of their stiffness on every bellows.
* ``cascade sweep --profile NAME -o cloud.csv``: the quasi-static twin sweep of a profile (no
  dynamics, no adapter; :mod:`pneutrunk.modules.calibration.sweep`).
"""

from __future__ import annotations

import argparse
import sys
import time
from collections.abc import Callable
from pathlib import Path

import numpy as np

from pneutrunk.cascade.cli import Subcommands
from pneutrunk.cascade.cli.output import print_json, progress_bar

#: The paper's grid as the lab ran it: 17 levels per bellows, 0-4.8 bar (4913 points).
RIG_STEP_BAR = 0.3
RIG_MAX_BAR = 4.8
EXIT_FAULT = 1
EXIT_INTERRUPTED = 130


def register(subparsers: Subcommands) -> None:
    """Add ``sweep``."""
    from pneutrunk.modules.calibration.rig_sweep import MeasurementPlan

    d = MeasurementPlan()
    parser = subparsers.add_parser(
        "sweep", help="sweep a module over the pressure grid and write a point cloud",
        description="With --config and --module: the sweep through the module's configured "
                    "adapter (resumable, one fsynced row per point). Without: the "
                    "quasi-static twin sweep of --profile.")
    parser.add_argument("--config", help="chain YAML: sweep one of its modules on its adapter")
    parser.add_argument("--module", type=int,
                        help="module of --config to sweep [1-based module number]")
    parser.add_argument("--resume", action="store_true",
                        help="continue the sweep recorded in --output (its manifest must match)")
    parser.add_argument("--profile", default="pneutrunk",
                        help="module profile of the quasi-static twin sweep (without --config)")
    parser.add_argument("--step-bar", type=float, default=None,
                        help=f"pressure step per bellows [bar] (default: {RIG_STEP_BAR:g} with "
                             "--config, the paper's grid as the lab ran it; 0.2 otherwise)")
    parser.add_argument("--max-bar", type=float, default=None,
                        help=f"highest pressure of the grid [bar] (default: {RIG_MAX_BAR:g} "
                             "with --config; the profile's working maximum otherwise)")
    parser.add_argument("--settle-s", type=float, default=d.settle_min_s,
                        help="shortest wait at a point before the settle test [s]")
    parser.add_argument("--settle-tolerance-deg", type=float, default=d.settle_tolerance_deg,
                        help="settled when the mean tilt of one window moved less than this "
                             "against the previous window [deg]")
    parser.add_argument("--settle-window-s", type=float, default=d.settle_window_s,
                        help="length of the settle test's windows [s]")
    parser.add_argument("--settle-timeout-s", type=float, default=d.settle_timeout_s,
                        help="longest wait; the point is recorded with settled=0 [s]")
    parser.add_argument("--samples", type=int, default=d.samples,
                        help="readings averaged per point (M) [readings]")
    parser.add_argument("--ramp-bar-per-s", type=float, default=d.ramp_rate_bar_per_s,
                        help="largest command rate between points [bar/s]")
    parser.add_argument("--seed", type=int, default=0, help="seed of the sensor noise (twin)")
    parser.add_argument("-o", "--output", required=True,
                        help="point-cloud CSV (first columns alpha_x_deg,alpha_y_deg,p1_bar,"
                             "p2_bar,p3_bar)")
    parser.add_argument("--json", action="store_true", help="print a JSON summary")
    parser.set_defaults(func=run_sweep)


def run_sweep(args: argparse.Namespace) -> int:
    """Run ``cascade sweep``."""
    if args.config is None:
        if args.module is not None or args.resume:
            from pneutrunk.cascade.errors import CascadeError

            raise CascadeError("--module and --resume need --config CHAIN.yaml")
        return _twin_sweep(args)
    return _rig_sweep(args)


def _twin_sweep(args: argparse.Namespace) -> int:
    from pneutrunk.modules.calibration.sweep import pressure_grid, sweep_twin
    from pneutrunk.modules.profile.parameters import get_profile

    profile = get_profile(args.profile)
    step = 0.2 if args.step_bar is None else args.step_bar
    total = pressure_grid(step, profile.pressure_max_bar).shape[0]
    bar = progress_bar(total, "sweep", enabled=not args.json)

    def progress(done: int, total: int) -> None:
        bar.n = done
        bar.refresh()

    result = sweep_twin(profile, step, args.seed, progress)
    bar.close()
    result.cloud.save_csv(args.output)
    summary = {"output": args.output, "points": result.cloud.size, "profile": profile.name,
               "step_bar": result.step_bar, "seed": result.seed,
               "max_residual_nm": result.max_residual_nm}
    if args.json:
        print_json(summary)
    else:
        print(f"wrote {result.cloud.size} points of profile '{profile.name}' "
              f"(step {result.step_bar:g} bar) to {args.output}")
    return 0


def _rig_sweep(args: argparse.Namespace) -> int:
    from pneutrunk.cascade.config import load_config
    from pneutrunk.cascade.errors import CascadeError
    from pneutrunk.modules.calibration.regression import profile_hash
    from pneutrunk.modules.calibration.rig_sweep import (
        POINT_ORDER,
        CloudLog,
        MeasurementPlan,
        SweepFaultError,
        SweepFingerprint,
        SweepInterruptedError,
        check_manifest,
        grid_sha256,
        write_manifest,
    )
    from pneutrunk.modules.calibration.rig_sweep import run_sweep as run_rig_sweep
    from pneutrunk.modules.calibration.sweep import pressure_grid
    from pneutrunk.modules.profile.parameters import get_profile

    config = load_config(args.config)
    n = len(config.modules)
    if args.module is None or not 1 <= args.module <= n:
        raise CascadeError(f"--module must name one of the chain's {n} modules (1..{n}), got "
                           f"{args.module}")
    k = args.module - 1
    step = RIG_STEP_BAR if args.step_bar is None else args.step_bar
    top = RIG_MAX_BAR if args.max_bar is None else args.max_bar
    profile = get_profile(config.modules[k].profile)
    if top > profile.pressure_max_bar + 1e-9:
        raise CascadeError(f"--max-bar {top:g} exceeds module {args.module}'s working maximum "
                           f"{profile.pressure_max_bar:g} bar")
    grid = pressure_grid(step, top)
    plan = MeasurementPlan(args.ramp_bar_per_s, args.settle_s, args.settle_window_s,
                           args.settle_tolerance_deg, args.settle_timeout_s, args.samples)
    others = [[m.stiffness_bar / 3.0] * 3 if j != k else [] for j, m in
              enumerate(config.modules)]
    twin = _is_sim(config.modules[k].adapter)
    module_cfg = config.modules[k].model_dump(mode="json", exclude={"feedforward",
                                                                      "stiffness_bar"})
    fingerprint = SweepFingerprint(
        config={"module": module_cfg, "module_count": n,
                "rates": config.rates.model_dump(mode="json"),
                **({"sim_seed": args.seed} if twin else {})},
        module=args.module,
        grid={"step_bar": step, "max_bar": top, "points": int(grid.shape[0]),
              "sha256": grid_sha256(grid)},
        point_order=POINT_ORDER,
        profile={"name": profile.name, "sha256": profile_hash(profile)},
        plan={key: value for key, value in vars(plan).items()},
        others_bar=others)
    output = Path(args.output)
    if args.resume:
        check_manifest(output, fingerprint)
        log, state = CloudLog.resume(output, grid)
        if state.torn_line is not None:
            print(f"cascade sweep: warning: {output}: dropped the torn last line "
                  f"{state.torn_line[:60]!r} (a write cut short); point {state.points} is "
                  "measured again", file=sys.stderr)
    else:
        if output.exists():
            from pneutrunk.modules.calibration.pointcloud import DataFileError

            raise DataFileError(str(output), "exists; pass --resume to continue that sweep or "
                                "choose another output")
        write_manifest(output, fingerprint)
        log = CloudLog.create(output)
    if log.points >= grid.shape[0]:
        log.close()
        return _report(args, output, log.points, grid.shape[0], 0, log.points, 0.0)
    rig = _build_rig(config, k, others, args.seed)
    bar = progress_bar(grid.shape[0], f"sweep m{args.module}", enabled=not args.json)
    bar.n = log.points
    bar.refresh()

    def progress(done: int, total: int) -> None:
        bar.n = done
        bar.refresh()

    started = log.points
    try:
        outcome = run_rig_sweep(rig, grid, plan, log, progress)
    except SweepInterruptedError as exc:
        bar.close()
        print(f"cascade sweep: {exc}", file=sys.stderr)
        return EXIT_INTERRUPTED
    except SweepFaultError as exc:
        bar.close()
        print(f"cascade sweep: error: {exc}", file=sys.stderr)
        return EXIT_FAULT
    finally:
        bar.close()
        rig.close()
    return _report(args, output, outcome.points, grid.shape[0], outcome.unsettled, started,
                   outcome.rig_time_s)


def _report(args: argparse.Namespace, output: Path, points: int, total: int, unsettled: int,
            started: int, rig_time_s: float) -> int:
    summary = {"output": str(output), "points": points, "grid_points": total,
               "resumed_from": started, "unsettled": unsettled,
               "rig_time_s": round(rig_time_s, 3), "module": args.module}
    if args.json:
        print_json(summary)
    else:
        note = f", {unsettled} not settled within the timeout" if unsettled else ""
        start = f" (resumed at point {started})" if started else ""
        print(f"wrote {points} of {total} points of module {args.module} to {output}"
              f"{start}{note}")
    return 0


def _is_sim(adapter: object) -> bool:
    """Whether an adapter entry is the twin (``sim`` or ``{kind: sim}``)."""
    return getattr(adapter, "kind", adapter) == "sim"


class AdapterRig:
    """A module's adapter behind its safety layer as a sweep rig (``Rig`` protocol).

    The chain's other modules are commanded too (holding their pressures), so every
    adapter's watchdog sees a command each cycle.

    Args:
        layers: One safety layer per module of the chain, activated.
        module: 0-based index of the swept module.
        hold_bar: Pressures of the other modules (``[]`` for the swept one) [bar].
        wait: Lets one control period pass (the twin's ``advance`` or a paced sleep).
        control_period_s: Cycle period [s].
        release: Called once by :meth:`close` (stop the links).
    """

    def __init__(self, layers: list, module: int, hold_bar: list[list[float]],
                 wait: Callable[[float], None], control_period_s: float,
                 release: Callable[[], None]) -> None:
        self._layers = layers
        self._module = module
        self._hold = [np.asarray(h, float) for h in hold_bar]
        self._wait = wait
        self._period = control_period_s
        self._release = release
        self._closed = False

    @property
    def control_period_s(self) -> float:
        """Cycle period [s]."""
        return self._period

    @property
    def fault(self) -> str | None:
        """The first latched fault of any module of the chain."""
        for layer in self._layers:
            if layer.faulted:
                return f"{layer.name}: {layer.fault.code.value}: {layer.fault.message}"
        return None

    def cycle(self, pressures_bar: np.ndarray):  # noqa: ANN201 - a RigSample
        """Command, wait one period, read every module; the swept module's sample."""
        from pneutrunk.modules.calibration.rig_sweep import RigSample

        for j, layer in enumerate(self._layers):
            layer.write(pressures_bar if j == self._module else self._hold[j])
        self._wait(self._period)
        readings = [layer.read() for layer in self._layers]
        r = readings[self._module]
        return RigSample(float(r.time_s), np.degrees(r.tilts_rad), np.asarray(r.pressures_bar))

    def vent(self) -> None:
        """Deactivate every module: the safety layers apply their safe state (vent)."""
        for layer in self._layers:
            try:
                layer.deactivate()
            except Exception:  # noqa: BLE001 - venting the others matters more
                pass

    def close(self) -> None:
        """Vent and release the adapters (idempotent)."""
        if not self._closed:
            self._closed = True
            self.vent()
            self._release()


def _build_rig(config, module: int, hold_bar: list[list[float]], seed: int) -> AdapterRig:  # noqa: ANN001
    """The swept module and its chain on their configured adapters, safety layers on."""
    from pneutrunk.modules.hardware.safety import SafeState, SafetyConfig, SafetyLayer
    from pneutrunk.modules.profile.parameters import get_profile

    period = 1.0 / config.rates.control_rate_hz
    profiles = [get_profile(m.profile) for m in config.modules]
    if all(_is_sim(m.adapter) for m in config.modules):
        from pneutrunk.cascade.model import config_urdf
        from pneutrunk.modules.hardware.sim import SimulatedChain
        from pneutrunk.modules.physics.multibody import ChainModel, Payload

        chain = ChainModel(profiles, tool_offset_m=config.tool_offset_m,
                           payload=Payload(mass_kg=config.payload.mass_kg,
                                           offset_m=config.payload.offset_m),
                           urdf=config_urdf(config))
        sim = SimulatedChain(chain, physics_dt_s=1.0 / config.rates.physics_rate_hz, seed=seed,
                             control_period_s=period)
        adapters = sim.adapters()
        wait: Callable[[float], None] = sim.advance
        release: Callable[[], None] = lambda: None  # noqa: E731 - nothing to release
    else:
        from pneutrunk.cascade.runtime.adapters import build_hardware_adapters

        hardware = build_hardware_adapters(config, profiles)
        adapters = list(hardware.adapters)
        wait = _paced_sleep()
        release = hardware.close
    layers = [SafetyLayer(a, SafetyConfig.for_profile(p, control_period_s=period,
                                                      safe_state=SafeState.VENT))
              for a, p in zip(adapters, profiles, strict=True)]
    try:
        for layer in layers:
            layer.configure()
            layer.activate()
    except BaseException:
        release()
        raise
    return AdapterRig(layers, module, hold_bar, wait, period, release)


def _paced_sleep() -> Callable[[float], None]:
    """A wait that keeps a fixed cycle rate on the wall clock (drift-free deadlines)."""
    deadline = [time.monotonic()]

    def wait(period_s: float) -> None:
        deadline[0] += period_s
        delay = deadline[0] - time.monotonic()
        if delay > 0:
            time.sleep(delay)
        elif delay < -10 * period_s:   # far behind (a stall): restart the schedule
            deadline[0] = time.monotonic()

    return wait

