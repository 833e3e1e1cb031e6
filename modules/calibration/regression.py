"""Two-step regression of a point cloud into a feed-forward model (paper section 4.1).

Step 1: at each aggregate level, Algorithm 1 gives three pressures at every node of the
reference grid (paper: -10..10 deg step 0.05 deg on both axes), and a second-order surface
``P = c0 + c1 ax + c2 ay + c3 ax^2 + c4 ax ay + c5 ay^2`` (degrees, eq. 10) is fitted per
bellows. Step 2: each of the six coefficients becomes a 7th-order polynomial of ``P_agr``
(:func:`pneutrunk.modules.calibration.feedforward.fit_coefficient_polynomials`), each level weighted
by the inverse variance of its first-step fit (levels where a quadratic surface cannot represent
Algorithm
1's output, e.g. where the cloud is degenerate, would otherwise bend the polynomials at the
well-represented levels; measured on the twin this halves the band errors).

Honest validity: where the cloud holds no points near a reference at the requested
aggregate pressure, Algorithm 1 grows its tolerances and borrows points of other aggregate
pressures (at 15 bar every bellows is at 5 bar and the reachable tilt set is a point). A
grid node is *supported* when its region was found with the aggregate tolerance at most
``support_aggr_tol_bar``; a level is *valid* when at least ``min_support_fraction`` of its
grid is supported and its surface fits Algorithm 1's output about as well as the other
supported levels do (RMS residual, worst bellows, at most ``max_surface_rms_ratio`` times the
median over the supported levels: a level where the cloud's inverse map is not quadratic,
e.g. the twin's degenerate low-stiffness region, fits several times worse than the rest,
while a uniformly noisy cloud raises all levels alike). The model's ``P_agr`` validity is the
widest run of consecutive valid levels. Every level's figures are kept in the provenance.
"""

from __future__ import annotations

import hashlib
import json
import time
from collections.abc import Callable, Sequence
from dataclasses import asdict, dataclass, field
from importlib import metadata
from pathlib import Path

import numpy as np

from pneutrunk.modules.calibration.algorithm1 import Algorithm1Params, extract_pressures
from pneutrunk.modules.calibration.feedforward import (
    POLY_ORDER,
    FeedForwardModel,
    Validity,
    fit_coefficient_polynomials,
    surface_basis,
)
from pneutrunk.modules.calibration.pointcloud import PointCloud
from pneutrunk.modules.calibration.validity import (
    DEFAULT_MARGIN_DEG,
    DEFAULT_WINDOW_BAR,
    RegionLevel,
    TiltRegion,
    level_polygon,
    region_from_levels,
)
from pneutrunk.modules.errors import InvalidInputError
from pneutrunk.modules.profile.parameters import ModuleProfile

ProgressCallback = Callable[[int, int], None]


def level_range(start_bar: float, stop_bar: float, step_bar: float) -> tuple[float, ...]:
    """Levels ``start, start + step, ..., stop`` (inclusive, rounded to 1e-9 bar)."""
    if not step_bar > 0 or stop_bar < start_bar:
        raise InvalidInputError("levels", "need step > 0 and stop >= start")
    count = int(np.floor((stop_bar - start_bar) / step_bar + 1e-9)) + 1
    return tuple(float(v) for v in np.round(start_bar + step_bar * np.arange(count), 9))


DEFAULT_LEVELS_BAR = level_range(3.6, 15.0, 0.6)
# Fewest grid nodes a quadratic surface (six coefficients) is fitted on.
_MIN_REGION_NODES = 12


