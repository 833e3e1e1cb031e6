"""The adapters a chain configuration names: the shared twin, or links to PLCs.

Every module of a chain is either simulated (``sim``: views onto one shared chain twin, which
couples the modules) or on a PLC (``opcua``, ``udp``). Modules whose adapter settings are
equal apart from their ``slot`` share one link, so each PLC gets one batched exchange per
control cycle (:mod:`pneutrunk.modules.hardware.link`). A chain that mixes the twin and PLCs is
refused: the twin cannot be coupled to real modules.
"""

from __future__ import annotations

from collections.abc import Sequence
from dataclasses import dataclass

from pneutrunk.cascade.config import (
    ChainConfig,
    OpcUaAdapterConfig,
    SimAdapterConfig,
    UdpAdapterConfig,
)
from pneutrunk.cascade.errors import CascadeError
from pneutrunk.modules.hardware.link import ChainLink, LinkModuleAdapter
from pneutrunk.modules.hardware.opcua import (
    SECURITY_NONE,
    OpcUaLink,
    OpcUaNodeMap,
    OpcUaSecurity,
    OpcUaSettings,
)
from pneutrunk.modules.hardware.udp import UdpLink, UdpSettings
from pneutrunk.modules.profile.parameters import ModuleProfile


class AdapterConfigError(CascadeError):
    """The chain's adapters cannot be built as configured (mixed kinds, a slot used twice)."""


@dataclass(frozen=True)
class HardwareAdapters:
    """The PLC adapters of a chain and the links behind them.

    Attributes:
        adapters: One adapter per module, base to tip.
        links: The links (one per PLC).
    """

    adapters: tuple[LinkModuleAdapter, ...]
    links: tuple[ChainLink, ...]

    def close(self) -> None:
        """Release every adapter (the last one on a link disconnects it)."""
        for adapter in self.adapters:
            adapter.close()


def uses_twin(config: ChainConfig) -> bool:
    """Whether every module of ``config`` is simulated.

    Raises:
        AdapterConfigError: If the chain mixes the twin and PLCs.
    """
    sim = [isinstance(m.adapter, SimAdapterConfig) for m in config.modules]
    if all(sim):
        return True
    if any(sim):
        first = sim.index(True)
        raise AdapterConfigError(f"modules[{first}].adapter is 'sim' but other modules are on a "
                                 "PLC; a chain is either all simulated or all on PLCs")
    return False


def build_hardware_adapters(config: ChainConfig,
                            profiles: Sequence[ModuleProfile]) -> HardwareAdapters:
    """One PLC adapter per module of ``config``, modules with equal settings on one link.

    Args:
        config: A chain whose modules are all on PLCs.
        profiles: Each module's profile (the regulators' working range).

    Raises:
        AdapterConfigError: If two modules use one slot of a PLC or a slot is out of range.
    """
    groups: dict[object, list[tuple[int, int]]] = {}
    for k, module in enumerate(config.modules):
        cfg = module.adapter
        slot = k if cfg.slot is None else cfg.slot
        if slot >= cfg.slot_count:
            raise AdapterConfigError(f"modules[{k}].adapter: slot {slot} outside the PLC's "
                                     f"{cfg.slot_count} slots")
        key = cfg.model_copy(update={"slot": None})
        taken = [j for j, s in groups.get(key, []) if s == slot]
        if taken:
            raise AdapterConfigError(f"modules[{k}].adapter: slot {slot} is already "
                                     f"modules[{taken[0]}]'s on the same PLC")
        groups.setdefault(key, []).append((k, slot))
    adapters: list[LinkModuleAdapter | None] = [None] * len(config.modules)
    links: list[ChainLink] = []
    for key, members in groups.items():
        limit = min(profiles[k].regulator.working_max_bar for k, _ in members)
        link = _link(key, limit, tuple(s for _, s in members))
        links.append(link)
        for k, slot in members:
            adapters[k] = LinkModuleAdapter(link, slot, f"m{k + 1}")
    return HardwareAdapters(tuple(a for a in adapters if a is not None), tuple(links))


def _link(cfg: OpcUaAdapterConfig | UdpAdapterConfig, pressure_limit_bar: float,
          used_slots: tuple[int, ...]) -> ChainLink:
    if isinstance(cfg, OpcUaAdapterConfig):
        return OpcUaLink(opcua_settings(cfg), pressure_limit_bar, used_slots)
    return UdpLink(udp_settings(cfg, pressure_limit_bar), pressure_limit_bar)


def udp_settings(cfg: UdpAdapterConfig, pressure_limit_bar: float) -> UdpSettings:
    """The hardware settings of a UDP adapter entry (the PLC's clamp defaults to the limit)."""
    max_value = (cfg.plc_max_value if cfg.plc_max_value is not None
                 else int(round(pressure_limit_bar * cfg.scale_per_bar)))
    return UdpSettings(plc_address=cfg.plc_address, plc_port=cfg.plc_port,
                       plc_reading_port=cfg.plc_reading_port, pc_address=cfg.pc_address,
                       pc_port=cfg.pc_port, scale_per_bar=cfg.scale_per_bar,
                       plc_max_value=max_value, slot_count=cfg.slot_count,
                       stale_after_s=cfg.stale_after_s,
                       connect_timeout_s=cfg.connect_timeout_s)


def opcua_settings(cfg: OpcUaAdapterConfig) -> OpcUaSettings:
    """The hardware settings of an OPC UA adapter entry."""
    security = (OpcUaSecurity(SECURITY_NONE) if cfg.security == SECURITY_NONE
                else OpcUaSecurity(**cfg.security.model_dump()))
    return OpcUaSettings(
        endpoint=cfg.endpoint, security=security, namespace_uri=cfg.namespace_uri,
        nodes=OpcUaNodeMap(**cfg.nodes.model_dump()), slot_count=cfg.slot_count,
        request_timeout_s=cfg.request_timeout_s, connect_timeout_s=cfg.connect_timeout_s,
        prefetch_read=cfg.prefetch_read)


