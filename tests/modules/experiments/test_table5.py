"""Table 5 (issue 12): the twin's step figures beside the paper's, and the dynamic fit."""

import dataclasses

import pytest

from pneutrunk.modules.errors import InvalidInputError
from pneutrunk.modules.experiments import step, table5
from pneutrunk.modules.experiments.common import Setup
from pneutrunk.modules.profile.parameters import PNEUTRUNK


def _transitions(scale: float = 1.0, settle: float | None = None) -> list[dict]:
    """The paper's own PID figures as step-experiment transitions (times scaled)."""
    out = []
    for key in step.PAPER:
        rise, settling, first_max, overshoot = step.PAPER[key]["pid"]
        out.append({"rise_s": rise * scale,
                    "settling_s": settle if settling is None else settling * scale,
                    "first_max_s": first_max * scale, "overshoot_pct": overshoot})
    return out


def test_rows_carry_the_papers_values_and_the_lower_bound():
    rows = table5.table5_rows(_transitions(settle=6.0), "pid")
    assert [r.transition for r in rows] == ["x -8 -> 8", "y 10 -> -10", "x 8 -> -8",
                                            "y -10 -> 10"]
    assert [r.settling_paper_s for r in rows] == [5.42, 4.5, 5.0, 8.04]
    assert [r.settling_paper_is_lower_bound for r in rows] == [False, False, True, False]
    assert set(rows[0].to_dict()) == {
        "transition", "rise_s", "rise_paper_s", "settling_s", "settling_paper_s",
        "settling_paper_is_lower_bound", "first_max_s", "first_max_paper_s", "overshoot_pct",
        "overshoot_paper_pct"}


@pytest.mark.parametrize(("scale", "within"), [(1.0, 4), (1.25, 4), (0.65, 1), (1.4, 1)])
def test_settling_within_30_percent(scale, within):
    # The lower-bound row ("5<") holds for any settling from 3.5 s on, or none (here).
    rows = table5.table5_rows(_transitions(scale, settle=None), "pid")
    assert sum(r.settling_within(0.3) for r in rows) == within


def test_the_cost_is_lowest_at_the_papers_figures():
    exact = table5.table5_cost(table5.table5_rows(_transitions(settle=6.0), "pid"), 12.0)
    slower = table5.table5_cost(table5.table5_rows(_transitions(1.5, settle=9.0), "pid"), 12.0)
    assert exact == pytest.approx(0.0, abs=1e-12)
    assert slower > 1.0


def test_with_dynamics_changes_only_the_named_fields():
    fitted = table5.with_dynamics(PNEUTRUNK, {"regulator.dead_time_s": 0.03,
                                              "joint_friction_nm": 0.5}, name="fitted")
    assert fitted.regulator.dead_time_s == 0.03 and fitted.joint_friction_nm == 0.5
    assert fitted.name == "fitted" and fitted.bellows == PNEUTRUNK.bellows
    assert table5.dynamic_values(fitted)["regulator.dead_time_s"] == 0.03


def test_an_unknown_parameter_path_is_refused():
    with pytest.raises(InvalidInputError, match="regulator.valve_size"):
        table5.with_dynamics(PNEUTRUNK, {"regulator.valve_size": 1.0})


def test_a_budget_below_the_simplex_is_refused():
    with pytest.raises(InvalidInputError, match="max_evaluations"):
        table5.fit_dynamics(PNEUTRUNK, Setup(), max_evaluations=3)


def test_the_shipped_table5_profile_reproduces_the_pid_settling():
    # Issue 12's target: PID settling within +-30 % of Table 5 in at least 3 of 4
    # transitions, on the step experiment's full run, with the controller declaring the
    # default module (the fitted profile's statics are the default's).
    from pneutrunk.modules.profile.parameters import get_profile

    plant = get_profile("pneutrunk_table5")
    assert dataclasses.replace(plant, name="x", regulator=PNEUTRUNK.regulator, **{
        k: getattr(PNEUTRUNK, k) for k in ("bending_creep_stiffness_nm_per_rad",
                                           "bending_creep_time_s", "joint_friction_nm")}
    ) == dataclasses.replace(PNEUTRUNK, name="x")
    rows = table5.measure_table5(Setup(plant=plant), ("pid",))["pid"]
    assert sum(r.settling_within(0.3) for r in rows) >= 3
