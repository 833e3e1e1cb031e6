"""Hardware adapter interface of one module (DESIGN 3.8).

An adapter is the only thing between a module's controller and its hardware (or twin):
three pressure setpoints out, three pressure readbacks and two tilt readings in. Its
lifecycle follows ros2_control's hardware components::

    UNCONFIGURED --configure--> INACTIVE --activate--> ACTIVE --deactivate--> INACTIVE
          any state --error--> FAULT --configure--> INACTIVE

:class:`ModuleAdapter` enforces the transitions; an implementation (the twin, an OPC UA
client of a PLC) fills in the ``on_*`` hooks only. Pressures are in geometric bellows order
(bellows 1, 2, 3 of the module geometry); a hardware adapter that talks to a PLC with another
order remaps them itself.
"""

from __future__ import annotations

import enum
from abc import ABC, abstractmethod
from dataclasses import dataclass

import numpy as np

from pneutrunk.modules.errors import InvalidInputError, ModuleError


class AdapterState(enum.Enum):
    """Lifecycle state of an adapter."""

    UNCONFIGURED = "unconfigured"
    INACTIVE = "inactive"
    ACTIVE = "active"
    FAULT = "fault"


class AdapterError(ModuleError):
    """Root of the adapter errors.

    Attributes:
        adapter: Name of the adapter.
    """

    def __init__(self, adapter: str, message: str) -> None:
        self.adapter = adapter
        super().__init__(f"adapter '{adapter}': {message}")


class AdapterStateError(AdapterError):
    """A lifecycle method was called in a state that does not allow it.

    Attributes:
        state: The state the adapter was in.
        operation: What was attempted.
    """

    def __init__(self, adapter: str, state: AdapterState, operation: str) -> None:
        self.state = state
        self.operation = operation
        super().__init__(adapter, f"cannot {operation} in state '{state.value}'")


class CommunicationError(AdapterError):
    """The adapter could not exchange data with its hardware (timeout, lost link)."""


@dataclass(frozen=True)
class ModuleReading:
    """One sample of a module's inputs.

    Attributes:
        time_s: Time stamp on the adapter's clock [s].
        tilts_rad: Measured ``(alpha_x, alpha_y)`` [rad].
        pressures_bar: Regulator readbacks of bellows 1, 2, 3 [bar].
        fresh: False when this is the last finite sample repeated (set by the safety layer)
            because the hardware did not answer, answered with NaN or infinity, or was
            handed to its own safe state by a fault.
    """

    time_s: float
    tilts_rad: np.ndarray
    pressures_bar: np.ndarray
    fresh: bool = True


class ModuleAdapter(ABC):
    """Lifecycle-checked access to one module's three regulators and two tilt sensors.

    Args:
        name: Name used in messages and logs (e.g. ``m2``).
    """

    def __init__(self, name: str) -> None:
        self.name = name
        self._state = AdapterState.UNCONFIGURED
        self.fault_reason: str | None = None

    @property
    def state(self) -> AdapterState:
        """Current lifecycle state."""
        return self._state

    # -- lifecycle --------------------------------------------------------------------------
    def configure(self) -> None:
        """Connect and set the adapter up (from UNCONFIGURED or FAULT) -> INACTIVE."""
        self._require((AdapterState.UNCONFIGURED, AdapterState.FAULT), "configure")
        self.on_configure()
        self.fault_reason = None
        self._state = AdapterState.INACTIVE

    def activate(self) -> None:
        """Start exchanging data (INACTIVE -> ACTIVE)."""
        self._require((AdapterState.INACTIVE,), "activate")
        self.on_activate()
        self._state = AdapterState.ACTIVE

    def deactivate(self) -> None:
        """Stop commanding (ACTIVE -> INACTIVE); the hardware keeps its safe behaviour."""
        self._require((AdapterState.ACTIVE,), "deactivate")
        self.on_deactivate()
        self._state = AdapterState.INACTIVE

    def error(self, reason: str) -> None:
        """Enter FAULT from any state and let the hardware take its safe state.

        The safety layer calls it when a fault vents the module or when its safe command
        cannot be sent; :meth:`configure` (then :meth:`activate`) leaves FAULT.

        Args:
            reason: Why (kept in :attr:`fault_reason`).
        """
        self.fault_reason = reason
        self._state = AdapterState.FAULT
        self.on_error(reason)

    def read(self) -> ModuleReading:
        """Read tilts and pressure readbacks (INACTIVE or ACTIVE).

        Raises:
            AdapterStateError: If not configured or in FAULT.
            CommunicationError: If the hardware did not answer.
        """
        state = self._state
        if state is not AdapterState.ACTIVE and state is not AdapterState.INACTIVE:
            raise AdapterStateError(self.name, state, "read")
        return self.on_read()

    def write(self, pressures_bar: np.ndarray) -> None:
        """Send three pressure setpoints (ACTIVE only) [bar].

        Raises:
            AdapterStateError: If not ACTIVE.
            InvalidInputError: On a wrong shape or a non-finite value (nothing is sent).
        """
        if self._state is not AdapterState.ACTIVE:
            raise AdapterStateError(self.name, self._state, "write")
        p = np.asarray(pressures_bar, dtype=float)
        if p.shape != (3,):
            raise InvalidInputError("pressures_bar", f"expected 3 values, got shape {p.shape}")
        if not np.isfinite(p).all():
            raise InvalidInputError("pressures_bar", f"non-finite setpoint {p.tolist()}")
        self.on_write(p)

    def _require(self, allowed: tuple[AdapterState, ...], operation: str) -> None:
        if self._state not in allowed:
            raise AdapterStateError(self.name, self._state, operation)

    # -- implementation hooks ---------------------------------------------------------------
    @abstractmethod
    def now_s(self) -> float:
        """The adapter's clock [s] (simulated time for the twin, monotonic for hardware)."""

    @property
    @abstractmethod
    def pressure_limit_bar(self) -> float:
        """Upper end of the regulators' working range [bar]."""

    def on_configure(self) -> None:
        """Connect to the hardware (default: nothing to do)."""
        return None

    def on_activate(self) -> None:
        """Prepare to be commanded (default: nothing to do)."""
        return None

    def on_deactivate(self) -> None:
        """Stop being commanded (default: nothing to do)."""
        return None

    @abstractmethod
    def on_error(self, reason: str) -> None:
        """Put the hardware into its safe state after a fault."""

    @abstractmethod
    def on_read(self) -> ModuleReading:
        """Return one reading from the hardware."""

    @abstractmethod
    def on_write(self, pressures_bar: np.ndarray) -> None:
        """Send three validated, finite setpoints [bar] to the hardware."""