@dataclass(frozen=True)
class ReferenceGrid:
    """The square reference grid of the first regression step.

    Attributes:
        min_deg: Lower end of both axes [deg].
        max_deg: Upper end of both axes [deg].
        step_deg: Grid step [deg].
    """

    min_deg: float = -10.0
    max_deg: float = 10.0
    step_deg: float = 0.05

    def __post_init__(self) -> None:
        if not (np.isfinite([self.min_deg, self.max_deg, self.step_deg]).all()
                and self.step_deg > 0 and self.max_deg > self.min_deg):
            raise InvalidInputError("grid", "need finite min < max and step > 0")

    @property
    def axis_deg(self) -> np.ndarray:
        """Node coordinates of one axis [deg]."""
        count = int(np.floor((self.max_deg - self.min_deg) / self.step_deg + 1e-9)) + 1
        return np.round(self.min_deg + self.step_deg * np.arange(count), 9)

    def nodes_deg(self) -> tuple[np.ndarray, np.ndarray]:
        """Flattened ``(alpha_x, alpha_y)`` of every node [deg]."""
        ax, ay = np.meshgrid(self.axis_deg, self.axis_deg, indexing="ij")
        return ax.ravel(), ay.ravel()


@dataclass(frozen=True)
class CalibrationSettings:
    """Everything the calibration depends on.

    Attributes:
        levels_bar: Aggregate levels of the first step [bar]; levels above the cloud's
            largest aggregate pressure are left out (and reported).
        grid: Reference grid.
        algorithm1: Algorithm 1 parameters.
        support_aggr_tol_bar: Largest aggregate tolerance at which a grid node still
            counts as supported by the cloud [bar].
        min_support_fraction: Supported fraction a level needs to be inside the validity.
        max_surface_rms_ratio: Largest first-step RMS residual (worst bellows) of a level
            inside the validity, relative to the median over the supported levels.
        surface_rms_floor_bar: RMS residual that always passes that test [bar].
        region_margin_deg: Shrink of each level's hull of the cloud's tilts [deg]
            (:mod:`pneutrunk.modules.calibration.validity`).
        region_window_bar: Half width of the aggregate window of each level's hull [bar].
        min_region_inradius_deg: Smallest disc a level's region must hold for its surface
            to be fitted there [deg] (default: Algorithm 1's default plane tolerance, so a
            region is more than one Algorithm 1 neighbourhood); a smaller region is fitted
            on the whole grid, as in the paper, and lies outside the validity.
    """

    levels_bar: tuple[float, ...] = DEFAULT_LEVELS_BAR
    grid: ReferenceGrid = field(default_factory=ReferenceGrid)
    algorithm1: Algorithm1Params = field(default_factory=Algorithm1Params)
    support_aggr_tol_bar: float = 0.45
    min_support_fraction: float = 0.95
    max_surface_rms_ratio: float = 3.0
    surface_rms_floor_bar: float = 0.01
    region_margin_deg: float = DEFAULT_MARGIN_DEG
    region_window_bar: float = DEFAULT_WINDOW_BAR
    min_region_inradius_deg: float = 1.5

    def __post_init__(self) -> None:
        levels = np.asarray(self.levels_bar, dtype=float)
        if levels.ndim != 1 or not np.all(np.isfinite(levels)) or np.any(np.diff(levels) <= 0):
            raise InvalidInputError("levels_bar", "must be finite and strictly increasing")
        if levels.size < POLY_ORDER + 1:
            raise InvalidInputError("levels_bar", f"need at least {POLY_ORDER + 1} levels for "
                                    "the 7th-order second step")
        if not 0 < self.min_support_fraction <= 1:
            raise InvalidInputError("min_support_fraction", "must be in (0, 1]")
        if not (np.isfinite(self.region_margin_deg) and self.region_margin_deg >= 0):
            raise InvalidInputError("region_margin_deg", "must be finite and >= 0")
        if not (np.isfinite(self.region_window_bar) and self.region_window_bar > 0):
            raise InvalidInputError("region_window_bar", "must be finite and > 0")

    def to_dict(self) -> dict:
        """Plain dictionary (for provenance)."""
        return {"levels_bar": list(self.levels_bar), "grid_deg": asdict(self.grid),
                "algorithm1": self.algorithm1.to_dict(),
                "support_aggr_tol_bar": self.support_aggr_tol_bar,
                "min_support_fraction": self.min_support_fraction,
                "max_surface_rms_ratio": self.max_surface_rms_ratio,
                "surface_rms_floor_bar": self.surface_rms_floor_bar,
                "region_margin_deg": self.region_margin_deg,
                "region_window_bar": self.region_window_bar,
                "min_region_inradius_deg": self.min_region_inradius_deg}


