"""Lifecycle of the adapter interface (modules/hardware/adapter.py)."""

from __future__ import annotations

import numpy as np
import pytest

from pneutrunk.modules.errors import InvalidInputError, ModuleError
from pneutrunk.modules.hardware.adapter import (
    AdapterState,
    AdapterStateError,
    ModuleAdapter,
    ModuleReading,
)


class RecordingAdapter(ModuleAdapter):
    """Minimal hardware stand-in recording what reaches the hardware."""

    def __init__(self) -> None:
        super().__init__("fake")
        self.sent: list[np.ndarray] = []
        self.vented = False
        self.calls: list[str] = []

    def now_s(self) -> float:
        return 0.0

    @property
    def pressure_limit_bar(self) -> float:
        return 5.0

    def on_configure(self) -> None:
        self.calls.append("configure")

    def on_activate(self) -> None:
        self.calls.append("activate")

    def on_deactivate(self) -> None:
        self.calls.append("deactivate")

    def on_error(self, reason: str) -> None:
        self.vented = True

    def on_read(self) -> ModuleReading:
        return ModuleReading(0.0, np.zeros(2), np.zeros(3))

    def on_write(self, pressures_bar: np.ndarray) -> None:
        self.sent.append(pressures_bar.copy())


@pytest.fixture
def adapter() -> RecordingAdapter:
    return RecordingAdapter()


def test_full_lifecycle_calls_hooks_in_order(adapter: RecordingAdapter) -> None:
    assert adapter.state is AdapterState.UNCONFIGURED
    adapter.configure()
    assert adapter.state is AdapterState.INACTIVE
    adapter.read()  # reading is allowed while inactive
    adapter.activate()
    adapter.write(np.array([1.0, 2.0, 3.0]))
    adapter.deactivate()
    assert adapter.state is AdapterState.INACTIVE
    assert adapter.calls == ["configure", "activate", "deactivate"]
    np.testing.assert_array_equal(adapter.sent[0], [1.0, 2.0, 3.0])


@pytest.mark.parametrize("operation", ["activate", "deactivate", "read", "write"])
def test_operations_refused_before_configure(adapter: RecordingAdapter, operation: str) -> None:
    args = (np.zeros(3),) if operation == "write" else ()
    with pytest.raises(AdapterStateError) as err:
        getattr(adapter, operation)(*args)
    assert err.value.state is AdapterState.UNCONFIGURED
    assert isinstance(err.value, ModuleError)


def test_write_needs_active(adapter: RecordingAdapter) -> None:
    adapter.configure()
    with pytest.raises(AdapterStateError):
        adapter.write(np.zeros(3))
    assert adapter.sent == []


@pytest.mark.parametrize("bad", [[np.nan, 0, 0], [0, np.inf, 0], [1.0, 2.0]])
def test_write_rejects_bad_values_before_hardware(adapter: RecordingAdapter, bad: list) -> None:
    adapter.configure()
    adapter.activate()
    with pytest.raises(InvalidInputError):
        adapter.write(np.array(bad, dtype=float))
    assert adapter.sent == []


def test_error_latches_until_configure(adapter: RecordingAdapter) -> None:
    adapter.configure()
    adapter.activate()
    adapter.error("overpressure")
    assert adapter.state is AdapterState.FAULT and adapter.vented
    assert adapter.fault_reason == "overpressure"
    with pytest.raises(AdapterStateError):
        adapter.read()
    with pytest.raises(AdapterStateError):
        adapter.activate()
    adapter.configure()
    assert adapter.state is AdapterState.INACTIVE and adapter.fault_reason is None
