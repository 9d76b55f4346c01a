"""Free water: a simple polygon minus obstacles (docs/spec.md "Geodesic coverage").

:class:`Water` is the non-convex workspace of geodesic coverage: the outer boundary (any
simple polygon, stored counter-clockwise) minus holes (land, piers, moored hulls, islands;
each a simple polygon strictly inside, stored **clockwise**, so that the water lies on the
left of every stored edge, outer and holes alike).

Geodesic distance. A shortest path through a polygonal domain bends only at the free
space's reflex corners (:attr:`Water.reflex_vertices`), so

    d_g(q, p) = |q − p|                                   if q sees p,
              = min_{v visible from q} |q − v| + D(p, v)   otherwise,

with D(p, v) the shortest-path length from p to the corner v on the visibility graph of the
corners and p (all-pairs distances between corners by Dijkstra, ``scipy.sparse.csgraph``,
once per water; p's own visible corners per query). This is exact (no grid). The direction
u(q) in which the path leaves p is (q − p)/|q − p| when q sees p, else the unit vector from p
to the first corner of the path (the first hop).

Visibility of many points from one source (a corner or an agent) is a star-shaped polygon
found by casting rays at every vertex direction ± :data:`RAY_EPS` (between consecutive rays
the nearest edge is one edge): a point is visible iff it is on the source's side of the
chord of its angular sector. Points within :data:`RAY_EPS` radians of a vertex direction
may be misclassified (a sliver of angular width 2·RAY_EPS); :meth:`Water.visible` (a segment
test against every edge) has no such sliver. For many (point, star) pairs at once the stars
are concatenated (:class:`StarSet`, :func:`stars_contain`: one search in the concatenated
angles, corrected to the exact per-star position, so the result is the per-star one).

Labelling many points (:func:`nearest_labels`, the partition's hot loop): the candidate
sources come from a k-d tree (the Euclidean distance bounds d_g from below), a point that sees
a source directly gets |q − p| for it (a path via a corner is never shorter), and the
corners' visibility of a point is computed only when some evaluated source is hidden from it.

Validation (:meth:`Water.from_polygons`): self-intersecting rings, holes outside the water,
holes touching or overlapping the boundary or each other, and water split into several parts
are refused with a ValueError naming the polygon (its name or index) and a point. Holes of
zero area (to :data:`DEGENERATE_REL_AREA` of the water's area) are **dropped** (a zero-area
obstacle removes no water and changes no integral).
"""
from __future__ import annotations

import math
from collections.abc import Sequence
from dataclasses import dataclass, field
from functools import cached_property
from typing import Any, NamedTuple

import numpy as np

from .geometry import Workspace

__all__ = ["Water", "Star", "StarSet", "stars_contain", "RAY_EPS", "DEGENERATE_REL_AREA"]

#: angular offset (rad) of the rays cast either side of each vertex direction (see module doc)
RAY_EPS = 1e-9
#: a hole with area below this fraction of the outer polygon's area is dropped
DEGENERATE_REL_AREA = 1e-12
#: relative (to the water's size) tolerance of the geometric predicates
REL_TOL = 1e-12


def _signed_area(v: np.ndarray) -> float:
    x, y = v[:, 0], v[:, 1]
    return 0.5 * float(np.sum(x * np.roll(y, -1) - np.roll(x, -1) * y))


def _clean_ring(v: Any, what: str) -> np.ndarray:
    try:
        a = np.array(v, dtype=np.float64)
    except (TypeError, ValueError):
        raise ValueError(f"{what}: vertices must be an array of shape (k, 2) of numbers") from None
    if a.ndim != 2 or a.shape[1] != 2:
        raise ValueError(f"{what}: vertices must have shape (k, 2), got {a.shape}")
    if not np.all(np.isfinite(a)):
        bad = int(np.flatnonzero(~np.all(np.isfinite(a), axis=1))[0])
        raise ValueError(f"{what}: vertex {bad} is not finite: {a[bad].tolist()}")
    if a.shape[0] >= 2 and np.array_equal(a[0], a[-1]):
        a = a[:-1]                          # closing vertex repeated
    if a.shape[0] == 0:
        return a
    scale = max(float(np.max(np.ptp(a, axis=0))), 1e-300)
    tol2 = (1e-12 * scale) ** 2
    keep = np.sum((np.roll(a, -1, axis=0) - a) ** 2, axis=1) > tol2
    a = a[keep]
    # drop collinear straight-through vertices (the same set, fewer corners)
    while a.shape[0] >= 3:
        e0 = a - np.roll(a, 1, axis=0)
        e1 = np.roll(a, -1, axis=0) - a
        cr = e0[:, 0] * e1[:, 1] - e0[:, 1] * e1[:, 0]
        dot = np.sum(e0 * e1, axis=1)
        drop = (np.abs(cr) <= 1e-12 * scale * scale) & (dot > 0)
        if not drop.any():
            break
        a = a[~drop]
    return a


def _self_intersection_point(ring: np.ndarray) -> str | None:
    import shapely
    from shapely.geometry import LinearRing

    lr = LinearRing(ring)
    if lr.is_simple:
        return None
    why = shapely.is_valid_reason(shapely.Polygon(ring))
    return why


def _cross2(u: np.ndarray, v: np.ndarray) -> float:
    return float(u[0] * v[1] - u[1] * v[0])


def _has_crossing(ring: np.ndarray) -> bool:
    """Two non-adjacent edges of the ring cross properly (a bow tie; a flat, back-and-forth
    ring of zero area has none)."""
    k = ring.shape[0]
    a, b = ring, np.roll(ring, -1, axis=0)
    for i in range(k):
        for j in range(i + 2, k):
            if i == 0 and j == k - 1:
                continue
            d1 = _cross2(b[i] - a[i], a[j] - a[i])
            d2 = _cross2(b[i] - a[i], b[j] - a[i])
            d3 = _cross2(b[j] - a[j], a[i] - a[j])
            d4 = _cross2(b[j] - a[j], b[i] - a[j])
            if d1 * d2 < 0 and d3 * d4 < 0:
                return True
    return False


