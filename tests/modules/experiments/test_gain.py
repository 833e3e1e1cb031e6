"""The gain experiment's checks: exact comparisons, and plain words where the paper fails."""

from __future__ import annotations

import copy

import pytest

from pneutrunk.modules.experiments.gain import claim_notes, evaluate_checks


def _r(overshoot_deg: float, settling_s: float) -> dict:
    return {"overshoot_deg": overshoot_deg, "settling_s": settling_s, "iae": 1.0}


#: A section where the variable gain is the paper's: no worse than the better constant in
#: every case, better than each somewhere.
PAPER_LIKE = {
    "large_step": {"ki350": _r(1.5, 0.80), "ki75": _r(0.0, 2.50), "variable": _r(0.6, 0.70)},
    "small_step": {"ki350": _r(0.4, 0.60), "ki75": _r(0.0, 0.90), "variable": _r(0.0, 0.60)},
    "large_residual": {"ki350": _r(0.9, 1.20), "ki75": _r(0.0, 3.00), "variable": _r(0.5, 1.00)},
}


def test_the_paper_like_section_meets_both_checks_and_has_no_claim_notes() -> None:
    assert all(evaluate_checks(PAPER_LIKE).values())
    assert claim_notes(PAPER_LIKE) == []


@pytest.mark.parametrize("settling_s, met", [(0.80, True), (0.81, False)])
def test_one_control_period_later_is_worse_not_a_tie(settling_s: float, met: bool) -> None:
    # Session 3 passed the check on 0.49 vs 0.48 s through a 0.01 s tie allowance.
    section = copy.deepcopy(PAPER_LIKE)
    section["large_step"]["variable"] = _r(0.0, settling_s)
    section["large_step"]["ki75"] = _r(0.0, 0.80)   # the better constant now settles at 0.80
    section["large_step"]["ki350"] = _r(2.5, 0.60)  # over the 2 deg limit: not the better one
    assert evaluate_checks(section)["variable_no_worse_than_better_constant"] is met


def test_more_overshoot_than_350_is_reported_as_not_reproduced() -> None:
    section = copy.deepcopy(PAPER_LIKE)
    for case in section:
        section[case]["variable"]["overshoot_deg"] = section[case]["ki350"]["overshoot_deg"] + 0.01
    notes = claim_notes(section)
    assert any(n.startswith("NOT REPRODUCED: the variable gain overshoots more than K=350 in "
                            "large_step, small_step, large_residual (3 of 3") for n in notes)
    # ... and the check it breaks names the paper's claim.
    assert any("check variable_no_worse_than_better_constant failed" in n for n in notes)
