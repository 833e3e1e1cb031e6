"""Accuracy report of a calibration (paper Table 3, and more).

* Table 3 figures per bellows: max and mean ``|error|`` (and the signed mean the paper
  prints) of the model's pressures at the measured tilts and aggregate pressure of the cloud
  points, against the pressures that produced them, for aggregate bands (default 6, 9 and
  12 +- 1.5 bar): on the points inside the model's validity box, and on the whole band
  (flagged: outside the validity the model extrapolates).
* The same on a held-out part of the cloud (the model is re-calibrated on the rest).
* Tilt round trip [deg]: model pressures for held-out reference tilts, through a forward
  model ``tilt(P1, P2, P3)`` (polynomial regression fitted to the training part of the
  cloud), against the references; the forward model's own error on held-out points is
  reported next to it (the noise floor of the check).
* The ANFIS baseline beside the model in the 9 +- 1.5 bar band.
* A plot of Algorithm 1's output against the smooth model along a sine reference (the
  paper's "Output from algorithm 1 vs. Interpolation").
"""

from __future__ import annotations

import itertools
import time
from dataclasses import asdict, dataclass, field
from pathlib import Path

import numpy as np

from pneutrunk.modules.calibration.algorithm1 import extract_pressures
from pneutrunk.modules.calibration.anfis import AnfisBaseline, AnfisSettings, train_anfis
from pneutrunk.modules.calibration.feedforward import FeedForwardModel, Validity
from pneutrunk.modules.calibration.pointcloud import PointCloud
from pneutrunk.modules.calibration.regression import CalibrationSettings, calibrate
from pneutrunk.modules.errors import InvalidInputError

DEFAULT_BANDS_BAR = (6.0, 9.0, 12.0)
DEFAULT_SETTINGS = CalibrationSettings()
DEFAULT_ANFIS = AnfisSettings()


@dataclass(frozen=True)
class PressureErrors:
    """Pressure errors per bellows on a set of points (model minus measured).

    Attributes:
        points: Number of points.
        max_abs_bar: ``[3]`` max ``|error|`` [bar].
        mean_abs_bar: ``[3]`` mean ``|error|`` [bar].
        mean_bar: ``[3]`` signed mean error [bar].
    """

    points: int
    max_abs_bar: list[float]
    mean_abs_bar: list[float]
    mean_bar: list[float]

    @classmethod
    def of(cls, predicted: np.ndarray, measured: np.ndarray) -> PressureErrors | None:
        """Errors of ``predicted`` against ``measured`` ``(Q, 3)``; ``None`` if empty."""
        if predicted.shape[0] == 0:
            return None
        e = predicted - measured
        return cls(int(e.shape[0]), _r(np.abs(e).max(axis=0)), _r(np.abs(e).mean(axis=0)),
                   _r(e.mean(axis=0)))


@dataclass(frozen=True)
class RoundTrip:
    """Tilt round trip on held-out points [deg].

    Attributes:
        points: Number of points.
        rms_deg: ``[2]`` RMS tilt error of model -> forward model (x, y) [deg].
        max_deg: ``[2]`` max ``|tilt error|`` (x, y) [deg].
        forward_rms_deg: ``[2]`` RMS error of the forward model alone at the measured
            pressures of the same points (x, y) [deg].
    """

    points: int
    rms_deg: list[float]
    max_deg: list[float]
    forward_rms_deg: list[float]


@dataclass(frozen=True)
class BandReport:
    """Figures for one aggregate band.

    Attributes:
        centre_bar: Band centre [bar].
        half_width_bar: Band half width [bar].
        evaluated_range_bar: Part of the band inside the model's validity [bar] (``None``
            if the band lies outside it).
        ff: Model errors on the band's points inside the validity box.
        ff_whole_band: Model errors on all the band's points with tilts in the box
            (including aggregate pressures outside the validity).
        ff_heldout: Errors of the model calibrated without the held-out points, on the
            held-out points inside both models' validity boxes.
        round_trip: Tilt round trip of that model on the same held-out points.
        round_trip_whole_band: The round trip on all held-out points of the band with tilts
            in the box (including aggregate pressures outside the validity).
        anfis: ANFIS (paper form: tilt inputs) on the band's points inside the box.
        anfis_with_stiffness: ANFIS with ``P_agr`` as a third input, same points.
    """

    centre_bar: float
    half_width_bar: float
    evaluated_range_bar: tuple[float, float] | None
    ff: PressureErrors | None
    ff_whole_band: PressureErrors | None
    ff_heldout: PressureErrors | None
    round_trip: RoundTrip | None
    round_trip_whole_band: RoundTrip | None
    anfis: PressureErrors | None = None
    anfis_with_stiffness: PressureErrors | None = None


