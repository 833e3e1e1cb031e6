"""Static equilibrium of a module chain under constant pressures (quasi-static work).

Solves ``tau_bellows(alpha, P) - g(alpha) = 0`` by damped Newton with Pinocchio's
generalised gravity and its derivatives. The hysteresis play element can be carried
through a sequence of equilibria (a rig's sweep), so quasi-static hysteresis shows; the
viscoelastic creep arm is taken as relaxed (the rig waits for the tilt to settle).
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np
import pinocchio as pin

from pneutrunk.modules.errors import InvalidInputError
from pneutrunk.modules.physics.bellows import play_update
from pneutrunk.modules.physics.dynamics import BellowsForceModel
from pneutrunk.modules.physics.multibody import ChainModel


@dataclass(frozen=True)
class Equilibrium:
    """A static equilibrium.

    Attributes:
        tilts_rad: Tilts ``(N, 2)`` as ``(alpha_x, alpha_y)`` [rad].
        residual_nm: Largest remaining joint torque [N m].
        iterations: Newton iterations used.
        slider_m: Hysteresis memory after the move (``None`` without hysteresis).
    """

    tilts_rad: np.ndarray
    residual_nm: float
    iterations: int
    slider_m: np.ndarray | None


class StaticSolver:
    """Static equilibria of a chain.

    Args:
        chain: The chain model.
        tolerance_nm: Torque residual at which Newton stops [N m].
        max_iterations: Newton iteration cap.
    """

    def __init__(self, chain: ChainModel, tolerance_nm: float = 1e-7,
                 max_iterations: int = 60) -> None:
        self.chain = chain
        self.forces = BellowsForceModel(chain)
        self.data = chain.model.createData()
        self.tolerance_nm = tolerance_nm
        self.max_iterations = max_iterations
        self._fd_step = 1e-6

    def _gravity(self, tilts: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        """Gravity torques ``(N, 2)`` and their Jacobian ``(2N, 2N)`` in tilt order."""
        q = self.chain.tilts_to_q(tilts)
        model, data = self.chain.model, self.data
        g = pin.computeGeneralizedGravity(model, data, q)
        dg = pin.computeGeneralizedGravityDerivatives(model, data, q)
        order = self.chain.tilt_q_index.reshape(-1)
        return g[order].reshape(tilts.shape), dg[np.ix_(order, order)]

    def _residual(self, tilts: np.ndarray, pressure: np.ndarray,
                  slider: np.ndarray | None) -> np.ndarray:
        return self.forces.static_torques(tilts, pressure, slider)

    def _jacobian(self, tilts: np.ndarray, pressure: np.ndarray,
                  slider: np.ndarray | None) -> np.ndarray:
        """Central-difference Jacobian of the bellows torques ``(2N, 2N)`` in tilt order."""
        n2 = tilts.size
        jac = np.empty((n2, n2))
        h = self._fd_step
        for j in range(n2):
            step = np.zeros(n2)
            step[j] = h
            step = step.reshape(tilts.shape)
            plus = self._residual(tilts + step, pressure, slider)
            minus = self._residual(tilts - step, pressure, slider)
            jac[:, j] = ((plus - minus) / (2 * h)).reshape(-1)
        return jac

    def solve(self, pressure_bar: np.ndarray, initial_tilts_rad: np.ndarray | None = None,
              slider_m: np.ndarray | None = None) -> Equilibrium:
        """Equilibrium tilts of the chain at constant pressures.

        Args:
            pressure_bar: Pressures ``(N, 3)`` [bar].
            initial_tilts_rad: Newton start ``(N, 2)`` [rad] (zero tilt by default).
            slider_m: Hysteresis memory ``(N, 3)`` before the move; ``None`` ignores
                hysteresis.

        Returns:
            The equilibrium (with the updated hysteresis memory when given).

        Raises:
            InvalidInputError: On NaN pressures or a wrong shape.
        """
        n = self.chain.module_count
        pressure = np.asarray(pressure_bar, dtype=float)
        if pressure.shape != (n, 3) or not np.all(np.isfinite(pressure)):
            raise InvalidInputError("pressures_bar", f"need finite values of shape {(n, 3)}")
        tilts = np.zeros((n, 2)) if initial_tilts_rad is None else np.array(initial_tilts_rad,
                                                                             dtype=float)
        residual_norm = np.inf
        iterations = 0
        for iterations in range(1, self.max_iterations + 1):  # noqa: B007 - reported below
            g, dg = self._gravity(tilts)
            r = self._residual(tilts, pressure, slider_m) - g
            residual_norm = float(np.max(np.abs(r)))
            if residual_norm < self.tolerance_nm:
                break
            jac = self._jacobian(tilts, pressure, slider_m) - dg
            try:
                step = np.linalg.solve(jac, -r.reshape(-1))
            except np.linalg.LinAlgError:
                step = -np.linalg.lstsq(jac, r.reshape(-1), rcond=None)[0]
            # Damp large steps: the stops and the play element are only piecewise smooth.
            largest = np.max(np.abs(step))
            if largest > 0.1:
                step *= 0.1 / largest
            tilts = tilts + step.reshape(n, 2)
        new_slider = None
        if slider_m is not None:
            z = self.forces.heights(tilts)
            half_width = self.forces.bellows["play_half_width_m"][:, None]
            new_slider = play_update(np.asarray(slider_m, dtype=float), z, half_width)
        return Equilibrium(tilts, residual_norm, iterations, new_slider)

    def relaxed_slider(self, tilts_rad: np.ndarray) -> np.ndarray:
        """Hysteresis memory of bellows that were assembled relaxed at ``tilts_rad``."""
        return self.forces.heights(np.asarray(tilts_rad, dtype=float))
