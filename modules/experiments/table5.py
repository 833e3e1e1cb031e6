"""Dynamic identification from the paper's Table 5 (issue 12, DESIGN 3.3a).

The twin's dynamic parameters that the static cloud cannot see (regulator lag and dead time,
the bellows' viscoelastic creep, the universal joint's friction) are fitted so that the
paper's PID with Table 4's gains, run in the step experiment (:mod:`.step`) on the twin,
reproduces Table 5's PID column: rise time, 5 % settling, first maximum and overshoot of the
four transitions. The FFvI column is then predicted without further tuning: it is the
held-out check.

The fit is a bounded Nelder-Mead search (``scipy.optimize.minimize``) in the logarithms of
the parameters, over the same closed-loop step simulation the experiment runs: the figures
are step functions of the parameters (a settling time jumps when an oscillation crosses the
band), so no gradient method applies.
"""

from __future__ import annotations

import dataclasses
import math
from collections.abc import Callable, Mapping, Sequence
from dataclasses import dataclass

import numpy as np
from scipy.optimize import minimize

from pneutrunk.modules.errors import InvalidInputError
from pneutrunk.modules.experiments import step
from pneutrunk.modules.experiments.common import Setup
from pneutrunk.modules.profile.parameters import ModuleProfile
from pneutrunk.modules.twin.report import free_bellows_step

#: Paper's settling time of PID x 8 -> -8, printed as "5<": a lower bound [s].
PID_SETTLING_LOWER_BOUND_S = 5.0
#: Table 5's figures, in :data:`step.PAPER`'s order of transitions.
FIGURES = ("rise_s", "settling_s", "first_max_s", "overshoot_pct")


@dataclass(frozen=True)
class DynamicParameter:
    """One fitted parameter of a profile, with the bounds of the search.

    Attributes:
        group: ``"regulator"``, ``"bellows"`` or ``""`` (a field of the profile itself).
        name: Field name (its unit is in the name).
        lower: Smallest value searched (> 0: the search is in logarithms).
        upper: Largest value searched.
    """

    group: str
    name: str
    lower: float
    upper: float

    @property
    def path(self) -> str:
        """``group.name`` as in a profile YAML."""
        return f"{self.group}.{self.name}" if self.group else self.name


#: The parameters the fit moves, with physically plausible ranges: ITV1050 lags of tens of
#: ms to a second; up to 0.2 s of transport delay in the tubes; the bent bellows' rubber
#: creep up to several times the module's static tilt stiffness (about 100 N m/rad at
#: 9 bar), relaxing over seconds (the paper's passive return is not settled after 8 s); joint
#: friction up to a third of a bar's torque on one bellows (about 30 N m).
DYNAMIC_PARAMETERS: tuple[DynamicParameter, ...] = (
    DynamicParameter("regulator", "fill_time_constant_s", 0.02, 1.5),
    DynamicParameter("regulator", "exhaust_time_constant_s", 0.05, 4.0),
    DynamicParameter("regulator", "dead_time_s", 0.002, 0.2),
    DynamicParameter("", "bending_creep_stiffness_nm_per_rad", 1.0, 3000.0),
    DynamicParameter("", "bending_creep_time_s", 0.3, 15.0),
    DynamicParameter("", "joint_friction_nm", 0.01, 10.0),
)
#: Where the search starts unless told otherwise: the default regulator, a 10 ms delay, and
#: a creep arm of the order of the module's tilt stiffness (a first probe showed settling of
#: seconds there; the search moves every parameter from it).
FIT_START: dict[str, float] = {
    "regulator.fill_time_constant_s": 0.06, "regulator.exhaust_time_constant_s": 0.25,
    "regulator.dead_time_s": 0.01, "bending_creep_stiffness_nm_per_rad": 300.0,
    "bending_creep_time_s": 3.0, "joint_friction_nm": 0.1,
}
#: The paper's free bellows (Fig. 5) rises 0 -> 5 bar in about 0.4 s: a regulator that fits
#: Table 5 must not break it, so its misfit is part of the cost.
FIG5_RISE_S = 0.4


def dynamic_values(profile: ModuleProfile,
                   parameters: Sequence[DynamicParameter] = DYNAMIC_PARAMETERS
                   ) -> dict[str, float]:
    """The profile's current values of ``parameters``, by :attr:`DynamicParameter.path`."""
    out = {}
    for p in parameters:
        owner = getattr(profile, p.group) if p.group else profile
        out[p.path] = float(getattr(owner, p.name))
    return out


