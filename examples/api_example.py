"""Command a few end-effector poses through the Python API (runs headless).

Builds the built-in 3-module chain (or the YAML given as the first argument), drives the
simulated chain to three goals in closed loop (a position, a full pose and a pointing
axis, then the same pose stiffer), prints each result and writes the run log.

    python examples/api_example.py                 # built-in 3-module chain
    python examples/api_example.py examples/chain_6.yaml
    python examples/api_example.py --viz           # also watch it in MeshCat

The goals are the tool poses of tilt sets (Pinocchio forward kinematics of the chain), so
they are reachable; any pose can be given instead, e.g. ``PositionGoal((0.02, 0.0, 0.47))``.
"""

from __future__ import annotations

import argparse
import sys
from pathlib import Path

import numpy as np

from pneutrunk.cascade import AxisGoal, Chain, PoseGoal, PositionGoal, default_config, load_config


def main(argv: list[str] | None = None) -> int:
    """Run the example; returns the exit code."""
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("config", nargs="?", type=Path, help="chain YAML")
    parser.add_argument("--viz", action="store_true", help="show the chain in MeshCat")
    parser.add_argument("--log", type=Path, default=Path("api_example_run.jsonl"))
    args = parser.parse_args(argv)

    config = default_config() if args.config is None else load_config(args.config)
    viewer = None
    if args.viz:
        from pneutrunk.cascade import build_chain
        from pneutrunk.cascade.viewer import ChainViewer

        viewer = ChainViewer(build_chain(config).model)
        print("MeshCat:", viewer.url)

    with Chain(config, log_path=args.log, viewer=viewer, realtime=args.viz) as chain:
        n = chain.module_count
        model = chain.built.model
        chain.home()
        lean = model.tip_pose(np.radians(np.tile([[3.0, -2.0]], (n, 1))) * min(1.0, 3.0 / n))
        twist = model.tip_pose(np.radians(np.tile([[-2.0, 3.0]], (n, 1))) * min(1.0, 3.0 / n))
        # A stiffer level inside every module's calibrated P_agr range.
        stiffer_bar = min(r[1] for r in chain.built.p_agr_range_bar) - 0.5
        goals = [
            ("position", PositionGoal(tuple(lean.translation))),
            ("pose", PoseGoal.from_se3(twist)),
            ("axis", AxisGoal(tuple(lean.translation), axis=tuple(lean.rotation[:, 2]))),
            ("pose, stiffer", PoseGoal.from_se3(twist, stiffness_bar=(stiffer_bar,) * n)),
        ]
        for label, goal in goals:
            out = chain.move_to(goal, label=label)
            ori = "" if out.orientation_err_deg is None else f", {out.orientation_err_deg:.3f} deg"
            print(f"{label:14s} {out.status:11s} {out.position_err_mm:.3f} mm{ori}; P_agr "
                  + " ".join(f"{s:.1f}" for s in out.stiffness_bar) + " bar")
        t = chain.timing()
        print(f"control cycles: {t.cycles}, median {t.median_ms:.3f} ms, p99 {t.p99_ms:.3f} ms")
    print(f"run log: {args.log}")
    return 0


if __name__ == "__main__":
    sys.exit(main())
