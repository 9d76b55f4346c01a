"""Non-convex water (docs/harbours.md): the scenario's side of it — building the water from a
scenario (an outline and ``[[workspace.obstacles]]``, or a GeoJSON chart projected with pyproj)
and the workspace-like queries the run needs on it (containment, land, line of sight, walls).

The geometry kernel (geodesic distances, paths, the geodesic partition) is
:class:`maacc_mj.water.Water` and :mod:`maacc_mj.geodesic`; :class:`Harbour` holds one
``Water`` and answers, with shapely, what the world, the guards, the comms and the renderer
ask of a workspace (the same names as :class:`maacc_mj.geometry.Workspace` where the meaning
is the same: ``contains``, ``inside``, ``distance_outside``, ``project_inside``, ``vertices``,
``area``, ``diameter_scale``, ``boundary_tol``).

A convex outline without obstacles is never a Harbour: it is today's ``Workspace``, on
today's code path (bit-identical results).

No MuJoCo here (the partition side imports this module).
"""
from __future__ import annotations

import json
from collections.abc import Mapping, Sequence
from dataclasses import dataclass, field
from typing import Any

import numpy as np

from .geometry import BOUNDARY_REL_TOL

__all__ = ["Harbour", "Projection", "LandError", "build_water", "read_geojson", "is_harbour"]

#: projected coordinates below this many metres from the origin are "local" (a harbour):
#: beyond it the azimuthal equidistant frame's area distortion (≈ ρ²/(6R²)) exceeds 1e-6
LOCAL_EXTENT_M = 2.0e5


class LandError(ValueError):
    """A polygon problem of the water or its obstacles: ``where`` names the part (the
    scenario key is added by the parser), ``reason`` says what is wrong."""

    def __init__(self, where: str, reason: str):
        self.where, self.reason = where, reason
        super().__init__(f"{where}: {reason}")

    def __reduce__(self):  # crosses a process boundary (a pool or Ray worker) as itself
        return (type(self), (self.where, self.reason))


def is_harbour(workspace: Any) -> bool:
    """True for non-convex water (a :class:`Harbour`), False for today's convex ``Workspace``."""
    return isinstance(workspace, Harbour)


# --------------------------------------------------------------------------- projection

@dataclass(frozen=True)
class Projection:
    """A chart's CRS ↔ the run's local metric frame.

    The local frame is PROJ's **azimuthal equidistant** projection on the WGS84 ellipsoid,
    centred on ``origin`` (lon, lat; x east, y north, metres): distances from the origin are
    exact geodesic distances and, a kilometre away, lengths and areas are distorted by
    about ρ²/(6R²) ≈ 4e-9 (any direction), so a harbour's geometry is metric to far below
    the partition's tolerance. (A transverse Mercator centred on the origin distorts areas
    by ≈ x²/R² ≈ 2.5e-8 at 1 km: also fine, but anisotropic.)"""

    crs: str
    origin: tuple[float, float]
    _fwd: Any = field(repr=False, compare=False, default=None)
    _inv: Any = field(repr=False, compare=False, default=None)
    _lonlat: Any = field(repr=False, compare=False, default=None)

    @property
    def local(self) -> str:
        lon, lat = self.origin
        return (f"+proj=aeqd +lat_0={lat!r} +lon_0={lon!r} +x_0=0 +y_0=0 +ellps=WGS84 "
                f"+towgs84=0,0,0,0,0,0,0 +units=m +no_defs")

    @classmethod
    def make(cls, crs: str, origin: tuple[float, float]) -> "Projection":
        from pyproj import CRS, Transformer

        src = CRS.from_user_input(crs)
        p = cls(crs, (float(origin[0]), float(origin[1])))
        local = CRS.from_proj4(p.local)
        object.__setattr__(p, "_fwd", Transformer.from_crs(src, local, always_xy=True))
        object.__setattr__(p, "_inv", Transformer.from_crs(local, src, always_xy=True))
        object.__setattr__(p, "_lonlat", Transformer.from_crs(local, CRS.from_epsg(4326), always_xy=True))
        return p

    def forward(self, pts: Any) -> np.ndarray:
        """Points (..., 2) in :attr:`crs` → local metres."""
        q = np.asarray(pts, float)
        x, y = self._fwd.transform(q[..., 0], q[..., 1])
        return np.stack([np.asarray(x, float), np.asarray(y, float)], axis=-1)

    def inverse(self, xy: Any) -> np.ndarray:
        """Local metres (..., 2) → :attr:`crs`."""
        q = np.asarray(xy, float)
        x, y = self._inv.transform(q[..., 0], q[..., 1])
        return np.stack([np.asarray(x, float), np.asarray(y, float)], axis=-1)

    def to_lonlat(self, xy: Any) -> np.ndarray:
        """Local metres (..., 2) → (lon, lat) degrees (WGS84)."""
        q = np.asarray(xy, float)
        x, y = self._lonlat.transform(q[..., 0], q[..., 1])
        return np.stack([np.asarray(x, float), np.asarray(y, float)], axis=-1)

    def as_dict(self) -> dict[str, Any]:
        """What ``summary.json`` records (:func:`maacc_mj.results.RunResults.to_lonlat` reads it)."""
        return {"crs": self.crs, "origin": list(self.origin), "local": self.local,
                "method": "azimuthal equidistant (PROJ aeqd, WGS84) centred on origin; x east, y north, m"}


