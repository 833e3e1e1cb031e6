"""Where a feed-forward model is valid: the tilt region the cloud supports, per aggregate level.

A real module's reachable tilt set shrinks as ``P_agr`` grows (at 14.4 bar every bellows is
at its maximum and the set is a point), so one tilt box times one ``P_agr`` range refuses
measured points. :class:`TiltRegion` stores, for each calibration level, a convex polygon in
the ``(alpha_x, alpha_y)`` plane [deg]: the convex hull of the cloud's tilts within
``window_bar`` of the level, shrunk by ``margin_deg``, cut to the reference grid's box.

Representation (written here because no maintained library interpolates convex sets): the
polygon of every level is described by its *support values* ``h_j`` in ``K`` fixed outward
directions ``n_j = (cos t_j, sin t_j)``, ``t_j = 2 pi j / K``: the polygon is
``{t : n_j . t <= h_j for all j}``. With fixed directions,

* shrinking by a margin is ``h_j - margin`` (the hull's support values are those of its
  vertices, :class:`scipy.spatial.ConvexHull`);
* between two levels the support values are interpolated linearly in ``P_agr``: the
  Minkowski interpolation of the two polygons, again convex, and a linear inequality in
  ``(alpha_x, alpha_y, P_agr)`` on each interval (what a QP needs);
* a point strictly inside (``centre_deg``, the Chebyshev centre of the level's polygon)
  interpolates to a point inside the interpolated polygon.

The fixed-direction polygon circumscribes the hull; with ``K = 48`` it overshoots a vertex of
a hull of radius 20 deg by at most ``20 (1 / cos(pi / 48) - 1) = 0.04 deg``, well inside the
margin.
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np
from numba import njit
from numba.extending import register_jitable
from scipy.optimize import linprog
from scipy.spatial import ConvexHull, QhullError

from pneutrunk.modules.errors import InvalidInputError

DIRECTIONS = 48
#: Default half width of the aggregate window whose points make a level's hull [bar]: half
#: the paper's 0.6 bar level step, so a point between two levels is in both levels' hulls.
DEFAULT_WINDOW_BAR = 0.3
#: Default shrink of every hull [deg]: half the lab's 1-deg sensor step (the tilts of the
#: lab's files are whole degrees, so a hull vertex is uncertain by that much).
DEFAULT_MARGIN_DEG = 0.5
_INSIDE_TOL_DEG = 1e-9


def directions(count: int = DIRECTIONS) -> np.ndarray:
    """The ``(K, 2)`` outward unit normals ``(cos t_j, sin t_j)``, ``t_j = 2 pi j / K``."""
    angles = 2.0 * np.pi * np.arange(count) / count
    return np.stack([np.cos(angles), np.sin(angles)], axis=1)


@dataclass(frozen=True)
class RegionAt:
    """The region at one ``P_agr``: ``n_j . t <= support_deg[j]`` inside the box.

    Attributes:
        normals: ``(K, 2)`` outward unit normals.
        support_deg: ``(K,)`` support values [deg].
        centre_deg: ``(2,)`` a point inside [deg].
        box_deg: ``(2, 2)`` axis, (min, max) [deg].
    """

    normals: np.ndarray
    support_deg: np.ndarray
    centre_deg: np.ndarray
    box_deg: np.ndarray

    def rows(self) -> tuple[np.ndarray, np.ndarray]:
        """Every half plane (polygon and box) as ``(A (K+4, 2), b (K+4,))``, ``A t <= b``."""
        eye = np.array([[1.0, 0.0], [0.0, 1.0], [-1.0, 0.0], [0.0, -1.0]])
        b = np.r_[self.support_deg, self.box_deg[0, 1], self.box_deg[1, 1],
                  -self.box_deg[0, 0], -self.box_deg[1, 0]]
        return np.r_[self.normals, eye], b

    def vertices_deg(self) -> np.ndarray:
        """Polygon vertices ``(V, 2)`` in counter-clockwise order [deg] (for plots)."""
        a, b = self.rows()
        pts = []
        for i in range(a.shape[0]):
            for j in range(i + 1, a.shape[0]):
                det = a[i, 0] * a[j, 1] - a[i, 1] * a[j, 0]
                if abs(det) < 1e-12:
                    continue
                p = np.linalg.solve(a[[i, j]], b[[i, j]])
                if np.all(a @ p <= b + 1e-7):
                    pts.append(p)
        if not pts:
            return np.empty((0, 2))
        pts = np.unique(np.round(np.array(pts), 9), axis=0)
        c = pts.mean(axis=0)
        return pts[np.argsort(np.arctan2(pts[:, 1] - c[1], pts[:, 0] - c[0]))]


@dataclass(frozen=True, eq=False)
class TiltRegion:
    """The validity region of a model: a convex tilt polygon per ``P_agr`` level.

    Attributes:
        levels_bar: ``(L,)`` strictly increasing levels [bar]; outside ``[first, last]``
            nothing is valid.
        support_deg: ``(L, K)`` support values per level and direction [deg] (margin
            already subtracted).
        centre_deg: ``(L, 2)`` a point inside each level's polygon [deg].
        box_deg: ``(2, 2)`` the reference grid's box: axis (x, y), (min, max) [deg].
        margin_deg: The shrink applied to the hulls [deg].
        window_bar: Half width of the aggregate window of each hull [bar].
    """

    levels_bar: np.ndarray
    support_deg: np.ndarray
    centre_deg: np.ndarray
    box_deg: np.ndarray
    margin_deg: float
    window_bar: float

    def __post_init__(self) -> None:
        levels = np.asarray(self.levels_bar, float)
        support = np.asarray(self.support_deg, float)
        centre = np.asarray(self.centre_deg, float)
        box = np.asarray(self.box_deg, float)
        if levels.ndim != 1 or levels.size < 1 or np.any(np.diff(levels) <= 0):
            raise InvalidInputError("region.levels_bar", "need strictly increasing levels")
        if support.shape != (levels.size, support.shape[-1]) or support.shape[-1] < 3:
            raise InvalidInputError("region.support_deg",
                                    f"expected shape ({levels.size}, K >= 3), got {support.shape}")
        if centre.shape != (levels.size, 2) or box.shape != (2, 2):
            raise InvalidInputError("region", "centre_deg must be (L, 2) and box_deg (2, 2)")
        for name, value in (("levels_bar", levels), ("support_deg", support),
                            ("centre_deg", centre), ("box_deg", box)):
            if not np.all(np.isfinite(value)):
                raise InvalidInputError(f"region.{name}", "contains NaN or infinite values")
            value.setflags(write=False)
            object.__setattr__(self, name, value)

    def __eq__(self, other: object) -> bool:
        if not isinstance(other, TiltRegion):
            return NotImplemented
        return (all(np.array_equal(getattr(self, f), getattr(other, f)) for f in
                    ("levels_bar", "support_deg", "centre_deg", "box_deg"))
                and (self.margin_deg, self.window_bar) == (other.margin_deg, other.window_bar))

    __hash__ = None  # type: ignore[assignment]  # mutable-looking arrays: not hashable

    @property
    def normals(self) -> np.ndarray:
        """``(K, 2)`` the outward normals of the support values."""
        return directions(self.support_deg.shape[1])

    @property
    def p_agr_range_bar(self) -> tuple[float, float]:
        """``(first, last)`` level [bar]."""
        return float(self.levels_bar[0]), float(self.levels_bar[-1])

    def _interpolated(self, p_agr_bar: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        """Support values ``(..., K)`` and centres ``(..., 2)`` at ``P_agr`` (clamped)."""
        lv = self.levels_bar
        p = np.clip(np.asarray(p_agr_bar, float), lv[0], lv[-1])
        if lv.size == 1:
            shape = p.shape
            return (np.broadcast_to(self.support_deg[0], shape + self.support_deg.shape[1:]),
                    np.broadcast_to(self.centre_deg[0], shape + (2,)))
        i = np.clip(np.searchsorted(lv, p, side="right") - 1, 0, lv.size - 2)
        w = ((p - lv[i]) / (lv[i + 1] - lv[i]))[..., None]
        support = (1 - w) * self.support_deg[i] + w * self.support_deg[i + 1]
        centre = (1 - w) * self.centre_deg[i] + w * self.centre_deg[i + 1]
        return support, centre

    def at(self, p_agr_bar: float) -> RegionAt:
        """The polygon at one aggregate pressure (clamped into the level range)."""
        support, centre = self._interpolated(np.float64(p_agr_bar))
        return RegionAt(self.normals, np.array(support), np.array(centre), self.box_deg)

    def excess_deg(self, alpha_x_deg: np.ndarray | float, alpha_y_deg: np.ndarray | float,
                   p_agr_bar: np.ndarray | float) -> np.ndarray:
        """How far each point lies outside the region in tilt (``<= 0``: inside) [deg].

        ``inf`` where ``P_agr`` is outside the level range.
        """
        ax, ay, pa = np.broadcast_arrays(np.asarray(alpha_x_deg, float),
                                         np.asarray(alpha_y_deg, float),
                                         np.asarray(p_agr_bar, float))
        support, _ = self._interpolated(pa)
        n = self.normals
        poly = np.max(ax[..., None] * n[:, 0] + ay[..., None] * n[:, 1] - support, axis=-1)
        box = self.box_deg
        out = np.maximum.reduce([poly, box[0, 0] - ax, ax - box[0, 1], box[1, 0] - ay,
                                 ay - box[1, 1]])
        lo, hi = self.p_agr_range_bar
        return np.where((pa >= lo - 1e-9) & (pa <= hi + 1e-9), out, np.inf)

    def contains(self, alpha_x_deg: np.ndarray | float, alpha_y_deg: np.ndarray | float,
                 p_agr_bar: np.ndarray | float) -> np.ndarray:
        """Boolean mask of the points inside the region."""
        return self.excess_deg(alpha_x_deg, alpha_y_deg, p_agr_bar) <= _INSIDE_TOL_DEG

    def pull_inside(self, tilts_deg: np.ndarray, p_agr_bar: np.ndarray) -> np.ndarray:
        """Move points outside the region towards its centre at their ``P_agr`` until inside.

        The radial map ``c + lam (t - c)`` with the largest ``lam <= 1`` that satisfies every
        half plane; points inside are returned unchanged.

        Args:
            tilts_deg: ``(..., 2)`` tilts [deg].
            p_agr_bar: ``(...)`` aggregate pressures [bar] (clamped into the level range).
        """
        t = np.asarray(tilts_deg, float)
        support, centre = self._interpolated(p_agr_bar)
        n = self.normals
        eye = np.array([[1.0, 0.0], [0.0, 1.0], [-1.0, 0.0], [0.0, -1.0]])
        normals = np.r_[n, eye]
        box = self.box_deg
        bound = np.concatenate([support, np.broadcast_to(
            np.array([box[0, 1], box[1, 1], -box[0, 0], -box[1, 0]]),
            support.shape[:-1] + (4,))], axis=-1)
        d = t - centre
        rise = d @ normals.T                       # n . (t - c)
        room = bound - centre @ normals.T          # h - n . c  (> 0: c is inside)
        with np.errstate(divide="ignore", invalid="ignore"):
            lam = np.where(rise > 0, room / rise, np.inf)
        scale = np.clip(np.min(lam, axis=-1), 0.0, 1.0)[..., None]
        # Just inside, so a round-off does not leave the point on the wrong side.
        return centre + np.where(scale < 1.0, scale * (1.0 - 1e-9), 1.0) * d

    def within_box(self, box_deg: np.ndarray) -> TiltRegion:
        """The region cut to a narrower box (e.g. a configured tilt range), centres redone.

        Raises:
            InvalidInputError: If the box leaves a level's polygon empty.
        """
        box = np.array([[max(self.box_deg[a, 0], box_deg[a][0]),
                         min(self.box_deg[a, 1], box_deg[a][1])] for a in range(2)])
        if np.array_equal(box, self.box_deg):
            return self
        eye = np.array([[1.0, 0.0], [0.0, 1.0], [-1.0, 0.0], [0.0, -1.0]])
        centres = np.empty_like(self.centre_deg)
        for i, support in enumerate(self.support_deg):
            bound = np.r_[support, box[0, 1], box[1, 1], -box[0, 0], -box[1, 0]]
            centre, radius = chebyshev_centre(np.r_[self.normals, eye], bound)
            if radius <= 1e-9:
                raise InvalidInputError("tilt limits", f"the box {box.tolist()} deg leaves no "
                                        f"tilt of the region at {self.levels_bar[i]:g} bar")
            centres[i] = centre
        return TiltRegion(self.levels_bar, self.support_deg, centres, box, self.margin_deg,
                          self.window_bar)

    def to_dict(self) -> dict:
        """JSON-ready dictionary."""
        return {"kind": "support_polygons",
                "description": (
                    "Per level: the polygon {t: n_j . t <= support_deg[level][j]} with "
                    "n_j = (cos 2 pi j / K, sin 2 pi j / K), cut to box_deg; support values "
                    "interpolate linearly in P_agr between levels; nothing is valid outside "
                    "[levels_bar[0], levels_bar[-1]]. Tilts (alpha_x, alpha_y) in degrees."),
                "levels_bar": self.levels_bar.tolist(),
                "directions": int(self.support_deg.shape[1]),
                "support_deg": self.support_deg.tolist(),
                "centre_deg": self.centre_deg.tolist(),
                "box_deg": self.box_deg.tolist(),
                "margin_deg": self.margin_deg, "window_bar": self.window_bar}

    @classmethod
    def from_dict(cls, data: dict) -> TiltRegion:
        """Rebuild from :meth:`to_dict` output.

        Raises:
            InvalidInputError: If a field is missing or malformed.
        """
        try:
            if data.get("kind") != "support_polygons":
                raise InvalidInputError("region.kind", f"unknown kind {data.get('kind')!r}")
            support = np.array(data["support_deg"], float)
            if support.ndim != 2 or support.shape[1] != int(data["directions"]):
                raise InvalidInputError("region.support_deg",
                                        "one value per level and direction expected")
            return cls(np.array(data["levels_bar"], float), support,
                       np.array(data["centre_deg"], float), np.array(data["box_deg"], float),
                       float(data["margin_deg"]), float(data["window_bar"]))
        except (KeyError, TypeError, ValueError, AttributeError) as exc:
            raise InvalidInputError("region", f"malformed: {exc}") from None


@dataclass(frozen=True)
class RegionLevel:
    """One level's polygon before it joins a region (``None`` support: empty level).

    Attributes:
        level_bar: The level [bar].
        points: Cloud points in the level's window.
        support_deg: ``(K,)`` shrunk support values, or ``None`` if nothing is left.
        centre_deg: ``(2,)`` Chebyshev centre, or ``None``.
        inradius_deg: Radius of the largest disc inside the shrunk polygon [deg] (0: empty).
    """

    level_bar: float
    points: int
    support_deg: np.ndarray | None
    centre_deg: np.ndarray | None
    inradius_deg: float


def chebyshev_centre(normals: np.ndarray, bound: np.ndarray) -> tuple[np.ndarray, float]:
    """Centre and radius of the largest disc in ``{t : normals t <= bound}`` (an LP).

    Returns:
        ``(centre (2,), radius)``; radius ``<= 0`` when the polygon is empty or flat.
    """
    norms = np.linalg.norm(normals, axis=1)
    res = linprog(np.array([0.0, 0.0, -1.0]), A_ub=np.c_[normals, norms], b_ub=bound,
                  bounds=[(None, None), (None, None), (0.0, None)], method="highs")
    if res.status != 0:
        return np.zeros(2), 0.0
    return res.x[:2], float(res.x[2])


def level_polygon(tilts_deg: np.ndarray, aggregate_bar: np.ndarray, level_bar: float,
                  box_deg: np.ndarray, margin_deg: float = DEFAULT_MARGIN_DEG,
                  window_bar: float = DEFAULT_WINDOW_BAR,
                  count: int = DIRECTIONS) -> RegionLevel:
    """The shrunk hull of the tilts whose aggregate pressure is within the window of a level.

    Args:
        tilts_deg: ``(M, 2)`` cloud tilts [deg].
        aggregate_bar: ``(M,)`` their aggregate pressures [bar].
        level_bar: The level [bar].
        box_deg: ``(2, 2)`` the reference grid's box [deg].
        margin_deg: Shrink [deg].
        window_bar: Half width of the aggregate window [bar].
        count: Number of fixed directions.
    """
    # 1e-6 bar: the lab's float32 pressures sum to 7.499999 where 7.5 is meant.
    sel = np.abs(np.asarray(aggregate_bar) - level_bar) <= window_bar + 1e-6
    pts = np.asarray(tilts_deg, float)[sel]
    empty = RegionLevel(float(level_bar), int(sel.sum()), None, None, 0.0)
    if pts.shape[0] < 3:
        return empty
    try:
        hull = ConvexHull(pts)
    except QhullError:       # all points on a line: no area
        return empty
    normals = directions(count)
    support = np.max(pts[hull.vertices] @ normals.T, axis=0) - margin_deg
    eye = np.array([[1.0, 0.0], [0.0, 1.0], [-1.0, 0.0], [0.0, -1.0]])
    bound = np.r_[support, box_deg[0, 1], box_deg[1, 1], -box_deg[0, 0], -box_deg[1, 0]]
    centre, radius = chebyshev_centre(np.r_[normals, eye], bound)
    if radius <= 1e-6:
        return empty
    return RegionLevel(float(level_bar), int(sel.sum()), support, centre, radius)


def region_from_levels(levels: list[RegionLevel], box_deg: np.ndarray, margin_deg: float,
                       window_bar: float) -> TiltRegion:
    """Join non-empty consecutive levels into a :class:`TiltRegion`.

    Raises:
        InvalidInputError: If a level is empty.
    """
    for lv in levels:
        if lv.support_deg is None:
            raise InvalidInputError("region", f"level {lv.level_bar:g} bar has an empty region")
    return TiltRegion(np.array([lv.level_bar for lv in levels]),
                      np.array([lv.support_deg for lv in levels]),
                      np.array([lv.centre_deg for lv in levels]), np.asarray(box_deg, float),
                      float(margin_deg), float(window_bar))


def region_dtype(width: int, directions_count: int) -> np.dtype:
    """Record type of one module's region in a chain's table (see :class:`ChainRegions`).

    Fields: the module's index in the chain, its number of levels, then per level (``width``
    rows; rows past the module's own level count repeat its last level): the level [bar],
    the support values in ``directions_count`` directions [deg], a point inside [deg] and the
    radius of the disc about it inside the level's polygon and box [deg] (the quick test:
    discs interpolate as the polygons do); the box: axis, (min, max) [deg]; the outward
    normals of the support values.
    """
    return np.dtype([
        ("chain_index", np.int64),
        ("level_count", np.int64),
        ("levels_bar", np.float64, (width,)),
        ("support_deg", np.float64, (width, directions_count)),
        ("centre_deg", np.float64, (width, 2)),
        ("inradius_deg", np.float64, (width,)),
        ("box_deg", np.float64, (2, 2)),
        ("normals", np.float64, (directions_count, 2)),
    ], align=True)


class ChainRegions:
    """The validity regions of a chain's modules, for the resolver (tilts in radians).

    Modules whose model has no region (format version 1) are unconstrained here (their box
    applies elsewhere). The resolver evaluates one tilt per module several times per
    iteration, so the regions are stacked once into one record array (:func:`region_dtype`:
    one argument, so a compiled call costs about a microsecond, where a tuple of arrays took
    20 us to pass) and every query is one compiled call for the whole chain
    (:func:`region_excess`, :func:`region_pull_inside`); the NumPy version took 100-130 us
    per call at N = 10, the resolver's largest cost per iteration.

    Args:
        regions: One :class:`TiltRegion` or ``None`` per module.
    """

    def __init__(self, regions: list[TiltRegion | None] | tuple[TiltRegion | None, ...]) -> None:
        self.regions = tuple(regions)
        self.active = tuple(k for k, r in enumerate(self.regions) if r is not None)
        if not self.active:
            return
        used = [self.regions[k] for k in self.active]
        count = used[0].support_deg.shape[1]
        if any(r.support_deg.shape[1] != count for r in used):
            # Different direction counts cannot share one table: resample is not worth it.
            raise InvalidInputError("regions", "the chain's regions use different numbers "
                                    "of directions")
        width = max(r.levels_bar.size for r in used)
        normals = directions(count)
        eye = np.array([[1.0, 0.0], [0.0, 1.0], [-1.0, 0.0], [0.0, -1.0]])
        rows = np.r_[normals, eye]
        table = np.zeros(len(used), dtype=region_dtype(width, count))
        for record, k, r in zip(table, self.active, used, strict=True):
            n = r.levels_bar.size
            box = r.box_deg
            radius = [max(float((np.r_[h, box[0, 1], box[1, 1], -box[0, 0], -box[1, 0]]
                                 - rows @ c).min()), 0.0)
                      for h, c in zip(r.support_deg, r.centre_deg, strict=True)]
            record["chain_index"], record["level_count"] = k, n
            # Padding repeats the last level so an index past it reads the last polygon.
            record["levels_bar"][:n], record["levels_bar"][n:] = r.levels_bar, np.inf
            record["support_deg"][:n], record["support_deg"][n:] = r.support_deg, \
                r.support_deg[-1]
            record["centre_deg"][:n], record["centre_deg"][n:] = r.centre_deg, r.centre_deg[-1]
            record["inradius_deg"][:n], record["inradius_deg"][n:] = radius, radius[-1]
            record["box_deg"], record["normals"] = box, normals
        self._table = table

    def __bool__(self) -> bool:
        return bool(self.active)

    def excess_deg(self, tilts_rad: np.ndarray, stiffness_bar: np.ndarray) -> np.ndarray:
        """``(N,)`` how far each module's tilt lies outside its region at its ``P_agr`` [deg].

        ``> 0``: the distance outside (along the worst half plane); ``<= 0``: inside (minus
        the distance to the inscribed disc when inside that, a lower bound of the margin);
        ``-inf`` for modules without a region. The ``P_agr`` is clamped into the region's
        level range (the ``P_agr`` range is a limit of its own).
        """
        t = np.ascontiguousarray(tilts_rad, dtype=float).reshape(-1, 2)
        out = np.full(t.shape[0], -np.inf)
        if self.active:
            region_excess(self._table, t, np.ascontiguousarray(stiffness_bar, dtype=float)
                          .reshape(-1), out)
        return out

    def pull_inside(self, tilts_rad: np.ndarray, stiffness_bar: np.ndarray) -> np.ndarray:
        """Tilts ``(N, 2)`` [rad] moved radially into each module's region at its ``P_agr``.

        The map of :meth:`TiltRegion.pull_inside`; tilts already inside are returned
        unchanged (bit for bit).
        """
        t = np.array(tilts_rad, dtype=float).reshape(-1, 2)
        if self.active:
            region_pull_inside(self._table, t, np.ascontiguousarray(stiffness_bar, dtype=float)
                               .reshape(-1))
        return t


# -- compiled kernels (the resolver calls these several times per iteration) --

_DEG_PER_RAD = 180.0 / math.pi
_RAD_PER_DEG = math.pi / 180.0


@register_jitable
def _interpolation(region, stiffness_bar):  # pragma: no cover - compiled
    """Level index ``i``, next index and weight of ``P_agr`` (clamped) in a region record."""
    size = region.level_count
    levels = region.levels_bar
    p = min(max(stiffness_bar, levels[0]), levels[size - 1])
    i = 0
    while i + 2 < size and levels[i + 1] <= p:
        i += 1
    nxt = min(i + 1, size - 1)
    span = levels[nxt] - levels[i]
    weight = (p - levels[i]) / span if span > 0.0 else 0.0
    return i, nxt, weight


@register_jitable
def _centre(region, i, nxt, weight):  # pragma: no cover - compiled
    c = region.centre_deg
    return ((1.0 - weight) * c[i, 0] + weight * c[nxt, 0],
            (1.0 - weight) * c[i, 1] + weight * c[nxt, 1])


@register_jitable
def _outside_deg(region, i, nxt, weight, x_deg, y_deg):  # pragma: no cover - compiled
    """Largest excursion beyond the interpolated polygon's half planes and the box [deg]."""
    support = region.support_deg
    normals = region.normals
    worst = -math.inf
    for j in range(normals.shape[0]):
        h = (1.0 - weight) * support[i, j] + weight * support[nxt, j]
        worst = max(worst, normals[j, 0] * x_deg + normals[j, 1] * y_deg - h)
    box = region.box_deg
    return max(worst, box[0, 0] - x_deg, x_deg - box[0, 1], box[1, 0] - y_deg,
               y_deg - box[1, 1])


