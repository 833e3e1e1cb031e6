"""Load feed-forward of a cascade: the pressure offsets that carry the downstream chain.

Each module's feed-forward model is calibrated on a module alone; in a chain, the modules
above press on it and its equilibrium under the feed-forward pressures sags away from the
reference (several degrees at the base of a 6-module chain). Left to the integral term, the
sag is removed slowly (the integral gain of a heavily loaded module has to be low for
stability, see :func:`integral_gain_scale`).

:class:`LoadCompensation` computes, at the reference tilts, the static torque balance of the
whole chain with the profile's bellows model
(:class:`pneutrunk.modules.physics.dynamics.BellowsForceModel`, relaxed hysteresis) against
Pinocchio's generalised gravity, and the pressure offsets
``dP`` (three per module, summing to zero so the aggregate pressure is kept) that close it
to first order: ``D dP = g(q) - tau_b(q, P_ff)`` with ``D = d tau_b / dP`` by finite
differences. It runs at the task rate.
"""

from __future__ import annotations

import numpy as np
import pinocchio as pin

from pneutrunk.cascade.errors import CascadeError
from pneutrunk.modules.control.base import FeedForward
from pneutrunk.modules.physics.dynamics import BellowsForceModel
from pneutrunk.modules.physics.multibody import ChainModel

_DP_BAR = 0.05
#: Share of the bellows' own tilt stiffness a module keeps against the gravity gradient of the
#: chain above it (its P_agr floor). 0.15 left the base of a 7-module chain so close to
#: buckling that its sway (0.6-0.8 Hz) grew under the integral action with the one-cycle I/O
#: delay; at 0.5 it decays (tuned on random reachable goals, seed 11, 4-7 modules).
STIFFNESS_FLOOR_RATIO = 0.5
_DA_RAD = 1e-3


class CannotStandError(CascadeError):
    """A module would need more ``P_agr`` than its feed-forward model covers to carry the chain.

    Attributes:
        module: 1-based module number (base is 1).
        needed_bar: The ``P_agr`` it needs to stand at home [bar] (``inf``: none does).
        model_max_bar: Where its feed-forward model ends [bar].
    """

    def __init__(self, module: int, needed_bar: float, model_max_bar: float) -> None:
        self.module = module
        self.needed_bar = needed_bar
        self.model_max_bar = model_max_bar
        needs = (f"P_agr >= {needed_bar:.1f} bar" if np.isfinite(needed_bar)
                 else "more P_agr than its bellows can give (3 x the working maximum)")
        super().__init__(
            f"module {module} cannot hold the chain above it at home: it needs {needs} to keep "
            f"{STIFFNESS_FLOOR_RATIO:g} of its bellows' tilt stiffness against the load, but "
            f"its feed-forward model ends at {model_max_bar:.1f} bar (use fewer modules, a "
            "lighter payload or a model calibrated to higher P_agr)")


