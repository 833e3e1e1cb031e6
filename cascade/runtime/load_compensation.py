"""Load feed-forward of a cascade: the pressure offsets that carry the downstream chain.

Each module's feed-forward model is calibrated on a module alone; in a chain, the modules
above press on it and its equilibrium under the feed-forward pressures sags away from the
reference (several degrees at the base of a 6-module chain). Left to the integral term, the
sag is removed slowly (the integral gain of a heavily loaded module has to be low for
stability, see :func:`integral_gain_scale`).

What the controller knows (DESIGN 3.3a). This runs on the controller side, so it never
evaluates the plant's force model (the twin's bellows, hysteresis, bending and joint terms).
It uses what the controller declares, :class:`NominalModules`:

- the calibrated feed-forward models: at ``P_ff(alpha, P_agr)`` a module alone on a level
  base holds ``alpha``, so its bellows' torque there is the gravity torque of its own top
  plate, ``tau_b(alpha, P_ff) = g_alone(alpha)``;
- the nominal chain (geometry and masses: the Pinocchio model the resolver uses too) for the
  gravity of the chain, ``g(q)``, and of each module alone;
- the nominal bellows' spring law (eq. 4 and 8 of the declared profile, not the plant's) for
  one thing only, the force per bar of each bellows at its height, which with the bellows
  lengths' Jacobian (eq. 1) gives ``D = d tau_b / dP = J_l^T diag(dF/dP)``.

The bellows' torque near the calibrated equilibrium is then
``tau_b(alpha, P) = g_alone(alpha) + D (P - P_ff(alpha))``: the offsets ``dP`` (three per
module, summing to zero so the aggregate pressure is kept) solve
``D dP = g(q) - g_alone(alpha)``, and the bellows' tilt stiffness at fixed pressures is
``D dP_ff/dalpha - dg_alone/dalpha`` (the feed-forward model's slope says how much pressure
difference a degree takes). It runs at the task rate.
"""

from __future__ import annotations

from collections.abc import Sequence
from dataclasses import dataclass

import numpy as np
import pinocchio as pin

from pneutrunk.cascade.errors import CascadeError
from pneutrunk.modules.calibration.feedforward import FeedForwardModel
from pneutrunk.modules.control.base import FeedForward
from pneutrunk.modules.kinematics import chain_kinematics, geometry_records
from pneutrunk.modules.physics.bellows import spring_force_n
from pneutrunk.modules.physics.multibody import ChainModel

#: Pressure step of the force-per-bar difference quotient [bar].
_DP_BAR = 0.05
#: Share of the bellows' own tilt stiffness a module keeps against the gravity gradient of the
#: chain above it (its P_agr floor). 0.15 left the base of a 7-module chain so close to
#: buckling that its sway (0.6-0.8 Hz) grew under the integral action with the one-cycle I/O
#: delay; at 0.5 it decays (tuned on random reachable goals, seed 11, 4-7 modules).
STIFFNESS_FLOOR_RATIO = 0.5
_DA_RAD = 1e-3