# --------------------------------------------------------------------------- GeoJSON

def _rings_of(geom: Mapping[str, Any], where: str) -> list[list[Any]]:
    """A Polygon's or MultiPolygon's polygons, each a list of rings (exterior first)."""
    kind = geom.get("type")
    coords: Any = geom.get("coordinates")
    if kind == "Polygon":
        return [coords]
    if kind == "MultiPolygon":
        return list(coords)
    raise LandError(where, f"geometry type {kind!r} is not supported (Polygon or MultiPolygon)")


@dataclass(frozen=True)
class ChartFeature:
    kind: str        # "water" | "land"
    name: str
    polygons: list[list[Any]]  # polygons → rings → [x, y] points (in the chart's CRS)


#: GeoJSON feature properties that say "land" (first match wins): ``kind``/``maacc`` = land,
#: or OpenStreetMap-like tags; anything else is water
LAND_TAGS = {"kind": {"land", "obstacle", "pier", "breakwater", "hull", "island"},
             "maacc": {"land"}, "natural": {"land", "coastline", "beach", "bare_rock"},
             "man_made": {"pier", "breakwater", "groyne", "quay"}, "landuse": None, "building": None}


#: ``landuse`` values that are water in OpenStreetMap (a harbour's landuse polygon covers its basin)
WATER_LANDUSE = {"harbour", "port", "basin", "reservoir", "salt_pond", "aquaculture"}


def _feature_kind(props: Mapping[str, Any]) -> str:
    for tag, values in LAND_TAGS.items():
        v = props.get(tag)
        if v is None:
            continue
        if tag in ("kind", "maacc") and v == "water":
            return "water"
        if tag == "landuse" and v in WATER_LANDUSE:
            continue
        if values is None or v in values:
            return "land"
    return "water"


def read_geojson(data: Mapping[str, Any]) -> list[ChartFeature]:
    """The features of a GeoJSON object: a Polygon or MultiPolygon (water, its holes land),
    a Feature, or a FeatureCollection of water and land features (``properties.kind`` =
    ``"water"`` | ``"land"``; OpenStreetMap's ``natural``, ``man_made``, ``landuse``,
    ``building`` tags are understood too: :data:`LAND_TAGS`)."""
    if not isinstance(data, Mapping) or "type" not in data:
        raise LandError("<geojson>", "not a GeoJSON object (no 'type')")
    kind = data["type"]
    if kind in ("Polygon", "MultiPolygon"):
        return [ChartFeature("water", "water", _rings_of(data, "<geojson>"))]
    feats = [data] if kind == "Feature" else data.get("features") if kind == "FeatureCollection" else None
    if feats is None:
        raise LandError("<geojson>", f"type {kind!r} is not supported (Polygon, MultiPolygon, Feature, "
                        f"FeatureCollection)")
    out = []
    for j, f in enumerate(feats):
        props = f.get("properties") or {}
        name = str(props.get("name") or f.get("id") or f"feature {j}")
        g = f.get("geometry")
        if not g:
            continue
        if g.get("type") in ("LineString", "MultiLineString", "Point", "MultiPoint"):
            continue  # coastlines as lines, buoys: not areas (docs/harbours.md)
        out.append(ChartFeature(_feature_kind(props), name, _rings_of(g, f"features[{j}] ({name})")))
    if not any(f.kind == "water" for f in out):
        raise LandError("<geojson>", "no water feature (a Polygon or MultiPolygon whose properties do not "
                        "mark it as land)")
    return out


