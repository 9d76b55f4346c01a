"""Workspace validation and bounded Voronoi partition (SPEC §1–2, §7 check 2).

The partition tests run on the reference (:func:`voronoi_cells_clipped`) and on the
vectorized :func:`maacc_mj.voronoi.voronoi_cells` alike."""
from __future__ import annotations

import numpy as np
import pytest
import shapely
from shapely.geometry import Point, Polygon

from maacc_mj.geometry import VoronoiCell, Workspace, clip_halfplane, voronoi_cells_clipped
from maacc_mj.voronoi import voronoi_cells

HARBOUR = [(1.0, 0.05), (2.2, 0.05), (3.0, 0.5), (3.0, 2.4), (2.5, 3.0), (1.2, 3.0), (0.05, 2.4), (0.05, 0.4)]
IMPLS = [voronoi_cells_clipped, voronoi_cells]
AGENTS = np.array([(0.20, 2.20), (0.80, 1.78), (0.70, 1.35), (0.50, 0.93), (0.30, 0.50)])


def _signed_area(v):
    return 0.5 * np.sum(v[:, 0] * np.roll(v[:, 1], -1) - np.roll(v[:, 0], -1) * v[:, 1])


def test_unit_square_and_harbour_area_centroid():
    sq = Workspace([(0, 0), (1, 0), (1, 1), (0, 1)])
    assert sq.area == pytest.approx(1.0, abs=1e-15)
    np.testing.assert_allclose(sq.centroid, [0.5, 0.5], atol=1e-15)
    w = Workspace(HARBOUR)
    assert abs(w.area - 7.86125) < 1e-12
    np.testing.assert_allclose(w.centroid, [1.544774, 1.503782], atol=5e-7)
    assert w.vertices.shape == (8, 2) and not w.vertices.flags.writeable


def test_clockwise_input_reoriented():
    w = Workspace(HARBOUR[::-1])
    assert _signed_area(w.vertices) > 0
    assert w.area == pytest.approx(7.86125, abs=1e-12)
    ref = Workspace(HARBOUR)
    assert {tuple(v) for v in w.vertices.tolist()} == {tuple(v) for v in ref.vertices.tolist()}
    np.testing.assert_allclose(w.centroid, ref.centroid, atol=1e-14)


def test_closed_ring_accepted():
    w = Workspace(HARBOUR + [HARBOUR[0]])
    assert w.vertices.shape == (8, 2) and w.area == pytest.approx(7.86125, abs=1e-12)


def test_collinear_and_repeated_vertices_removed():
    w = Workspace([(0, 0), (0.5, 0), (1, 0), (1, 1), (1, 1), (0, 1)])
    assert w.vertices.shape == (4, 2)
    assert w.area == pytest.approx(1.0)


@pytest.mark.parametrize(
    "verts, msg",
    [
        ([(0, 0), (1, 0)], "fewer than 3"),
        ([(0, 0), (1, 0), (1, 0)], "fewer than 3"),
        ([(0, 0), (1, 0), (np.nan, 1)], "not finite"),
        ([(0, 0), (1, 0), (np.inf, 1), (0, 1)], "not finite"),
        ([(0, 0), (2, 0), (1, 0.5), (2, 2), (0, 2)], "not convex at vertex 2"),
        ([(0, 0), (1, 1), (1, 0), (0, 1)], "self-intersecting"),
        # pentagram: every turn has the same sign, yet it winds twice
        ([(np.cos(a), np.sin(a)) for a in np.pi / 2 + 4 * np.pi / 5 * np.arange(5)], "self-intersecting"),
        ([(0, 0), (1, 1), (2, 2)], "fewer than 3"),
        ([[0, 0, 0], [1, 0, 0], [0, 1, 0]], "shape"),
    ],
)
def test_invalid_polygons_rejected(verts, msg):
    with pytest.raises(ValueError, match=msg):
        Workspace(verts)


