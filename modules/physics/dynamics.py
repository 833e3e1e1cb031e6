"""Forward dynamics of a chain of bellows modules on Pinocchio (DESIGN 4.2).

Joint torques come from the bellows forces through ``dl/dq`` (virtual work), plus bending
stiffness, joint damping, mechanical stops and optional external wrenches; gravity and the
coupled rigid-body dynamics of the whole chain are Pinocchio's ``aba``. Each bellows has
its own regulator lag, hysteresis (play operator) and viscoelastic creep state. Integration
is fixed-step semi-implicit Euler (1 kHz default: the stiffest mode is about 100 rad/s).

One module is a chain of length one: the single-module twin and the cascade twin both
use :class:`ChainDynamics` unchanged.
"""

from __future__ import annotations

from collections.abc import Sequence
from dataclasses import dataclass

import numpy as np
import pinocchio as pin

from pneutrunk.modules.errors import InvalidInputError
from pneutrunk.modules.kinematics import chain_kinematics
from pneutrunk.modules.physics.forces import (
    BELLOWS_STATE_DTYPE,
    MOTION_DTYPE,
    RELAXATION_DTYPE,
    bellows_torques,
    chain_records,
    relaxation_records,
    twin_step_to_forces,
)
from pneutrunk.modules.physics.multibody import ChainModel
from pneutrunk.modules.physics.regulator import RegulatorBank


@dataclass(frozen=True)
class ExternalWrench:
    """A wrench applied at the origin of a frame, expressed in world orientation.

    Attributes:
        frame: Frame name (e.g. ``m1_top`` or ``tip``).
        force_n: Force [N].
        torque_nm: Torque [N m].
    """

    frame: str
    force_n: tuple[float, float, float] = (0.0, 0.0, 0.0)
    torque_nm: tuple[float, float, float] = (0.0, 0.0, 0.0)


class BellowsForceModel:
    """Bellows lengths, forces and joint torques of every module of a chain.

    Args:
        chain: The chain model (its profiles give geometry and bellows parameters).

    Attributes:
        geometry: ``(N,)`` geometry records (:data:`~pneutrunk.modules.kinematics.GEOMETRY_DTYPE`).
        bellows: ``(N,)`` bellows records
            (:data:`~pneutrunk.modules.physics.bellows.BELLOWS_DTYPE`).
        joints: ``(N,)`` joint records (:data:`~pneutrunk.modules.physics.forces.JOINT_DTYPE`).
    """

    def __init__(self, chain: ChainModel) -> None:
        self.module_count = n = chain.module_count
        self.geometry, self.bellows, self.joints = chain_records(chain.profiles)
        self._relaxed = np.ones(n, dtype=RELAXATION_DTYPE)
        self._fitting_m = self.bellows["fitting_length_m"][:, None].copy()
        self._motion = np.zeros(n, dtype=MOTION_DTYPE)
        self._static_state = np.zeros((n, 3), dtype=BELLOWS_STATE_DTYPE)

    def heights(self, tilts_rad: np.ndarray) -> np.ndarray:
        """Bellows heights ``z`` (attachment distance minus fittings) ``(N, 3)`` [m]."""
        _, lengths, _ = chain_kinematics(self.geometry, tilts_rad)
        return lengths - self._fitting_m

    def torques(self, motion: np.ndarray, pressure_bar: np.ndarray, state: np.ndarray,
                creep_relaxation: np.ndarray, update_state: bool) -> np.ndarray:
        """Joint torques ``(N, 2)`` [N m] into ``motion["torque_nm"]`` (:func:`bellows_torques`).

        Args:
            motion: ``(N,)`` :data:`~pneutrunk.modules.physics.forces.MOTION_DTYPE` records.
            pressure_bar: ``(N, 3)`` pressures [bar].
            state: ``(N, 3)`` bellows states
                (:data:`~pneutrunk.modules.physics.forces.BELLOWS_STATE_DTYPE`).
            creep_relaxation: ``(N,)`` creep relaxations per step
                (:data:`~pneutrunk.modules.physics.forces.RELAXATION_DTYPE`).
            update_state: Write the new slider and creep states back.
        """
        bellows_torques(self.geometry, self.bellows, self.joints, motion, pressure_bar, state,
                        creep_relaxation, update_state)
        return motion["torque_nm"]

    def static_torques(self, tilts_rad: np.ndarray, pressure_bar: np.ndarray,
                       slider_m: np.ndarray | None = None) -> np.ndarray:
        """Joint torques at rest ``(N, 2)`` [N m] with the creep arm relaxed.

        With ``slider_m`` the hysteresis element acts as after a quasi-static move from that
        memory state; without, it is relaxed at the current heights.
        """
        motion, state = self._motion, self._static_state
        motion["tilt_rad"] = tilts_rad
        motion["rate_rad_s"] = 0.0
        motion["friction_slider_rad"] = tilts_rad  # joint friction and bending creep relaxed
        motion["bending_creep_rad"] = tilts_rad
        state["slider_m"] = self.heights(tilts_rad) if slider_m is None else slider_m
        bellows_torques(self.geometry, self.bellows, self.joints, motion,
                        np.ascontiguousarray(pressure_bar, dtype=float), state, self._relaxed,
                        False)
        return motion["torque_nm"].copy()


