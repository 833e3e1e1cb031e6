"""The feed-forward model of one module (paper eq. 10 and section 4.1).

Per bellows ``b`` the pressure is a second-order surface in the tilts (degrees, as in
eq. 10), ``P_b = c0 + c1 ax + c2 ay + c3 ax^2 + c4 ax ay + c5 ay^2``, whose six coefficients
are 7th-order polynomials of the aggregate pressure ``P_agr``: 6 x 8 numbers per bellows, as
the lab's PLC stores them. Internally the polynomial variable is the normalised
``s = (P_agr - centre) / half_span`` (well conditioned); :meth:`FeedForwardModel.plc_coefficients`
converts to plain powers of ``P_agr`` in bar.

The file format is JSON, versioned (:data:`FORMAT`, :data:`VERSION`), with the validity
and the provenance of the calibration. Version 2 adds the validity *region* (a tilt polygon per
aggregate level, :mod:`pneutrunk.modules.calibration.validity`); version 1 files (a box) are
still read, and their validity stays the box.

Eq. 10 is written once, here: :func:`surface_pressure` (the surface), :func:`surface_gradient`
(its tilt derivatives), :func:`coefficient_at` and :func:`coefficient_slope` (a coefficient's
polynomial in ``P_agr`` and its derivative). They run in Python on NumPy arrays and inside
compiled kernels (the FFvI step, the resolver) alike; a model's arrays travel into those as one
:data:`FEEDFORWARD_DTYPE` record per module.
"""

from __future__ import annotations

import json
from dataclasses import dataclass, field
from importlib import resources
from pathlib import Path

import numpy as np
from numba import njit
from numba.extending import register_jitable
from numpy.polynomial import polynomial as npoly

from pneutrunk.modules.calibration.validity import TiltRegion
from pneutrunk.modules.errors import InvalidInputError, ModuleError

FORMAT = "pneutrunk-cascade/feedforward"
VERSION = 2
#: Versions this build reads (1: box validity only).
READABLE_VERSIONS = (1, 2)
SURFACE_TERMS = ("1", "ax", "ay", "ax^2", "ax*ay", "ay^2")
POLY_ORDER = 7
#: One module's model: ``coefficients`` ``(3, 6, 8)`` (bellows x surface term x power of the
#: normalised ``s``) and the normalisation ``s = (P_agr - centre) / half_span`` [bar].
FEEDFORWARD_DTYPE = np.dtype([
    ("coefficients", np.float64, (3, len(SURFACE_TERMS), POLY_ORDER + 1)),
    ("p_agr_centre_bar", np.float64),
    ("p_agr_half_span_bar", np.float64),
], align=True)


# -- eq. 10, the only copy ----------------------------------------------------------------------


@register_jitable
def surface_pressure(c0, c1, c2, c3, c4, c5, ax, ay):
    """Eq. 10 ``c0 + c1 ax + c2 ay + c3 ax^2 + c4 ax ay + c5 ay^2`` [bar], tilts in [deg]."""
    return c0 + c1 * ax + c2 * ay + c3 * ax * ax + c4 * ax * ay + c5 * ay * ay


@register_jitable
def surface_gradient(c1, c2, c3, c4, c5, ax, ay):
    """``d/d(alpha_x, alpha_y)`` of :func:`surface_pressure` [bar/deg]."""
    return c1 + 2.0 * c3 * ax + c4 * ay, c2 + c4 * ax + 2.0 * c5 * ay


def surface_basis(ax_deg: np.ndarray, ay_deg: np.ndarray) -> np.ndarray:
    """Design matrix ``(Q, 6)`` of eq. 10, the terms :data:`SURFACE_TERMS` (degrees)."""
    ax = np.asarray(ax_deg, float)
    ay = np.asarray(ay_deg, float)
    return np.stack([np.ones_like(ax), ax, ay, ax * ax, ax * ay, ay * ay], axis=-1)


@register_jitable
def normalised_level(model, p_agr_bar):  # pragma: no cover - compiled
    """``s = (P_agr - centre) / half_span`` of one :data:`FEEDFORWARD_DTYPE` record."""
    return (p_agr_bar - model.p_agr_centre_bar) / model.p_agr_half_span_bar