@dataclass(frozen=True)
class CalibrationReport:
    """The whole report (see the module notes).

    Attributes:
        source: Cloud source.
        source_sha256: Cloud hash.
        points: Cloud size.
        validity: The model's validity (as in its file).
        bands: Per-band figures.
        heldout_fraction: Fraction of the cloud held out.
        forward_model_degree: Degree of the polynomial forward model.
        anfis: ANFIS training figures (both forms).
        timings_s: Wall times of the report's parts [s].
        plot: Path of the sine-reference plot, if written.
        validity_figures: The cloud's own points against the validity and the model
            (:func:`validity_figures`), when the cloud covers their band.
        validity_figures_all_rows: The same on every row of the file, when the model was
            calibrated on part of it (runs that disagree dropped,
            :mod:`pneutrunk.modules.calibration.runs`); its round trip runs through a
            forward fit of every row.
    """

    source: str
    source_sha256: str
    points: int
    validity: dict
    bands: list[BandReport]
    heldout_fraction: float
    forward_model_degree: int
    anfis: dict = field(default_factory=dict)
    timings_s: dict = field(default_factory=dict)
    plot: str | None = None
    validity_figures: ValidityFigures | None = None
    validity_figures_all_rows: ValidityFigures | None = None

    def to_dict(self) -> dict:
        """JSON-ready dictionary."""
        return asdict(self)

    def band(self, centre_bar: float) -> BandReport:
        """The band centred at ``centre_bar``."""
        for b in self.bands:
            if abs(b.centre_bar - centre_bar) < 1e-9:
                return b
        raise KeyError(centre_bar)


def _r(values: np.ndarray, digits: int = 5) -> list[float]:
    return [round(float(v), digits) for v in np.asarray(values).ravel()]


def _monomials(pressures_bar: np.ndarray, degree: int) -> np.ndarray:
    """All monomials of the three pressures up to ``degree`` ``(Q, terms)``."""
    cols = [np.ones(pressures_bar.shape[0])]
    for d in range(1, degree + 1):
        for combo in itertools.combinations_with_replacement(range(3), d):
            cols.append(np.prod(pressures_bar[:, combo], axis=1))
    return np.stack(cols, axis=1)


@dataclass(frozen=True)
class TiltForwardModel:
    """Polynomial regression ``tilt(P1, P2, P3)`` fitted to a cloud.

    Attributes:
        degree: Polynomial degree.
        coefficients: ``(terms, 2)`` least-squares coefficients.
    """

    degree: int
    coefficients: np.ndarray

    @classmethod
    def fit(cls, cloud: PointCloud, degree: int = 5) -> TiltForwardModel:
        """Least-squares fit on every point of ``cloud``."""
        basis = _monomials(cloud.pressures_bar, degree)
        if basis.shape[0] < basis.shape[1]:
            raise InvalidInputError("cloud", f"{cloud.size} points cannot fit a degree-"
                                    f"{degree} forward model ({basis.shape[1]} terms)")
        coeffs, *_ = np.linalg.lstsq(basis, cloud.tilts_deg, rcond=None)
        return cls(degree, coeffs)

    def tilts_deg(self, pressures_bar: np.ndarray) -> np.ndarray:
        """Predicted tilts ``(Q, 2)`` [deg] for pressures ``(Q, 3)`` [bar]."""
        return _monomials(np.asarray(pressures_bar, float).reshape(-1, 3),
                          self.degree) @ self.coefficients


