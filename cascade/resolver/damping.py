"""Levenberg-Marquardt damping of the resolver's steps (Nielsen's update from the gain ratio).

The damping ``mu`` is added to the diagonal of the QP's tilt block. It starts at ``tau``
times the largest diagonal entry of ``J^T W^2 J``; after an accepted step with gain ratio
``rho`` (actual over predicted merit decrease) it is scaled by
``max(0.1, 1 - (2 rho - 1)^3)``, or by 0.1 when ``rho > 0.75`` (the model is good: go
Gauss-Newton fast); after a rejected step it is multiplied by ``nu``, which
doubles on each consecutive rejection (K. Madsen, H. B. Nielsen, O. Tingleff, "Methods for
non-linear least squares problems", 2004, section 3.2).
"""

from __future__ import annotations

import numpy as np


class LevenbergMarquardt:
    """Levenberg-Marquardt damping with Nielsen's update from the gain ratio.

    Args:
        tau: Initial damping relative to the largest diagonal entry of ``J^T W^2 J``.
    """

    def __init__(self, tau: float) -> None:
        self.tau = tau
        self.mu: float | None = None
        self.floor = 0.0
        self.nu = 2.0

    def start(self, weighted_jacobian: np.ndarray) -> None:
        """Initial ``mu`` from the first weighted goal Jacobian ``W J``."""
        diag = np.einsum("ij,ij->j", weighted_jacobian, weighted_jacobian)
        scale = float(diag.max(initial=0.0))
        self.mu = self.tau * scale
        self.floor = 1e-12 * scale

    def accept(self, gain: float) -> None:
        """An accepted step with gain ratio ``gain``: lower ``mu`` (at most tenfold)."""
        if self.mu is not None:
            gain = min(max(gain, 0.0), 1.0)
            factor = 0.1 if gain > 0.75 else max(0.1, 1.0 - (2.0 * gain - 1.0) ** 3)
            self.mu = max(self.mu * factor, self.floor)
        self.nu = 2.0

    def reject(self) -> None:
        """A rejected step: raise ``mu`` by ``nu`` and double ``nu``."""
        if self.mu is not None:
            self.mu = max(self.mu, 1e-12) * self.nu
        self.nu *= 2.0

    @property
    def exhausted(self) -> bool:
        """Twenty-odd rejections in a row: no step of any length improves the merit."""
        return self.nu > 2.0 ** 24
