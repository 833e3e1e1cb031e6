"""The chain's fault policy: what every module does when any module faults (DESIGN 3.8).

A module's safety layer (:mod:`pneutrunk.modules.hardware.safety`) sees only its own module.
When one module faults, the others must not keep commanding a chain whose one link has gone
limp or stopped answering, so within the same control cycle the run loop latches a fault on
every module and each takes the safe state the chain's ``fault_policy`` names:

- ``hold_all``: every module, the faulted one too, holds its last applied command;
- ``vent_all``: every module vents to 0 bar;
- ``vent_faulted``: the faulted module vents, every other one holds its last applied command.

``hold_all`` is the default: a chain that holds keeps its pose and stiffness, where venting
one base module drops everything above it. A loop overrun (:class:`OverrunMonitor`: ``K``
consecutive control cycles longer than the period) is a fault of the whole loop, so every
module takes the faulted module's state. The run then ends (:class:`ChainFaultError`, one
line of reason); :meth:`pneutrunk.cascade.runtime.runtime.Chain.reset_faults` clears it.
"""

from __future__ import annotations

from collections.abc import Sequence
from dataclasses import dataclass

from pneutrunk.cascade.errors import CascadeError
from pneutrunk.modules.hardware.safety import FaultCode, SafeState, SafetyLayer

HOLD_ALL = "hold_all"
VENT_ALL = "vent_all"
VENT_FAULTED = "vent_faulted"


@dataclass(frozen=True)
class PolicyStates:
    """The safe states of one fault policy.

    Attributes:
        faulted: What a module that faulted itself does.
        others: What every other module does.
        description: The policy in words, for the one-line reason.
    """

    faulted: SafeState
    others: SafeState
    description: str


#: Every fault policy by its YAML name (``fault_policy`` in the chain config).
POLICIES: dict[str, PolicyStates] = {
    HOLD_ALL: PolicyStates(SafeState.HOLD, SafeState.HOLD,
                           "every module holds its last applied command"),
    VENT_ALL: PolicyStates(SafeState.VENT, SafeState.VENT, "every module vents to 0 bar"),
    VENT_FAULTED: PolicyStates(SafeState.VENT, SafeState.HOLD,
                               "the faulted module vents, the others hold their last "
                               "applied command"),
}


@dataclass(frozen=True)
class ModuleFault:
    """One fault that set the chain's policy off.

    Attributes:
        module: Module name (``m2``), or ``loop`` for an overrun.
        code: Fault code (:class:`~pneutrunk.modules.hardware.safety.FaultCode` value).
        message: What was seen, with the numbers.
    """

    module: str
    code: str
    message: str


@dataclass(frozen=True)
class ChainFault:
    """A fault of the chain: which modules faulted and the policy applied to all of them.

    Attributes:
        time_s: Chain time of the control cycle that saw it [s].
        policy: The fault policy applied.
        origin: The faults that set it off.
    """

    time_s: float
    policy: str
    origin: tuple[ModuleFault, ...]

    @property
    def reason(self) -> str:
        """One line: what faulted, when, why, and what the chain did."""
        what = "; ".join(f"{f.module}: {f.code}: {f.message}" for f in self.origin)
        return (f"fault at t={self.time_s:.3f} s: {what}; fault policy {self.policy}: "
                f"{POLICIES[self.policy].description}")


class ChainFaultError(CascadeError):
    """The run ended on a fault (the policy was applied to every module).

    Attributes:
        fault: The chain's fault.
    """

    def __init__(self, fault: ChainFault) -> None:
        self.fault = fault
        super().__init__(fault.reason)


def policy_states(policy: str) -> PolicyStates:
    """The safe states of ``policy``.

    Raises:
        KeyError: If the policy is unknown (the config validates it first).
    """
    return POLICIES[policy]


def apply_fault_policy(modules: Sequence[SafetyLayer], policy: str,
                       time_s: float) -> ChainFault | None:
    """If any module has a fault latched, put every module into the policy's safe state.

    Args:
        modules: Every module's safety layer, base to tip.
        policy: ``hold_all``, ``vent_all`` or ``vent_faulted``.
        time_s: Chain time of the cycle [s].

    Returns:
        The chain's fault, or ``None`` when no module is faulted.
    """
    faulted = [m for m in modules if m.fault is not None]
    if not faulted:
        return None
    states = policy_states(policy)
    origin = tuple(ModuleFault(m.name, m.fault.code.value, m.fault.message)
                   for m in faulted if m.fault is not None)
    names = ", ".join(f.module for f in origin)
    for m in modules:
        if m.fault is not None:
            # Re-applies the layer's own fault state when it differs from the policy's.
            m.latch_fault(m.fault.code, m.fault.message, states.faulted)
        else:
            m.latch_fault(FaultCode.CHAIN_POLICY, f"{names} faulted; fault policy {policy}",
                          states.others)
    return ChainFault(float(time_s), policy, origin)


def latch_overrun(modules: Sequence[SafetyLayer], policy: str, time_s: float,
                  message: str) -> ChainFault:
    """Latch an overrun fault on every module (each takes the faulted module's state).

    Args:
        modules: Every module's safety layer.
        policy: The fault policy.
        time_s: Chain time of the cycle [s].
        message: The overrun, with the numbers.
    """
    state = policy_states(policy).faulted
    for m in modules:
        m.latch_fault(FaultCode.OVERRUN, message, state)
    return ChainFault(float(time_s), policy,
                      (ModuleFault("loop", FaultCode.OVERRUN.value, message),))


class OverrunMonitor:
    """Counts consecutive control cycles whose computation took longer than the period.

    Args:
        limit_cycles: Consecutive overruns that make a fault (``K``).
        period_s: Control period [s].
    """

    def __init__(self, limit_cycles: int, period_s: float) -> None:
        if limit_cycles < 1:
            raise ValueError(f"limit_cycles must be >= 1, got {limit_cycles}")
        self.limit_cycles = int(limit_cycles)
        self.period_s = float(period_s)
        self.consecutive = 0
        self._longest_s = 0.0

    def observe(self, elapsed_s: float) -> str | None:
        """Account one cycle's computation time [s]; a message when the limit is reached."""
        if elapsed_s <= self.period_s:
            self.consecutive = 0
            self._longest_s = 0.0
            return None
        self.consecutive += 1
        self._longest_s = max(self._longest_s, elapsed_s)
        if self.consecutive < self.limit_cycles:
            return None
        return (f"{self.consecutive} consecutive control cycles overran the "
                f"{self.period_s * 1e3:.1f} ms period (longest {self._longest_s * 1e3:.1f} ms)")

    def reset(self) -> None:
        """Forget the overruns counted so far."""
        self.consecutive = 0
        self._longest_s = 0.0
