"""Water (issue 19): validation, visibility and exact geodesic distance against hand-computed
shortest paths and an independent brute-force reference."""
from __future__ import annotations

import math

import numpy as np
import pytest

from maacc_mj.geodesic import brute_force_distance
from maacc_mj.water import Water

SQUARE = [(0, 0), (10, 0), (10, 10), (0, 10)]
#: a wall at x ∈ [4.9, 5.1] from the bottom to y = 4 and from the top down to y = 6 (gap 4..6)
WALL = [(0, 0), (4.9, 0), (4.9, 4), (5.1, 4), (5.1, 0), (10, 0), (10, 10), (5.1, 10), (5.1, 6),
        (4.9, 6), (4.9, 10), (0, 10)]
L_SHAPE = [(0, 0), (10, 0), (10, 4), (4, 4), (4, 10), (0, 10)]
#: the thesis harbour with a pier from the south quay and a moored hull
PIER_OUTER = [(1.0, 0.05), (1.6, 0.05), (1.6, 1.2), (1.7, 1.2), (1.7, 0.05), (2.2, 0.05), (3.0, 0.5),
              (3.0, 2.4), (2.5, 3.0), (1.2, 3.0), (0.05, 2.4), (0.05, 0.4)]
HULL = [(0.6, 1.9), (1.2, 1.9), (1.25, 2.0), (1.2, 2.1), (0.6, 2.1)]
ISLAND = [(2.2, 1.8), (2.5, 1.8), (2.5, 2.1), (2.2, 2.1)]


def _signed(v):
    return 0.5 * float(np.sum(v[:, 0] * np.roll(v[:, 1], -1) - np.roll(v[:, 0], -1) * v[:, 1]))


def test_validation_names_the_culprit_and_where():
    with pytest.raises(ValueError, match="water boundary is self-intersecting"):
        Water.from_polygons([(0, 0), (1, 1), (1, 0), (0, 1)])
    with pytest.raises(ValueError, match="obstacle 'bowtie' is self-intersecting"):
        Water.from_polygons(SQUARE, [[(2, 2), (4, 4), (4, 2), (2, 4)]], names=["bowtie"])
    with pytest.raises(ValueError, match=r"'ship' is not inside the water: e\.g\. its point \(1[01]"):
        Water.from_polygons(SQUARE, [[(9, 4), (11, 4), (11, 6), (9, 6)]], names=["ship"])
    with pytest.raises(ValueError, match=r"'quay' touches the water boundary at \(10, "):
        Water.from_polygons(SQUARE, [[(8, 4), (10, 4), (10, 6), (8, 6)]], names=["quay"])
    with pytest.raises(ValueError, match=r"'b' overlaps 'a' at \("):
        Water.from_polygons(SQUARE, [[(2, 2), (5, 2), (5, 5), (2, 5)], [(4, 4), (6, 4), (6, 6), (4, 6)]],
                            names=["a", "b"])
    with pytest.raises(ValueError, match=r"obstacle 1 touches 'a' at \(5, "):
        Water.from_polygons(SQUARE, [[(2, 2), (5, 2), (5, 5), (2, 5)], [(5, 3), (6, 3), (6, 4), (5, 4)]],
                            names=["a", None])
    with pytest.raises(ValueError, match="fewer than 3"):
        Water.from_polygons([(0, 0), (1, 1)])


def test_zero_area_obstacle_is_dropped_and_orientation_is_stored():
    w = Water.from_polygons(SQUARE[::-1], [[(2, 2), (3, 3), (4, 4)], [(5, 5), (5, 5), (5, 5)]])
    assert w.holes == () and w.is_convex and w.area == pytest.approx(100.0)
    w2 = Water.from_polygons(SQUARE, [[(2, 2), (2, 4), (4, 4), (4, 2)]])    # CW given
    w3 = Water.from_polygons(SQUARE, [[(2, 2), (4, 2), (4, 4), (2, 4)]])    # CCW given
    assert _signed(w2.holes[0]) < 0 and _signed(w3.holes[0]) < 0 and _signed(w2.outer) > 0
    assert w2.area == pytest.approx(96.0)
    # water on the left of every edge: the left normal of each edge's midpoint points into water
    e = w2.edges()
    mid = e.mean(axis=1)
    d = e[:, 1] - e[:, 0]
    left = mid + 1e-3 * np.stack([-d[:, 1], d[:, 0]], 1) / np.hypot(d[:, 0], d[:, 1])[:, None]
    assert w2.contains(left).all()
    assert not w2.is_convex and not Water.from_polygons(L_SHAPE).is_convex
    with pytest.raises(ValueError, match="not convex"):
        w2.as_workspace()


