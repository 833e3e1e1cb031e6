"""The paper's experiments reproduced on the module twin (DESIGN 3.7).

Each experiment module has ``run(out_dir, quick, setup, progress) -> dict`` (writes its
Markdown/CSV table and PNG figure into ``out_dir`` and its section of
``out_dir/summary.json``) and ``evaluate_checks(section) -> dict[str, bool]`` (each of its
targets against the paper, by name, passed or not; not to be confused with the resolver's
``check_targets``, which checks tilt and ``P_agr`` targets against the module limits).

Every experiment runs through :class:`~pneutrunk.modules.experiments.closed_loop.ClosedLoop`,
whose I/O timing is the one model of every run loop
(:mod:`~pneutrunk.modules.hardware.output_latch`): a command written in control cycle ``k``
reaches the regulators at the start of cycle ``k + 1``.
"""

from __future__ import annotations

import importlib
from types import ModuleType

#: Experiment names in run order, with their relative cost (for progress bars).
EXPERIMENTS: dict[str, float] = {"step": 1.0, "sine": 1.0, "stiffness": 6.0, "load": 20.0,
                                 "gain": 2.0}


def experiment(name: str) -> ModuleType:
    """The module of one experiment (imported on demand).

    Raises:
        InvalidInputError: On an unknown name (the message lists the valid ones).
    """
    from pneutrunk.modules.errors import InvalidInputError

    if name not in EXPERIMENTS:
        raise InvalidInputError("experiment", f"unknown '{name}'; valid: {', '.join(EXPERIMENTS)}")
    return importlib.import_module(f"pneutrunk.modules.experiments.{name}")
