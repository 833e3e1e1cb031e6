"""ANFIS feed-forward baseline (paper section 5, Table 3), with ``anfis-toolbox``.

As in the paper: one first-order Sugeno network per bellows, inputs ``alpha_x`` and
``alpha_y`` [deg], 10 generalised-bell membership functions per input (100 rules), output
the bellows pressure, trained on the cloud points whose aggregate pressure lies within
``9 +- 1.5`` bar (and whose tilts lie in the model's tilt box). Training uses the library's
hybrid rule (least squares for the consequents, gradient steps for the membership
functions) for a bounded number of epochs: the least-squares half converges in the first
epoch, later epochs change the training error by less than 1e-4 bar on the twin's cloud.

Such a network has no stiffness input: it stands for one stiffness, and inside a 3-bar-wide
band its error includes the pressure spread of the band. ``include_aggregate=True`` adds
``P_agr`` as a third input (the library needs the same number of membership functions on
every input, so ``n_mfs`` then applies to all three).
"""

from __future__ import annotations

import time
from dataclasses import dataclass

import numpy as np

from pneutrunk.modules.calibration.pointcloud import PointCloud
from pneutrunk.modules.errors import InvalidInputError


@dataclass(frozen=True)
class AnfisSettings:
    """Training settings.

    Attributes:
        n_mfs: Generalised-bell membership functions per input (paper: 10).
        epochs: Hybrid-training epochs (bounded; see the module notes).
        band_centre_bar: Centre of the aggregate band of the training data [bar].
        band_half_width_bar: Half width of that band [bar].
        tilt_box_deg: ``(min, max)`` of both tilts of the training points [deg].
        include_aggregate: Add ``P_agr`` as a third input.
        learning_rate: Gradient step of the membership parameters.
        seed: Random state of the library.
    """

    n_mfs: int = 10
    epochs: int = 2
    band_centre_bar: float = 9.0
    band_half_width_bar: float = 1.5
    tilt_box_deg: tuple[float, float] = (-10.0, 10.0)
    include_aggregate: bool = False
    learning_rate: float = 0.01
    seed: int = 0

    def __post_init__(self) -> None:
        if self.n_mfs < 2:
            raise InvalidInputError("n_mfs", "need at least 2 membership functions per input")
        if self.epochs < 1:
            raise InvalidInputError("epochs", "must be >= 1")
        if not self.band_half_width_bar > 0:
            raise InvalidInputError("band_half_width_bar", "must be > 0")


@dataclass(frozen=True)
class AnfisBaseline:
    """Three trained networks, one per bellows.

    Attributes:
        settings: How they were trained.
        networks: The ``anfis_toolbox.ANFISRegressor`` of bellows 1, 2, 3.
        training_points: Number of training points.
        training_rmse_bar: ``(3,)`` RMS training error per bellows [bar].
        training_s: Wall time of the training [s].
    """

    settings: AnfisSettings
    networks: tuple
    training_points: int
    training_rmse_bar: np.ndarray
    training_s: float

    def pressures_bar(self, alpha_x_deg: np.ndarray, alpha_y_deg: np.ndarray,
                      p_agr_bar: np.ndarray | float | None = None) -> np.ndarray:
        """Predicted pressures ``(Q, 3)`` [bar] (``p_agr_bar`` only with the third input)."""
        ax, ay = (np.asarray(v, float).ravel() for v in np.broadcast_arrays(alpha_x_deg,
                                                                            alpha_y_deg))
        x = np.c_[ax, ay]
        if self.settings.include_aggregate:
            if p_agr_bar is None:
                raise InvalidInputError("p_agr_bar", "this network takes P_agr as an input")
            x = np.c_[x, np.broadcast_to(np.asarray(p_agr_bar, float).ravel(), ax.shape)]
        return np.stack([net.predict(x) for net in self.networks], axis=-1)


def band_mask(cloud: PointCloud, centre_bar: float, half_width_bar: float,
              tilt_box_deg: tuple[float, float]) -> np.ndarray:
    """Points with ``|P_agr - centre| <= half_width`` and both tilts inside the box."""
    t = cloud.tilts_deg
    lo, hi = tilt_box_deg
    return ((np.abs(cloud.aggregate_bar - centre_bar) <= half_width_bar + 1e-9)
            & np.all((t >= lo) & (t <= hi), axis=1))


def train_anfis(cloud: PointCloud, settings: AnfisSettings = AnfisSettings()) -> AnfisBaseline:
    """Train the baseline on a cloud's band.

    Raises:
        InvalidInputError: If the band holds fewer points than the network has rules.
    """
    from anfis_toolbox import ANFISRegressor  # deferred: only the baseline needs it

    mask = band_mask(cloud, settings.band_centre_bar, settings.band_half_width_bar,
                     settings.tilt_box_deg)
    x = cloud.tilts_deg[mask]
    if settings.include_aggregate:
        x = np.c_[x, cloud.aggregate_bar[mask]]
    rules = settings.n_mfs ** x.shape[1]
    if mask.sum() < rules:
        raise InvalidInputError("cloud", f"only {int(mask.sum())} points in the band "
                                f"{settings.band_centre_bar:g} +- "
                                f"{settings.band_half_width_bar:g} bar; need >= {rules}")
    y = cloud.pressures_bar[mask]
    t0 = time.perf_counter()
    networks = []
    rmse = np.empty(3)
    # The universe of discourse is the tilt box (and the band): the membership functions
    # then cover the whole range the network answers for, even a constant input.
    box = tuple(float(v) for v in settings.tilt_box_deg)
    ranges = {0: {"range": box}, 1: {"range": box}}
    if settings.include_aggregate:
        ranges[2] = {"range": (settings.band_centre_bar - settings.band_half_width_bar,
                               settings.band_centre_bar + settings.band_half_width_bar)}
    for b in range(3):
        net = ANFISRegressor(n_mfs=settings.n_mfs, mf_type="bell", optimizer="hybrid",
                             epochs=settings.epochs, learning_rate=settings.learning_rate,
                             random_state=settings.seed, verbose=False, inputs_config=ranges)
        net.fit(x, y[:, b])
        rmse[b] = float(np.sqrt(np.mean((net.predict(x) - y[:, b]) ** 2)))
        networks.append(net)
    return AnfisBaseline(settings, tuple(networks), int(mask.sum()), rmse,
                         time.perf_counter() - t0)
