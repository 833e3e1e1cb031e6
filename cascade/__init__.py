"""Cascade level: chain config, Pinocchio model, OSQP resolver, chain runtime, MeshCat, CLI.

The public API is this package's top level::

    from pneutrunk.cascade import Chain, PositionGoal, default_config

    with Chain(default_config()) as chain:            # the simulated default chain
        chain.home()
        outcome = chain.move_to(PositionGoal((0.02, 0.01, 0.475)))   # tip position [m]

Where things live (imports point downward only: ``planners`` -> ``cascade`` -> ``modules``):

- :mod:`~pneutrunk.cascade.config` (YAML -> frozen pydantic models) and
  :mod:`~pneutrunk.cascade.goals` (end-effector goals and the error terms they contribute);
- :mod:`~pneutrunk.cascade.model`: :class:`BuiltChain`, the URDF, Pinocchio model and
  per-module feed-forward models of a config (:func:`build_chain`);
- :mod:`~pneutrunk.cascade.resolver`: the OSQP resolver that splits a goal into per-module tilt
  and aggregate-pressure targets (``solver`` iterates, ``qp`` owns the OSQP problem,
  ``feedforward`` and ``load`` linearise the modules' models and the load rule, ``limits``
  checks targets against every limit, ``result`` is what a solve returns);
- :mod:`~pneutrunk.cascade.runtime`: :class:`Chain`, the run loop (resolver at the task rate,
  one FFvI per module at the control rate, adapters behind safety layers), its load
  compensation and run log;
- :mod:`~pneutrunk.cascade.viewer` (MeshCat), :mod:`~pneutrunk.cascade.demo` (the main job),
  :mod:`~pneutrunk.cascade.bench` and :mod:`~pneutrunk.cascade.cli` (the ``cascade`` command).

Names are resolved on first access (PEP 562), so ``import pneutrunk.cascade`` and the
command line's start stay cheap; nothing runs at import time.
"""

from __future__ import annotations

import importlib
from typing import TYPE_CHECKING, Any

#: Public name -> module that defines it.
_EXPORTS: dict[str, str] = {
    "AxisGoal": "pneutrunk.cascade.goals",
    "BuiltChain": "pneutrunk.cascade.model",
    "CascadeError": "pneutrunk.cascade.errors",
    "Chain": "pneutrunk.cascade.runtime.runtime",
    "ChainConfig": "pneutrunk.cascade.config",
    "ConfigError": "pneutrunk.cascade.errors",
    "GoalOutcome": "pneutrunk.cascade.runtime.runtime",
    "PoseGoal": "pneutrunk.cascade.goals",
    "PositionGoal": "pneutrunk.cascade.goals",
    "Resolver": "pneutrunk.cascade.resolver.solver",
    "ResolverResult": "pneutrunk.cascade.resolver.result",
    "build_chain": "pneutrunk.cascade.model",
    "default_config": "pneutrunk.cascade.config",
    "load_config": "pneutrunk.cascade.config",
}

__all__ = [
    "AxisGoal",
    "BuiltChain",
    "CascadeError",
    "Chain",
    "ChainConfig",
    "ConfigError",
    "GoalOutcome",
    "PoseGoal",
    "PositionGoal",
    "Resolver",
    "ResolverResult",
    "build_chain",
    "default_config",
    "load_config",
]

if TYPE_CHECKING:  # pragma: no cover - for type checkers and IDEs only
    from pneutrunk.cascade.config import ChainConfig, default_config, load_config
    from pneutrunk.cascade.errors import CascadeError, ConfigError
    from pneutrunk.cascade.goals import AxisGoal, PoseGoal, PositionGoal
    from pneutrunk.cascade.model import BuiltChain, build_chain
    from pneutrunk.cascade.resolver.result import ResolverResult
    from pneutrunk.cascade.resolver.solver import Resolver
    from pneutrunk.cascade.runtime.runtime import Chain, GoalOutcome


def __getattr__(name: str) -> Any:
    """Import a public name on first use."""
    try:
        module = _EXPORTS[name]
    except KeyError:
        raise AttributeError(f"module 'pneutrunk.cascade' has no attribute '{name}'") from None
    value = getattr(importlib.import_module(module), name)
    globals()[name] = value   # later lookups skip this function
    return value


def __dir__() -> list[str]:
    return sorted(set(globals()) | set(__all__))