@dataclass(frozen=True)
class LevelFit:
    """First-step result at one aggregate level.

    Attributes:
        level_bar: Aggregate pressure [bar].
        coefficients: ``(3, 6)`` surface coefficients per bellows.
        rms_residual_bar: ``(3,)`` RMS of Algorithm 1 output minus the surface [bar].
        supported_fraction: Fraction of grid nodes supported by the cloud.
        median_growth_steps: Median number of Algorithm 1 tolerance growths.
        max_growth_steps: Largest number of growths.
        region_nodes: Grid nodes inside the level's region, the nodes its surface was
            fitted on (0: the region is too small and the whole grid was used).
        region_inradius_deg: Radius of the largest disc inside the level's region [deg].
    """

    level_bar: float
    coefficients: np.ndarray
    rms_residual_bar: np.ndarray
    supported_fraction: float
    median_growth_steps: float
    max_growth_steps: int
    region_nodes: int = 0
    region_inradius_deg: float = 0.0

    def to_dict(self) -> dict:
        """JSON-ready dictionary (coefficients left out: the model holds them)."""
        return {"level_bar": self.level_bar,
                "rms_residual_bar": [round(float(v), 6) for v in self.rms_residual_bar],
                "supported_fraction": round(self.supported_fraction, 4),
                "median_growth_steps": self.median_growth_steps,
                "max_growth_steps": self.max_growth_steps,
                "region_nodes": self.region_nodes,
                "region_inradius_deg": round(self.region_inradius_deg, 4)}


@dataclass(frozen=True)
class CalibrationResult:
    """A calibration.

    Attributes:
        model: The feed-forward model.
        levels: First-step results per level used.
        dropped_levels_bar: Requested levels above the cloud's aggregate range [bar].
        algorithm1_s: Time spent in Algorithm 1 [s].
        fitting_s: Time spent in both regressions [s].
    """

    model: FeedForwardModel
    levels: tuple[LevelFit, ...]
    dropped_levels_bar: tuple[float, ...]
    algorithm1_s: float
    fitting_s: float


def valid_range(levels_bar: Sequence[float], valid: Sequence[bool]) -> tuple[float, float] | None:
    """The widest run of consecutive valid levels ``(first, last)`` [bar], or ``None``."""
    best: tuple[int, int] | None = None
    start = None
    ok = [bool(v) for v in valid] + [False]
    for i, flag in enumerate(ok):
        if flag and start is None:
            start = i
        elif not flag and start is not None:
            if best is None or i - 1 - start > best[1] - best[0]:
                best = (start, i - 1)
            start = None
    if best is None:
        return None
    return float(levels_bar[best[0]]), float(levels_bar[best[1]])