class Star(NamedTuple):
    """Visibility polygon of one source as a star: ray angles ``rel`` (sorted, measured from
    ``start`` counter-clockwise, in [0, 2π]) and their first hits ``hits``; ``full``: the
    rays span the whole circle (an interior source) or a wedge (a corner)."""

    source: np.ndarray
    start: float
    rel: np.ndarray
    hits: np.ndarray
    full: bool


#: offset between stars' angle ranges in :class:`StarSet` (a star's angles lie in [0, 4π])
_STAR_OFFSET = 8.0 * math.pi


class StarSet(NamedTuple):
    """Several :class:`Star` s concatenated, for testing many (point, star) pairs in one
    vectorized call (:func:`stars_contain`); the same arithmetic as
    :meth:`Water.star_contains`, pair by pair."""

    src: np.ndarray       # (s, 2)
    start: np.ndarray     # (s,)
    full: np.ndarray      # (s,) bool
    lo: np.ndarray        # (s,) first index of each star's rays
    size: np.ndarray      # (s,) number of rays
    rel: np.ndarray       # (L,) ray angles, star by star
    key: np.ndarray       # (L,) rel + _STAR_OFFSET · star (sorted)
    hits: np.ndarray      # (L, 2)

    @classmethod
    def of(cls, stars: Sequence[Star]) -> "StarSet":
        sizes = np.array([st.rel.size for st in stars], dtype=np.intp)
        lo = np.concatenate([[0], np.cumsum(sizes)[:-1]]).astype(np.intp) if len(stars) else np.zeros(0, np.intp)
        rel = np.concatenate([st.rel for st in stars]) if len(stars) else np.zeros(0)
        sid = np.repeat(np.arange(len(stars)), sizes)
        return cls(np.array([st.source for st in stars], dtype=np.float64).reshape(-1, 2),
                   np.array([st.start for st in stars], dtype=np.float64),
                   np.array([st.full for st in stars], dtype=bool), lo, sizes, rel,
                   rel + _STAR_OFFSET * sid,
                   np.concatenate([st.hits for st in stars]) if len(stars) else np.zeros((0, 2)))


def stars_contain(ss: StarSet, sid: np.ndarray, q: np.ndarray, tol: float) -> np.ndarray:
    """Point q[t] (P, 2) visible from the source of star sid[t] (P,): :meth:`Water.star_contains`
    for many pairs at once (the search in the concatenated angles is corrected to the exact
    per-star position, so the result is the per-star one)."""
    src = ss.src[sid]
    dx = q[:, 0] - src[:, 0]
    dy = q[:, 1] - src[:, 1]
    two_pi = 2.0 * math.pi
    rel = np.mod(np.arctan2(dy, dx) - ss.start[sid], two_pi)
    lo, size = ss.lo[sid], ss.size[sid]
    rel = np.where(ss.full[sid] & (rel < ss.rel[lo]), rel + two_pi, rel)
    k = np.searchsorted(ss.key, rel + _STAR_OFFSET * sid, side="right") - lo
    k = np.clip(k, 0, size)
    last = ss.rel.size - 1
    for _ in range(8):                    # the offset's rounding: step to the exact position
        up = (k < size) & (ss.rel[np.minimum(lo + k, last)] <= rel)
        dn = (k > 0) & (ss.rel[np.maximum(lo + k - 1, 0)] > rel)
        if not (up.any() or dn.any()):
            break
        k = k + up - dn
    inside = (k > 0) & (k < size)
    k = np.clip(k, 1, size - 1)
    h0, h1 = ss.hits[lo + k - 1], ss.hits[lo + k]
    ex, ey = h1[:, 0] - h0[:, 0], h1[:, 1] - h0[:, 1]
    cq = ex * (q[:, 1] - h0[:, 1]) - ey * (q[:, 0] - h0[:, 0])
    cs = ex * (src[:, 1] - h0[:, 1]) - ey * (src[:, 0] - h0[:, 0])
    vis = inside & (cq * np.sign(cs) >= -tol * np.hypot(ex, ey))
    vis |= (dx * dx + dy * dy) <= 0.0
    return vis