@register_jitable
def coefficient_at(model, b, j, s):  # pragma: no cover - compiled
    """Surface coefficient ``j`` of bellows ``b`` at normalised level ``s`` (Horner)."""
    c = model.coefficients
    acc = 0.0
    for k in range(c.shape[2] - 1, -1, -1):
        acc = acc * s + c[b, j, k]
    return acc


@register_jitable
def coefficient_slope(model, b, j, s):  # pragma: no cover - compiled
    """``d/dP_agr`` of :func:`coefficient_at` [1/bar]."""
    c = model.coefficients
    acc = 0.0
    for k in range(c.shape[2] - 1, 0, -1):
        acc = acc * s + k * c[b, j, k]
    return acc / model.p_agr_half_span_bar


# A dispatcher, not ``register_jitable``: Numba keys a jitable's compiled copy on the caller's
# flags too, and a jitable caller compiles without a CPython wrapper, so the helpers above
# would compile a second time for this caller (a cold start paid 0.3-0.5 s for it).
@njit(cache=True)
def model_pressure(model, b, p_agr_bar, ax, ay):  # pragma: no cover - compiled
    """Eq. 10 pressure of bellows ``b`` [bar] at ``P_agr`` [bar] and tilts [deg]."""
    s = normalised_level(model, p_agr_bar)
    return surface_pressure(coefficient_at(model, b, 0, s), coefficient_at(model, b, 1, s),
                            coefficient_at(model, b, 2, s), coefficient_at(model, b, 3, s),
                            coefficient_at(model, b, 4, s), coefficient_at(model, b, 5, s),
                            ax, ay)


@njit(cache=True)
def level_pressures(surface, ax, ay, out):  # pragma: no cover - compiled
    """Eq. 10 for the three bellows from their coefficients at one level.

    Args:
        surface: ``(3, 6)`` surface coefficients.
        ax: Tilt about x [deg].
        ay: Tilt about y [deg].
        out: ``(3,)`` pressures [bar], written.
    """
    for b in range(3):
        c = surface[b]
        out[b] = surface_pressure(c[0], c[1], c[2], c[3], c[4], c[5], ax, ay)


@njit(cache=True)
def surface_coefficients_batch(models, module_index, p_agr_bar, slope, out
                               ):  # pragma: no cover - compiled
    """The six surface coefficients of every bellows at a batch of levels.

    Args:
        models: ``(N,)`` :data:`FEEDFORWARD_DTYPE` records.
        module_index: ``(K,)`` int64, the model each level belongs to.
        p_agr_bar: ``(K,)`` aggregate pressures [bar].
        slope: Write ``d c / d P_agr`` [1/bar] instead of the coefficients.
        out: ``(K, 3, 6)`` written.
    """
    for k in range(p_agr_bar.shape[0]):
        model = models[module_index[k]]
        s = normalised_level(model, p_agr_bar[k])
        for b in range(3):
            for j in range(6):
                if slope:
                    out[k, b, j] = coefficient_slope(model, b, j, s)
                else:
                    out[k, b, j] = coefficient_at(model, b, j, s)


def feedforward_records(models: list[FeedForwardModel] | tuple[FeedForwardModel, ...]
                        ) -> np.ndarray:
    """The :data:`FEEDFORWARD_DTYPE` records ``(N,)`` of a sequence of models."""
    out = np.zeros(len(models), dtype=FEEDFORWARD_DTYPE)
    for m, model in enumerate(models):
        out[m]["coefficients"] = model.coefficients
        out[m]["p_agr_centre_bar"] = model.p_agr_centre_bar
        out[m]["p_agr_half_span_bar"] = model.p_agr_half_span_bar
    return out


class FeedForwardFileError(ModuleError, ValueError):
    """A feed-forward model file is missing, of another format, or malformed.

    Attributes:
        path: The file.
        reason: What is wrong.
    """

    def __init__(self, path: str, reason: str) -> None:
        self.path = path
        self.reason = reason
        super().__init__(f"{path}: {reason}")