def calibrate(cloud: PointCloud, settings: CalibrationSettings = CalibrationSettings(),
              progress: ProgressCallback | None = None) -> CalibrationResult:
    """Fit a feed-forward model to a point cloud.

    Args:
        cloud: The measured cloud.
        settings: Levels, grid and Algorithm 1 parameters.
        progress: Called as ``progress(levels_done, levels_total)``.

    Returns:
        The model with per-level diagnostics.

    Raises:
        InvalidInputError: If fewer than eight levels lie within the cloud's aggregate
            range, or no run of levels is supported well enough for a validity range.
    """
    max_agr = float(cloud.aggregate_bar.max())
    levels = tuple(v for v in settings.levels_bar if v <= max_agr + 1e-6)
    dropped = tuple(v for v in settings.levels_bar if v > max_agr + 1e-6)
    if len(levels) < POLY_ORDER + 1:
        raise InvalidInputError("levels_bar", f"only {len(levels)} level(s) lie within the "
                                f"cloud's aggregate range (max {max_agr:.2f} bar); need "
                                f"{POLY_ORDER + 1}")
    ax, ay = settings.grid.nodes_deg()
    basis = surface_basis(ax, ay)
    grid = settings.grid
    box = np.array([[grid.min_deg, grid.max_deg], [grid.min_deg, grid.max_deg]])
    a1 = settings.algorithm1
    fits: list[LevelFit] = []
    polygons: list[RegionLevel] = []
    grams: list[np.ndarray] = []
    t_alg = t_fit = 0.0
    agr = cloud.aggregate_bar
    for i, level in enumerate(levels):
        t0 = time.perf_counter()
        polygon = level_polygon(cloud.tilts_deg, agr, level, box, settings.region_margin_deg,
                                settings.region_window_bar)
        inside = np.zeros(ax.size, dtype=bool)
        if polygon.support_deg is not None:
            inside = _polygon_region(polygon, box).contains(ax, ay, level)
        if (polygon.inradius_deg < settings.min_region_inradius_deg
                or inside.sum() < _MIN_REGION_NODES):
            inside[:] = True      # too small a region to fit six coefficients on: whole grid
            region_nodes = 0
        else:
            region_nodes = int(inside.sum())
        res = extract_pressures(cloud, ax[inside], ay[inside], level, a1)
        t1 = time.perf_counter()
        # Least squares on the region's nodes only: outside them Algorithm 1 borrows points
        # of other aggregate pressures and would bend the surface where the model is used.
        coeffs = np.linalg.lstsq(basis[inside], res.pressures_bar, rcond=None)[0].T  # (3, 6)
        resid = res.pressures_bar - basis[inside] @ coeffs.T
        t_fit += time.perf_counter() - t1
        t_alg += t1 - t0
        supported = a1.aggr_t_at(res.growth_steps) <= settings.support_aggr_tol_bar + 1e-12
        grams.append(basis[inside].T @ basis[inside] / inside.sum())
        fits.append(LevelFit(level, coeffs, np.sqrt(np.mean(resid ** 2, axis=0)),
                             float(np.mean(supported)), float(np.median(res.growth_steps)),
                             int(res.growth_steps.max()), region_nodes,
                             polygon.inradius_deg))
        polygons.append(polygon)
        if progress is not None:
            progress(i + 1, len(levels))
    supported = [f.supported_fraction >= settings.min_support_fraction and f.region_nodes > 0
                 for f in fits]
    worst_rms = np.array([float(f.rms_residual_bar.max()) for f in fits])
    if not any(supported):
        raise InvalidInputError("cloud", "no aggregate level is supported by the cloud on "
                                f">= {settings.min_support_fraction:.0%} of its region's grid "
                                "nodes (a region holding a disc of "
                                f"{settings.min_region_inradius_deg:g} deg); use a denser "
                                "cloud")
    # The floor keeps exact (synthetic) clouds, whose residuals are round-off, all valid.
    rms_limit = max(settings.max_surface_rms_ratio * float(np.median(worst_rms[supported])),
                    settings.surface_rms_floor_bar)
    valid = [ok and r <= rms_limit for ok, r in zip(supported, worst_rms, strict=True)]
    p_range = valid_range(levels, valid)
    if p_range is None:  # pragma: no cover - the median level always passes
        raise InvalidInputError("cloud", "no valid aggregate level")
    in_range = [p_range[0] - 1e-9 <= lv <= p_range[1] + 1e-9 for lv in levels]
    region = region_from_levels([p for p, ok in zip(polygons, in_range, strict=True) if ok],
                                box, settings.region_margin_deg, settings.region_window_bar)
    validity = Validity(p_range, (grid.min_deg, grid.max_deg), (grid.min_deg, grid.max_deg),
                        region)
    provenance = {
        "method": "Algorithm 1 over the reference grid, 2nd-order surface per level and "
                  "bellows, 7th-order polynomial of P_agr per coefficient (paper 4.1)",
        "source": cloud.source,
        "source_sha256": cloud.sha256,
        "points": cloud.size,
        "dropped_rows": len(cloud.dropped),
        "settings": settings.to_dict(),
        "levels_used_bar": list(levels),
        "levels_dropped_bar": list(dropped),
        "level_fits": [f.to_dict() for f in fits],
        "validity_rule": "tilt region per level: convex hull of the cloud's tilts within "
                         f"{settings.region_window_bar:g} bar of the level, shrunk by "
                         f"{settings.region_margin_deg:g} deg, cut to the grid; P_agr range: "
                         "widest run of consecutive levels whose region holds a disc of "
                         f"{settings.min_region_inradius_deg:g} deg, "
                         f">= {settings.min_support_fraction:.0%} of them supported (region found "
                         f"with aggrT <= {settings.support_aggr_tol_bar:g} bar) and whose "
                         "surface RMS residual is <= "
                         f"{settings.max_surface_rms_ratio:g} x the supported levels' median "
                         f"({rms_limit:.4f} bar)",
        "second_step_weights": "inverse variance of each level's surface fit; each level's "
                               "surface matched over its region's grid nodes (Gram "
                               "matrix); levels without a region left out",
        "tool": f"pneutrunk-cascade {_version()}",
    }
    t1 = time.perf_counter()
    # Inverse-variance weights; the floor keeps exact (synthetic) fits finite and equal.
    variance = np.array([max(float(np.mean(f.rms_residual_bar ** 2)), 1e-8) for f in fits])
    # Levels without a region of their own (fitted on the whole grid from borrowed points)
    # stay out of the second step when enough others remain.
    used = np.array([f.region_nodes > 0 for f in fits])
    if used.sum() < POLY_ORDER + 1:
        used[:] = True
    model = fit_coefficient_polynomials(np.array(levels)[used],
                                        np.array([f.coefficients for f in fits])[used],
                                        validity, provenance, weights=1.0 / variance[used],
                                        grams=np.array(grams)[used])
    t_fit += time.perf_counter() - t1
    return CalibrationResult(model, tuple(fits), dropped, t_alg, t_fit)