@dataclass(frozen=True, eq=False)
class Water:
    """Free water: a simple polygon (outer; any orientation given, stored CCW) minus holes
    (obstacles; stored CW, so the water is on the left of every edge), with names.

    Construct with :meth:`from_polygons` (validates; see the module docstring). All arrays
    are read-only.
    """

    outer: np.ndarray
    holes: tuple[np.ndarray, ...] = ()
    hole_names: tuple[str, ...] = ()
    _cache: dict = field(default_factory=dict, init=False, repr=False, compare=False)

    def __getstate__(self) -> dict:
        """Pickled without what it computed (the cache and the cached properties: the
        triangulation, stars and corner graph, ≈ 40× the water itself, sent to every pool or
        Ray worker); they are rebuilt on first use."""
        cls = type(self)
        state = {k: v for k, v in self.__dict__.items() if not isinstance(getattr(cls, k, None), cached_property)}
        state["_cache"] = {}
        return state

    # ------------------------------------------------------------------ construction
    @classmethod
    def from_polygons(cls, outer: Any, holes: Sequence[Any] = (), names: Sequence[str | None] | None = None) -> "Water":
        """Validate and build. ``names[k]`` names hole k in messages (default ``"obstacle k"``).

        Raises ValueError naming the culprit and a point: self-intersection (outer or a hole),
        a hole not inside the outer polygon, a hole touching/overlapping the boundary or
        another hole, fewer than 3 vertices, zero-area water, water split into parts. Holes
        of zero area are dropped (documented: they remove no water)."""
        import shapely

        holes = list(holes)
        if names is None:
            names = [None] * len(holes)
        names = list(names)
        if len(names) != len(holes):
            raise ValueError(f"{len(names)} names given for {len(holes)} holes")
        labels = [str(nm) if nm else f"obstacle {k}" for k, nm in enumerate(names)]
        o = _clean_ring(outer, "water boundary")
        if o.shape[0] < 3:
            raise ValueError(f"water boundary: fewer than 3 distinct vertices ({o.shape[0]})")
        why = _self_intersection_point(o)
        if why is not None:
            raise ValueError(f"water boundary is self-intersecting: {why}")
        A_out = _signed_area(o)
        if abs(A_out) <= 1e-12 * float(np.max(np.ptp(o, axis=0))) ** 2:
            raise ValueError("water boundary has zero area")
        if A_out < 0:
            o = o[::-1].copy()
        outer_poly = shapely.Polygon(o)
        kept: list[np.ndarray] = []
        kept_names: list[str] = []
        kept_polys: list[Any] = []
        scale = float(np.max(np.ptp(o, axis=0)))
        tol = REL_TOL * max(1.0, scale, float(np.abs(o).max()))
        for k, (h, nm) in enumerate(zip(holes, labels)):
            what = f"obstacle {nm!r}" if names[k] else nm
            hv = _clean_ring(h, what)
            if hv.shape[0] >= 3:
                why = _self_intersection_point(hv)
                if why is not None and (_has_crossing(hv)
                                        or abs(_signed_area(hv)) > DEGENERATE_REL_AREA * abs(A_out)):
                    raise ValueError(f"{what} is self-intersecting: {why}")
            if hv.shape[0] < 3 or abs(_signed_area(hv)) <= DEGENERATE_REL_AREA * abs(A_out):
                continue                    # zero area: removes no water (documented)
            if _signed_area(hv) > 0:
                hv = hv[::-1].copy()        # holes stored clockwise
            hp = shapely.Polygon(hv)
            if not outer_poly.contains(hp):
                out = hp.difference(outer_poly)
                if out.is_empty:            # inside but touching: reported below
                    pass
                else:
                    pt = out.representative_point()
                    raise ValueError(f"{what} is not inside the water: e.g. its point "
                                     f"({pt.x:.6g}, {pt.y:.6g}) is outside the water boundary")
            dist = hp.exterior.distance(outer_poly.exterior)
            if dist <= tol:
                pt = shapely.shortest_line(hp.exterior, outer_poly.exterior).coords[0]
                raise ValueError(f"{what} touches the water boundary at ({pt[0]:.6g}, {pt[1]:.6g}): "
                                 "merge it into the boundary or leave a gap")
            for other, onm in zip(kept_polys, kept_names):
                if hp.distance(other) <= tol:
                    inter = hp.intersection(other)
                    if inter.is_empty:
                        pt = shapely.shortest_line(hp, other).coords[0]
                    else:
                        rp = inter.representative_point()
                        pt = (rp.x, rp.y)
                    verb = "overlaps" if hp.intersection(other).area > 0 else "touches"
                    raise ValueError(f"{what} {verb} {onm!r} at ({pt[0]:.6g}, {pt[1]:.6g}): "
                                     "merge them into one obstacle or leave a gap")
            kept.append(hv)
            kept_names.append(nm)
            kept_polys.append(hp)
        # holes strictly inside and pairwise disjoint leave the water connected; checked anyway
        free = outer_poly.difference(shapely.union_all(kept_polys)) if kept_polys else outer_poly
        if free.geom_type != "Polygon":
            parts = sorted(free.geoms, key=lambda g: -g.area)
            desc = ", ".join(f"part {i} (area {g.area:.6g}, e.g. point ({g.representative_point().x:.6g}, "
                             f"{g.representative_point().y:.6g}))" for i, g in enumerate(parts))
            raise ValueError(f"the water is split into {len(parts)} parts: {desc}")
        return cls(o, tuple(kept), tuple(kept_names))

    def __post_init__(self) -> None:
        o = np.ascontiguousarray(np.array(self.outer, dtype=np.float64))
        if o.ndim != 2 or o.shape[1] != 2 or o.shape[0] < 3:
            raise ValueError(f"outer must have shape (k >= 3, 2), got {o.shape}")
        if _signed_area(o) < 0:
            o = o[::-1].copy()
        hs = []
        for h in self.holes:
            hv = np.ascontiguousarray(np.array(h, dtype=np.float64))
            if hv.ndim != 2 or hv.shape[1] != 2 or hv.shape[0] < 3:
                raise ValueError(f"a hole must have shape (k >= 3, 2), got {hv.shape}")
            if _signed_area(hv) > 0:
                hv = hv[::-1].copy()
            hv.setflags(write=False)
            hs.append(hv)
        o.setflags(write=False)
        names = tuple(self.hole_names) or tuple(f"obstacle {k}" for k in range(len(hs)))
        if len(names) != len(hs):
            raise ValueError(f"{len(names)} hole names for {len(hs)} holes")
        object.__setattr__(self, "outer", o)
        object.__setattr__(self, "holes", tuple(hs))
        object.__setattr__(self, "hole_names", names)

    # ------------------------------------------------------------------ basic geometry
    @cached_property
    def polygon(self) -> Any:
        """The water as a shapely Polygon (with interiors)."""
        import shapely

        return shapely.Polygon(self.outer, [h for h in self.holes])

    @cached_property
    def _prepared(self) -> Any:
        import shapely

        p = shapely.Polygon(self.outer, [h for h in self.holes])
        shapely.prepare(p)
        return p

    @cached_property
    def is_convex(self) -> bool:
        """Outer polygon strictly convex and no holes: callers keep today's convex code path."""
        if self.holes:
            return False
        try:
            Workspace(self.outer)
        except ValueError:
            return False
        return True

    def as_workspace(self) -> Workspace:
        """The convex :class:`~maacc_mj.geometry.Workspace` (only when :attr:`is_convex`)."""
        if not self.is_convex:
            raise ValueError("the water is not convex (or has obstacles): no convex Workspace")
        return Workspace(self.outer)

    @cached_property
    def area(self) -> float:
        return _signed_area(self.outer) + sum(_signed_area(h) for h in self.holes)

    @cached_property
    def diameter(self) -> float:
        """Largest Euclidean distance between two points of the water (outer vertices)."""
        o = self.outer
        d = o[:, None, :] - o[None, :, :]
        return float(np.sqrt(np.max(np.sum(d * d, axis=-1))))

    @property
    def diameter_scale(self) -> float:
        """Largest bounding-box side (like :attr:`Workspace.diameter_scale`)."""
        return float(np.max(np.ptp(self.outer, axis=0)))

    @property
    def bounds(self) -> tuple[float, float, float, float]:
        """(xmin, ymin, xmax, ymax)."""
        lo, hi = self.outer.min(axis=0), self.outer.max(axis=0)
        return float(lo[0]), float(lo[1]), float(hi[0]), float(hi[1])

    @cached_property
    def tol(self) -> float:
        """Length tolerance of the predicates: REL_TOL · max(1, size, |coordinates|)."""
        return REL_TOL * max(1.0, self.diameter_scale, float(np.abs(self.outer).max()))

    @property
    def rings(self) -> tuple[np.ndarray, ...]:
        """Outer ring (CCW) then holes (CW): water on the left of every edge."""
        return (self.outer, *self.holes)

    @cached_property
    def _edges(self) -> np.ndarray:
        e = np.concatenate([np.stack([r, np.roll(r, -1, axis=0)], axis=1) for r in self.rings])
        e.setflags(write=False)
        return e

    def edges(self) -> np.ndarray:
        """(k, 2, 2): every boundary and hole edge, start → end, water on the left."""
        return self._edges

    @cached_property
    def vertices(self) -> np.ndarray:
        v = np.concatenate(self.rings)
        v.setflags(write=False)
        return v

    @cached_property
    def _incident(self) -> tuple[np.ndarray, np.ndarray]:
        """(prev edge, next edge) index of every vertex (``vertices`` order)."""
        prev, nxt = [], []
        base = 0
        for r in self.rings:
            k = r.shape[0]
            i = np.arange(k)
            nxt.append(base + i)
            prev.append(base + (i - 1) % k)
            base += k
        return np.concatenate(prev), np.concatenate(nxt)

    @cached_property
    def _reflex_index(self) -> np.ndarray:
        out = []
        base = 0
        for r in self.rings:
            e0 = r - np.roll(r, 1, axis=0)
            e1 = np.roll(r, -1, axis=0) - r
            cr = e0[:, 0] * e1[:, 1] - e0[:, 1] * e1[:, 0]
            out.append(base + np.flatnonzero(cr < 0))   # a right turn with water on the left
            base += r.shape[0]
        idx = np.concatenate(out).astype(np.intp)
        idx.setflags(write=False)
        return idx

    @property
    def reflex_vertices(self) -> np.ndarray:
        """(k, 2) the free space's reflex corners (interior angle > π, seen from the water):
        the outer ring's reflex vertices and every hole's convex vertices."""
        v = self.vertices[self._reflex_index]
        v.setflags(write=False)
        return v

    def contains(self, points: Any, tol: float = 0.0) -> np.ndarray:
        """Boolean (...,): the point is in the closed water (within ``tol`` metres)."""
        import shapely

        q = np.asarray(points, dtype=np.float64)
        flat = q.reshape(-1, 2)
        res = np.asarray(shapely.intersects_xy(self._prepared, flat[:, 0], flat[:, 1]), dtype=bool)
        if tol > 0 and not res.all():
            out = np.flatnonzero(~res)
            res[out] = shapely.dwithin(self._prepared, shapely.points(flat[out]), tol)
        return res.reshape(q.shape[:-1])

    def clearance(self, points: Any) -> np.ndarray:
        """Distance (m) from each point to the nearest land/boundary edge (..,)."""
        import shapely

        q = np.asarray(points, dtype=np.float64)
        flat = q.reshape(-1, 2)
        b = self.polygon.boundary
        return np.asarray(shapely.distance(b, shapely.points(flat)), dtype=np.float64).reshape(q.shape[:-1])

    # ------------------------------------------------------------------ visibility
    def visible(self, a: Any, b: Any) -> np.ndarray | bool:
        """The closed segment a→b stays in the (closed) water: comms line of sight, path
        legs. Broadcasts over leading dimensions of ``a`` and ``b`` (..., 2); a bool for
        single points. Grazing a corner or running along an edge is visible."""
        A = np.asarray(a, dtype=np.float64)
        B = np.asarray(b, dtype=np.float64)
        A, B = np.broadcast_arrays(A, B)
        shape = A.shape[:-1]
        res = self._visible_pairs(A.reshape(-1, 2), B.reshape(-1, 2))
        if shape == ():
            return bool(res[0])
        return res.reshape(shape)

    def _visible_pairs(self, A: np.ndarray, B: np.ndarray, chunk: int = 4096) -> np.ndarray:
        out = np.empty(A.shape[0], dtype=bool)
        for s in range(0, A.shape[0], chunk):
            out[s:s + chunk] = self._visible_chunk(A[s:s + chunk], B[s:s + chunk])
        return out

    def _visible_chunk(self, A: np.ndarray, B: np.ndarray) -> np.ndarray:
        E = self._edges
        P0, P1 = E[:, 0], E[:, 1]
        tol = self.tol
        d = B - A                                           # (m, 2)
        e = P1 - P0                                         # (k, 2)
        Ln = np.hypot(d[:, 0], d[:, 1])
        Le = np.hypot(e[:, 0], e[:, 1])

        def cross(ux, uy, vx, vy):
            return ux * vy - uy * vx

        # orientation of the edge endpoints w.r.t. the segment, and vice versa (distances)
        o1 = cross(d[:, None, 0], d[:, None, 1], P0[None, :, 0] - A[:, None, 0], P0[None, :, 1] - A[:, None, 1])
        o2 = cross(d[:, None, 0], d[:, None, 1], P1[None, :, 0] - A[:, None, 0], P1[None, :, 1] - A[:, None, 1])
        o3 = cross(e[None, :, 0], e[None, :, 1], A[:, None, 0] - P0[None, :, 0], A[:, None, 1] - P0[None, :, 1])
        o4 = cross(e[None, :, 0], e[None, :, 1], B[:, None, 0] - P0[None, :, 0], B[:, None, 1] - P0[None, :, 1])
        sd = np.maximum(Ln, 1e-300)[:, None]
        se = np.maximum(Le, 1e-300)[None, :]
        d1, d2, d3, d4 = o1 / sd, o2 / sd, o3 / se, o4 / se
        proper = (((d1 > tol) & (d2 < -tol)) | ((d1 < -tol) & (d2 > tol))) & \
                 (((d3 > tol) & (d4 < -tol)) | ((d3 < -tol) & (d4 > tol)))
        ok = ~proper.any(axis=1)
        # endpoints must be in water
        ok &= self.contains(A, tol) & self.contains(B, tol)
        # the segment may enter land only through a vertex it touches: test the midpoints of
        # the pieces between touched vertices (and the segment's midpoint)
        V = self.vertices
        cand = np.flatnonzero(ok)
        if cand.size:
            Ac, dc, Lc = A[cand], d[cand], np.maximum(Ln[cand], 1e-300)
            rel = V[None, :, :] - Ac[:, None, :]
            t = (rel[..., 0] * dc[:, None, 0] + rel[..., 1] * dc[:, None, 1]) / (Lc * Lc)[:, None]
            off = np.abs(rel[..., 0] * dc[:, None, 1] - rel[..., 1] * dc[:, None, 0]) / Lc[:, None]
            touch = (off <= tol) & (t > tol / Lc[:, None]) & (t < 1 - tol / Lc[:, None])
            mids = [np.full(cand.size, 0.5)]
            rows = np.flatnonzero(touch.any(axis=1))
            test_pts = [Ac + 0.5 * dc]
            bad = ~self.contains(test_pts[0], tol)
            for r in rows.tolist():
                ts = np.sort(np.concatenate([[0.0, 1.0], t[r, touch[r]]]))
                m = 0.5 * (ts[1:] + ts[:-1])
                pts = Ac[r] + m[:, None] * dc[r]
                if not self.contains(pts, tol).all():
                    bad[r] = True
            del mids
            ok[cand[bad]] = False
        return ok

    def _ray_hits(self, s: np.ndarray, dirs: np.ndarray, exclude: np.ndarray | None = None) -> np.ndarray:
        """Distance from ``s`` along each unit direction (R, 2) to the first edge (edges in
        ``exclude`` ignored; hits at distance ≤ tol ignored): the compiled kernel
        (:func:`maacc_mj._kernels._geodesic.ray_hits`, the same arithmetic as
        :meth:`_ray_hits_reference`)."""
        from ._kernels import _geodesic

        keep = np.ones(self._edges.shape[0], dtype=np.uint8)
        if exclude is not None and exclude.size:
            keep[exclude] = 0
        out = np.empty(dirs.shape[0])
        s = np.asarray(s, dtype=np.float64)
        _geodesic.ray_hits(float(s[0]), float(s[1]), np.ascontiguousarray(dirs, dtype=np.float64),
                           np.ascontiguousarray(self._edges), keep, float(self.tol), out)
        return out

    def _ray_hits_reference(self, s: np.ndarray, dirs: np.ndarray, exclude: np.ndarray | None = None
                            ) -> np.ndarray:
        """:meth:`_ray_hits` in NumPy (the reference, tests)."""
        E = self._edges
        if exclude is not None and exclude.size:
            keep = np.ones(E.shape[0], dtype=bool)
            keep[exclude] = False
            E = E[keep]
        a = E[:, 0] - s
        e = E[:, 1] - E[:, 0]
        den = dirs[:, None, 0] * e[None, :, 1] - dirs[:, None, 1] * e[None, :, 0]      # (R, k)
        tn = a[None, :, 0] * e[None, :, 1] - a[None, :, 1] * e[None, :, 0]
        un = a[None, :, 0] * dirs[:, None, 1] - a[None, :, 1] * dirs[:, None, 0]
        with np.errstate(divide="ignore", invalid="ignore"):
            t = tn / den
            u = un / den
        valid = (np.abs(den) > 1e-300) & (t > self.tol) & (u >= -1e-12) & (u <= 1 + 1e-12)
        t = np.where(valid, t, np.inf)
        return t.min(axis=1)

    def star(self, source: Any, corner: int | None = None) -> Star:
        """Visibility polygon of ``source`` (a water point, or the vertex with index
        ``corner`` of :attr:`vertices`, then limited to its water wedge)."""
        s = np.asarray(source, dtype=np.float64)
        V = self.vertices
        rel_v = V - s
        far = np.hypot(rel_v[:, 0], rel_v[:, 1]) > self.tol
        ang = np.arctan2(rel_v[far, 1], rel_v[far, 0])
        ang = np.concatenate([ang - RAY_EPS, ang + RAY_EPS])
        two_pi = 2.0 * math.pi
        if corner is None:
            start = -math.pi
            rel = np.sort(np.mod(ang - start, two_pi))
            excl = None
            full = True
        else:
            prev, nxt = self._incident
            ep, en = self._edges[prev[corner]], self._edges[nxt[corner]]
            out_dir = en[1] - en[0]                       # leaves the corner, water on the left
            in_dir = ep[0] - ep[1]                        # back along the incoming edge
            start = math.atan2(out_dir[1], out_dir[0])
            width = math.atan2(in_dir[1], in_dir[0]) - start
            width = width % two_pi
            rel = np.mod(ang - start, two_pi)
            rel = rel[(rel > 0) & (rel < width)]
            rel = np.sort(np.concatenate([rel, [min(RAY_EPS, width / 4), width - min(RAY_EPS, width / 4)]]))
            excl = np.array([prev[corner], nxt[corner]])
            full = False
        th = start + rel
        dirs = np.stack([np.cos(th), np.sin(th)], axis=1)
        t = self._ray_hits(s, dirs, excl)
        t = np.where(np.isfinite(t), t, 0.0)
        hits = s + t[:, None] * dirs
        if full:
            rel = np.append(rel, rel[0] + two_pi)
            hits = np.vstack([hits, hits[:1]])
        return Star(s, start, rel, hits, full)

    def star_contains(self, st: Star, points: np.ndarray) -> np.ndarray:
        """Points (m, 2) visible from the star's source (see the module docstring)."""
        q = np.asarray(points, dtype=np.float64)
        dx = q[:, 0] - st.source[0]
        dy = q[:, 1] - st.source[1]
        rel = np.mod(np.arctan2(dy, dx) - st.start, 2.0 * math.pi)
        if st.full:
            rel = np.where(rel < st.rel[0], rel + 2.0 * math.pi, rel)
        k = np.searchsorted(st.rel, rel, side="right")
        inside = (k > 0) & (k < st.rel.size)
        k = np.clip(k, 1, st.rel.size - 1)
        h0, h1 = st.hits[k - 1], st.hits[k]
        ex, ey = h1[:, 0] - h0[:, 0], h1[:, 1] - h0[:, 1]
        cq = ex * (q[:, 1] - h0[:, 1]) - ey * (q[:, 0] - h0[:, 0])
        cs = ex * (st.source[1] - h0[:, 1]) - ey * (st.source[0] - h0[:, 0])
        vis = inside & (cq * np.sign(cs) >= -self.tol * np.hypot(ex, ey))
        vis |= (dx * dx + dy * dy) <= 0.0
        return vis

    @cached_property
    def corner_stars(self) -> tuple[Star, ...]:
        return tuple(self.star(self.vertices[c], corner=int(c)) for c in self._reflex_index)

    @cached_property
    def corner_star_set(self) -> StarSet:
        return StarSet.of(self.corner_stars)

    # ------------------------------------------------------------------ shortest paths
    @cached_property
    def corner_graph(self) -> tuple[np.ndarray, np.ndarray]:
        """(G (k, k) shortest-path lengths between reflex corners through water, P (k, k)
        predecessors: P[a, b] the corner before b on the path from a, −9999 if none)."""
        from scipy.sparse import csr_matrix
        from scipy.sparse.csgraph import dijkstra

        C = self.reflex_vertices
        k = C.shape[0]
        if k == 0:
            return np.zeros((0, 0)), np.zeros((0, 0), dtype=np.intp)
        ia, ib = np.triu_indices(k, 1)
        vis = self._visible_pairs(C[ia], C[ib])
        ia, ib = ia[vis], ib[vis]
        w = np.hypot(*(C[ia] - C[ib]).T)
        M = csr_matrix((np.concatenate([w, w]), (np.concatenate([ia, ib]), np.concatenate([ib, ia]))), shape=(k, k))
        G, P = dijkstra(M, directed=False, return_predecessors=True)
        G.setflags(write=False)
        P.setflags(write=False)
        return G, P

    def sources(self, points: Any) -> "Sources":
        """Shortest paths from each point (n, 2) to every reflex corner (see :class:`Sources`)."""
        P = np.asarray(points, dtype=np.float64).reshape(-1, 2)
        C = self.reflex_vertices
        k, n = C.shape[0], P.shape[0]
        G, _ = self.corner_graph
        if k == 0:
            z = np.zeros((n, 0))
            return Sources(P, z, np.zeros((n, 0), dtype=np.intp), np.zeros((n, 0), dtype=np.intp))
        vis = np.empty((n, k), dtype=bool)
        for c, st in enumerate(self.corner_stars):
            vis[:, c] = self.star_contains(st, P)
        direct = np.where(vis, np.hypot(P[:, None, 0] - C[None, :, 0], P[:, None, 1] - C[None, :, 1]), np.inf)
        tot = direct[:, :, None] + G[None, :, :]                       # via first hop w to v
        first = np.argmin(tot, axis=1)                                 # (n, k)
        D = np.take_along_axis(tot, first[:, None, :], axis=1)[:, 0, :]
        return Sources(P, D, first, self._pred(first))

    def _pred(self, first: np.ndarray) -> np.ndarray:
        """Corner before v on the path (−1: the source itself) given the first hops."""
        _, Pm = self.corner_graph
        k = first.shape[1]
        v = np.broadcast_to(np.arange(k), first.shape)
        pred = Pm[first, v] if k else first.copy()
        pred = np.where(first == v, -1, pred)
        return np.asarray(pred, dtype=np.intp)

    def geodesic_distance(self, sources: Any, points: Any) -> tuple[np.ndarray, np.ndarray]:
        """(d (n, m) shortest-path lengths through water, u (n, m, 2) unit directions in
        which the path from source i leaves it towards point q; zero where q = p_i).
        Points unreachable (on land) get inf and u = 0."""
        S = self.sources(sources)
        Q = np.asarray(points, dtype=np.float64).reshape(-1, 2)
        lab = label_points(self, S, Q, all_sources=True)
        return lab.dist, lab.u

    def shortest_path(self, a: Any, b: Any) -> np.ndarray:
        """(k, 2) polyline from a to b through water (a, corners, b)."""
        A = np.asarray(a, dtype=np.float64).reshape(2)
        B = np.asarray(b, dtype=np.float64).reshape(2)
        S = self.sources(A[None])
        lab = label_points(self, S, B[None], all_sources=True)
        anc = int(lab.anchor[0, 0])
        if not np.isfinite(lab.dist[0, 0]):
            raise ValueError(f"no path through water from {A.tolist()} to {B.tolist()}")
        pts = [B]
        C = self.reflex_vertices
        _, Pm = self.corner_graph
        if anc >= 0:
            f = int(S.first[0, anc])
            v = anc
            chain = [v]
            while v != f:
                v = int(Pm[f, v])
                chain.append(v)
            pts.extend(C[c] for c in chain)
        pts.append(A)
        return np.array(pts[::-1])