@register_jitable
def _disc_slack(region, i, nxt, weight, x_deg, y_deg):  # pragma: no cover - compiled
    """Distance inside the interpolated inscribed disc [deg] (``> 0``: surely inside)."""
    cx, cy = _centre(region, i, nxt, weight)
    r = region.inradius_deg
    radius = (1.0 - weight) * r[i] + weight * r[nxt]
    return radius - math.sqrt((x_deg - cx) ** 2 + (y_deg - cy) ** 2)


@njit(cache=True)
def region_excess(table, tilts_rad, stiffness_bar, out):  # pragma: no cover - compiled
    """Per active module how far its tilt lies outside its region [deg], into ``out[k]``.

    Args:
        table: ``(m,)`` :func:`region_dtype` records of the active modules.
        tilts_rad: ``(N, 2)`` tilts [rad].
        stiffness_bar: ``(N,)`` ``P_agr`` [bar].
        out: ``(N,)`` written at the active modules only.
    """
    for row in range(table.shape[0]):
        region = table[row]
        k = region.chain_index
        i, nxt, weight = _interpolation(region, stiffness_bar[k])
        x, y = tilts_rad[k, 0] * _DEG_PER_RAD, tilts_rad[k, 1] * _DEG_PER_RAD
        slack = _disc_slack(region, i, nxt, weight, x, y)
        out[k] = -slack if slack > _INSIDE_TOL_DEG else _outside_deg(region, i, nxt, weight,
                                                                      x, y)