def with_dynamics(profile: ModuleProfile, values: Mapping[str, float],
                  name: str | None = None) -> ModuleProfile:
    """``profile`` with the fields ``values`` names (``group.name`` paths) replaced.

    Raises:
        InvalidInputError: On a path that is not a field of the profile.
    """
    groups: dict[str, dict[str, float]] = {}
    for path, value in values.items():
        group, _, field = path.rpartition(".")
        owner = getattr(profile, group) if group else profile
        if group not in ("", "regulator", "bellows") or not hasattr(owner, field):
            raise InvalidInputError("dynamics", f"'{path}' is not a field of the profile")
        groups.setdefault(group, {})[field] = float(value)
    changes: dict[str, object] = dict(groups.pop("", {}))
    for group, fields in groups.items():
        changes[group] = dataclasses.replace(getattr(profile, group), **fields)
    if name is not None:
        changes["name"] = name
    return dataclasses.replace(profile, **changes)


@dataclass(frozen=True)
class Table5Row:
    """One transition of Table 5: the twin's figures beside the paper's.

    Attributes:
        transition: e.g. ``"x -8 -> 8"``.
        rise_s: 10-90 % rise time [s] (``None``: 90 % not reached).
        rise_paper_s: The paper's [s].
        settling_s: 5 % settling time [s] (``None``: not settled within the hold).
        settling_paper_s: The paper's [s].
        settling_paper_is_lower_bound: The paper prints only "more than" this value.
        first_max_s: Time of the first maximum [s].
        first_max_paper_s: The paper's [s].
        overshoot_pct: Overshoot [% of the step].
        overshoot_paper_pct: The paper's [%].
    """

    transition: str
    rise_s: float | None
    rise_paper_s: float
    settling_s: float | None
    settling_paper_s: float
    settling_paper_is_lower_bound: bool
    first_max_s: float | None
    first_max_paper_s: float
    overshoot_pct: float | None
    overshoot_paper_pct: float

    def settling_within(self, tolerance: float) -> bool:
        """Settling within ``+-tolerance`` (relative) of the paper's, or beyond its bound."""
        if self.settling_paper_is_lower_bound:
            return self.settling_s is None or self.settling_s >= (
                (1.0 - tolerance) * self.settling_paper_s)
        if self.settling_s is None:
            return False
        return abs(self.settling_s / self.settling_paper_s - 1.0) <= tolerance

    def to_dict(self) -> dict:
        """JSON-ready dictionary."""
        return dataclasses.asdict(self)


def table5_rows(transitions: Sequence[dict], controller: str) -> list[Table5Row]:
    """Rows of ``controller`` from the step experiment's four transitions."""
    rows = []
    for key, ours in zip(step.PAPER, transitions, strict=True):
        paper = step.PAPER[key][controller]
        bound = paper[1] is None
        rows.append(Table5Row(
            transition=f"{key[0]} {key[1]:g} -> {key[2]:g}",
            rise_s=ours["rise_s"], rise_paper_s=paper[0],
            settling_s=ours["settling_s"],
            settling_paper_s=PID_SETTLING_LOWER_BOUND_S if bound else paper[1],
            settling_paper_is_lower_bound=bound,
            first_max_s=ours["first_max_s"], first_max_paper_s=paper[2],
            overshoot_pct=ours["overshoot_pct"], overshoot_paper_pct=paper[3]))
    return rows


@dataclass(frozen=True)
class StepTiming:
    """Length of the step runs (the step experiment's full run by default).

    Attributes:
        warmup_s: Hold at the first pose before the scored steps [s].
        hold_s: Length of each scored step [s] (the paper's slowest settles in 8 s).
    """

    warmup_s: float = 10.0
    hold_s: float = 12.0


#: Step runs of the fit: a shorter warm-up and hold than the experiment's (the paper's
#: slowest PID settles in 8.04 s), a quarter less simulation per evaluation.
FIT_TIMING = StepTiming(warmup_s=6.0, hold_s=10.0)


def measure_table5(setup: Setup, controllers: Sequence[str] = ("pid", "ffvi"),
                   timing: StepTiming | None = None) -> dict[str, list[Table5Row]]:
    """Run the step experiment's sequence per controller and tabulate it as Table 5."""
    timing = timing or StepTiming()
    out = {}
    for i, name in enumerate(controllers):
        _, transitions = step.run_controller(setup, name, timing.warmup_s, timing.hold_s, i)
        out[name] = table5_rows(transitions, name)
    return out


def _log_ratio(ours: float | None, paper: float, missing: float) -> float:
    value = missing if ours is None or ours <= 0 else ours
    return math.log(max(value, 1e-3) / paper)