def split_cloud(cloud: PointCloud, heldout_fraction: float = 0.2,
                seed: int = 0) -> tuple[PointCloud, PointCloud]:
    """Random ``(train, heldout)`` split of a cloud."""
    if not 0 < heldout_fraction < 1:
        raise InvalidInputError("heldout_fraction", "must be in (0, 1)")
    order = np.random.default_rng(seed).permutation(cloud.size)
    n_test = max(1, int(round(heldout_fraction * cloud.size)))
    test = np.sort(order[:n_test])
    train = np.sort(order[n_test:])
    return cloud.subset(train, " [train]"), cloud.subset(test, " [held out]")


_EDGE_BAR = 1e-6  # aggregate pressures are sums of rounded set points: 8.4 may be 8.39999...


def _intersection(a: Validity, b: Validity) -> Validity:
    """The box both validities cover (may be empty: then ``min > max`` somewhere)."""
    def both(r1: tuple[float, float], r2: tuple[float, float]) -> tuple[float, float]:
        return max(r1[0], r2[0]), min(r1[1], r2[1])
    return Validity(both(a.p_agr_range_bar, b.p_agr_range_bar),
                    both(a.tilt_x_range_deg, b.tilt_x_range_deg),
                    both(a.tilt_y_range_deg, b.tilt_y_range_deg))


def _inside(model: FeedForwardModel | Validity, cloud: PointCloud, lo: float,
            hi: float) -> np.ndarray:
    """Points in the validity box whose aggregate pressure lies in ``[lo, hi]``."""
    agr = cloud.aggregate_bar
    t = cloud.tilts_deg
    v = model if isinstance(model, Validity) else model.validity
    lo = max(lo, v.p_agr_range_bar[0])
    hi = min(hi, v.p_agr_range_bar[1])
    return ((agr >= lo - _EDGE_BAR) & (agr <= hi + _EDGE_BAR)
            & (t[:, 0] >= v.tilt_x_range_deg[0]) & (t[:, 0] <= v.tilt_x_range_deg[1])
            & (t[:, 1] >= v.tilt_y_range_deg[0]) & (t[:, 1] <= v.tilt_y_range_deg[1]))


def _whole_band(model: FeedForwardModel, cloud: PointCloud, centre_bar: float,
                half_width_bar: float) -> np.ndarray:
    """Band points with tilts in the validity box, any aggregate pressure of the band."""
    v = model.validity
    wide = Validity((-np.inf, np.inf), v.tilt_x_range_deg, v.tilt_y_range_deg)
    return _inside(wide, cloud, centre_bar - half_width_bar, centre_bar + half_width_bar)


def _ff_errors(model: FeedForwardModel, cloud: PointCloud,
               mask: np.ndarray) -> PressureErrors | None:
    t = cloud.tilts_deg[mask]
    return PressureErrors.of(model.pressures_bar(t[:, 0], t[:, 1], cloud.aggregate_bar[mask]),
                             cloud.pressures_bar[mask])


def _anfis_errors(net: AnfisBaseline | None, cloud: PointCloud,
                  mask: np.ndarray) -> PressureErrors | None:
    if net is None or not mask.any():
        return None
    t = cloud.tilts_deg[mask]
    return PressureErrors.of(net.pressures_bar(t[:, 0], t[:, 1], cloud.aggregate_bar[mask]),
                             cloud.pressures_bar[mask])


def band_errors(model: FeedForwardModel, cloud: PointCloud, centre_bar: float,
                half_width_bar: float = 1.5) -> PressureErrors | None:
    """Table 3 figures of ``model`` on ``cloud``'s band points inside the validity box."""
    return _ff_errors(model, cloud, _inside(model, cloud, centre_bar - half_width_bar,
                                            centre_bar + half_width_bar))


