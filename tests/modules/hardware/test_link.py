"""The shared PLC link: one batched read and one batched write per control cycle."""

from __future__ import annotations

import numpy as np
import pytest

from pneutrunk.modules.hardware.adapter import CommunicationError
from pneutrunk.modules.hardware.link import ChainLink, LinkModuleAdapter, LinkSnapshot


class CountingLink(ChainLink):
    """A link whose exchanges are counted (and can fail)."""

    def __init__(self, slots: int = 4, used=None) -> None:
        super().__init__("counting", slots, 5.0, used)
        self.reads = 0
        self.writes: list[tuple[np.ndarray, np.ndarray]] = []
        self.opens = 0
        self.fail_writes = False

    def open(self) -> None:
        self.opens += 1

    def close(self) -> None:
        pass

    def exchange_read(self) -> LinkSnapshot:
        self.reads += 1
        tilts = np.full((self.slot_count, 2), 0.01 * self.reads)
        return LinkSnapshot(self.now_s(), tilts, np.zeros((self.slot_count, 3)))

    def exchange_write(self, setpoints_bar: np.ndarray, mask: np.ndarray) -> None:
        if self.fail_writes:
            raise CommunicationError(self.name, "BadUserAccessDenied")
        self.writes.append((setpoints_bar.copy(), mask.copy()))
        self.write_error = None


def _modules(link: ChainLink, slots) -> list[LinkModuleAdapter]:
    adapters = [LinkModuleAdapter(link, s, f"m{i + 1}") for i, s in enumerate(slots)]
    for a in adapters:
        a.configure()
        a.activate()
    return adapters


def _cycle(adapters, value: float) -> list:
    readings = [a.read() for a in adapters]
    for a in adapters:
        a.write(np.full(3, value))
    return readings


@pytest.mark.parametrize("slots", [(0, 1, 2), (1, 3)])
def test_one_read_and_one_write_exchange_per_cycle(slots) -> None:
    link = CountingLink()
    adapters = _modules(link, slots)
    assert link.opens == 1                       # the first module connects, once
    for k in range(5):
        readings = _cycle(adapters, float(k))
        assert len({r.tilts_rad[0] for r in readings}) == 1   # one batch for every module
    assert link.reads == 5
    assert len(link.writes) == 5
    setpoints, mask = link.writes[-1]
    assert mask.tolist() == [s in slots for s in range(4)]
    assert np.allclose(setpoints[list(slots)], 4.0)


def test_pending_setpoints_go_out_before_the_next_read_when_the_last_module_is_silent() -> None:
    link = CountingLink()
    adapters = _modules(link, (0, 1))
    writes = len(link.writes)
    adapters[0].read()
    adapters[1].read()
    adapters[0].write(np.full(3, 2.0))           # the last module (a faulted one) writes nothing
    assert len(link.writes) == writes
    adapters[0].read()                           # the next cycle starts: the batch goes first
    assert len(link.writes) == writes + 1 and link.writes[-1][1].tolist()[:2] == [True, False]


def test_a_fault_vents_its_module_at_once() -> None:
    link = CountingLink()
    adapters = _modules(link, (0, 1))
    _cycle(adapters, 3.0)
    adapters[1].error("test")
    setpoints, mask = link.writes[-1]
    assert mask.tolist() == [False, True, False, False] and np.allclose(setpoints[1], 0.0)


def test_refused_setpoints_make_the_reads_no_answer() -> None:
    link = CountingLink()
    adapters = _modules(link, (0,))
    link.fail_writes = True
    with pytest.raises(CommunicationError):
        _cycle(adapters, 1.0)
    with pytest.raises(CommunicationError, match="setpoints not accepted"):
        adapters[0].read()
    link.fail_writes = False
    adapters[0].write(np.full(3, 1.0))
    adapters[0].read()                           # a good write clears it
    assert link.write_error is None


def test_the_last_module_to_close_disconnects() -> None:
    closed = []
    link = CountingLink()
    link.close = lambda: closed.append(True)
    adapters = _modules(link, (0, 1))
    adapters[0].close()
    assert not closed
    adapters[1].close()
    assert closed == [True]


def test_a_slot_outside_the_plc_is_refused() -> None:
    with pytest.raises(IndexError, match="slot 4 outside 0..3"):
        LinkModuleAdapter(CountingLink(), 4, "m5")
