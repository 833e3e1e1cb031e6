"""Tilt rates for the sway damping: a Kalman filter per joint on the module's declared sway model.

The sway damping (:meth:`~pneutrunk.cascade.runtime.load_compensation.LoadCompensation.
damping_offsets_bar`) feeds each module's tilt rate back as a pressure difference, with the
largest gain at the base of a long chain (about 44 N m s/rad on module 1 of 7, 0.01 at the
tip). A rate taken by differencing the tilt sensors (0.05 deg noise, 0.05 deg ADC steps) and
low-passed at :data:`~pneutrunk.cascade.runtime.runtime.RATE_FILTER_S` passes that noise on:
the base's bellows moved by hundredths of a bar at random and the 7-module tip swayed 1-2 mm
at rest (measured: damped with the twin's true rates, the same chain swayed 4x less). A harder
low-pass adds lag at the 1 Hz sway it has to damp (5 ms more already left it swaying more).

What the controller knows says more: each module sways like a damped oscillator whose
stiffness and damping the load compensation declares (DESIGN 3.3a: the nominal chain's
inertia, the bellows' tilt stiffness from the feed-forward model's slope, the gravity gradient
of the chain above, and the damping it applies). So per joint a steady-state Kalman filter
estimates ``(tilt, rate, acceleration disturbance)`` of

    ``d2alpha/dt2 = -omega^2 alpha - 2 zeta omega dalpha/dt + d``,   ``d`` a random walk,

from the tilt reading alone (``d`` takes up the equilibrium, the coupling to the other
modules and whatever the declared model misses). Sensor noise that does not look like the
module's sway is rejected without the lag of a low-pass at the sway frequency. The
discretisation (:func:`scipy.linalg.expm`) and the gains (:func:`scipy.linalg.
solve_discrete_are`) come from SciPy; the filter is written here because no maintained
library we use runs a bank of fixed-gain Kalman filters at the control rate.
"""

from __future__ import annotations

from typing import NamedTuple

import numpy as np
from scipy.linalg import expm, solve_discrete_are

from pneutrunk.cascade.errors import CascadeError

#: Intensity of the disturbance's random walk, as the frequency [rad/s] at which it matches
#: the sensor noise: the larger, the faster the filter follows what the model misses (and
#: the more noise it passes). Tuned on random reachable goals (never the demo's goals or
#: plants; ``benchmarks/bench_chain_sway.py``): on 7 modules, plant 21, 15 and 20 rad/s held
#: the chain, 10 let the base sway (35 mm) and 25, 30 and 40 faulted its regulators on
#: pressure tracking, so the margin is narrow; 20 then held 7 modules on plant 22, 6 on 23
#: and 5 on 21.
DISTURBANCE_BANDWIDTH_RAD_S = 20.0


#: Riccati steps per model change in the control loop (see :meth:`SwayRateFilter.set_model`).
RICCATI_STEPS = 20


class KalmanGains(NamedTuple):
    """One joint's filter: transition ``(3, 3)``, gain ``(3,)``, a-priori covariance ``(3, 3)``."""

    transition: np.ndarray
    gain: np.ndarray
    covariance: np.ndarray


class SwayRateError(CascadeError):
    """The rate filter cannot be built (a period, noise or stiffness out of range)."""


def kalman_gains(omega_rad_s: float, zeta: float, control_period_s: float,
                 sensor_noise_rad: float, bandwidth_rad_s: float
                 ) -> KalmanGains:
    """Transition, steady-state measurement-update gain and covariance of one joint.

    Args:
        omega_rad_s: Undamped sway frequency of the module [rad/s] (0: a free mass).
        zeta: Its damping ratio [1].
        control_period_s: Filter period [s].
        sensor_noise_rad: Standard deviation of a tilt reading [rad].
        bandwidth_rad_s: See :data:`DISTURBANCE_BANDWIDTH_RAD_S`.

    Raises:
        SwayRateError: If the period, noise or bandwidth is not positive and finite.
    """
    values = (control_period_s, sensor_noise_rad, bandwidth_rad_s)
    if not all(np.isfinite(v) and v > 0.0 for v in values) or not (
            np.isfinite(omega_rad_s) and omega_rad_s >= 0.0 and np.isfinite(zeta)):
        raise SwayRateError(f"sway rate filter: period {control_period_s} s, noise "
                            f"{sensor_noise_rad} rad, bandwidth {bandwidth_rad_s} rad/s must be "
                            f"> 0, omega {omega_rad_s} rad/s >= 0")
    a = np.array([[0.0, 1.0, 0.0],
                  [-omega_rad_s ** 2, -2.0 * zeta * omega_rad_s, 1.0],
                  [0.0, 0.0, 0.0]])
    phi = expm(a * control_period_s)
    # The random walk of d: its spectral density puts the filter's corner near the bandwidth
    # (a triple integrator from d's noise to the tilt: q = r w^6 dt for white readings).
    r = sensor_noise_rad ** 2
    q = np.zeros((3, 3))
    q[2, 2] = r * bandwidth_rad_s ** 6 * control_period_s ** 2
    c = np.array([[1.0, 0.0, 0.0]])
    p = solve_discrete_are(phi.T, c.T, q, np.array([[r]]))
    gain = (p @ c.T / (c @ p @ c.T + r)).ravel()
    return KalmanGains(phi, gain, p)


