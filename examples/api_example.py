"""Command a few end-effector poses through the Python API (runs headless).

Builds the built-in 3-module chain (or the YAML given as the first argument), drives the
simulated chain to three goals in closed loop (a position, a full pose given in degrees and
a pointing axis, then the same pose stiffer), prints each result with the bellows pressures
it ended with, and writes the run log (to a temporary folder unless ``--log`` names a file).

    python examples/api_example.py                 # built-in 3-module chain
    python examples/api_example.py examples/chain_6.yaml --log run.jsonl
    python examples/api_example.py --viz           # also watch it in MeshCat

The goals are the tool poses of tilt sets (Pinocchio forward kinematics of the chain), so
they are reachable; any pose can be given instead, e.g. ``PositionGoal((0.02, 0.0, 0.47))``.
"""

from __future__ import annotations

import argparse
import sys
import tempfile
from pathlib import Path

import numpy as np
import pinocchio as pin

from pneutrunk.cascade import AxisGoal, Chain, PoseGoal, PositionGoal, default_config, load_config


def main(argv: list[str] | None = None) -> int:
    """Run the example; returns the exit code."""
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("config", nargs="?", type=Path, help="chain YAML")
    parser.add_argument("--viz", action="store_true", help="show the chain in MeshCat")
    parser.add_argument("--log", type=Path,
                        help="run log to write (default: in a new temporary folder)")
    args = parser.parse_args(argv)
    log = args.log if args.log is not None else \
        Path(tempfile.mkdtemp(prefix="pneutrunk_api_")) / "run.jsonl"

    config = default_config() if args.config is None else load_config(args.config)
    viewer = None
    if args.viz:
        from pneutrunk.cascade import build_chain
        from pneutrunk.cascade.viewer import ChainViewer

        viewer = ChainViewer(build_chain(config).model)
        print("MeshCat:", viewer.url)

    with Chain(config, log_path=log, viewer=viewer, realtime=args.viz) as chain:
        n = chain.module_count
        model = chain.built.model
        chain.home()
        lean = model.tip_pose(np.radians(np.tile([[3.0, -2.0]], (n, 1))) * min(1.0, 3.0 / n))
        twist = model.tip_pose(np.radians(np.tile([[-2.0, 3.0]], (n, 1))) * min(1.0, 3.0 / n))
        # Stiffer by 3 bar, inside every module's calibrated P_agr range (as the demo).
        stiffer_bar = min(max(chain.built.stiffness_bar) + 3.0,
                          min(r[1] for r in chain.built.p_agr_range_bar) - 0.5)
        # Orientations in degrees say so in the name (from_rpy_rad takes radians).
        twist_rpy_deg = tuple(np.degrees(pin.rpy.matrixToRpy(twist.rotation)))
        goals = [
            ("position", PositionGoal(tuple(lean.translation))),
            ("pose", PoseGoal.from_rpy_deg(tuple(twist.translation), twist_rpy_deg)),
            ("axis", AxisGoal(tuple(lean.translation), axis=tuple(lean.rotation[:, 2]))),
            ("pose, stiffer", PoseGoal.from_se3(twist, stiffness_bar=(stiffer_bar,) * n)),
        ]
        for label, goal in goals:
            out = chain.move_to(goal, label=label)
            ori = "" if out.orientation_err_deg is None else f", {out.orientation_err_deg:.3f} deg"
            print(f"{label:14s} {out.status:11s} {out.position_err_mm:.3f} mm{ori}; P_agr "
                  + " ".join(f"{s:.1f}" for s in out.stiffness_bar) + " bar")
            # Per module, the bellows pressures commanded and measured at the end [bar].
            for k, (cmd, meas) in enumerate(zip(out.commanded_pressures_bar,
                                                out.measured_pressures_bar, strict=True)):
                print(f"    module {k + 1}: commanded " + " ".join(f"{p:.2f}" for p in cmd)
                      + ", measured " + " ".join(f"{p:.2f}" for p in meas) + " bar")
        t = chain.timing()
        print(f"control cycles: {t.cycles}, median {t.median_ms:.3f} ms, p99 {t.p99_ms:.3f} ms")
    print(f"run log: {log}")
    return 0


if __name__ == "__main__":
    sys.exit(main())
