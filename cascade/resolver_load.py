"""Load-dependent minimum aggregate pressure of every module (DESIGN 4.3).

A module must be stiff enough to carry what sits above it. At the current tilts the gravity
torque on each module's two joints is Pinocchio's generalised gravity
(``computeGeneralizedGravity``, the ``rnea`` of a chain at rest); the module's tilt
stiffness at aggregate pressure ``P_agr`` is ``K = J^T diag(k_i) J + k_bend I`` with
``J = dl/dalpha`` the bellows-length Jacobian (eq. 1) and ``k_i`` the bellows' axial
stiffness (eq. 8) at the feed-forward pressures of that ``P_agr``. The rule: the static sag
``|K^-1 tau_g|`` may not exceed ``max_gravity_sag_deg``. The smallest ``P_agr`` meeting it
is found on a grid over the model's range and refined by linear interpolation of the sag
(conservative, the sag being convex and decreasing in ``P_agr``).

The FFvI controller's integral term removes the sag in operation; the rule keeps the
module out of the soft regime where a small load change means a large tilt change. It is
evaluated at the iterate's tilts (lagged by one iteration) and re-checked at the final one.
"""

from __future__ import annotations

import numpy as np
import pinocchio as pin

from cascade.model import Chain
from cascade.resolver_feedforward import StackedFeedForward
from cascade.resolver_kernels import gravity_sag, load_minimum, surface_table
from modules.kernels import pack_parameters


class LoadRule:
    """Minimum ``P_agr`` per module from the gravity torques.

    Args:
        chain: The built chain.
        feedforward: Its stacked feed-forward models.
        max_sag_rad: Largest allowed static gravity sag [rad].
        grid_size: Number of ``P_agr`` levels scanned over each model's range.
    """

    def __init__(self, chain: Chain, feedforward: StackedFeedForward, max_sag_rad: float,
                 grid_size: int = 24) -> None:
        self._model = chain.model.model
        self._data = self._model.createData()
        self._index = np.ascontiguousarray(chain.model.tilt_q_index, dtype=np.int64)
        self.max_sag_rad = float(max_sag_rad)
        self._prm, self._top, self._base = pack_parameters(chain.profiles)
        lo, hi = chain.p_agr_range_bar[:, 0], chain.p_agr_range_bar[:, 1]
        self.grid_bar = np.ascontiguousarray(
            lo[:, None] + (hi - lo)[:, None] * np.linspace(0.0, 1.0, grid_size)[None, :])
        self._sag = np.empty_like(self.grid_bar)
        self._table = np.empty(self.grid_bar.shape + (3, 6))
        surface_table(feedforward.coefficients, feedforward.centre_bar,
                      feedforward.half_span_bar, self.grid_bar, self._table)

    def gravity_torques(self, q: np.ndarray) -> np.ndarray:
        """Gravity torques ``(N, 2)`` on ``(alpha_x, alpha_y)`` at configuration ``q`` [N m]."""
        tau = pin.computeGeneralizedGravity(self._model, self._data, q)
        return tau[self._index]

    def sag_rad(self, tilts_rad: np.ndarray, q: np.ndarray) -> np.ndarray:
        """Gravity sag ``(N, G)`` of every module at every grid level [rad]."""
        gravity_sag(self._table, self._prm, self._top, self._base,
                    np.ascontiguousarray(tilts_rad, dtype=float),
                    np.ascontiguousarray(self.gravity_torques(q)), self._sag)
        return self._sag

    def minimum_bar(self, tilts_rad: np.ndarray, q: np.ndarray) -> np.ndarray:
        """Smallest ``P_agr`` ``(N,)`` keeping each module's sag within the limit [bar].

        ``inf`` marks a module whose load the model's whole range cannot carry.
        """
        out = np.empty(self.grid_bar.shape[0])
        # One compiled call for the sag scan and the level search (this runs at every
        # resolver iterate).
        load_minimum(self._table, self._prm, self._top, self._base,
                     np.ascontiguousarray(tilts_rad, dtype=float),
                     pin.computeGeneralizedGravity(self._model, self._data, q), self._index,
                     self.grid_bar, self.max_sag_rad, out)
        return out