def test_halfplanes_and_contains():
    w = Workspace(HARBOUR)
    A, b = w.halfplanes()
    assert A.shape == (8, 2) and b.shape == (8,)
    np.testing.assert_allclose(np.linalg.norm(A, axis=1), 1.0)
    poly = Polygon(HARBOUR)
    rng = np.random.default_rng(0)
    pts = rng.uniform(-0.5, 3.5, size=(2000, 2))
    inside = w.contains(pts)
    ref = shapely.contains_xy(poly, pts[:, 0], pts[:, 1])
    assert np.array_equal(inside, ref)
    assert np.all(A @ w.centroid < b)
    # tol widens the region by tol metres
    assert w.contains(np.array([3.05, 1.0]), tol=0.06) and not w.contains(np.array([3.05, 1.0]))
    assert w.edges.shape == (8, 2, 2)


def test_project_inside():
    w = Workspace(HARBOUR)
    poly = Polygon(HARBOUR)
    margin = 0.1
    inner = poly.buffer(-margin, join_style="mitre")
    rng = np.random.default_rng(1)
    pts = rng.uniform(-1.0, 4.0, size=(500, 2))
    out = w.project_inside(pts, margin)
    A, b = w.halfplanes()
    assert np.all(out @ A.T - b <= -margin + 1e-12)
    for p, o in zip(pts, out):
        d_ref = inner.distance(Point(p))
        assert abs(np.linalg.norm(o - p) - d_ref) < 1e-12
    deep = np.array([[1.5, 1.5], [1.0, 1.0]])
    np.testing.assert_array_equal(w.project_inside(deep, margin), deep)
    assert w.project_inside(np.array([5.0, 1.0]), 0.0).shape == (2,)
    with pytest.raises(ValueError, match="margin"):
        w.project_inside(pts, 5.0)


def _shapely_cells(points, poly):
    """Brute force: Ω ∩ every bisector half-plane (all pairs), with shapely."""
    big = 100.0
    cells = []
    for i, pi in enumerate(points):
        c = poly
        for j, pj in enumerate(points):
            if i == j:
                continue
            n = pj - pi
            mid = 0.5 * (pi + pj)
            t = np.array([-n[1], n[0]]) / np.linalg.norm(n)
            nn = n / np.linalg.norm(n)
            hp = Polygon([mid + big * t, mid - big * t, mid - big * t - big * nn, mid + big * t - big * nn])
            c = c.intersection(hp)
        cells.append(c)
    return cells


def _brute_neighbours(points, w, rel=1e-10):
    out = []
    for i in range(len(points)):
        v, lab = w.vertices.copy(), np.full(w.n_vertices, -1)
        for j in range(len(points)):
            if j != i:
                a = points[j] - points[i]
                v, lab = clip_halfplane(v, lab, a, 0.5 * (points[j] @ points[j] - points[i] @ points[i]), j)
        L = np.linalg.norm(np.roll(v, -1, axis=0) - v, axis=1)
        out.append(sorted({int(l) for l, ll in zip(lab, L) if l >= 0 and ll > rel * w.diameter_scale}))
    return out


@pytest.mark.parametrize("seed, n", [(0, 2), (1, 3), (2, 5), (3, 9), (4, 20), (5, 40)])
@pytest.mark.parametrize("impl", IMPLS, ids=["reference", "vectorized"])
def test_voronoi_matches_shapely_and_brute_force(seed, n, impl):
    w = Workspace(HARBOUR)
    rng = np.random.default_rng(seed)
    pts = rng.uniform(0.0, 3.0, size=(4 * n, 2))
    pts = pts[w.contains(pts)][:n]
    assert len(pts) == n
    cells = impl(pts, w)
    ref = _shapely_cells(pts, Polygon(HARBOUR))
    total = 0.0
    for i, (cell, rc) in enumerate(zip(cells, ref)):
        assert isinstance(cell, VoronoiCell)
        assert _signed_area(cell.vertices) > 0  # CCW
        mine = Polygon(cell.vertices)
        assert abs(mine.area - rc.area) < 1e-12
        assert mine.symmetric_difference(rc).area < 1e-12
        assert abs(mine.intersection(rc).area - rc.area) < 1e-12
        total += mine.area
        # labelled edges lie on the bisector with that neighbour; boundary edges on ∂Ω
        v = cell.vertices
        for e, lab in enumerate(cell.labels):
            mid = 0.5 * (v[e] + v[(e + 1) % len(v)])
            if lab >= 0:
                assert abs(np.linalg.norm(mid - pts[i]) - np.linalg.norm(mid - pts[lab])) < 1e-12
            else:
                assert Polygon(HARBOUR).exterior.distance(Point(mid)) < 1e-12
    assert abs(total - w.area) < 1e-12
    brute = _brute_neighbours(pts, w)
    mine_nb = [sorted({int(l) for l in c.labels if l >= 0}) for c in cells]
    assert mine_nb == brute
    for i, nb in enumerate(mine_nb):  # symmetric
        for j in nb:
            assert i in mine_nb[j]