def round_trip(model: FeedForwardModel, forward: TiltForwardModel, cloud: PointCloud,
               mask: np.ndarray, pressure_max_bar: float = 5.0) -> RoundTrip | None:
    """Model pressures at the points' tilts -> forward model -> tilt error [deg]."""
    if not mask.any():
        return None
    t = cloud.tilts_deg[mask]
    p = model.pressures_bar(t[:, 0], t[:, 1], cloud.aggregate_bar[mask])
    # The regulators cannot apply pressures outside their range.
    err = forward.tilts_deg(np.clip(p, 0.0, pressure_max_bar)) - t
    floor = forward.tilts_deg(cloud.pressures_bar[mask]) - t
    return RoundTrip(int(mask.sum()), _r(np.sqrt(np.mean(err ** 2, axis=0)), 4),
                     _r(np.abs(err).max(axis=0), 4), _r(np.sqrt(np.mean(floor ** 2, axis=0)), 4))


def sine_reference(samples: int = 400, amplitude_deg: float = 10.0) -> tuple[np.ndarray,
                                                                           np.ndarray,
                                                                           np.ndarray]:
    """One period of the paper's sine reference: ``t`` [s], ``alpha_x``, ``alpha_y`` [deg]."""
    t = np.linspace(0.0, 2 * np.pi, samples)
    return t, amplitude_deg * np.sin(t), amplitude_deg * np.sin(t + np.pi / 2)


def plot_algorithm1_vs_model(model: FeedForwardModel, cloud: PointCloud, path: str | Path,
                             settings: CalibrationSettings, p_agr_bar: float | None = None,
                             amplitude_deg: float | None = None) -> Path:
    """PNG of Algorithm 1's output and the model's along a sine reference.

    Args:
        model: The model.
        cloud: The cloud it was calibrated from.
        path: PNG file to write.
        settings: Calibration settings (Algorithm 1 parameters).
        p_agr_bar: Stiffness of the plot (default: middle of the validity) [bar].
        amplitude_deg: Sine amplitude (default: the validity's smaller tilt half range).
    """
    import matplotlib

    matplotlib.use("Agg")  # headless; must precede pyplot
    import matplotlib.pyplot as plt

    v = model.validity
    p_agr = float(np.mean(v.p_agr_range_bar)) if p_agr_bar is None else p_agr_bar
    amp = (min(-v.tilt_x_range_deg[0], v.tilt_x_range_deg[1], -v.tilt_y_range_deg[0],
               v.tilt_y_range_deg[1]) if amplitude_deg is None else amplitude_deg)
    t, ax, ay = sine_reference(400, amp)
    alg = extract_pressures(cloud, ax, ay, p_agr, settings.algorithm1).pressures_bar
    ff = model.pressures_bar(ax, ay, p_agr)
    fig, axes = plt.subplots(3, 1, figsize=(8, 7), sharex=True)
    for b in range(3):
        axes[b].step(t, alg[:, b], where="mid", color="0.55", lw=1, label="Algorithm 1")
        axes[b].plot(t, ff[:, b], color="C0", lw=2, label="feed-forward model")
        axes[b].set_ylabel(f"P{b + 1} [bar]")
        axes[b].grid(alpha=0.3)
    axes[0].legend(loc="upper right")
    axes[0].set_title(f"Algorithm 1 vs. model, alpha_x = {amp:g} sin t, alpha_y = {amp:g} "
                      f"cos t [deg], P_agr = {p_agr:g} bar")
    axes[2].set_xlabel("t [s]")
    fig.tight_layout()
    out = Path(path)
    out.parent.mkdir(parents=True, exist_ok=True)
    fig.savefig(out, dpi=110)
    plt.close(fig)
    return out