def load_geojson_file(path: Any) -> Any:
    with path.open("r", encoding="utf-8") as fh:
        return json.load(fh)


# --------------------------------------------------------------------------- building the water

def _simple_polygon(pts: Any, where: str) -> Any:
    import shapely
    from shapely.validation import explain_validity

    try:
        a = np.asarray(pts, float)
    except (TypeError, ValueError):
        raise LandError(where, "vertices must be a list of [x, y] pairs of numbers") from None
    if a.ndim != 2 or a.shape[1] != 2:
        shape = f"{a.shape[0]} vertices of {a.shape[1]} coordinates" if a.ndim == 2 else f"an array of shape {a.shape}"
        raise LandError(where, f"vertices must be [x, y] pairs, got {shape}")
    if len(a) < 3:
        raise LandError(where, f"a polygon needs at least 3 [x, y] vertices, got {len(a)}")
    if not np.isfinite(a).all():
        raise LandError(where, "has non-finite coordinates")
    poly = shapely.Polygon(a)
    if not poly.is_valid:
        raise LandError(where, f"is not a simple polygon: {explain_validity(poly)}")
    if poly.area <= 1e-12 * max(1.0, float(np.ptp(a, axis=0).max())) ** 2:
        raise LandError(where, "has zero area")
    return shapely.orient_polygons(poly)


def _where(p: Any) -> str:
    c = p.representative_point()
    return f"({c.x:.6g}, {c.y:.6g})"


@dataclass
class WaterParts:
    """The water after the land is taken out: one or more connected parts (shapely Polygons),
    with the names of the land that made each hole and what was merged."""

    parts: list[Any]
    land: list[tuple[str, Any]]  # (name, shapely polygon) of every land piece, after merging
    merged: list[str]


def build_water(outline: Any, obstacles: Sequence[tuple[str, Any]], *, merge_overlaps: bool) -> WaterParts:
    """The water = ``outline`` minus the obstacles (each ``(name, polygon)``; already simple
    shapely polygons). Obstacles overlapping each other are merged into one (named a + b);
    one that crosses the outline cuts the outline instead; one entirely outside is an error.
    With ``merge_overlaps`` False, overlapping obstacles are an error instead (a scenario's
    hand-written obstacles: say which and where)."""
    import shapely

    merged: list[str] = []
    pieces: list[tuple[str, Any]] = []
    for name, poly in obstacles:
        if not poly.intersects(outline):
            raise LandError(name, f"lies entirely outside the water (at {_where(poly)})")
        pieces.append((name, poly))
    # overlapping obstacles (touching counts: they are one piece of land)
    k = 0
    while k < len(pieces):
        name, poly = pieces[k]
        for m in range(k + 1, len(pieces)):
            n2, p2 = pieces[m]
            if poly.intersects(p2):
                where = _where(poly.intersection(p2))
                if not merge_overlaps:
                    raise LandError(name, f"overlaps obstacle {n2!r} near {where}: obstacles must be disjoint "
                                    f"(draw them as one polygon)")
                merged.append(f"{name!r} and {n2!r} overlap near {where}: merged into one obstacle")
                pieces[k] = (f"{name}+{n2}", shapely.union(poly, p2))
                del pieces[m]
                break
        else:
            k += 1
    water = outline
    land: list[tuple[str, Any]] = []
    for name, poly in pieces:
        if not outline.contains(poly):
            merged.append(f"{name!r} crosses the water's outline near {_where(poly.difference(outline))}: "
                          f"cut out of the outline (it is part of the shore)")
        water = water.difference(poly)
        land.append((name, poly))
    water = shapely.normalize(water) if water.is_empty else water
    parts = list(getattr(water, "geoms", [water]))
    parts = [shapely.orient_polygons(p) for p in parts if p.area > 0]
    return WaterParts(parts, land, merged)


def _ring(poly_ring: Any) -> np.ndarray:
    a = np.asarray(poly_ring.coords, float)
    return a[:-1] if len(a) > 1 and np.array_equal(a[0], a[-1]) else a


def _land_tan(u: np.ndarray, w: np.ndarray, side: float) -> float:
    """tan θ of the land angle θ between an edge leaving a vertex along ``u`` and the
    neighbouring edge leaving it along ``w``, the land on the right of ``u`` (``side`` = 1)
    or on its left (``side`` = −1); inf when θ ≥ 90° (a rectangle on the edge then stays on
    the land side of the neighbour)."""
    w = w / np.linalg.norm(w)
    cos, sin = float(u @ w), side * float(u[1] * w[0] - u[0] * w[1])  # sin > 0: w on the land side
    if cos <= 0.0 or sin <= 0.0:
        return float("inf")
    return sin / cos