def _polygon_region(polygon: RegionLevel, box: np.ndarray) -> TiltRegion:
    """A one-level :class:`TiltRegion` of a polygon (to test grid nodes against it)."""
    return TiltRegion(np.array([polygon.level_bar]), polygon.support_deg[None],
                      polygon.centre_deg[None], box, 0.0, 0.0)


def _version() -> str:
    try:
        return metadata.version("pneutrunk-cascade")
    except metadata.PackageNotFoundError:  # running from a source tree
        return "unknown"


def profile_hash(profile: ModuleProfile) -> str:
    """SHA-256 of a profile's complete parameter set (frozen dataclass repr)."""
    return hashlib.sha256(repr(profile).encode()).hexdigest()


def calibrate_twin_model(profile: ModuleProfile, step_bar: float = 0.2,
                         cache_dir: str | Path | None = None,
                         settings: CalibrationSettings = CalibrationSettings(),
                         seed: int = 0) -> FeedForwardModel:
    """Sweep the twin of ``profile`` and calibrate a feed-forward model from the cloud.

    Args:
        profile: Module profile.
        step_bar: Sweep step per bellows [bar].
        cache_dir: If given, the model is cached there, keyed by the hash of the profile,
            the step, the seed and the settings; a cached model is returned as is.
        settings: Calibration settings.
        seed: Sensor-noise seed of the sweep.

    Returns:
        The calibrated model.
    """
    from pneutrunk.modules.calibration.sweep import sweep_twin  # deferred: pulls in the physics

    key_src = json.dumps({"profile": profile_hash(profile), "step_bar": step_bar,
                          "seed": seed, "settings": settings.to_dict(),
                          "tool": _version()}, sort_keys=True)
    key = hashlib.sha256(key_src.encode()).hexdigest()[:16]
    cached = Path(cache_dir) / f"{profile.name}_ff_{key}.json" if cache_dir else None
    if cached is not None and cached.exists():
        return FeedForwardModel.load(cached)
    sweep = sweep_twin(profile, step_bar, seed)
    model = calibrate(sweep.cloud, settings).model
    model = FeedForwardModel(model.coefficients, model.p_agr_centre_bar,
                             model.p_agr_half_span_bar, model.validity,
                             {**model.provenance, "profile": profile.name,
                              "profile_sha256": profile_hash(profile),
                              "sweep_step_bar": step_bar, "sweep_seed": seed})
    if cached is not None:
        cached.parent.mkdir(parents=True, exist_ok=True)
        tmp = cached.with_suffix(".tmp")
        model.save(tmp)
        tmp.replace(cached)  # atomic: a concurrent reader never sees half a file
    return model