def plot_validity_regions(model: FeedForwardModel, cloud: PointCloud, path: str | Path,
                          max_panels: int = 12) -> Path:
    """PNG of the validity region of each level over the cloud's tilts in its window.

    Args:
        model: A model whose validity has a region (format version 2).
        cloud: The cloud it was calibrated from.
        path: PNG file to write.
        max_panels: Most levels drawn (evenly picked from the region's levels).

    Raises:
        InvalidInputError: If the model has no region (a version-1 box validity).
    """
    import matplotlib

    matplotlib.use("Agg")  # headless; must precede pyplot
    import matplotlib.pyplot as plt

    region = model.validity.region
    if region is None:
        raise InvalidInputError("model", "its validity is a box (format version 1): no region "
                                "to plot; recalibrate with this version")
    levels = region.levels_bar
    pick = np.unique(np.round(np.linspace(0, levels.size - 1, min(max_panels, levels.size)))
                     .astype(int))
    cols = min(4, pick.size)
    rows = int(np.ceil(pick.size / cols))
    fig, axes = plt.subplots(rows, cols, figsize=(3.2 * cols, 3.2 * rows), squeeze=False,
                             sharex=True, sharey=True)
    agr, t = cloud.aggregate_bar, cloud.tilts_deg
    box = region.box_deg
    for panel, ax in zip(pick, axes.ravel(), strict=False):
        level = float(levels[panel])
        near = np.abs(agr - level) <= region.window_bar + 1e-6
        at = region.at(level)
        inside = region.contains(t[near, 0], t[near, 1], level)
        ax.scatter(t[near][inside, 0], t[near][inside, 1], s=4, color="0.45", label="inside")
        ax.scatter(t[near][~inside, 0], t[near][~inside, 1], s=6, color="C3", label="outside")
        v = at.vertices_deg()
        if v.shape[0]:
            ax.fill(v[:, 0], v[:, 1], facecolor="C0", alpha=0.15, edgecolor="C0", lw=1.5)
        ax.plot(*at.centre_deg, "+", color="C0")
        ax.add_patch(plt.Rectangle((box[0, 0], box[1, 0]), box[0, 1] - box[0, 0],
                                   box[1, 1] - box[1, 0], fill=False, ls=":", color="0.3"))
        ax.set_title(f"P_agr {level:g} +- {region.window_bar:g} bar", fontsize=9)
        ax.set_aspect("equal")
        ax.grid(alpha=0.3)
    for ax in axes.ravel()[pick.size:]:
        ax.set_visible(False)
    for ax in axes[-1]:
        ax.set_xlabel("alpha_x [deg]")
    for ax in axes[:, 0]:
        ax.set_ylabel("alpha_y [deg]")
    axes[0, 0].legend(loc="lower left", fontsize=7)
    fig.suptitle(f"validity region per level (hull - {region.margin_deg:g} deg, within the "
                 f"{box[0, 0]:g}..{box[0, 1]:g} deg grid) over the measured tilts")
    fig.tight_layout()
    out = Path(path)
    out.parent.mkdir(parents=True, exist_ok=True)
    fig.savefig(out, dpi=100)
    plt.close(fig)
    return out


@dataclass(frozen=True)
class ValidityFigures:
    """How well a model and its validity cover the cloud's own measured points.

    Attributes:
        p_agr_band_bar: ``(min, max)`` aggregate pressure of the points evaluated [bar].
        tilt_limit_deg: Largest ``|alpha_x|``, ``|alpha_y|`` of the points evaluated [deg].
        points: Measured points in that band and box (every one of them).
        inside_fraction: Fraction of them inside the model's validity.
        mean_abs_error_bar: Mean ``|model - measured|`` pressure over all of them, all
            bellows [bar].
        max_abs_error_bar: Largest such error [bar].
        round_trip: Per level [bar] (as text): grid nodes inside the validity there, and the
            RMS ``(alpha_x, alpha_y)`` [deg] of forward-model tilt at the model's pressures
            minus the node.
    """

    p_agr_band_bar: tuple[float, float]
    tilt_limit_deg: float
    points: int
    inside_fraction: float
    mean_abs_error_bar: float
    max_abs_error_bar: float
    round_trip: dict


