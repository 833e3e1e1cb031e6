"""The simulated PLC's task: the twin behind a process image, and its fault knobs."""

from __future__ import annotations

import numpy as np
import pytest

from pneutrunk.modules.hardware.plc_sim.twin_task import PlcFaults, PlcTwin
from pneutrunk.modules.physics.multibody import ChainModel
from pneutrunk.modules.profile.parameters import PNEUTRUNK


@pytest.fixture(scope="module")
def chain2() -> ChainModel:
    return ChainModel([PNEUTRUNK] * 2)


def _run(twin: PlcTwin, cycles: int, setpoint=(3.0, 2.0, 4.0)) -> list:
    images = []
    for _ in range(cycles):
        twin.setpoints_bar[:2] = setpoint
        twin.mark_commanded()
        images.append(twin.tick())
    return images


def test_setpoints_drive_the_twin_and_unused_slots_stay_zero(chain2: ChainModel) -> None:
    twin = PlcTwin(chain2, 7, PlcFaults())
    image = _run(twin, 100)[-1]
    assert image.tilts_deg.shape == (7, 2) and image.pressures_bar.shape == (7, 3)
    assert np.allclose(image.pressures_bar[0], (3.0, 2.0, 4.0), atol=0.1)   # after 1 s
    assert np.allclose(image.tilts_deg[2:], 0.0) and np.allclose(image.pressures_bar[2:], 0.0)
    assert abs(image.tilts_deg[0]).max() > 1.0


def test_setpoints_are_clamped_to_the_regulators_range(chain2: ChainModel) -> None:
    twin = PlcTwin(chain2, 7, PlcFaults())
    image = _run(twin, 100, setpoint=(9.0, -2.0, 3.0))[-1]
    limit = PNEUTRUNK.regulator.working_max_bar
    assert image.pressures_bar[0, 0] == pytest.approx(limit, abs=0.1)
    assert image.pressures_bar[0, 1] == pytest.approx(0.0, abs=0.1)


def test_fault_times_count_from_the_first_setpoint(chain2: ChainModel) -> None:
    twin = PlcTwin(chain2, 7, PlcFaults(nan_after_s=0.2, exit_after_s=0.5))
    for _ in range(100):                          # serving, nobody commands yet
        assert np.isfinite(twin.tick().tilts_deg).all()
    assert not twin.should_exit()
    images = _run(twin, 30)
    assert np.isfinite(images[18].tilts_deg).all() and np.isnan(images[-1].tilts_deg[:2]).all()
    assert np.isnan(images[-1].pressures_bar[:2]).all()
    assert not twin.should_exit()
    _run(twin, 20)
    assert twin.should_exit()


def test_frozen_tilts_stay_while_the_pressures_move(chain2: ChainModel) -> None:
    twin = PlcTwin(chain2, 7, PlcFaults(freeze_after_s=0.1))
    _run(twin, 15)
    images = _run(twin, 50, setpoint=(4.5, 1.0, 1.0))
    assert np.array_equal(images[0].tilts_deg, images[-1].tilts_deg)
    assert not np.allclose(images[0].pressures_bar, images[-1].pressures_bar, atol=0.5)


def test_a_delay_publishes_older_images(chain2: ChainModel) -> None:
    direct = PlcTwin(chain2, 7, PlcFaults(seed=4))
    delayed = PlcTwin(chain2, 7, PlcFaults(seed=4, delay_ms=50.0))
    a, b = _run(direct, 40), _run(delayed, 40)
    assert np.allclose(b[-1].tilts_deg, a[-6].tilts_deg)


def test_writes_are_refused_from_their_time_on(chain2: ChainModel) -> None:
    twin = PlcTwin(chain2, 7, PlcFaults(reject_writes_after_s=0.1))
    _run(twin, 5)
    assert not twin.writes_rejected()
    _run(twin, 10)
    assert twin.writes_rejected()


@pytest.mark.parametrize("kwargs", [{"drop_rate": 1.0}, {"drop_rate": -0.1}, {"delay_ms": -1},
                                    {"nan_after_s": -2.0}])
def test_bad_knobs_are_refused(kwargs: dict) -> None:
    with pytest.raises(ValueError, match=next(iter(kwargs))):
        PlcFaults(**kwargs)


def test_the_drop_rate_is_met(chain2: ChainModel) -> None:
    twin = PlcTwin(chain2, 7, PlcFaults(drop_rate=0.1, seed=2))
    drops = sum(twin.drop() for _ in range(5000))
    assert 400 <= drops <= 600