# --------------------------------------------------------------------------- the workspace

class Harbour:
    """Non-convex water Ω: an outline with holes (land, piers, breakwaters, moored hulls,
    islands), around one :class:`~maacc_mj.water.Water` (the geodesic kernel).

    ``vertices`` is the outline (CCW), ``obstacles`` the holes as ``(name, vertices)``;
    ``projection`` is the chart's :class:`Projection` (None for metric scenarios)."""

    def __init__(self, polygon: Any, hole_names: Sequence[str], projection: Projection | None = None,
                 notes: Sequence[str] = ()):
        import shapely

        from .water import Water

        poly = shapely.orient_polygons(polygon)
        self.polygon = poly
        shapely.prepare(self.polygon)
        self.vertices = _ring(poly.exterior)
        self.vertices.setflags(write=False)
        holes = [_ring(r)[::-1].copy() for r in poly.interiors]  # each CCW, as the obstacle itself
        self.obstacles: tuple[tuple[str, np.ndarray], ...] = tuple(zip(hole_names, holes))
        self.projection = projection
        self.notes = tuple(notes)
        self.water = Water.from_polygons(self.vertices, holes, list(hole_names))
        self._scale = float(np.max(np.ptp(self.vertices, axis=0)))
        self._boundary_tol = BOUNDARY_REL_TOL * max(1.0, self._scale, float(np.abs(self.vertices).max()))
        self._land = [(n, shapely.Polygon(h)) for n, h in self.obstacles]
        for _, p in self._land:
            shapely.prepare(p)
        self._outline = shapely.Polygon(self.vertices)
        shapely.prepare(self._outline)

    # ------------------------------------------------------------------ Workspace-like
    @property
    def area(self) -> float:
        return float(self.polygon.area)

    @property
    def centroid(self) -> np.ndarray:
        c = self.polygon.centroid
        return np.array([c.x, c.y])

    @property
    def diameter_scale(self) -> float:
        return self._scale

    @property
    def boundary_tol(self) -> float:
        return self._boundary_tol

    @property
    def n_vertices(self) -> int:
        return int(len(self.vertices) + sum(len(h) for _, h in self.obstacles))

    def edges(self) -> np.ndarray:
        """(k, 2, 2) every boundary edge: the outline's (CCW), then each obstacle's (its own CCW
        order; the water is to the right of an obstacle edge, to the left of an outline edge)."""
        out = []
        for ring in (self.vertices, *(h for _, h in self.obstacles)):
            out.append(np.stack([ring, np.roll(ring, -1, axis=0)], axis=1))
        return np.concatenate(out)

    def wall_edges(self) -> tuple[np.ndarray, np.ndarray]:
        """(edges (k, 2, 2), unit normals (k, 2) pointing from the water into the land): the
        kernel's edges, which have the water on their left (outline CCW, holes CW)."""
        e = np.asarray(self.water.edges(), float)
        d = e[:, 1] - e[:, 0]
        d /= np.linalg.norm(d, axis=1)[:, None]
        return e, np.stack([d[:, 1], -d[:, 0]], axis=1)

    def wall_boxes(self, want: float, max_trim: float) -> list[tuple[np.ndarray, np.ndarray, float]]:
        """The wall boxes of the land, as ``(start, end, thickness)``: each a rectangle on the
        part start–end of a :meth:`wall_edges` edge, extending ``thickness`` along the edge's
        normal into the land, that stays in the land (meets the water in no area).

        Every edge gets a box spanning it whole, at most ``want`` thick, halved until it fits
        (a pier narrower than ``want``: the box never sticks out into the water on its other
        side). At a vertex whose land angle θ is under 90° (a ship's bow, a pointed pier end)
        a rectangle on the whole edge sticks out across the neighbouring edge however thick it
        is, so that box comes out thin (≈ 1e-9 want); it keeps the tip covered, and a second,
        thick box is added behind it, its end moved back from the tip by ``thickness / tan θ``
        (at most ``max_trim``), so that the land there is solid too."""
        import shapely

        def fits(a: np.ndarray, b: np.ndarray, n: np.ndarray, th: float) -> bool:
            rect = shapely.Polygon([a, b, b + n * th, a + n * th])
            return bool(shapely.intersection(self.polygon, rect).area <= 1e-9 * float(np.linalg.norm(b - a)) * th)

        out: list[tuple[np.ndarray, np.ndarray, float]] = []
        for ring in self.water.rings:
            ring = np.asarray(ring, float)
            k = len(ring)
            for i in range(k):
                a, b = ring[i], ring[(i + 1) % k]
                d = b - a
                L = float(np.linalg.norm(d))
                u = d / L
                n = np.array([u[1], -u[0]])  # water on the left: the land's side
                th = float(want)
                for _ in range(40):
                    if fits(a, b, n, th):
                        break
                    th *= 0.5
                out.append((a, b, th))
                # tan θ at each end (inf where θ ≥ 90°: the whole-edge box is not cut short there)
                tans = [_land_tan(u, ring[i - 1] - a, 1.0), _land_tan(-u, ring[(i + 2) % k] - b, -1.0)]
                if all(np.isinf(tans)):
                    continue
                th2 = min(float(want), *(max_trim * t for t in tans))
                for _ in range(40):
                    s0, s1 = (th2 / t for t in tans)
                    a2, b2 = a + u * s0, b - u * s1
                    if s0 + s1 < 0.5 * L and fits(a2, b2, n, th2):
                        if th2 > 2.0 * th:
                            out.append((a2, b2, th2))
                        break
                    th2 *= 0.5
        return out

    def contains(self, points: Any, tol: float = 0.0) -> np.ndarray:
        """(...,) in the water (closed) or within ``tol`` metres of it (the kernel's)."""
        return self.water.contains(points, tol)

    def inside(self, points: Any) -> np.ndarray:
        """In Ω or on ∂Ω to :attr:`boundary_tol` (the rule for starts, targets and containment)."""
        return self.contains(points, tol=self._boundary_tol)

    def distance_outside(self, points: Any) -> np.ndarray:
        """(...,) distance (m) from each point to the water (0 in it)."""
        import shapely

        q = np.asarray(points, float)
        flat = q.reshape(-1, 2)
        out = np.zeros(len(flat))
        far = ~shapely.intersects_xy(self.polygon, flat[:, 0], flat[:, 1])
        if far.any():
            out[far] = shapely.distance(self.polygon, shapely.points(flat[far]))
        return out.reshape(q.shape[:-1])

    def clearance(self, points: Any) -> np.ndarray:
        """(...,) signed distance (m) to the land: positive in the water, negative on land."""
        d = self.water.clearance(points)
        return np.where(self.water.contains(points), d, -d)

    def project_inside(self, points: Any, margin: float = 0.0) -> np.ndarray:
        """Nearest point of the water at least ``margin`` from the land to each point (points
        already there are returned unchanged)."""
        import shapely
        from shapely.ops import nearest_points

        q = np.asarray(points, float)
        flat = q.reshape(-1, 2).copy()
        core = self.polygon.buffer(-float(margin)) if margin > 0 else self.polygon
        if core.is_empty:
            raise ValueError(f"margin {margin} is too large: nothing of the water is left")
        ok = shapely.intersects_xy(core, flat[:, 0], flat[:, 1])
        for k in np.flatnonzero(~ok):
            p = nearest_points(core, shapely.Point(flat[k]))[0]
            flat[k] = (p.x, p.y)
        return flat.reshape(q.shape)

    # ------------------------------------------------------------------ land
    def land_at(self, point: Any) -> str:
        """Which land a point (not in the water) is on: ``obstacle 'pier'`` or ``outside the water's outline``."""
        import shapely

        x, y = float(point[0]), float(point[1])
        for name, p in self._land:
            if shapely.intersects_xy(p, x, y):
                return f"obstacle {name!r}"
        return "outside the water's outline"

    def inside_outline(self, points: Any) -> np.ndarray:
        """(...,) inside the outline (obstacles ignored), to :attr:`boundary_tol`: where a
        target with ``on_boundary = "stop"`` stops."""
        import shapely

        q = np.asarray(points, float)
        flat = q.reshape(-1, 2)
        ok = shapely.intersects_xy(self._outline, flat[:, 0], flat[:, 1])
        if not ok.all():
            bad = np.flatnonzero(~ok)
            ok[bad] = shapely.distance(self._outline, shapely.points(flat[bad])) <= self._boundary_tol
        return ok.reshape(q.shape[:-1])

    def segments_clear(self, a: Any, b: Any) -> np.ndarray:
        """(...,) True where the straight segment a–b lies in the (closed) water: line of
        sight (the kernel's :meth:`~maacc_mj.water.Water.visible`)."""
        A, B = np.broadcast_arrays(np.asarray(a, float), np.asarray(b, float))
        fa, fb = A.reshape(-1, 2), B.reshape(-1, 2)
        same = np.all(fa == fb, axis=1)
        ok = self.water.contains(fa)  # a point sees itself where it is in the water
        if (~same).any():
            ok[~same] = np.asarray(self.water.visible(fa[~same], fb[~same]), bool).reshape(-1)
        return ok.reshape(A.shape[:-1])

    def first_land_crossing(self, pts: np.ndarray) -> tuple[int, str, np.ndarray] | None:
        """The first point of the polyline ``pts`` (m, 2) on an obstacle, or whose segment from
        the previous point crosses one: (index, obstacle name, a point on the obstacle)."""
        import shapely

        p = np.asarray(pts, float)
        best: tuple[int, str, np.ndarray] | None = None
        lines = shapely.linestrings(np.stack([p[:-1], p[1:]], axis=1)) if len(p) > 1 else None
        for name, land in self._land:
            on = shapely.contains_xy(land, p[:, 0], p[:, 1])
            if lines is not None:
                on[1:] |= shapely.intersects(land, lines) & ~shapely.touches(land, lines)
            if on.any():
                k = int(np.argmax(on))
                if best is None or k < best[0]:
                    hit = land.intersection(lines[k - 1]) if k > 0 and lines is not None else shapely.Point(p[k])
                    c = hit.representative_point() if not hit.is_empty else shapely.Point(p[k])
                    best = (k, name, np.array([c.x, c.y]))
        return best

    def geodesic_path(self, a: Any, b: Any) -> np.ndarray:
        """(k, 2) the shortest path through the water from a to b (the kernel's)."""
        return np.asarray(self.water.shortest_path(np.asarray(a, float), np.asarray(b, float)), float)

    def describe(self) -> str:
        names = ", ".join(n for n, _ in self.obstacles) or "none"
        return f"non-convex water, {self.area:.6g} m², outline of {len(self.vertices)} vertices, obstacles: {names}"