def validity_figures(model: FeedForwardModel, cloud: PointCloud,
                     p_agr_band_bar: tuple[float, float] = (7.5, 10.5),
                     tilt_limit_deg: float = 10.0,
                     round_trip_levels_bar: tuple[float, ...] = (6.0, 9.0),
                     grid_step_deg: float = 0.5, forward_degree: int = 5,
                     pressure_max_bar: float = 5.0) -> ValidityFigures:
    """The validity and accuracy figures of issue 9 for a model on its own cloud.

    Every measured point of the band and box is evaluated (inside the validity or not); the
    round trip runs over the grid nodes inside the validity at each level, through a
    black-box forward fit ``tilt(P1, P2, P3)`` of the whole cloud (:class:`TiltForwardModel`),
    the model's pressures clipped to the regulators' range.

    Args:
        model: The model.
        cloud: The cloud it was calibrated from.
        p_agr_band_bar: Aggregate band of the points evaluated [bar].
        tilt_limit_deg: Box of the points evaluated [deg].
        round_trip_levels_bar: Levels of the round trip [bar].
        grid_step_deg: Node spacing of the round trip's grid [deg].
        forward_degree: Degree of the forward fit.
        pressure_max_bar: Regulator range [bar].
    """
    agr, t = cloud.aggregate_bar, cloud.tilts_deg
    sel = ((agr >= p_agr_band_bar[0] - _EDGE_BAR) & (agr <= p_agr_band_bar[1] + _EDGE_BAR)
           & (np.abs(t) <= tilt_limit_deg).all(axis=1))
    if not sel.any():
        raise InvalidInputError("cloud", f"no measured point in P_agr {p_agr_band_bar} bar "
                                f"with |alpha| <= {tilt_limit_deg:g} deg")
    inside = model.validity.contains(t[sel, 0], t[sel, 1], agr[sel])
    err = np.abs(model.pressures_bar(t[sel, 0], t[sel, 1], agr[sel]) - cloud.pressures_bar[sel])
    forward = TiltForwardModel.fit(cloud, forward_degree)
    v = model.validity
    gx = np.arange(v.tilt_x_range_deg[0], v.tilt_x_range_deg[1] + 1e-9, grid_step_deg)
    gy = np.arange(v.tilt_y_range_deg[0], v.tilt_y_range_deg[1] + 1e-9, grid_step_deg)
    ax, ay = (a.ravel() for a in np.meshgrid(gx, gy, indexing="ij"))
    trips = {}
    for level in round_trip_levels_bar:
        ok = v.contains(ax, ay, level)
        if not ok.any():
            trips[f"{level:g}"] = {"grid_points": 0, "rms_deg": None}
            continue
        p = np.clip(model.pressures_bar(ax[ok], ay[ok], level), 0.0, pressure_max_bar)
        e = forward.tilts_deg(p) - np.c_[ax[ok], ay[ok]]
        trips[f"{level:g}"] = {"grid_points": int(ok.sum()),
                               "rms_deg": _r(np.sqrt(np.mean(e ** 2, axis=0)), 4)}
    return ValidityFigures((float(p_agr_band_bar[0]), float(p_agr_band_bar[1])),
                           float(tilt_limit_deg), int(sel.sum()),
                           round(float(inside.mean()), 5), round(float(err.mean()), 5),
                           round(float(err.max()), 5), trips)


@dataclass(frozen=True)
class ReportSettings:
    """How a calibration is measured.

    Attributes:
        bands_bar: Centres of the aggregate bands [bar].
        half_width_bar: Half width of every band [bar].
        heldout_fraction: Fraction of the cloud held out of the second calibration.
        seed: Seed of the split.
        forward_degree: Degree of the forward model of the round trip.
        pressure_max_bar: Regulator range used to clip round-trip pressures [bar].
    """

    bands_bar: tuple[float, ...] = DEFAULT_BANDS_BAR
    half_width_bar: float = 1.5
    heldout_fraction: float = 0.2
    seed: int = 0
    forward_degree: int = 5
    pressure_max_bar: float = 5.0


