"""Shared fixtures of the cascade-level tests: built chains and resolvers, cached per size."""

from __future__ import annotations

from collections.abc import Callable

import pytest

from pneutrunk.cascade.config import ChainConfig, default_config
from pneutrunk.cascade.model import BuiltChain, build_chain
from pneutrunk.cascade.resolver.solver import Resolver


@pytest.fixture(scope="session")
def default_chain() -> BuiltChain:
    """The built-in three-module chain."""
    return build_chain(default_config())


@pytest.fixture(scope="session")
def resolver_for() -> Callable[..., Resolver]:
    """``resolver_for(n, **config)``: a resolver of an n-module chain, cached per arguments."""
    cache: dict[tuple, Resolver] = {}

    def make(n: int, **overrides: object) -> Resolver:
        key = (n, repr(sorted(overrides.items())))
        if key not in cache:
            cache[key] = Resolver(build_chain(ChainConfig(name=f"t{n}", module_count=n,
                                                          **overrides)))
        return cache[key]

    return make
