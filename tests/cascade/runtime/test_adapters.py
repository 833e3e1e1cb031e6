"""The adapters a chain configuration names."""

from __future__ import annotations

import pytest

from pneutrunk.cascade.config import parse_config
from pneutrunk.cascade.model import build_chain
from pneutrunk.cascade.runtime.adapters import (
    AdapterConfigError,
    build_hardware_adapters,
    uses_twin,
)
from pneutrunk.modules.hardware.opcua import OpcUaLink
from pneutrunk.modules.hardware.udp import UdpLink

UDP = "{kind: udp, plc_address: 10.0.0.2, scale_per_bar: 100}"


def _config(text: str):
    return parse_config("name: t\n" + text, "t.yaml")


def test_the_old_spelling_is_the_twin() -> None:
    assert uses_twin(_config("module_count: 2\nmodule_defaults: {adapter: sim}\n"))


def test_modules_of_one_plc_share_one_link_on_their_slots() -> None:
    config = _config(f"module_count: 3\nadapter: {UDP}\n")
    hardware = build_hardware_adapters(config, build_chain(config).profiles)
    assert not uses_twin(config)
    assert len(hardware.links) == 1 and isinstance(hardware.links[0], UdpLink)
    assert [a.slot for a in hardware.adapters] == [0, 1, 2]
    assert [a.name for a in hardware.adapters] == ["m1", "m2", "m3"]


def test_two_plcs_get_two_links() -> None:
    config = _config(
        "modules:\n"
        "  - {adapter: {kind: opcua, endpoint: 'opc.tcp://10.0.0.1:4840', security: none}}\n"
        "  - {adapter: {kind: opcua, endpoint: 'opc.tcp://10.0.0.1:4840', security: none,"
        " slot: 5}}\n"
        f"  - {{adapter: {UDP}}}\n")
    hardware = build_hardware_adapters(config, build_chain(config).profiles)
    assert [type(link) for link in hardware.links] == [OpcUaLink, UdpLink]
    assert hardware.links[0].used_slots == (0, 5)
    assert hardware.adapters[0].link is hardware.adapters[1].link


def test_a_slot_used_twice_is_refused() -> None:
    config = _config(
        "modules:\n"
        f"  - {{adapter: {UDP}}}\n"
        "  - {adapter: {kind: udp, plc_address: 10.0.0.2, scale_per_bar: 100, slot: 0}}\n")
    with pytest.raises(AdapterConfigError, match=r"modules\[1\].adapter: slot 0 is already"):
        build_hardware_adapters(config, build_chain(config).profiles)


def test_a_chain_mixing_the_twin_and_plcs_is_refused() -> None:
    config = _config(f"modules:\n  - {{adapter: sim}}\n  - {{adapter: {UDP}}}\n")
    with pytest.raises(AdapterConfigError, match="either all simulated or all on PLCs"):
        uses_twin(config)
