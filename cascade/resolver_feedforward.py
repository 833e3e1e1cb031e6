"""Every module's feed-forward model evaluated at once, in resolver units (rad, bar).

:class:`StackedFeedForward` stacks the ``(3, 6, 8)`` coefficient arrays of N
:class:`modules.feedforward.FeedForwardModel` objects and evaluates the pressures and their
derivatives of all modules in one compiled pass (:func:`cascade.resolver_kernels.ff_evaluate`).
It computes exactly what each model's
:meth:`~modules.feedforward.FeedForwardModel.pressures_bar` and
:meth:`~modules.feedforward.FeedForwardModel.jacobian` give (tested against them), with
tilts in radians instead of degrees.
"""

from __future__ import annotations

from collections.abc import Sequence
from dataclasses import dataclass

import numpy as np

from cascade.resolver_kernels import ff_evaluate
from modules.feedforward import FeedForwardModel


@dataclass(frozen=True)
class StackedPressures:
    """Pressures of every bellows of every module and their derivatives.

    Attributes:
        pressures_bar: ``(N, 3)`` [bar].
        dp_dtilt_bar_per_rad: ``dP_b / d(alpha_x, alpha_y)``, ``(N, 3, 2)`` [bar/rad].
        dp_dagr: ``dP_b / dP_agr``, ``(N, 3)`` [bar/bar].
    """

    pressures_bar: np.ndarray
    dp_dtilt_bar_per_rad: np.ndarray
    dp_dagr: np.ndarray


class StackedFeedForward:
    """The feed-forward models of a chain, evaluated together.

    Args:
        models: One model per module, base to tip.
    """

    def __init__(self, models: Sequence[FeedForwardModel]) -> None:
        self.module_count = len(models)
        self.coefficients = np.ascontiguousarray(np.stack([m.coefficients for m in models]))
        self.centre_bar = np.array([m.p_agr_centre_bar for m in models])
        self.half_span_bar = np.array([m.p_agr_half_span_bar for m in models])
        n = self.module_count
        self._p = np.empty((n, 3))
        self._dt = np.empty((n, 3, 2))
        self._ds = np.empty((n, 3))

    def pressures(self, tilts_rad: np.ndarray, p_agr_bar: np.ndarray) -> np.ndarray:
        """Bellows pressures ``(N, 3)`` [bar] at tilts ``(N, 2)`` [rad] and ``P_agr (N,)``."""
        out = np.empty((self.module_count, 3))
        ff_evaluate(self.coefficients, self.centre_bar, self.half_span_bar,
                    np.ascontiguousarray(tilts_rad, dtype=float),
                    np.ascontiguousarray(p_agr_bar, dtype=float), False, out, self._dt, self._ds)
        return out

    def linearise(self, tilts_rad: np.ndarray, p_agr_bar: np.ndarray
                  ) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
        """:meth:`evaluate` into buffers reused by the next call (the resolver's inner loop).

        Returns:
            ``(pressures (N, 3), dP/dtilt (N, 3, 2), dP/dP_agr (N, 3))``, overwritten by the
            next call: copy what must outlive it.
        """
        ff_evaluate(self.coefficients, self.centre_bar, self.half_span_bar, tilts_rad,
                    p_agr_bar, True, self._p, self._dt, self._ds)
        return self._p, self._dt, self._ds

    def evaluate(self, tilts_rad: np.ndarray, p_agr_bar: np.ndarray) -> StackedPressures:
        """Pressures and their analytic derivatives at tilts ``(N, 2)`` and ``P_agr (N,)``."""
        n = self.module_count
        p, dt, ds = np.empty((n, 3)), np.empty((n, 3, 2)), np.empty((n, 3))
        ff_evaluate(self.coefficients, self.centre_bar, self.half_span_bar,
                    np.ascontiguousarray(tilts_rad, dtype=float),
                    np.ascontiguousarray(p_agr_bar, dtype=float), True, p, dt, ds)
        return StackedPressures(p, dt, ds)