@dataclass(frozen=True)
class NominalModules:
    """What the controller side declares about the modules of a chain (DESIGN 3.3a).

    Attributes:
        chain: The nominal chain: the declared profiles' geometry and masses (Pinocchio), and
            their bellows' spring law for the force per bar. A plant drawn around it
            (:mod:`pneutrunk.modules.twin.plant`) is never passed here.
        feedforward: The calibrated feed-forward model of every module, base to tip.
    """

    chain: ChainModel
    feedforward: tuple[FeedForwardModel, ...]

    def __post_init__(self) -> None:
        if len(self.feedforward) != self.chain.module_count:
            raise CascadeError(f"{len(self.feedforward)} feed-forward models for "
                               f"{self.chain.module_count} modules")

    @classmethod
    def of(cls, chain: ChainModel,
           feedforward: Sequence[FeedForward | FeedForwardModel]) -> NominalModules:
        """From the chain and each module's feed-forward (evaluators or models)."""
        return cls(chain, tuple(f.model if isinstance(f, FeedForward) else f
                                for f in feedforward))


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
        nominal: What the controller declares (never the plant's parameters).
        max_offset_bar: Largest offset per bellows [bar].
        damping_ratio: Damping ratio the sway damping aims at per module (0: none).
        max_damped_rad_s: Above this sway frequency the damping ratio rolls off as
            ``(max / omega)^2`` (the regulators, about 0.4 s to full pressure, cannot follow
            faster sway) [rad/s]. With the one-cycle I/O delay, 10 rad/s made the rate
            feedback excite the 2.5-6 Hz modes of 4- and 7-module chains; 5 rad/s damps
            their 0.8-1.6 Hz sway without (tuned on random reachable goals, seed 11).
    """

    def __init__(self, nominal: NominalModules, max_offset_bar: float = 1.5,
                 damping_ratio: float = 1.5, max_damped_rad_s: float = 5.0) -> None:
        chain = nominal.chain
        self.nominal = nominal
        self.chain = chain
        self.model = chain.model
        self.data = chain.model.createData()
        self.max_offset_bar = float(max_offset_bar)
        self._idx = chain.tilt_q_index
        self.damping_ratio = float(damping_ratio)
        self.max_damped_rad_s = float(max_damped_rad_s)
        self._geometry = geometry_records(chain.profiles)
        self._bellows = [p.bellows for p in chain.profiles]
        self._fitting_m = np.array([[b.fitting_length_m] for b in self._bellows])
        self._feedforward = [FeedForward(m) for m in nominal.feedforward]
        # Each module alone on a level base: what its feed-forward model was calibrated on.
        self._alone = [ChainModel([p]) for p in chain.profiles]
        self._alone_data = [a.model.createData() for a in self._alone]
        data = chain.model.createData()
        m = pin.crba(chain.model, data, np.zeros(chain.model.nq))
        self.inertia_kg_m2 = np.array([0.5 * (m[i, i] + m[j, j]) for i, j in self._idx])

        self._balance = np.zeros((chain.module_count, 3, 3))
        self._damping_rhs = np.zeros((chain.module_count, 3))
        self._mapped = False
        self.damping_nm_s_per_rad = np.zeros(chain.module_count)
        #: The tilt stiffness the damping is sized on, per module [N m/rad] (refreshed with it).
        self.sway_stiffness_nm_per_rad = np.zeros(chain.module_count)

    def _gravity(self, tilts: np.ndarray) -> np.ndarray:
        """Generalised gravity of the chain at the tilts' joints ``(N, 2)`` [N m]."""
        q = self.chain.tilts_to_q(tilts)
        return pin.computeGeneralizedGravity(self.model, self.data, q)[self._idx]

    def _gravity_alone(self, tilts: np.ndarray) -> np.ndarray:
        """Gravity torque of each module alone on a level base ``(N, 2)`` [N m]."""
        out = np.empty((tilts.shape[0], 2))
        for k, (alone, data) in enumerate(zip(self._alone, self._alone_data, strict=True)):
            q = alone.tilts_to_q(tilts[k:k + 1])
            out[k] = pin.computeGeneralizedGravity(alone.model, data, q)[alone.tilt_q_index[0]]
        return out

    def torque_per_bar(self, tilts_rad: np.ndarray, pressures_bar: np.ndarray) -> np.ndarray:
        """``D = d tau_b / dP`` ``(N, 2, 3)`` [N m/bar] of the nominal bellows.

        The force per bar of each bellows at its height (the declared spring law, eq. 4
        and 8) through the lengths' Jacobian (eq. 1): ``tau = J_l^T F`` by virtual work.
        """
        tilts = np.ascontiguousarray(tilts_rad, dtype=float)
        p = np.asarray(pressures_bar, dtype=float)
        _, lengths, jac = chain_kinematics(self._geometry, tilts)
        heights = lengths - self._fitting_m
        force_per_bar = np.array([
            (spring_force_n(b, p[k] + _DP_BAR, heights[k])
             - spring_force_n(b, np.maximum(p[k] - _DP_BAR, 0.0), heights[k]))
            / (p[k] + _DP_BAR - np.maximum(p[k] - _DP_BAR, 0.0))
            for k, b in enumerate(self._bellows)])
        return np.transpose(jac, (0, 2, 1)) * force_per_bar[:, None, :]

    def _feedforward_slope(self, tilts: np.ndarray, p: np.ndarray) -> np.ndarray:
        """``dP_ff/dalpha`` ``(N, 3, 2)`` [bar/rad] at the level ``sum(P)`` of each module."""
        out = np.empty((tilts.shape[0], 3, 2))
        deg = np.degrees(tilts)
        for k, ff in enumerate(self._feedforward):
            level, _ = ff.level_and_spread(float(p[k].sum()))
            jac = ff.model.jacobian(deg[k, 0], deg[k, 1], level)
            out[k] = np.degrees(1.0) * jac.dp_dalpha_bar_per_deg
        return out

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
        alone = self._gravity_alone(tilts)
        if refresh or not self._mapped:
            d = self.torque_per_bar(tilts, p)
            a = np.concatenate([d, np.ones((n, 1, 3))], axis=1)
            try:
                self._balance = np.linalg.inv(a)
            except np.linalg.LinAlgError:
                self._balance = np.zeros((n, 3, 3))
                self._mapped = False
                return np.zeros_like(p)
            self._mapped = True
            total, bellows = self._tilt_stiffness(tilts, p, d, gravity, alone)
            # A module near buckling (gravity eating its stiffness) needs the damping most:
            # size it on at least a fraction of the bellows' own stiffness.
            stiffness = np.maximum(total, STIFFNESS_FLOOR_RATIO * np.maximum(bellows, 0.0))
            self.sway_stiffness_nm_per_rad = stiffness
            omega = np.sqrt(stiffness / self.inertia_kg_m2)
            c = 2.0 * self.damping_ratio * np.sqrt(stiffness * self.inertia_kg_m2)
            # Full damping only for sway the regulators can follow; above their bandwidth a
            # rate feedback through their lag adds phase more than damping: roll off as
            # (omega_max / omega)^2.
            rolloff = np.minimum(1.0, (self.max_damped_rad_s / np.maximum(omega, 1e-9)) ** 2)
            self.damping_nm_s_per_rad = c * rolloff
        # At the feed-forward pressures the bellows carry the module's own plate only.
        rhs = np.concatenate([gravity - alone, np.zeros((n, 1))], axis=1)
        dp = np.einsum("nij,nj->ni", self._balance, rhs)
        return np.clip(dp, -self.max_offset_bar, self.max_offset_bar)

    def tilt_stiffness(self, tilts_rad: np.ndarray, pressures_bar: np.ndarray
                       ) -> tuple[np.ndarray, np.ndarray]:
        """Tilt stiffness of every module about its own joints (mean of x and y) [N m/rad].

        Args:
            tilts_rad: Tilts ``(N, 2)`` [rad].
            pressures_bar: The feed-forward pressures at those tilts ``(N, 3)`` [bar] (their
                sum is the level whose feed-forward slope is used).

        Returns:
            ``(with_gravity, bellows_only)``, each ``(N,)``: the first includes the gravity
            gradient of the chain above (negative: the module buckles without feedback).
        """
        tilts = np.ascontiguousarray(tilts_rad, dtype=float)
        p = np.ascontiguousarray(pressures_bar, dtype=float)
        return self._tilt_stiffness(tilts, p, self.torque_per_bar(tilts, p),
                                    self._gravity(tilts), self._gravity_alone(tilts))

    def _tilt_stiffness(self, tilts: np.ndarray, p: np.ndarray, d: np.ndarray,
                        gravity: np.ndarray, alone: np.ndarray
                        ) -> tuple[np.ndarray, np.ndarray]:
        """:meth:`tilt_stiffness` given ``D`` and the gravity torques at ``tilts``.

        Bellows only: ``-d tau_b/dalpha = D dP_ff/dalpha - dg_alone/dalpha`` (the diagonal);
        with gravity, the gradient ``dg/dalpha`` of the chain's generalised gravity is added
        (negative for the modules above an upright joint: they take stiffness away).
        """
        slope = self._feedforward_slope(tilts, p)            # (N, 3, 2) bar/rad
        held = np.einsum("nij,njk->nik", d, slope)          # (N, 2, 2) N m/rad
        total = np.zeros(tilts.shape[0])
        bellows = np.zeros(tilts.shape[0])
        for axis in range(2):
            ti = tilts.copy()
            ti[:, axis] += _DA_RAD
            own = held[:, axis, axis] - (self._gravity_alone(ti) - alone)[:, axis] / _DA_RAD
            bellows += own / 2.0
            total += (own + (self._gravity(ti) - gravity)[:, axis] / _DA_RAD) / 2.0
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
    comp = LoadCompensation(NominalModules.of(chain, feedforward))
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
    comp = LoadCompensation(NominalModules.of(chain, feedforward))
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