@dataclass(frozen=True)
class FeedForwardJacobian:
    """Derivatives of the three pressures.

    Attributes:
        dp_dalpha_bar_per_deg: ``dP_b / d(alpha_x, alpha_y)``, shape ``(..., 3, 2)`` [bar/deg].
        dp_dagr: ``dP_b / dP_agr``, shape ``(..., 3)`` [bar/bar].
    """

    dp_dalpha_bar_per_deg: np.ndarray
    dp_dagr: np.ndarray


@dataclass(frozen=True)
class Validity:
    """Where the model was calibrated.

    Attributes:
        p_agr_range_bar: ``(min, max)`` aggregate pressure of the calibration levels [bar].
        tilt_x_range_deg: ``(min, max)`` of the reference grid in ``alpha_x`` [deg].
        tilt_y_range_deg: ``(min, max)`` of the reference grid in ``alpha_y`` [deg].
        region: The tilt region the cloud supports per aggregate level (``None``: the box;
            models of format version 1 have none).
    """

    p_agr_range_bar: tuple[float, float]
    tilt_x_range_deg: tuple[float, float]
    tilt_y_range_deg: tuple[float, float]
    region: TiltRegion | None = None

    def contains(self, alpha_x_deg: np.ndarray | float, alpha_y_deg: np.ndarray | float,
                 p_agr_bar: np.ndarray | float) -> np.ndarray:
        """Boolean mask of the inputs inside the validity (the region, else the box)."""
        ax, ay, pa = np.broadcast_arrays(np.asarray(alpha_x_deg, float),
                                         np.asarray(alpha_y_deg, float),
                                         np.asarray(p_agr_bar, float))
        in_range = (self.p_agr_range_bar[0] - 1e-9 <= pa) & (pa <= self.p_agr_range_bar[1] + 1e-9)
        if self.region is not None:
            return in_range & self.region.contains(ax, ay, pa)
        return ((self.tilt_x_range_deg[0] <= ax) & (ax <= self.tilt_x_range_deg[1])
                & (self.tilt_y_range_deg[0] <= ay) & (ay <= self.tilt_y_range_deg[1])
                & in_range)

    def describe(self) -> str:
        """One line for messages: the ``P_agr`` range and the tilt box or region."""
        p = f"P_agr {self.p_agr_range_bar[0]:g}-{self.p_agr_range_bar[1]:g} bar"
        if self.region is not None:
            return (f"{p}, the measured tilt region of each level (hull shrunk by "
                    f"{self.region.margin_deg:g} deg) within alpha_x "
                    f"{self.tilt_x_range_deg[0]:g}..{self.tilt_x_range_deg[1]:g} deg, alpha_y "
                    f"{self.tilt_y_range_deg[0]:g}..{self.tilt_y_range_deg[1]:g} deg")
        return (f"{p}, alpha_x {self.tilt_x_range_deg[0]:g}..{self.tilt_x_range_deg[1]:g} "
                f"deg, alpha_y {self.tilt_y_range_deg[0]:g}..{self.tilt_y_range_deg[1]:g} deg")

    def to_dict(self) -> dict:
        """JSON-ready dictionary (the file's ``validity`` field)."""
        out = {"p_agr_range_bar": list(self.p_agr_range_bar),
               "tilt_x_range_deg": list(self.tilt_x_range_deg),
               "tilt_y_range_deg": list(self.tilt_y_range_deg)}
        if self.region is not None:
            out["region"] = self.region.to_dict()
        return out

    @classmethod
    def from_dict(cls, data: dict) -> Validity:
        """Rebuild from :meth:`to_dict` output (``region`` optional)."""
        region = TiltRegion.from_dict(data["region"]) if "region" in data else None
        return cls(tuple(float(v) for v in data["p_agr_range_bar"]),
                   tuple(float(v) for v in data["tilt_x_range_deg"]),
                   tuple(float(v) for v in data["tilt_y_range_deg"]), region)