def table5_cost(rows: Sequence[Table5Row], hold_s: float) -> float:
    """Misfit of a PID column to the paper's.

    Squared log ratios of the times, settling weighted 4x (the target), overshoot as its
    difference in units of 10 % of the step. A lower-bound settling costs only when below
    its bound; a figure the run did not reach counts as the hold's length.
    """
    cost = 0.0
    for r in rows:
        cost += _log_ratio(r.rise_s, r.rise_paper_s, hold_s) ** 2
        cost += _log_ratio(r.first_max_s, r.first_max_paper_s, hold_s) ** 2
        settle = _log_ratio(r.settling_s, r.settling_paper_s, hold_s)
        if r.settling_paper_is_lower_bound:
            settle = min(settle, 0.0)
        cost += 4.0 * settle ** 2
        cost += ((r.overshoot_pct or 0.0) - r.overshoot_paper_pct) ** 2 / 100.0
    return cost


@dataclass(frozen=True)
class DynamicFit:
    """Result of :func:`fit_dynamics`.

    Attributes:
        values: Fitted values by parameter path.
        start_values: Values the search started from.
        cost: :func:`table5_cost` at the fitted values.
        start_cost: The same at the start.
        evaluations: Closed-loop simulations run.
        pid: The PID column at the fitted values.
    """

    values: dict[str, float]
    start_values: dict[str, float]
    cost: float
    start_cost: float
    evaluations: int
    pid: list[Table5Row]


def fit_dynamics(profile: ModuleProfile, setup: Setup, max_evaluations: int = 80,
                 timing: StepTiming | None = None, start: Mapping[str, float] | None = None,
                 progress: Callable[[int, float], None] | None = None) -> DynamicFit:
    """Fit :data:`DYNAMIC_PARAMETERS` of the plant ``profile`` to Table 5's PID column.

    The cost is :func:`table5_cost` plus the squared log ratio of the free bellows' 0 -> 5
    bar rise to Fig. 5's :data:`FIG5_RISE_S`.

    Args:
        profile: Plant profile to fit (its static parameters are kept).
        setup: Controller side (the nominal profile the PID declares; its ``plant`` is
            replaced by each candidate).
        max_evaluations: Budget of closed-loop simulations.
        timing: Length of the step runs (default :data:`FIT_TIMING`).
        start: Values to start from (default :data:`FIT_START`).
        progress: Called with ``(evaluations, best cost so far)`` after each simulation.

    Raises:
        InvalidInputError: On a budget below the parameter count plus one.
    """
    params = DYNAMIC_PARAMETERS
    if max_evaluations < len(params) + 1:
        raise InvalidInputError("max_evaluations", f"needs at least {len(params) + 1} "
                                f"simulations, got {max_evaluations}")
    timing = timing or FIT_TIMING
    lower = np.log([p.lower for p in params])
    upper = np.log([p.upper for p in params])
    start_values = dict(FIT_START if start is None else start)
    x0 = np.clip(np.log(np.maximum([start_values[p.path] for p in params], 1e-12)),
                 lower, upper)
    cache: dict[tuple, tuple[float, list[Table5Row]]] = {}
    best = [math.inf]

    def evaluate(x: np.ndarray) -> tuple[float, list[Table5Row]]:
        key = tuple(np.round(x, 9))
        if key not in cache:
            values = {p.path: float(v) for p, v in zip(params, np.exp(x), strict=True)}
            plant = with_dynamics(profile, values)
            rows = measure_table5(dataclasses.replace(setup, plant=plant), ("pid",),
                                  timing)["pid"]
            rise_s = free_bellows_step(plant)[0]
            fig5 = _log_ratio(rise_s if math.isfinite(rise_s) else None, FIG5_RISE_S, 3.0)
            cache[key] = (table5_cost(rows, timing.hold_s) + fig5 ** 2, rows)
            best[0] = min(best[0], cache[key][0])
            if progress is not None:
                progress(len(cache), best[0])
        return cache[key]

    start_cost = evaluate(x0)[0]
    # Initial simplex: a quarter of each log range, so the first steps probe every parameter.
    simplex = np.vstack([x0] + [np.clip(x0 + np.eye(len(params))[i] * 0.25 * (upper - lower)
                                        * (1 if x0[i] < (lower[i] + upper[i]) / 2 else -1),
                                        lower, upper) for i in range(len(params))])
    result = minimize(lambda x: evaluate(x)[0], x0, method="Nelder-Mead",
                      bounds=list(zip(lower, upper, strict=True)),
                      options={"maxfev": max_evaluations - 1, "initial_simplex": simplex,
                               "xatol": 1e-3, "fatol": 1e-3})
    cost, rows = evaluate(result.x)
    values = {p.path: float(v) for p, v in zip(params, np.exp(result.x), strict=True)}
    return DynamicFit(values, start_values, cost, start_cost, len(cache), rows)