class LoadCompensation:
    """Pressure offsets that balance gravity at the reference tilts.

    Args:
        chain: The chain model (profiles, Pinocchio model).
        max_offset_bar: Largest offset per bellows [bar].
        damping_ratio: Damping ratio the sway damping aims at per module (0: none).
        max_damped_rad_s: Above this sway frequency the damping ratio rolls off as
            ``(max / omega)^2`` (the regulators, about 0.4 s to full pressure, cannot follow
            faster sway) [rad/s]. With the one-cycle I/O delay, 10 rad/s made the rate
            feedback excite the 2.5-6 Hz modes of 4- and 7-module chains; 5 rad/s damps
            their 0.8-1.6 Hz sway without (tuned on random reachable goals, seed 11).
    """

    def __init__(self, chain: ChainModel, max_offset_bar: float = 1.5,
                 damping_ratio: float = 1.5, max_damped_rad_s: float = 5.0) -> None:
        self.chain = chain
        self.model = chain.model
        self.data = chain.model.createData()
        self.forces = BellowsForceModel(chain)
        self.max_offset_bar = float(max_offset_bar)
        self._idx = chain.tilt_q_index
        self.damping_ratio = float(damping_ratio)
        self.max_damped_rad_s = float(max_damped_rad_s)
        data = chain.model.createData()
        m = pin.crba(chain.model, data, np.zeros(chain.model.nq))
        self.inertia_kg_m2 = np.array([0.5 * (m[i, i] + m[j, j]) for i, j in self._idx])

        self._balance = np.zeros((chain.module_count, 3, 3))
        self._damping_rhs = np.zeros((chain.module_count, 3))
        self._mapped = False
        self.damping_nm_s_per_rad = np.zeros(chain.module_count)

    def _gravity(self, tilts: np.ndarray) -> np.ndarray:
        q = self.chain.tilts_to_q(tilts)
        return pin.computeGeneralizedGravity(self.model, self.data, q)[self._idx]

    def offsets_bar(self, tilts_rad: np.ndarray, pressures_bar: np.ndarray,
                    refresh: bool = True) -> np.ndarray:
        """Offsets ``(N, 3)`` [bar] to add to the feed-forward ``pressures_bar`` ``(N, 3)``.

        Args:
            tilts_rad: Reference tilts ``(N, 2)`` [rad].
            pressures_bar: Feed-forward pressures at those tilts ``(N, 3)`` [bar].
            refresh: Also recompute the torque-to-pressure map (used here and by
                :meth:`damping_offsets_bar`) and the sway damping; without, the last ones
                are used (they change slowly along a path).
        """
        tilts = np.ascontiguousarray(tilts_rad, dtype=float)
        p = np.ascontiguousarray(pressures_bar, dtype=float)
        n = tilts.shape[0]
        gravity = self._gravity(tilts)
        heights = self.forces.heights(tilts)
        b0 = self.forces.static_torques(tilts, p, heights)
        if refresh or not self._mapped:
            d = np.empty((n, 2, 3))
            for i in range(3):  # gravity does not depend on the pressures
                pi = p.copy()
                pi[:, i] += _DP_BAR
                d[:, :, i] = (self.forces.static_torques(tilts, pi, heights) - b0) / _DP_BAR
            a = np.concatenate([d, np.ones((n, 1, 3))], axis=1)
            try:
                self._balance = np.linalg.inv(a)
            except np.linalg.LinAlgError:
                self._balance = np.zeros((n, 3, 3))
                self._mapped = False
                return np.zeros_like(p)
            self._mapped = True
            total, bellows = self._tilt_stiffness(tilts, p, gravity, b0)
            # A module near buckling (gravity eating its stiffness) needs the damping most:
            # size it on at least a fraction of the bellows' own stiffness.
            stiffness = np.maximum(total, STIFFNESS_FLOOR_RATIO * np.maximum(bellows, 0.0))
            omega = np.sqrt(stiffness / self.inertia_kg_m2)
            c = 2.0 * self.damping_ratio * np.sqrt(stiffness * self.inertia_kg_m2)
            # Full damping only for sway the regulators can follow; above their bandwidth a
            # rate feedback through their lag adds phase more than damping: roll off as
            # (omega_max / omega)^2.
            rolloff = np.minimum(1.0, (self.max_damped_rad_s / np.maximum(omega, 1e-9)) ** 2)
            self.damping_nm_s_per_rad = c * rolloff
        rhs = np.concatenate([gravity - b0, np.zeros((n, 1))], axis=1)
        dp = np.einsum("nij,nj->ni", self._balance, rhs)
        return np.clip(dp, -self.max_offset_bar, self.max_offset_bar)

    def tilt_stiffness(self, tilts_rad: np.ndarray, pressures_bar: np.ndarray
                       ) -> tuple[np.ndarray, np.ndarray]:
        """Tilt stiffness of every module about its own joints (mean of x and y) [N m/rad].

        Returns:
            ``(with_gravity, bellows_only)``, each ``(N,)``: the first includes the gravity
            gradient of the chain above (negative: the module buckles without feedback).
        """
        tilts = np.ascontiguousarray(tilts_rad, dtype=float)
        p = np.ascontiguousarray(pressures_bar, dtype=float)
        return self._tilt_stiffness(tilts, p, self._gravity(tilts),
                                    self.forces.static_torques(tilts, p))

    def _tilt_stiffness(self, tilts: np.ndarray, p: np.ndarray, gravity: np.ndarray,
                        b0: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        """:meth:`tilt_stiffness` given the gravity and bellows torques at ``tilts``.

        The bellows torques of each perturbed configuration serve both the total and the
        bellows-only stiffness (each is evaluated once, not twice).
        """
        r0 = b0 - gravity
        total = np.zeros(tilts.shape[0])
        bellows = np.zeros(tilts.shape[0])
        for axis in range(2):
            ti = tilts.copy()
            ti[:, axis] += _DA_RAD
            bi = self.forces.static_torques(ti, p)
            total += -((bi - self._gravity(ti))[:, axis] - r0[:, axis]) / _DA_RAD / 2.0
            bellows += -(bi[:, axis] - b0[:, axis]) / _DA_RAD / 2.0
        return total, bellows

    def damping_offsets_bar(self, rates_rad_s: np.ndarray) -> np.ndarray:
        """Sway-damping pressure offsets ``(N, 3)`` [bar] at tilt rates ``(N, 2)`` [rad/s].

        Per module the offsets sum to zero and make the torque ``-c_k * rate``.
        """
        torque = -self.damping_nm_s_per_rad[:, None] * np.asarray(rates_rad_s, dtype=float)
        rhs = self._damping_rhs    # (N, 3), last column stays zero (the sum condition)
        rhs[:, :2] = torque
        dp = np.einsum("nij,nj->ni", self._balance, rhs)
        return np.clip(dp, -self.max_offset_bar, self.max_offset_bar)


class CompensatedFeedForward(FeedForward):
    """The calibrated feed-forward plus a load offset set from outside (task rate).

    Evaluates the same model as :class:`~pneutrunk.modules.control.base.FeedForward` (eq. 10,
    extended the same way outside the ``P_agr`` range), through its methods: it runs every
    control cycle of every module.

    Args:
        base: The module's feed-forward evaluator.
    """

    def __init__(self, base: FeedForward) -> None:
        super().__init__(base.model)
        self.offset_bar = np.zeros(3)
        self._last: tuple[float, float, float, np.ndarray] | None = None

    def base_pressures_bar(self, reference_deg: np.ndarray, stiffness_bar: float) -> np.ndarray:
        """The calibrated feed-forward alone ``(3,)`` [bar]."""
        ax, ay = float(reference_deg[0]), float(reference_deg[1])
        stiffness = float(stiffness_bar)
        last = self._last
        # The same reference and stiffness come back within a cycle (the load update, the
        # controller, its governor) and between task ticks: reuse the last evaluation.
        if last is not None and last[0] == ax and last[1] == ay and last[2] == stiffness:
            return last[3].copy()
        p = FeedForward.__call__(self, reference_deg, stiffness)
        self._last = (ax, ay, stiffness, p)
        return p.copy()

    def __call__(self, reference_deg: np.ndarray, stiffness_bar: float) -> np.ndarray:
        """Feed-forward pressures plus the load offset ``(3,)`` [bar] (not clamped)."""
        return self.base_pressures_bar(reference_deg, stiffness_bar) + self.offset_bar

    def pressures_at_levels(self, reference_deg: np.ndarray,
                            levels_bar: np.ndarray) -> np.ndarray:
        """Feed-forward plus load offset ``(L, 3)`` [bar] at one tilt for many levels."""
        return super().pressures_at_levels(reference_deg, levels_bar) + self.offset_bar


def stability_stiffness_bar(chain: ChainModel, feedforward: list[FeedForward],
                            requested_bar: np.ndarray, p_agr_max_bar: np.ndarray,
                            min_ratio: float = STIFFNESS_FLOOR_RATIO,
                            step_bar: float = 0.25) -> np.ndarray:
    """Smallest ``P_agr`` ``(N,)`` [bar] (not below ``requested_bar``) a module stands at.

    A module low in a long chain carries the modules above it like an inverted pendulum:
    their gravity gradient takes away tilt stiffness, and below some ``P_agr`` the module
    buckles without feedback (its gravity-included stiffness is negative). The level chosen
    keeps at least ``min_ratio`` of the bellows' own stiffness; modules that cannot reach it
    get ``p_agr_max_bar``.
    """
    comp = LoadCompensation(chain)
    n = chain.module_count
    out = np.array(requested_bar, dtype=float)
    pending = np.ones(n, dtype=bool)
    level = out.copy()
    while np.any(pending):
        ff = np.array([feedforward[k](np.zeros(2), level[k]) for k in range(n)])
        total, bellows = comp.tilt_stiffness(np.zeros((n, 2)), ff)
        ok = total >= min_ratio * bellows
        done = pending & (ok | (level >= p_agr_max_bar))
        out[done] = np.minimum(level[done], p_agr_max_bar[done])
        pending &= ~done
        level = np.where(pending, np.minimum(level + step_bar, p_agr_max_bar), level)
    return out


def check_can_stand(chain: ChainModel, feedforward: list[FeedForward],
                    p_agr_max_bar: np.ndarray) -> None:
    """Refuse a chain whose modules cannot carry it at home within their models' ``P_agr``.

    Args:
        chain: The chain model.
        feedforward: Each module's feed-forward evaluator.
        p_agr_max_bar: ``(N,)`` upper end of each module's model [bar].

    Raises:
        CannotStandError: For the first module (from the base) that needs more.
    """
    n = chain.module_count
    ceiling = np.array([3.0 * p.pressure_max_bar for p in chain.profiles])
    needed = stability_stiffness_bar(chain, feedforward, np.zeros(n), ceiling)
    comp = LoadCompensation(chain)
    ff = np.array([feedforward[k](np.zeros(2), needed[k]) for k in range(n)])
    total, bellows = comp.tilt_stiffness(np.zeros((n, 2)), ff)
    reachable = total >= STIFFNESS_FLOOR_RATIO * bellows
    for k in range(n):
        need = float(needed[k]) if reachable[k] else float("inf")
        if need > float(p_agr_max_bar[k]) + 1e-9:
            raise CannotStandError(k + 1, need, float(p_agr_max_bar[k]))


def integral_gain_scale(chain: ChainModel) -> np.ndarray:
    """Integral gain factor ``(N,)`` per module: ``sqrt(I_alone / I_k)``.

    ``I_k`` is the inertia the module's x joint sees in the chain (diagonal of the joint
    space inertia matrix, CRBA at zero tilt), ``I_alone`` the same for a module carrying
    nothing but its own plate (the paper's single module, for which the gain schedule was
    tuned). The sway frequency of a loaded module falls as ``1/sqrt(I_k)``; scaling the
    integral gain alike keeps the integral crossover at the same fraction of it.
    """
    data = chain.model.createData()
    m = pin.crba(chain.model, data, np.zeros(chain.model.nq))
    idx = chain.tilt_q_index
    inertia = np.array([m[idx[k, 0], idx[k, 0]] for k in range(chain.module_count)])
    alone = ChainModel([chain.profiles[-1]])
    m1 = pin.crba(alone.model, alone.model.createData(), np.zeros(alone.model.nq))
    reference = m1[alone.tilt_q_index[0, 0], alone.tilt_q_index[0, 0]]
    return np.minimum(1.0, np.sqrt(reference / inertia))