def test_contains_clearance_reflex():
    w = Water.from_polygons(SQUARE, [[(2, 2), (4, 2), (4, 4), (2, 4)]], names=["rock"])
    assert w.contains([[1, 1], [3, 3], [4, 3], [11, 1]]).tolist() == [True, False, True, False]
    assert w.clearance([[1, 3], [3, 5]]) == pytest.approx([1.0, 1.0])
    assert {tuple(v) for v in w.reflex_vertices.tolist()} == {(2, 2), (4, 2), (4, 4), (2, 4)}
    L = Water.from_polygons(L_SHAPE)
    assert L.reflex_vertices.tolist() == [[4.0, 4.0]]
    assert L.diameter == pytest.approx(math.hypot(10, 10))


def test_wall_with_a_gap():
    w = Water.from_polygons(WALL)
    assert not w.visible([2, 2], [8, 2]) and w.visible([2, 5], [8, 5])
    assert w.visible([4.9, 2], [4.9, 3.5])                      # along the wall's face: water
    assert w.visible([[2, 5], [2, 2]], [[8, 5], [8, 2]]).tolist() == [True, False]
    d, u = w.geodesic_distance([[2, 2]], [[8, 2], [8, 5]])
    leg = math.hypot(2.9, 2.0)
    assert d[0, 0] == pytest.approx(2 * leg + 0.2, rel=1e-12)
    # over the wall's top corner (4.9, 4), then straight through the gap
    assert d[0, 1] == pytest.approx(leg + math.hypot(3.1, 1.0), rel=1e-12)
    assert u[0, 0] == pytest.approx(np.array([2.9, 2.0]) / leg)
    path = w.shortest_path([2, 2], [8, 2])
    assert path.tolist() == [[2, 2], [4.9, 4], [5.1, 4], [8, 2]]


def test_l_shape_island_and_pier():
    L = Water.from_polygons(L_SHAPE)
    d, u = L.geodesic_distance([[8, 2]], [[2, 8], [9, 3]])
    assert d[0] == pytest.approx([math.hypot(4, 2) + math.hypot(2, 4), math.hypot(1, 1)], rel=1e-12)
    assert u[0, 0] == pytest.approx(np.array([-4, 2]) / math.hypot(4, 2))
    isl = Water.from_polygons(SQUARE, [[(4, 2), (6, 2), (6, 8), (4, 8)]])
    d, _ = isl.geodesic_distance([[1, 5]], [[9, 5]])
    assert d[0, 0] == pytest.approx(2 * math.hypot(3, 3) + 2, rel=1e-12)
    pier = Water.from_polygons(PIER_OUTER, [HULL])
    # from one side of the pier to the other: around its head (1.6, 1.2) – (1.7, 1.2)
    d, _ = pier.geodesic_distance([[1.4, 0.3]], [[1.9, 0.3]])
    assert d[0, 0] == pytest.approx(math.hypot(0.2, 0.9) + 0.1 + math.hypot(0.2, 0.9), rel=1e-12)


@pytest.mark.parametrize("holes", [[HULL], [HULL, ISLAND]])
def test_geodesic_distance_matches_brute_force(holes):
    w = Water.from_polygons(PIER_OUTER, holes)
    rng = np.random.default_rng(3)
    pts = rng.uniform([0.05, 0.05], [3.0, 3.0], (600, 2))
    pts = pts[w.contains(pts)]
    src = pts[:4]
    Q = pts[4:]
    d, u = w.geodesic_distance(src, Q)
    dref, duref = brute_force_distance(w, src, Q)
    assert np.all(np.isfinite(d))
    assert np.max(np.abs(d - dref)) < 1e-9
    assert np.max(np.abs(d[..., None] * u - duref)) < 1e-9
    # symmetric, and at least the Euclidean distance
    d2, _ = w.geodesic_distance(Q[:3], src)
    assert np.allclose(d2, d[:, :3].T, atol=1e-12)
    assert np.all(d >= np.hypot(Q[None, :, 0] - src[:, None, 0], Q[None, :, 1] - src[:, None, 1]) - 1e-12)