def harbour_from_parts(wp: WaterParts, projection: Projection | None) -> Harbour:
    """The Harbour of a one-part water (the caller has checked there is one part)."""
    import shapely

    poly = wp.parts[0]
    names = []
    for k, ring in enumerate(poly.interiors):
        hole = shapely.Polygon(ring)
        hit = [n for n, p in wp.land if p.intersects(hole) and p.intersection(hole).area > 0.5 * hole.area]
        names.append("+".join(hit) if hit else f"island {k}")
    return Harbour(poly, names, projection, wp.merged)


def part_label(part: Any, projection: Projection | None = None) -> str:
    c = part.representative_point()
    at = f"({c.x:.4g}, {c.y:.4g}) m"
    if projection is not None:
        lon, lat = projection.to_lonlat(np.array([c.x, c.y]))
        at += f" = lon {lon:.6f}, lat {lat:.6f}"
    return f"the water around {at}, {part.area:.4g} m²"


def assign_parts(parts: Sequence[Any], points: np.ndarray) -> np.ndarray:
    """(n,) the part each point is in (−1: none)."""
    import shapely

    out = np.full(len(points), -1)
    for k, p in enumerate(parts):
        hit = shapely.intersects_xy(p, points[:, 0], points[:, 1]) & (out < 0)
        out[hit] = k
    return out


def is_convex_polygon(poly: Any) -> bool:
    """True when ``poly`` (no holes) is convex (to 1e-12 of its area)."""
    return len(poly.interiors) == 0 and poly.convex_hull.area - poly.area <= 1e-12 * poly.area


def geodesic_area(lonlat_rings: Sequence[np.ndarray]) -> float:
    """The ellipsoidal (WGS84) area (m²) of a polygon given as lon/lat rings (exterior first):
    pyproj's ``Geod.polygon_area_perimeter`` (Karney), the reference the projection is tested against."""
    from pyproj import Geod

    g = Geod(ellps="WGS84")
    total = 0.0
    for k, r in enumerate(lonlat_rings):
        a, _ = g.polygon_area_perimeter(r[:, 0], r[:, 1])
        total += abs(a) if k == 0 else -abs(a)
    return total