@njit(cache=True)
def region_pull_inside(table, tilts_rad, stiffness_bar):  # pragma: no cover - compiled
    """Move every active module's tilt outside its region radially inside, in place.

    The radial map ``c + lam (t - c)`` towards the interpolated centre with the largest
    ``lam <= 1`` meeting every half plane and the box, times ``1 - 1e-9`` so that a round-off
    does not leave the point on the wrong side; tilts inside are not touched.

    Args:
        table: ``(m,)`` :func:`region_dtype` records of the active modules.
        tilts_rad: ``(N, 2)`` tilts [rad], rewritten where outside.
        stiffness_bar: ``(N,)`` ``P_agr`` [bar].
    """
    for row in range(table.shape[0]):
        region = table[row]
        k = region.chain_index
        normals = region.normals
        i, nxt, weight = _interpolation(region, stiffness_bar[k])
        x, y = tilts_rad[k, 0] * _DEG_PER_RAD, tilts_rad[k, 1] * _DEG_PER_RAD
        if _disc_slack(region, i, nxt, weight, x, y) > _INSIDE_TOL_DEG:
            continue
        if _outside_deg(region, i, nxt, weight, x, y) <= 0.0:
            continue
        cx, cy = _centre(region, i, nxt, weight)
        dx, dy = x - cx, y - cy
        support = region.support_deg
        scale = 1.0
        for j in range(normals.shape[0]):
            rise = normals[j, 0] * dx + normals[j, 1] * dy
            if rise > 0.0:
                h = (1.0 - weight) * support[i, j] + weight * support[nxt, j]
                scale = min(scale, (h - (normals[j, 0] * cx + normals[j, 1] * cy)) / rise)
        box = region.box_deg
        for axis, d, c in ((0, dx, cx), (1, dy, cy)):
            if d > 0.0:
                scale = min(scale, (box[axis, 1] - c) / d)
            elif d < 0.0:
                scale = min(scale, (box[axis, 0] - c) / d)
        scale = max(scale, 0.0) * (1.0 - 1e-9)
        tilts_rad[k, 0] = (cx + scale * dx) * _RAD_PER_DEG
        tilts_rad[k, 1] = (cy + scale * dy) * _RAD_PER_DEG