@pytest.mark.parametrize("n_sources", [1, 4, 20])
def test_nearest_labels_and_star_set_equal_the_per_source_computation(n_sources):
    """The partition's labelling (k-d tree candidates, corner visibility only where a source is
    not seen directly, all (point, star) pairs in one call) against label_points (every source,
    every corner, star by star): the same nearest distance, agent and anchor; and the
    concatenated star set against Water.star_contains, pair by pair, for agents' and corners'
    stars (n_sources = 20 > the 8 k-d tree candidates: the ball query is used)."""
    from maacc_mj.water import StarSet, label_points, nearest_labels, stars_contain

    w = Water.from_polygons(PIER_OUTER, [HULL, ISLAND])
    rng = np.random.default_rng(5)
    pts = rng.uniform([0.05, 0.05], [3.0, 3.0], (6000, 2))
    pts = pts[w.contains(pts)]
    src, Q = pts[:n_sources], pts[n_sources:]
    S = w.sources(src)
    stars = [w.star(p) for p in src]
    agent, anchor, d = nearest_labels(w, S, Q, stars, chunk=1000)
    ref = label_points(w, S, Q, all_sources=True, stars=stars)
    m = np.arange(Q.shape[0])
    assert np.array_equal(d, ref.dist.min(axis=0))
    assert np.array_equal(agent, ref.agent)
    assert np.array_equal(anchor, ref.anchor[agent, m])
    for group in (stars, list(w.corner_stars)):
        ss = StarSet.of(group)
        sid = rng.integers(0, len(group), Q.shape[0])
        got = stars_contain(ss, sid, Q, w.tol)
        want = np.array([w.star_contains(group[s], Q[t:t + 1])[0] for t, s in enumerate(sid.tolist())])
        assert np.array_equal(got, want)


@pytest.mark.parametrize("n_sources", [1, 4, 20])
def test_compiled_labelling_equals_the_numpy_reference(n_sources):
    """The compiled kernel of the partition's labelling (maacc_mj/_kernels/_geodesic.pyx)
    against water.nearest_labels, bit for bit: agent, anchor and distance of points in the water
    and on land (unreachable: inf), for one source, a few, and more than the k-d tree's 8."""
    from maacc_mj.water import StarSet, nearest_labels, nearest_labels_compiled

    w = Water.from_polygons(PIER_OUTER, [HULL, ISLAND])
    rng = np.random.default_rng(7)
    pts = rng.uniform([0.05, 0.05], [3.0, 3.0], (6000, 2))
    src = pts[w.contains(pts)][:n_sources]
    Q = rng.uniform([0.0, 0.0], [3.0, 3.0], (20000, 2))
    S = w.sources(src)
    ss = StarSet.of([w.star(p) for p in src])
    want = nearest_labels(w, S, Q, ss)
    got = nearest_labels_compiled(w, S, Q, ss)
    assert (~np.isfinite(want[2])).any() and np.isfinite(want[2]).any()
    for g, r in zip(got, want):
        assert np.array_equal(g, r)


def test_compiled_ray_casting_equals_the_numpy_reference():
    """The stars' ray casting (compiled Water._ray_hits) against its NumPy reference, bit for
    bit: rays from water points and from corners (their two edges excluded), every direction."""
    w = Water.from_polygons(PIER_OUTER, [HULL, ISLAND])
    rng = np.random.default_rng(11)
    th = rng.uniform(0, 2 * np.pi, 500)
    dirs = np.stack([np.cos(th), np.sin(th)], 1)
    prev, nxt = w._incident
    for src, excl in [(np.array([1.3, 0.4]), None), (np.array([0.6, 2.4]), None),
                      (w.vertices[3], np.array([prev[3], nxt[3]]))]:
        got, want = w._ray_hits(src, dirs, excl), w._ray_hits_reference(src, dirs, excl)
        assert np.isfinite(want).mean() > 0.5
        assert np.array_equal(got, want)


def test_compiled_labelling_refuses_stars_that_do_not_match_the_sources():
    """The kernel reads star j of source j unchecked (a segmentation fault before): a star set
    of another size is refused."""
    from maacc_mj.water import StarSet, nearest_labels_compiled

    w = Water.from_polygons(PIER_OUTER, [HULL, ISLAND])
    src = np.array([[0.5, 0.5], [2.5, 0.6], [2.6, 2.5], [0.6, 2.2]])
    S = w.sources(src)
    few = StarSet.of([w.star(x) for x in src[:2]])
    with pytest.raises(ValueError, match="one star per source"):
        nearest_labels_compiled(w, S, np.array([[1.0, 1.0]]), few)