@dataclass(frozen=True)
class FeedForwardModel:
    """Feed-forward pressures of one module as a function of tilt and aggregate pressure.

    Attributes:
        coefficients: ``(3, 6, 8)``: bellows x surface term x power of ``s``.
        p_agr_centre_bar: Centre of the ``P_agr`` normalisation [bar].
        p_agr_half_span_bar: Half span of the ``P_agr`` normalisation [bar].
        validity: The calibrated range.
        provenance: Where the model came from (source file and hash, grid, levels,
            Algorithm 1 parameters, tool version).
    """

    coefficients: np.ndarray
    p_agr_centre_bar: float
    p_agr_half_span_bar: float
    validity: Validity
    provenance: dict = field(default_factory=dict)

    def __post_init__(self) -> None:
        c = np.asarray(self.coefficients, dtype=float)
        if c.shape != (3, len(SURFACE_TERMS), POLY_ORDER + 1):
            raise InvalidInputError("coefficients", f"expected shape (3, 6, 8), got {c.shape}")
        if not np.all(np.isfinite(c)):
            raise InvalidInputError("coefficients", "contains NaN or infinite values")
        if not self.p_agr_half_span_bar > 0:
            raise InvalidInputError("p_agr_half_span_bar", "must be > 0")
        object.__setattr__(self, "coefficients", c)

    # -- evaluation ---------------------------------------------------------------------------
    @property
    def records(self) -> np.ndarray:
        """The model as a :data:`FEEDFORWARD_DTYPE` record array ``(1,)`` (made once)."""
        cached = self.__dict__.get("_records")
        if cached is None:
            cached = feedforward_records([self])
            object.__setattr__(self, "_records", cached)
        return cached

    def _coefficients(self, p_agr_bar: np.ndarray | float, slope: bool) -> np.ndarray:
        p = np.asarray(p_agr_bar, dtype=float)
        flat = np.ascontiguousarray(p.reshape(-1))
        out = np.empty((flat.size, 3, len(SURFACE_TERMS)))
        surface_coefficients_batch(self.records, np.zeros(flat.size, dtype=np.int64), flat,
                                   slope, out)
        return out.reshape(p.shape + (3, len(SURFACE_TERMS)))

    def surface_coefficients(self, p_agr_bar: np.ndarray | float) -> np.ndarray:
        """The six surface coefficients of every bellows at ``P_agr``, ``(..., 3, 6)``."""
        return self._coefficients(p_agr_bar, False)

    def pressures_bar(self, alpha_x_deg: np.ndarray | float, alpha_y_deg: np.ndarray | float,
                      p_agr_bar: np.ndarray | float) -> np.ndarray:
        """Feed-forward pressures ``(..., 3)`` [bar] (inputs broadcast together).

        Args:
            alpha_x_deg: Reference tilt about x [deg].
            alpha_y_deg: Reference tilt about y [deg].
            p_agr_bar: Aggregate pressure (stiffness) [bar].
        """
        ax, ay, pa = np.broadcast_arrays(np.asarray(alpha_x_deg, float),
                                         np.asarray(alpha_y_deg, float),
                                         np.asarray(p_agr_bar, float))
        c = np.moveaxis(self.surface_coefficients(pa), -1, 0)
        return surface_pressure(*c, ax[..., None], ay[..., None])

    def jacobian(self, alpha_x_deg: np.ndarray | float, alpha_y_deg: np.ndarray | float,
                 p_agr_bar: np.ndarray | float) -> FeedForwardJacobian:
        """Analytic derivatives of :meth:`pressures_bar`."""
        ax, ay, pa = np.broadcast_arrays(np.asarray(alpha_x_deg, float),
                                         np.asarray(alpha_y_deg, float),
                                         np.asarray(p_agr_bar, float))
        x, y = ax[..., None], ay[..., None]
        c = np.moveaxis(self.surface_coefficients(pa), -1, 0)
        dp_dalpha = np.stack(surface_gradient(*c[1:], x, y), axis=-1)
        # Eq. 10 is linear in its coefficients: dP/dP_agr is the surface of their slopes.
        dc = np.moveaxis(self._coefficients(pa, True), -1, 0)
        dp_dagr = surface_pressure(*dc, x, y)
        return FeedForwardJacobian(np.broadcast_to(dp_dalpha, ax.shape + (3, 2)).copy(),
                                   np.broadcast_to(dp_dagr, ax.shape + (3,)).copy())

    # -- export -------------------------------------------------------------------------------
    def plc_coefficients(self) -> np.ndarray:
        """The 48 numbers per bellows in plain powers of ``P_agr`` [bar], ``(3, 6, 8)``.

        ``c_j(P_agr) = sum_k out[b, j, k] * P_agr**k``: the layout of the lab's PLC.
        """
        out = np.empty_like(self.coefficients)
        # Substitute s = (P - c)/h: compose each polynomial with the affine map.
        affine = np.array([-self.p_agr_centre_bar, 1.0]) / self.p_agr_half_span_bar
        for b in range(3):
            for j in range(len(SURFACE_TERMS)):
                acc = np.zeros(1)
                power = np.ones(1)
                for k in range(POLY_ORDER + 1):
                    acc = npoly.polyadd(acc, self.coefficients[b, j, k] * power)
                    power = npoly.polymul(power, affine)
                out[b, j] = np.pad(acc, (0, POLY_ORDER + 1 - len(acc)))
        return out

    # -- persistence --------------------------------------------------------------------------
    def to_dict(self) -> dict:
        """JSON-ready, self-describing dictionary."""
        v = self.validity
        return {
            "format": FORMAT,
            "version": VERSION,
            "description": (
                "Feed-forward model of one bellows module: per bellows b, "
                "P_b = sum_j c[b][j](P_agr) * term_j(ax_deg, ay_deg) with terms "
                f"{list(SURFACE_TERMS)}, and c[b][j](P_agr) = sum_k coefficients[b][j][k] "
                "* s**k, s = (P_agr - p_agr_centre_bar) / p_agr_half_span_bar. "
                "Pressures in bar, tilts in degrees."),
            "surface_terms": list(SURFACE_TERMS),
            "poly_order": POLY_ORDER,
            "p_agr_centre_bar": self.p_agr_centre_bar,
            "p_agr_half_span_bar": self.p_agr_half_span_bar,
            "validity": v.to_dict(),
            "coefficients": self.coefficients.tolist(),
            "provenance": self.provenance,
        }

    @classmethod
    def from_dict(cls, data: dict, source: str = "<dict>") -> FeedForwardModel:
        """Rebuild a model from :meth:`to_dict` output.

        Raises:
            FeedForwardFileError: On another format, an unknown version or a missing field.
        """
        if not isinstance(data, dict) or data.get("format") != FORMAT:
            raise FeedForwardFileError(source, f"not a feed-forward model (format != {FORMAT!r})")
        if data.get("version") not in READABLE_VERSIONS:
            raise FeedForwardFileError(
                source, f"unsupported version {data.get('version')!r}; this build reads "
                f"{', '.join(str(v) for v in READABLE_VERSIONS)}")
        try:
            return cls(
                coefficients=np.array(data["coefficients"], dtype=float),
                p_agr_centre_bar=float(data["p_agr_centre_bar"]),
                p_agr_half_span_bar=float(data["p_agr_half_span_bar"]),
                validity=Validity.from_dict(data["validity"]),
                provenance=dict(data.get("provenance", {})),
            )
        except (KeyError, TypeError, ValueError, InvalidInputError) as exc:
            raise FeedForwardFileError(source, f"malformed model: {exc}") from None

    def save(self, path: str | Path) -> None:
        """Write the model as JSON."""
        Path(path).write_text(json.dumps(self.to_dict(), indent=1) + "\n")

    @classmethod
    def load(cls, path: str | Path) -> FeedForwardModel:
        """Read a model written by :meth:`save`.

        Raises:
            FeedForwardFileError: If the file is missing or malformed.
        """
        p = Path(path)
        try:
            text = p.read_text()
        except OSError as exc:
            raise FeedForwardFileError(str(p), f"cannot read: {exc.strerror}") from None
        try:
            data = json.loads(text)
        except json.JSONDecodeError as exc:
            raise FeedForwardFileError(str(p), f"invalid JSON at line {exc.lineno}") from None
        return cls.from_dict(data, str(p))


