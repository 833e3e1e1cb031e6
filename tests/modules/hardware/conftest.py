"""Shared fixtures of the hardware tests: a simulated PLC serving in a background thread."""

from __future__ import annotations

import asyncio
import threading
from collections.abc import Callable, Coroutine, Iterator
from contextlib import contextmanager
from typing import Any

import pytest


@contextmanager
def _serving(make: Callable[[Callable[[str], None]], Coroutine[Any, Any, str]],
            timeout_s: float = 60.0) -> Iterator[dict]:
    """Run ``make(ready)`` (``serve_opcua``/``serve_udp``) on an event loop in a thread.

    Yields a dict that gets ``"reason"`` when serving ends (``"task"``: the server's task); the
    server is cancelled on exit.
    """
    loop = asyncio.new_event_loop()
    ready = threading.Event()
    state: dict = {}

    async def main() -> None:
        state["task"] = asyncio.current_task()
        try:
            state["reason"] = await make(lambda _address: ready.set())
        except BaseException as exc:   # noqa: BLE001 - reported to the test below
            state["error"] = exc
            ready.set()

    thread = threading.Thread(target=loop.run_until_complete, args=(main(),), daemon=True)
    thread.start()
    if not ready.wait(timeout_s) or "error" in state:
        raise RuntimeError(f"the PLC did not start: {state.get('error')!r}")
    try:
        yield state
    finally:
        if thread.is_alive():
            loop.call_soon_threadsafe(state["task"].cancel)
            thread.join(10.0)
        loop.close()


@pytest.fixture
def serving():
    """``with serving(lambda ready: serve_udp(...)) as state:`` runs a PLC on real sockets."""
    return _serving