class ChainDynamics:
    """The physical chain: regulators, bellows, rigid bodies, integrated at a fixed step.

    Args:
        chain: Chain model (Pinocchio model and profiles).
        dt_s: Integration step [s].

    Attributes:
        time_s: Simulated time [s].
        q: Pinocchio configuration.
        v: Pinocchio velocity.
        setpoint_bar: Regulator setpoints ``(N, 3)`` in geometric bellows order [bar].
    """

    def __init__(self, chain: ChainModel, dt_s: float = 1e-3) -> None:
        if not (np.isfinite(dt_s) and 0 < dt_s <= 0.01):
            raise InvalidInputError("dt_s", f"integration step must be in (0, 0.01] s, got {dt_s}")
        self.chain = chain
        self.model = chain.model
        self.data = chain.model.createData()
        self.dt_s = float(dt_s)
        self.forces = BellowsForceModel(chain)
        self.regulators = RegulatorBank([p.regulator for p in chain.profiles])
        n = chain.module_count
        self._idx = chain.tilt_q_index
        self._creep_relaxation = relaxation_records(chain.profiles, self.dt_s)
        self._motion = np.zeros(n, dtype=MOTION_DTYPE)
        self._bellows_state = np.zeros((n, 3), dtype=BELLOWS_STATE_DTYPE)
        self._tau = np.zeros(self.model.nv)
        self._tilt_index = np.ascontiguousarray(chain.tilt_q_index, dtype=np.int64)
        self.setpoint_bar = np.zeros((n, 3))
        self._wrenches: tuple[tuple[int, int, ExternalWrench], ...] = ()
        self.reset()

    # -- state ------------------------------------------------------------------------------
    @property
    def pressure_bar(self) -> np.ndarray:
        """Actual bellows pressures ``(N, 3)`` [bar]."""
        return self.regulators.pressure_bar

    @property
    def tilts_rad(self) -> np.ndarray:
        """Tilts ``(N, 2)`` as ``(alpha_x, alpha_y)`` [rad]."""
        return self.q[self._idx]

    @property
    def tilt_rates_rad_s(self) -> np.ndarray:
        """Tilt rates ``(N, 2)`` [rad/s]."""
        return self.v[self._idx]

    @property
    def bellows_forces_n(self) -> np.ndarray:
        """Axial bellows forces of the last step ``(N, 3)`` [N] (a view)."""
        return self._bellows_state["force_n"]

    @property
    def slider_m(self) -> np.ndarray:
        """Hysteresis (play-operator) memory ``(N, 3)`` [m] (a view)."""
        return self._bellows_state["slider_m"]

    @slider_m.setter
    def slider_m(self, value: np.ndarray) -> None:
        self._bellows_state["slider_m"] = value

    @property
    def creep_m(self) -> np.ndarray:
        """Creep dashpot positions ``(N, 3)`` [m] (a view)."""
        return self._bellows_state["creep_m"]

    @creep_m.setter
    def creep_m(self, value: np.ndarray) -> None:
        self._bellows_state["creep_m"] = value

    def bellows_heights_m(self) -> np.ndarray:
        """Current bellows heights ``(N, 3)`` [m]."""
        return self.forces.heights(self.tilts_rad)

    def reset(self, tilts_rad: np.ndarray | None = None,
              pressure_bar: np.ndarray | None = None,
              slider_m: np.ndarray | None = None) -> None:
        """Put the chain at rest at the given tilts and pressures.

        Args:
            tilts_rad: Tilts ``(N, 2)`` [rad] (zero by default).
            pressure_bar: Pressures and setpoints ``(N, 3)`` [bar] (zero by default).
            slider_m: Hysteresis memory ``(N, 3)`` [m] (relaxed at the tilts by default).
        """
        n = self.chain.module_count
        tilts = np.zeros((n, 2)) if tilts_rad is None else np.asarray(tilts_rad, float)
        self.q = self.chain.tilts_to_q(tilts)
        self.v = np.zeros(self.model.nv)
        pressure = np.zeros((n, 3)) if pressure_bar is None else np.asarray(pressure_bar, float)
        self.setpoint_bar[:] = pressure
        z = self.forces.heights(tilts)
        self.slider_m = z.copy() if slider_m is None else np.array(slider_m, dtype=float)
        self.creep_m = z.copy()
        self._motion["friction_slider_rad"] = tilts  # joint friction and creep relaxed at rest
        self._motion["bending_creep_rad"] = tilts
        self.regulators.reset(pressure)
        self.time_s = 0.0

    def set_setpoints(self, pressure_bar: np.ndarray) -> None:
        """Command the regulators (geometric bellows order), shape ``(N, 3)`` [bar].

        The regulators clamp to their working range themselves; this only rejects what no
        regulator could be sent.

        Raises:
            InvalidInputError: On a wrong shape or a NaN/infinite pressure (the previous
                setpoints stay in force).
        """
        p = np.asarray(pressure_bar, dtype=float)
        if p.shape != self.setpoint_bar.shape:
            raise InvalidInputError("pressures_bar",
                                    f"expected shape {self.setpoint_bar.shape}, got {p.shape}")
        if not np.all(np.isfinite(p)):
            bad = tuple(np.argwhere(~np.isfinite(p))[0])
            raise InvalidInputError(
                "pressures_bar", f"module {bad[0] + 1} bellows {bad[1] + 1} is {p[bad]}")
        self.setpoint_bar[:] = p

    def set_external_wrenches(self, wrenches: Sequence[ExternalWrench]) -> None:
        """Replace the external wrenches (world orientation, applied at frame origins).

        Raises:
            InvalidInputError: If a frame does not exist (the message lists the valid ones).
        """
        resolved = []
        for w in wrenches:
            if not self.model.existFrame(w.frame):
                names = ", ".join(f.name for f in self.model.frames)
                raise InvalidInputError("frame", f"unknown frame '{w.frame}'; valid: {names}")
            fid = self.model.getFrameId(w.frame)
            resolved.append((fid, self.model.frames[fid].parentJoint, w))
        self._wrenches = tuple(resolved)

    def _external_forces(self) -> list[pin.Force]:
        pin.framesForwardKinematics(self.model, self.data, self.q)
        fext = [pin.Force.Zero() for _ in range(self.model.njoints)]
        for fid, joint, w in self._wrenches:
            # Wrench at the frame origin, world orientation -> about the world origin -> joint.
            f_origin = pin.SE3(np.eye(3), self.data.oMf[fid].translation).act(
                pin.Force(np.asarray(w.force_n, float), np.asarray(w.torque_nm, float)))
            fext[joint] = fext[joint] + self.data.oMi[joint].actInv(f_origin)
        return fext

    # -- dynamics ---------------------------------------------------------------------------
    def step(self, steps: int = 1) -> None:
        """Advance the chain by ``steps`` integration steps.

        Raises:
            FloatingPointError: If the state became non-finite (a diverged simulation).
        """
        dt = self.dt_s
        model, data = self.model, self.data
        q, v, tau, regulators = self.q, self.v, self._tau, self.regulators
        forces = self.forces
        plant = (forces.geometry, forces.bellows, forces.joints, regulators.per_step(dt),
                 self._creep_relaxation)
        delayed = regulators.has_dead_time
        # Everything but aba in one compiled call per step; the integration of a step's
        # accelerations is done at the start of the next call (and once after the loop).
        # Pinocchio's aba writes its result into data.ddq, which NumPy sees as a view: the
        # kernel reads it there (a copy of aba's returned array cost 2 us per step).
        acceleration = data.ddq
        chain_state = (q, v, acceleration, tau, self._tilt_index, regulators.pressure_bar,
                       self._motion, self._bellows_state)
        acting = self.setpoint_bar
        for k in range(steps):
            if delayed:
                acting = regulators.acting_setpoint(self.setpoint_bar, dt)
            twin_step_to_forces(plant, acting, chain_state, dt, k > 0, True)
            if self._wrenches:
                pin.aba(model, data, q, v, tau, self._external_forces())
            else:
                pin.aba(model, data, q, v, tau)
        if steps > 0:  # the last step's integration
            twin_step_to_forces(plant, acting, chain_state, dt, True, False)
        self.time_s += steps * dt
        if not (np.all(np.isfinite(self.q)) and np.all(np.isfinite(self.v))):
            raise FloatingPointError("chain dynamics diverged (non-finite state)")

    def run(self, duration_s: float) -> None:
        """Advance by ``duration_s`` (rounded to whole steps) [s]."""
        self.step(int(round(duration_s / self.dt_s)))