def default_model_path(profile_name: str = "pneutrunk") -> Path:
    """Path of the calibrated model shipped for a built-in profile."""
    data = resources.files("pneutrunk.modules.calibration") / "data"
    return Path(str(data / f"{profile_name}_ff.json"))


def load_default_model(profile_name: str = "pneutrunk") -> FeedForwardModel:
    """The calibrated feed-forward model shipped with the package for a built-in profile."""
    path = default_model_path(profile_name)
    if not path.exists():
        raise FeedForwardFileError(str(path), f"no shipped model for profile '{profile_name}'")
    return FeedForwardModel.load(path)


def fit_coefficient_polynomials(levels_bar: np.ndarray, surface_coeffs: np.ndarray,
                                validity: Validity, provenance: dict,
                                weights: np.ndarray | None = None,
                                grams: np.ndarray | None = None) -> FeedForwardModel:
    """Second regression step: each surface coefficient as a 7th-order polynomial of P_agr.

    Without ``grams`` the polynomials fit the first-step coefficients themselves. With them,
    each level's term is the mean squared difference of the two *surfaces* over the nodes the
    level was fitted on, ``(c(s_l) - c_l)^T G_l (c(s_l) - c_l)`` with ``G_l`` the normalised
    Gram matrix of eq. 10's basis there: a level whose region is small then pins the model
    only where its region is, instead of pulling every coefficient towards values that
    region does not determine.

    Args:
        levels_bar: Aggregate pressure levels ``(L,)`` [bar], ``L >= 8``.
        surface_coeffs: First-step coefficients ``(L, 3, 6)``.
        validity: Range to record.
        provenance: Provenance to record.
        weights: Optional least-squares weight of each level ``(L,)`` (e.g. the inverse
            variance of its first-step fit); ``None`` weighs all levels equally.
        grams: Optional ``(L, 6, 6)`` ``B_l^T B_l / n_l`` of each level's fitting nodes.

    Returns:
        The fitted model.
    """
    levels = np.asarray(levels_bar, dtype=float)
    if levels.size < POLY_ORDER + 1:
        raise InvalidInputError("levels_bar",
                                f"need at least {POLY_ORDER + 1} levels for a 7th-order fit")
    centre = 0.5 * (levels.min() + levels.max())
    half = 0.5 * (levels.max() - levels.min())
    s = (levels - centre) / half
    vander = s[:, None] ** np.arange(POLY_ORDER + 1)
    surface = np.asarray(surface_coeffs, float)
    w = np.ones(levels.size)
    if weights is not None:
        w = np.asarray(weights, dtype=float)
        if w.shape != levels.shape or not np.all(np.isfinite(w)) or np.any(w < 0):
            raise InvalidInputError("weights", "need one finite weight >= 0 per level")
    terms, powers = len(SURFACE_TERMS), POLY_ORDER + 1
    if grams is None:
        root = np.sqrt(w)[:, None]
        sol, *_ = np.linalg.lstsq(vander * root, surface.reshape(levels.size, -1) * root,
                                  rcond=None)
        coeffs = sol.T.reshape(3, terms, powers)
        return FeedForwardModel(coeffs, float(centre), float(half), validity, provenance)
    g = np.asarray(grams, dtype=float)
    if g.shape != (levels.size, terms, terms) or not np.all(np.isfinite(g)):
        raise InvalidInputError("grams", f"expected ({levels.size}, 6, 6) finite matrices")
    # Unknowns x[j * 8 + k] (term j, power k); level l's coefficients are M_l x with
    # M_l = I_6 (x) v_l^T. Rows sqrt(w_l) R_l M_l x = sqrt(w_l) R_l c_l with G_l = R_l^T R_l.
    design, target = [], []
    for lv in range(levels.size):
        eig, vec = np.linalg.eigh(0.5 * (g[lv] + g[lv].T))
        root = np.sqrt(np.clip(eig, 0.0, None) * w[lv])[:, None] * vec.T     # (6, 6)
        design.append(np.kron(root, vander[lv][None, :]))                    # (6, 48)
        target.append(surface[lv] @ root.T)                                  # (3, 6)
    sol, *_ = np.linalg.lstsq(np.concatenate(design), np.concatenate(target, axis=1).T,
                              rcond=None)                                     # (48, 3)
    coeffs = sol.T.reshape(3, terms, powers)
    return FeedForwardModel(coeffs, float(centre), float(half), validity, provenance)