class SwayRateFilter:
    """Tilt rates ``(N, 2)`` of every module from its readings, one Kalman filter per joint.

    Args:
        control_period_s: The period :meth:`update` is called at [s].
        sensor_noise_rad: Standard deviation of each module's tilt reading ``(N,)`` [rad]
            (the declared sensor's noise and ADC step).
        bandwidth_rad_s: See :data:`DISTURBANCE_BANDWIDTH_RAD_S`.
    """

    def __init__(self, control_period_s: float, sensor_noise_rad: np.ndarray,
                 bandwidth_rad_s: float = DISTURBANCE_BANDWIDTH_RAD_S) -> None:
        self.control_period_s = float(control_period_s)
        self.sensor_noise_rad = np.asarray(sensor_noise_rad, dtype=float)
        self.bandwidth_rad_s = float(bandwidth_rad_s)
        n = self.sensor_noise_rad.shape[0]
        self._phi = np.tile(np.eye(3), (n, 1, 1))
        self._gain = np.zeros((n, 3))
        self._covariance = np.zeros((n, 3, 3))
        self._model: tuple[np.ndarray, np.ndarray] | None = None
        #: ``(tilt [rad], rate [rad/s], disturbance [rad/s^2])`` per module and axis.
        self.state = np.zeros((n, 2, 3))
        self._started = False

    def set_model(self, omega_rad_s: np.ndarray, zeta: np.ndarray) -> None:
        """The modules' sway: frequency ``(N,)`` [rad/s] and damping ratio ``(N,)`` [1].

        The first model is solved exactly (:func:`kalman_gains`, a few ms per module: the
        run loop sets it before any module is active). Later ones run in the control loop,
        so their gains come from :data:`RICCATI_STEPS` steps of the Riccati recursion from
        the last solution (all modules at once, well under a millisecond): the model moves
        by a few % between task ticks, and the recursion contracts about as fast as the
        filter's poles (the base's gains are within 0.2 % of the exact ones after 10 steps
        of a 5 % change; a lightly damped light module near the tip converges slowly, but
        its damping gain is 0.01 N m s/rad).
        """
        omega = np.maximum(np.asarray(omega_rad_s, dtype=float), 0.0)
        zeta = np.asarray(zeta, dtype=float)
        if self._model is not None and np.allclose(self._model[0], omega, rtol=0.02) \
                and np.allclose(self._model[1], zeta, rtol=0.02):
            return   # the gains move little for a few % of stiffness: keep them
        first = self._model is None
        self._model = (omega.copy(), zeta.copy())
        if first:
            for k, (w, z, noise) in enumerate(zip(omega, zeta, self.sensor_noise_rad,
                                                  strict=True)):
                solved = kalman_gains(float(w), float(z), self.control_period_s,
                                      float(noise), self.bandwidth_rad_s)
                self._phi[k], self._gain[k], self._covariance[k] = solved
            return
        n = omega.shape[0]
        a = np.zeros((n, 3, 3))
        a[:, 0, 1] = 1.0
        a[:, 1, 0] = -omega ** 2
        a[:, 1, 1] = -2.0 * zeta * omega
        a[:, 1, 2] = 1.0
        self._phi = expm(a * self.control_period_s)
        r = self.sensor_noise_rad ** 2
        q = np.zeros((n, 3, 3))
        q[:, 2, 2] = r * self.bandwidth_rad_s ** 6 * self.control_period_s ** 2
        p = self._covariance
        for _ in range(RICCATI_STEPS):
            pc = p[:, :, 0]                                   # P C^T, C = (1, 0, 0)
            updated = p - pc[:, :, None] * pc[:, None, :] / (p[:, 0, 0] + r)[:, None, None]
            p = np.einsum("nij,njk,nlk->nil", self._phi, updated, self._phi) + q
        self._covariance = p
        self._gain = p[:, :, 0] / (p[:, 0, 0] + r)[:, None]

    def update(self, measured_tilts_rad: np.ndarray) -> np.ndarray:
        """Predict to this cycle, correct with its reading; the rates ``(N, 2)`` [rad/s]."""
        y = np.asarray(measured_tilts_rad, dtype=float)
        if not self._started:
            self.state[:] = 0.0
            self.state[:, :, 0] = y
            self._started = True
            return self.state[:, :, 1].copy()
        self.state = np.einsum("nij,naj->nai", self._phi, self.state)
        innovation = y - self.state[:, :, 0]
        self.state += self._gain[:, None, :] * innovation[:, :, None]
        return self.state[:, :, 1].copy()


__all__ = ["DISTURBANCE_BANDWIDTH_RAD_S", "SwayRateError", "SwayRateFilter", "kalman_gains"]