class Sources(NamedTuple):
    """Shortest paths from sources p (n, 2) to the reflex corners: D (n, k) lengths,
    first (n, k) the first corner on each path, pred (n, k) the corner before v (−1: p)."""

    P: np.ndarray
    D: np.ndarray
    first: np.ndarray
    pred: np.ndarray


class PointLabels(NamedTuple):
    """Per point and source: geodesic distance, anchor (the last corner before the point,
    −1: seen directly) and first-hop direction; ``agent``/``label`` the nearest source."""

    dist: np.ndarray      # (n, m) (all sources) or (m,) (nearest only)
    anchor: np.ndarray    # same shape, int
    u: np.ndarray         # (..., 2)
    agent: np.ndarray     # (m,)


def point_visibility(water: Water, Q: np.ndarray, chunk: int = 1 << 18) -> np.ndarray:
    """(m, k) visibility of points from the reflex corners."""
    k = water.reflex_vertices.shape[0]
    m = Q.shape[0]
    out = np.empty((m, k), dtype=bool)
    if k == 0 or m == 0:
        return out
    ss = water.corner_star_set
    step = max(1, chunk // k)
    cid = np.arange(k)
    for a in range(0, m, step):
        q = Q[a:a + step]
        mm = q.shape[0]
        out[a:a + mm] = stars_contain(ss, np.tile(cid, mm), np.repeat(q, k, axis=0), water.tol).reshape(mm, k)
    return out


def label_points(water: Water, S: Sources, Q: np.ndarray, *, all_sources: bool = False,
                 stars: Sequence[Star] | None = None) -> PointLabels:
    """Geodesic distance of points Q (m, 2) from every source (see :class:`Water`)."""
    C = water.reflex_vertices
    n, m = S.P.shape[0], Q.shape[0]
    visC = point_visibility(water, Q)                                     # (m, k)
    if stars is None:
        stars = [water.star(p) for p in S.P]
    dist = np.empty((n, m))
    anchor = np.empty((n, m), dtype=np.intp)
    if C.shape[0]:
        Eq = np.where(visC, np.hypot(Q[:, None, 0] - C[None, :, 0], Q[:, None, 1] - C[None, :, 1]), np.inf)
    for i in range(n):
        vis = water.star_contains(stars[i], Q)
        dd = np.hypot(Q[:, 0] - S.P[i, 0], Q[:, 1] - S.P[i, 1])
        best = np.where(vis, dd, np.inf)
        anc = np.full(m, -1, dtype=np.intp)
        if C.shape[0]:
            via = Eq + S.D[i][None, :]
            a = np.argmin(via, axis=1)
            dv = via[np.arange(m), a]
            better = dv < best
            best = np.where(better, dv, best)
            anc = np.where(better, a, anc)
        dist[i], anchor[i] = best, anc
    # first-hop directions
    u = np.zeros((n, m, 2))
    for i in range(n):
        d = anchor[i] < 0
        rel = Q - S.P[i]
        r = np.hypot(rel[:, 0], rel[:, 1])
        with np.errstate(invalid="ignore", divide="ignore"):
            ud = rel / r[:, None]
        ud[r <= 0] = 0.0
        if C.shape[0]:
            hop = C[S.first[i, np.maximum(anchor[i], 0)]] - S.P[i]
            uh = hop / np.maximum(np.hypot(hop[:, 0], hop[:, 1]), 1e-300)[:, None]
            u[i] = np.where(d[:, None], ud, uh)
        else:
            u[i] = ud
        u[i][~np.isfinite(dist[i])] = 0.0
    agent = np.argmin(dist, axis=0) if n else np.zeros(m, dtype=np.intp)
    return PointLabels(dist, anchor, u, agent)


def _pair_distance(water: Water, S: Sources, ss: StarSet, qi: np.ndarray, ai: np.ndarray, Q: np.ndarray,
                   eq: Any) -> tuple[np.ndarray, np.ndarray]:
    """(d_g, anchor) of point Q[qi[t]] from source ai[t]. Seen directly: |q − p| (a path via a
    corner is never shorter, by the triangle inequality); otherwise min over the corners v
    visible from q of |q − v| + D(p, v). ``eq(rows)`` gives the (len(rows), k) masked
    point–corner distances (computed only for the points that need them)."""
    q = Q[qi]
    vis = stars_contain(ss, ai, q, water.tol)
    pp = S.P[ai]
    best = np.where(vis, np.hypot(q[:, 0] - pp[:, 0], q[:, 1] - pp[:, 1]), np.inf)
    anc = np.full(qi.size, -1, dtype=np.intp)
    hid = np.flatnonzero(~vis)
    if water.reflex_vertices.shape[0] and hid.size:
        via = eq(qi[hid]) + S.D[ai[hid]]
        a = np.argmin(via, axis=1)
        best[hid] = via[np.arange(hid.size), a]
        anc[hid] = np.where(np.isfinite(best[hid]), a, -1)
    return best, anc


def nearest_labels(water: Water, S: Sources, Q: np.ndarray, stars: Sequence[Star] | StarSet, K: int = 1,
                   chunk: int = 1 << 16) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """(agent, anchor, d_g) of the geodesically nearest source of each point, pruned: the K
    Euclidean-nearest sources give an upper bound U(q); a source i is evaluated at q only if
    |q − p_i| < U(q) (d_g ≥ the Euclidean distance), and the corners' visibility of q only
    where a source that q does not see directly is evaluated. Exact like
    :func:`label_points`; on a tie the Euclidean-nearer source wins."""
    ss = stars if isinstance(stars, StarSet) else StarSet.of(stars)
    n, m = S.P.shape[0], Q.shape[0]
    agent = np.zeros(m, dtype=np.intp)
    anchor = np.full(m, -1, dtype=np.intp)
    best = np.full(m, np.inf)
    if m == 0 or n == 0:
        return agent, anchor, best
    from scipy.spatial import cKDTree

    tree = cKDTree(S.P)
    KK = min(n, max(K, 8))
    K = min(K, n)
    C = water.reflex_vertices
    k = C.shape[0]
    for c0 in range(0, m, chunk):
        Qc = Q[c0:c0 + chunk]
        mc = Qc.shape[0]
        # the masked point-corner distances, row by row on demand
        slot = np.full(mc, -1, dtype=np.intp)
        store: list[np.ndarray] = []
        filled = [0]

        def eq(rows: np.ndarray, Qc: np.ndarray = Qc, slot: np.ndarray = slot, store: list[np.ndarray] = store,
               filled: list[int] = filled, mc: int = mc) -> np.ndarray:
            mark = np.zeros(mc, dtype=bool)
            mark[rows[slot[rows] < 0]] = True
            new = np.flatnonzero(mark)
            if new.size:
                qn = Qc[new]
                vis = point_visibility(water, qn)
                store.append(np.where(vis, np.hypot(qn[:, None, 0] - C[None, :, 0], qn[:, None, 1] - C[None, :, 1]),
                                      np.inf))
                slot[new] = filled[0] + np.arange(new.size)
                filled[0] += new.size
            allq = store[0] if len(store) == 1 else np.concatenate(store)
            if len(store) > 1:
                store[:] = [allq]
            return allq[slot[rows]] if k else np.zeros((rows.size, 0))

        dk, ik = tree.query(Qc, k=KK)
        dk, ik = dk.reshape(mc, KK), ik.reshape(mc, KK)
        rows = np.arange(mc)
        # the K nearest, then the other candidates nearer than the bound
        qi = np.repeat(rows, K)
        ai = ik[:, :K].reshape(-1)
        d, a = _pair_distance(water, S, ss, qi, ai, Qc, eq)
        bc = d.reshape(mc, K).min(axis=1)
        more = dk[:, K:] < bc[:, None]
        qe, ce = np.nonzero(more)
        qs, as_, ds, ans, rank = [qi], [ai], [d], [a], [np.tile(np.arange(K), mc)]
        if qe.size:
            ae = ik[qe, K + ce]
            d2, a2 = _pair_distance(water, S, ss, qe, ae, Qc, eq)
            for lst, x in zip((qs, as_, ds, ans, rank), (qe, ae, d2, a2, K + ce)):
                lst.append(x)
        if KK < n:
            far = np.flatnonzero(dk[:, -1] < bc)
            if far.size:
                lists = tree.query_ball_point(Qc[far], bc[far])
                cnt = np.array([len(x) for x in lists], dtype=np.intp)
                qf = np.repeat(far, cnt)
                af = np.fromiter((j for x in lists for j in x), dtype=np.intp, count=int(cnt.sum()))
                seen = (ik[qf] == af[:, None]).any(axis=1)
                qf, af = qf[~seen], af[~seen]
                if qf.size:
                    d3, a3 = _pair_distance(water, S, ss, qf, af, Qc, eq)
                    for lst, x in zip((qs, as_, ds, ans, rank), (qf, af, d3, a3, KK + af)):
                        lst.append(x)
        qa, aa, da, na, ra = (np.concatenate(x) for x in (qs, as_, ds, ans, rank))
        o = np.lexsort((ra, da, qa))
        first = np.ones(o.size, dtype=bool)
        first[1:] = qa[o][1:] != qa[o][:-1]
        sel = o[first]
        fin = np.isfinite(da[sel])
        qq = qa[sel]
        best[c0 + qq] = da[sel]
        agent[c0 + qq] = np.where(fin, aa[sel], 0)
        anchor[c0 + qq] = np.where(fin, na[sel], -1)
    return agent, anchor, best


_StarArrays = tuple[np.ndarray, np.ndarray, np.ndarray, np.ndarray, np.ndarray, np.ndarray, np.ndarray]


def _star_arrays(ss: StarSet) -> _StarArrays:
    """A :class:`StarSet`'s arrays in the kernel's layouts (C-contiguous, uint8 flags)."""
    return (np.ascontiguousarray(ss.src, dtype=np.float64).reshape(-1, 2),
            np.ascontiguousarray(ss.start, dtype=np.float64),
            np.ascontiguousarray(ss.full, dtype=np.uint8),
            np.ascontiguousarray(ss.lo, dtype=np.intp), np.ascontiguousarray(ss.size, dtype=np.intp),
            np.ascontiguousarray(ss.rel, dtype=np.float64),
            np.ascontiguousarray(ss.hits, dtype=np.float64).reshape(-1, 2))


_A = np.ndarray
#: sources, corner distances, corners (3), the sources' star arrays (7), the corners' (7), tol, scratch (3)
LabellerArgs = tuple[_A, _A, _A, _A, _A, _A, _A, _A, _A, _A, _A, _A, _A, _A, _A, _A, _A, float, _A, _A, _A]


def labeller_args(water: Water, S: Sources, stars: Sequence[Star] | StarSet) -> LabellerArgs:
    """The arguments the compiled kernels' point labelling takes after the points (sources,
    corner distances, corners, the sources' and the corners' star arrays, tolerance, scratch)."""
    ss = stars if isinstance(stars, StarSet) else StarSet.of(stars)
    n = S.P.shape[0]
    C = np.ascontiguousarray(water.reflex_vertices, dtype=np.float64).reshape(-1, 2)
    k = C.shape[0]
    # the kernels read star j of source j, and the sources' corner distances, unchecked
    if ss.src.shape[0] != n or ss.hits.shape[0] != ss.rel.shape[0]:
        raise ValueError(f"need one star per source: {n} sources, {ss.src.shape[0]} stars")
    if np.size(S.D) != n * k:
        raise ValueError(f"corner distances must have shape ({n}, {k}), got {np.shape(S.D)}")
    cache = water._cache
    key = "corner_star_arrays"
    if key not in cache:
        cache[key] = _star_arrays(water.corner_star_set if k else StarSet.of([]))
    carr: _StarArrays = cache[key]
    D = np.ascontiguousarray(S.D, dtype=np.float64).reshape(n, k)
    a = _star_arrays(ss)
    return (np.ascontiguousarray(S.P, dtype=np.float64), D, C, a[0], a[1], a[2], a[3], a[4], a[5], a[6],
            carr[0], carr[1], carr[2], carr[3], carr[4], carr[5], carr[6], float(water.tol),
            np.empty(max(n, 1)), np.empty(max(n, 1), dtype=np.uint8), np.empty(max(k, 1)))


def nearest_labels_compiled(water: Water, S: Sources, Q: np.ndarray, stars: Sequence[Star] | StarSet
                            ) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """:func:`nearest_labels` (K = 1) by the compiled kernel
    (:func:`maacc_mj._kernels._geodesic.nearest_labels`): the same pruning and the same
    arithmetic point by point; the star test's search is the exact per-star one. The NumPy
    function stays the reference (tests)."""
    from ._kernels import _geodesic

    q = np.ascontiguousarray(Q, dtype=np.float64).reshape(-1, 2)
    m, n = q.shape[0], S.P.shape[0]
    agent = np.zeros(m, dtype=np.intp)
    anchor = np.full(m, -1, dtype=np.intp)
    best = np.full(m, np.inf)
    if m == 0 or n == 0:
        return agent, anchor, best
    a = labeller_args(water, S, stars)
    _geodesic.nearest_labels(q, *a[:18], agent, anchor, best, *a[18:])
    return agent, anchor, best