@pytest.mark.parametrize("impl", IMPLS, ids=["reference", "vectorized"])
def test_n1_and_n2(impl):
    w = Workspace(HARBOUR)
    (c,) = impl(np.array([[1.0, 1.0]]), w)
    assert np.all(c.labels == -1)
    assert Polygon(c.vertices).area == pytest.approx(w.area, abs=1e-14)
    sq = Workspace([(0, 0), (1, 0), (1, 1), (0, 1)])
    c0, c1 = impl(np.array([[0.25, 0.5], [0.75, 0.5]]), sq)
    assert Polygon(c0.vertices).area == pytest.approx(0.5, abs=1e-15)
    assert list(c0.labels).count(1) == 1 and list(c1.labels).count(0) == 1
    assert np.all(c0.vertices[:, 0] <= 0.5 + 1e-15)


@pytest.mark.parametrize("impl", IMPLS, ids=["reference", "vectorized"])
def test_collinear_generators_fall_back(impl):
    w = Workspace(HARBOUR)
    pts = np.stack([np.linspace(0.4, 2.6, 12), np.full(12, 1.5)], axis=1)
    cells = impl(pts, w)
    ref = _shapely_cells(pts, Polygon(HARBOUR))
    for cell, rc in zip(cells, ref):
        assert Polygon(cell.vertices).symmetric_difference(rc).area < 1e-12
    nb = [sorted({int(l) for l in c.labels if l >= 0}) for c in cells]
    assert nb[0] == [1] and nb[5] == [4, 6] and nb[11] == [10]


@pytest.mark.parametrize("impl", IMPLS, ids=["reference", "vectorized"])
def test_corner_touching_neighbours_excluded(impl):
    """Four generators symmetric about a point: diagonal cells meet at one point only."""
    sq = Workspace([(0, 0), (1, 0), (1, 1), (0, 1)])
    pts = np.array([[0.25, 0.25], [0.75, 0.25], [0.75, 0.75], [0.25, 0.75]])
    nb = [sorted({int(l) for l in c.labels if l >= 0}) for c in impl(pts, sq)]
    assert nb == [[1, 3], [0, 2], [1, 3], [0, 2]]
    # same with Delaunay (n > 8): a regular grid
    g = np.stack(np.meshgrid(np.linspace(0.1, 0.9, 4), np.linspace(0.1, 0.9, 4)), -1).reshape(-1, 2)
    cells = impl(g, sq)
    for i, c in enumerate(cells):
        for j in c.labels[c.labels >= 0]:
            assert np.isclose(np.linalg.norm(g[i] - g[j]), 0.8 / 3)


@pytest.mark.parametrize("impl", IMPLS, ids=["reference", "vectorized"])
def test_coincident_and_bad_generators(impl):
    w = Workspace(HARBOUR)
    with pytest.raises(ValueError, match="coincident"):
        impl(np.array([[1.0, 1.0], [2.0, 2.0], [1.0, 1.0]]), w)
    many = np.random.default_rng(0).uniform(0.5, 2.5, (100, 2))
    many[57] = many[3]
    with pytest.raises(ValueError, match="coincident"):
        impl(many, w)
    with pytest.raises(ValueError, match="finite"):
        impl(np.array([[np.nan, 1.0]]), w)
    with pytest.raises(ValueError, match="shape"):
        impl(np.zeros((3, 3)), w)