def build_report(model: FeedForwardModel, cloud: PointCloud,
                 settings: CalibrationSettings = DEFAULT_SETTINGS,
                 report: ReportSettings = ReportSettings(),
                 anfis: AnfisSettings | None = DEFAULT_ANFIS,
                 plot_dir: str | Path | None = None,
                 all_rows: PointCloud | None = None) -> CalibrationReport:
    """Measure a calibrated model against its cloud.

    Args:
        model: The model calibrated from ``cloud`` with ``settings``.
        cloud: The cloud.
        settings: The calibration settings (reused for the held-out calibration).
        report: Bands, held-out split and round-trip settings of the measurement.
        anfis: ANFIS settings (trained on the band of its settings); ``None`` skips it.
        plot_dir: Directory of the PNG plot (``None``: no plot).
        all_rows: Every row of the file, when ``cloud`` is part of it: its figures are
            reported beside the cloud's.

    Returns:
        The report.
    """
    bands_bar, half_width_bar = report.bands_bar, report.half_width_bar
    heldout_fraction, forward_degree = report.heldout_fraction, report.forward_degree
    seed, pressure_max_bar = report.seed, report.pressure_max_bar
    timings: dict[str, float] = {}
    t0 = time.perf_counter()
    train, test = split_cloud(cloud, heldout_fraction, seed)
    heldout_model = calibrate(train, settings).model
    forward = TiltForwardModel.fit(train, forward_degree)
    timings["heldout_calibration"] = round(time.perf_counter() - t0, 3)

    nets: dict[str, AnfisBaseline | None] = {"paper": None, "with_stiffness": None}
    anfis_info: dict = {}
    if anfis is not None:
        t0 = time.perf_counter()
        three = AnfisSettings(**{**asdict(anfis), "n_mfs": min(anfis.n_mfs, 4),
                                 "include_aggregate": True})
        for key, s in (("paper", anfis), ("with_stiffness", three)):
            try:
                net = train_anfis(cloud, s)
            except InvalidInputError as exc:
                anfis_info[key] = {"skipped": str(exc)}
                continue
            nets[key] = net
            anfis_info[key] = {"settings": asdict(s), "training_points": net.training_points,
                               "training_rmse_bar": _r(net.training_rmse_bar),
                               "training_s": round(net.training_s, 3)}
        timings["anfis"] = round(time.perf_counter() - t0, 3)

    bands = []
    for centre in bands_bar:
        lo, hi = centre - half_width_bar, centre + half_width_bar
        inside = _inside(model, cloud, lo, hi)
        vlo, vhi = model.validity.p_agr_range_bar
        evaluated = (max(lo, vlo), min(hi, vhi)) if max(lo, vlo) <= min(hi, vhi) else None
        whole = _whole_band(model, cloud, centre, half_width_bar)
        # Held-out points where both models are valid: the range the user is promised.
        test_inside = _inside(_intersection(model.validity, heldout_model.validity), test,
                              lo, hi)
        is_anfis_band = anfis is not None and abs(centre - anfis.band_centre_bar) < 1e-9
        bands.append(BandReport(
            centre, half_width_bar, evaluated,
            _ff_errors(model, cloud, inside), _ff_errors(model, cloud, whole),
            _ff_errors(heldout_model, test, test_inside),
            round_trip(heldout_model, forward, test, test_inside, pressure_max_bar),
            round_trip(heldout_model, forward, test, _whole_band(heldout_model, test, centre,
                                                                 half_width_bar),
                       pressure_max_bar),
            _anfis_errors(nets["paper"], cloud, inside) if is_anfis_band else None,
            _anfis_errors(nets["with_stiffness"], cloud, inside) if is_anfis_band else None))

    plot = None
    if plot_dir is not None:
        t0 = time.perf_counter()
        plot = str(plot_algorithm1_vs_model(model, cloud,
                                            Path(plot_dir) / "algorithm1_vs_model.png",
                                            settings))
        timings["plot"] = round(time.perf_counter() - t0, 3)
    v = model.validity
    figures, figures_all = (_figures_or_none(model, c, forward_degree, pressure_max_bar)
                            for c in (cloud, all_rows))
    return CalibrationReport(
        cloud.source, cloud.sha256, cloud.size,
        {"p_agr_range_bar": list(v.p_agr_range_bar), "tilt_x_range_deg":
         list(v.tilt_x_range_deg), "tilt_y_range_deg": list(v.tilt_y_range_deg)},
        bands, heldout_fraction, forward_degree, anfis_info, timings, plot, figures,
        figures_all)


def _figures_or_none(model: FeedForwardModel, cloud: PointCloud | None, forward_degree: int,
                     pressure_max_bar: float) -> ValidityFigures | None:
    """:func:`validity_figures`, or ``None`` without a cloud or when it misses the band."""
    if cloud is None:
        return None
    try:
        return validity_figures(model, cloud, forward_degree=forward_degree,
                                pressure_max_bar=pressure_max_bar)
    except InvalidInputError:   # the cloud does not cover the band
        return None
