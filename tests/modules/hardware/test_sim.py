"""The ``sim`` adapter: per-module views onto one shared, coupled chain twin."""

from __future__ import annotations

import numpy as np
import pytest

from pneutrunk.modules.hardware.adapter import CommunicationError
from pneutrunk.modules.hardware.sim import SimFaultInjection, SimulatedChain
from pneutrunk.modules.physics.multibody import ChainModel
from pneutrunk.modules.profile.parameters import PNEUTRUNK


@pytest.fixture(scope="module")
def chain3() -> ChainModel:
    return ChainModel([PNEUTRUNK] * 3)


@pytest.fixture
def sim(chain3: ChainModel) -> SimulatedChain:
    return SimulatedChain(chain3, seed=1)


def _activate(sim: SimulatedChain):
    adapters = sim.adapters()
    for a in adapters:
        a.configure()
        a.activate()
    return adapters


def test_one_shared_dynamics_and_names(sim: SimulatedChain) -> None:
    adapters = sim.adapters()
    assert [a.name for a in adapters] == ["m1", "m2", "m3"]
    assert all(a.sim.dynamics is sim.dynamics for a in adapters)


def test_write_reaches_only_its_row(sim: SimulatedChain) -> None:
    adapters = _activate(sim)
    adapters[1].write(np.array([1.0, 2.0, 3.0]))
    sim.advance(1.0)
    p = sim.dynamics.pressure_bar
    np.testing.assert_allclose(p[1], [1.0, 2.0, 3.0], atol=0.02)
    np.testing.assert_allclose(p[[0, 2]], 0.0, atol=1e-9)


def test_modules_are_coupled_through_the_chain(sim: SimulatedChain) -> None:
    """Tilting the tip module moves the base module: downstream gravity acts on it."""
    adapters = _activate(sim)
    for a in adapters:
        a.write(np.array([2.0, 2.0, 2.0]))
    sim.advance(3.0)
    base_before = sim.dynamics.tilts_rad[0].copy()
    adapters[2].write(np.array([4.0, 1.0, 1.0]))  # bellows 1 on +y: tilts the tip module
    sim.advance(3.0)
    assert abs(np.degrees(sim.dynamics.tilts_rad[2][0])) > 3.0
    assert np.max(np.abs(np.degrees(sim.dynamics.tilts_rad[0] - base_before))) > 0.05


def test_readings_come_through_the_sensor(sim: SimulatedChain) -> None:
    adapters = _activate(sim)
    for a in adapters:
        a.write(np.array([3.0, 1.0, 1.0]))
    sim.advance(3.0)
    q = PNEUTRUNK.sensor.quantisation_deg
    r = adapters[0].read()
    true_deg = np.degrees(sim.dynamics.tilts_rad[0])
    measured_deg = np.degrees(r.tilts_rad)
    assert np.all(np.abs(measured_deg - true_deg) < 0.4)
    np.testing.assert_allclose(measured_deg / q, np.round(measured_deg / q), atol=1e-6)
    assert r.time_s == pytest.approx(3.0)


def test_a_write_reaches_the_regulators_at_the_next_cycle(sim: SimulatedChain) -> None:
    adapters = _activate(sim)
    adapters[0].write(np.array([2.0, 2.0, 2.0]))     # written in the cycle that starts at 0
    sim.advance(0.009)
    np.testing.assert_allclose(sim.dynamics.setpoint_bar[0], 0.0)
    sim.advance(0.001)                                # the boundary at 10 ms: applied
    np.testing.assert_allclose(sim.dynamics.setpoint_bar[0], 2.0)
    adapters[0].write(np.array([3.0, 3.0, 3.0]))     # at 10 ms: due at 20 ms, inside the advance
    sim.advance(0.05)
    np.testing.assert_allclose(sim.dynamics.setpoint_bar[0], 3.0)
    np.testing.assert_allclose(sim.outputs.written_bar[0], 3.0)


def test_advance_keeps_time_with_fractional_periods(sim: SimulatedChain) -> None:
    steps = sum(sim.advance(1.0 / 300.0) for _ in range(300))
    assert steps == 1000
    assert sim.time_s == pytest.approx(1.0)


def test_injected_link_loss_and_supply_limit(sim: SimulatedChain) -> None:
    adapters = _activate(sim)
    sim.inject(0, SimFaultInjection(link_lost=True))
    with pytest.raises(CommunicationError):
        adapters[0].read()
    with pytest.raises(CommunicationError):
        adapters[0].write(np.zeros(3))
    sim.inject(0, SimFaultInjection())
    sim.inject(1, SimFaultInjection(supply_limit_bar=1.0))
    adapters[1].write(np.array([4.0, 4.0, 4.0]))
    sim.advance(1.0)
    assert np.all(sim.dynamics.pressure_bar[1] <= 1.0 + 1e-9)


def test_error_vents_the_module(sim: SimulatedChain) -> None:
    adapters = _activate(sim)
    adapters[0].write(np.array([3.0, 3.0, 3.0]))
    sim.advance(1.0)
    adapters[0].error("test")
    sim.advance(3.0)
    assert np.all(sim.dynamics.pressure_bar[0] < 0.2)
