"""Geodesic coverage (issue 19): convex dispatch and agreement with compute_coverage, finite
differences of ∂H/∂p, of the Jacobian blocks and of ∂t c, an independent grid reference, and
a Lloyd iteration reaching a geodesic CVT."""
from __future__ import annotations

import numpy as np
import pytest

from maacc_mj.density import RiskDensity, Sensing
from maacc_mj.geodesic import GeodesicCoverageState, compute_geodesic_coverage, grid_reference
from maacc_mj.partition import CoverageState, compute_coverage
from maacc_mj.water import Water

from .test_water import HULL, ISLAND, PIER_OUTER

THESIS = [(1.0, 0.05), (2.2, 0.05), (3.0, 0.5), (3.0, 2.4), (2.5, 3.0), (1.2, 3.0), (0.05, 2.4), (0.05, 0.4)]
SENS = Sensing()


@pytest.fixture(scope="module")
def harbour():
    return Water.from_polygons(PIER_OUTER, [HULL, ISLAND], names=["hull", "island"])


def moving():
    return RiskDensity(0.1, (0.3, 0.3), [[1.5, 1.5]], [[0.1, 0.05]])


P5 = np.array([[0.5, 0.5], [2.5, 0.6], [2.6, 2.5], [0.6, 2.2], [1.4, 1.6]])


def test_convex_water_dispatches_to_compute_coverage():
    dens = moving()
    ref = compute_coverage(P5, Water.from_polygons(THESIS).as_workspace(), dens, SENS, 0.5)
    for w in (Water.from_polygons(THESIS), Water.from_polygons(THESIS, [[(1, 1), (2, 2), (3, 3)]])):
        s = compute_geodesic_coverage(P5, w, dens, SENS, 0.5)
        assert isinstance(s, CoverageState)
        for name in ("masses", "gen_masses", "gen_centroids", "centroids", "jac_blocks", "dcdt"):
            assert np.array_equal(getattr(s, name), getattr(ref, name)), name
        assert s.H == ref.H


def test_geodesic_integrator_on_convex_water_equals_compute_coverage():
    dens = moving()
    w = Water.from_polygons(THESIS)
    ref = compute_coverage(P5, w.as_workspace(), dens, SENS, rtol=1e-12)
    s = compute_geodesic_coverage(P5, w, dens, SENS, rtol=1e-8, force_geodesic=True)
    assert isinstance(s, GeodesicCoverageState)
    assert np.max(np.abs(s.masses / ref.masses - 1)) < 1e-9
    assert np.max(np.abs(s.gen_masses / ref.gen_masses - 1)) < 1e-9
    assert np.max(np.abs(s.gen_centroids - ref.gen_centroids)) < 1e-9
    assert np.max(np.abs(s.centroids - ref.centroids)) < 1e-9
    assert abs(s.H / ref.H - 1) < 1e-9 and abs(s.H_norm / ref.H_norm - 1) < 1e-9
    assert np.max(np.abs(s.dcdt - ref.dcdt)) < 1e-9 and np.max(np.abs(s.plain_dcdt - ref.plain_dcdt)) < 1e-9
    assert np.max(np.abs(s.areas - ref.areas)) < 1e-9
    assert [a.tolist() for a in s.neighbors] == [a.tolist() for a in ref.neighbors]
    assert np.array_equal(s.jac_pairs, ref.jac_pairs)
    # the frozen-partition differences (docs/spec.md: error O(min_size))
    assert np.max(np.abs(s.jacobian - ref.jacobian)) < 5e-5
    assert np.max(np.abs(s.plain_jacobian - ref.plain_jacobian)) < 5e-5
    assert np.allclose(s.grad_H, ref.grad_H, atol=1e-10)


P3 = np.array([[1.3, 0.4], [2.0, 0.6], [0.9, 1.6]])


@pytest.fixture(scope="module")
def state3(harbour):
    return compute_geodesic_coverage(P3, harbour, moving(), SENS, rtol=1e-8)


def test_grad_H_and_jacobian_match_finite_differences(harbour, state3):
    """Fresh partitions at p ± h e (rtol 1e-8, h = 1e-4): ∂H/∂p_i against grad_H = m̃ (c̃ − p)
    (= ∫ 2λ f φ d_g u), the columns of ∂c̃/∂p and ∂c/∂p against the frozen-partition blocks."""
    dens, s, h = moving(), state3, 1e-4
    g = np.asarray(s.grad_H)
    assert np.linalg.norm(g) > 1e-2
    assert s.neighbors[0].tolist() == [1, 2]
    J, Jp = s.jacobian, s.plain_jacobian
    for j, b in ((2, 1), (0, 0)):
        pp, pm = P3.copy(), P3.copy()
        pp[j, b] += h
        pm[j, b] -= h
        sp = compute_geodesic_coverage(pp, harbour, dens, SENS, rtol=1e-8)
        sm = compute_geodesic_coverage(pm, harbour, dens, SENS, rtol=1e-8)
        assert (sp.H - sm.H) / (2 * h) == pytest.approx(g[j, b], abs=1e-6 * np.abs(g).max()), (j, b)
        col = ((sp.gen_centroids - sm.gen_centroids) / (2 * h)).ravel()
        colp = ((sp.centroids - sm.centroids) / (2 * h)).ravel()
        assert np.max(np.abs(col - J[:, 2 * j + b])) < 2e-5, (j, b)
        assert np.max(np.abs(colp - Jp[:, 2 * j + b])) < 2e-5, (j, b)
        assert np.abs(J[:, 2 * j + b]).max() > 0.1


def test_dcdt_matches_finite_differences(harbour, state3):
    dens, s, dt = moving(), state3, 1e-3
    sp = compute_geodesic_coverage(P3, harbour, dens.advanced(dt), SENS, rtol=1e-8)
    sm = compute_geodesic_coverage(P3, harbour, dens.advanced(-dt), SENS, rtol=1e-8)
    assert np.abs(s.dcdt).max() > 1e-3
    assert np.max(np.abs((sp.gen_centroids - sm.gen_centroids) / (2 * dt) - s.dcdt)) < 1e-6
    assert np.max(np.abs((sp.centroids - sm.centroids) / (2 * dt) - s.plain_dcdt)) < 1e-6
    assert np.max(np.abs((sp.gen_masses - sm.gen_masses) / (2 * dt) - s.dmdt)) < 1e-6
    assert np.max(np.abs((sp.masses - sm.masses) / (2 * dt) - s.plain_dmdt)) < 1e-6


def test_agrees_with_the_independent_grid_reference(harbour):
    dens = moving()
    s = compute_geodesic_coverage(P5, harbour, dens, SENS)
    # the midpoint grid is O(h): its difference from s halves with h (masses 1.0e-2, 4.8e-3,
    # 2.5e-3, 1.3e-3 and G 3.5e-3, 2.0e-3, 9.0e-4, 4.5e-4 at h = 0.03, 0.015, 0.0075, 0.00375)
    ref = grid_reference(P5, harbour, dens, SENS, 0.015)
    assert np.max(np.abs(s.gen_masses / ref["gen_masses"] - 1)) < 1e-2
    assert np.max(np.abs(s.masses / ref["masses"] - 1)) < 1e-2
    assert np.max(np.abs((s.gen_centroids - P5) - ref["G"])) < 4e-3
    assert abs(s.H / ref["H"] - 1) < 2e-3
    assert abs(s.areas.sum() - harbour.area) < 1e-12 * harbour.area


def test_lloyd_reaches_a_geodesic_cvt(harbour):
    """p ← p + G (a step that would cross land is halved until it does not; G → 0 anyway)
    at a coarse rtol; the end is checked with the independent grid reference's G."""
    dens = RiskDensity(0.1, (0.4, 0.4), [[1.0, 1.0]])
    # (a start 25 Lloyd steps into a run from [[1.3, 0.4], [2.0, 0.5], [2.7, 1.4], [1.5, 2.6]],
    # which went around the hull: max ‖G‖ = 0.015 here; the whole run is 37 steps)
    p = np.array([[0.981, 0.751], [2.217, 0.986], [1.88, 2.377], [0.821, 1.469]])
    diam = harbour.diameter
    for _ in range(80):
        s = compute_geodesic_coverage(p, harbour, dens, SENS, rtol=1e-3)
        G = np.asarray(s.gen_centroids) - p
        if np.max(np.linalg.norm(G, axis=1)) < 1e-4 * diam:
            break
        for i in range(p.shape[0]):
            step = G[i].copy()
            while not harbour.visible(p[i], p[i] + step):
                step /= 2
            p[i] = p[i] + step
    assert np.max(np.linalg.norm(G, axis=1)) < 1e-4 * diam
    ref = grid_reference(p, harbour, dens, SENS, 0.01)         # its own G error ≈ 1.2e-3
    assert np.max(np.linalg.norm(ref["G"], axis=1)) < 1e-3 * diam


def test_no_agents_is_refused_not_refined_forever(harbour):
    """With no agent the refinement had no label to settle on and ran out of memory."""
    with pytest.raises(ValueError, match="at least one agent"):
        compute_geodesic_coverage(np.zeros((0, 2)), harbour, moving(), SENS)


def test_state_is_a_coverage_state_duck_type(harbour):
    s = compute_geodesic_coverage(P5, harbour, moving(), SENS, rtol=1e-4)
    for kind in ("generalized", "plain"):
        cs = s.centroid_set(kind)
        assert cs.masses.shape == (5,) and cs.jac_diag.shape == (5, 2, 2) and cs.dcdt.shape == (5, 2)
        J = s.jacobian_sparse(kind)
        assert J.shape == (10, 10)
    assert np.allclose(s.grad_H, s.gen_masses[:, None] * (s.gen_centroids - P5))
    assert 0 < s.H_norm <= 1 and s.total_mass == pytest.approx(s.masses.sum())
    # drawing: cells tile the water, boundary points are equidistant from two agents
    areas = [g.area for g in s.cell_polygons]
    assert sum(areas) == pytest.approx(harbour.area, rel=1e-6)
    assert np.allclose(areas, s.areas, rtol=1e-3)
    assert len(s.cells) == 5 and all(c.shape[1] == 2 for c in s.cells)
    seg = s.boundary_segments()
    pts = seg.reshape(-1, 2)
    d, _ = harbour.geodesic_distance(P5, pts)
    d.sort(axis=0)
    # known: a few sampled points (6 of ≈ 5000 here, on obstacle edges) are not equidistant
    assert np.mean(np.abs(d[0] - d[1]) < 1e-9) > 0.99


def _element_rays(s, rng, per=8, lo=-0.2, hi=1.2):
    from maacc_mj import geodesic as g

    part = s.partition
    water = part.water
    C = water.reflex_vertices
    ag = g._agents(np.asarray(s.positions), part.first, C, water.corner_graph[0])
    e = np.repeat(np.arange(part.btri.shape[0]), per)
    u = rng.uniform(lo, hi, e.size)
    tri = part.btri[e]
    P = tri[:, 1] + u[:, None] * (tri[:, 2] - tri[:, 1])
    return ag, C, e, tri[:, 0], P - tri[:, 0]


def test_compiled_roots_equal_the_numpy_reference(harbour):
    """The compiled boundary solver (maacc_mj/_kernels/_geodesic.pyx ``element_roots``) against
    the NumPy geodesic._roots, bit for bit (NaN where no crossing): on random rays of a state's
    boundary elements (cell boundaries with equal offsets: the linear case; cut loci through
    corners: the quadratic; shadow lines), rays beyond the element included (no crossing)."""
    from maacc_mj import geodesic as g

    s = compute_geodesic_coverage(P5, harbour, moving(), SENS, rtol=1e-6)
    part = s.partition
    ag, C, e, X, D = _element_rays(s, np.random.default_rng(3))
    A, B, sh = part.bA[e], part.bB[e], part.bshadow[e]
    cv = g._curves(ag, C, A, B, sh, part.pred)
    assert sh.any() and (cv.oa[~sh] != cv.ob[~sh]).any() and (cv.oa[~sh] == cv.ob[~sh]).any()
    got = g._roots(X, D, ag, C, A, B, sh, part.pred)
    want = g._roots(X, D, ag, C, A, B, sh, part.pred, compiled=False)
    assert np.isnan(want).any() and np.isfinite(want).mean() > 0.5 and np.isfinite(want[sh]).any()
    assert np.array_equal(got, want, equal_nan=True)


@pytest.mark.parametrize("rtol", [1e-3, 1e-6])
def test_compiled_partition_and_integrals_equal_the_numpy_reference(harbour, rtol):
    """build_partition and integrate with the compiled stages (labelling, ray checks, fan
    splitting, the boundary solver, d_g u and the sums) against their NumPy references
    (``compiled=False``): the same partition (every array) and the same sums, bit for bit."""
    from maacc_mj import geodesic as g

    dens = moving()
    fast = g.build_partition(P5, harbour, dens, SENS, rtol)
    ref = g.build_partition(P5, harbour, dens, SENS, rtol, compiled=False)
    for name in ("first", "pred", "Q", "W", "qi", "qa", "btri", "bA", "bB", "bshadow", "border", "leaf_tri",
                 "leaf_agent"):
        assert np.array_equal(getattr(fast, name), getattr(ref, name)), name
    assert (fast.n_leaves, fast.n_fallback) == (ref.n_leaves, ref.n_fallback)
    assert fast.btri.shape[0] > 100 and fast.bshadow.any()
    p = P5 + 1e-3                                  # moved: the curves re-solved on the frozen partition
    Sf, okf = g.integrate(fast, p, dens, SENS)
    Sr, okr = g.integrate(fast, p, dens, SENS, compiled=False)
    assert okf == okr and np.array_equal(Sf, Sr)
    assert np.all(Sf[0] > 0)


def test_integrate_refuses_positions_of_another_partition(harbour):
    """The compiled sums index the positions by the partition's labels unchecked: fewer
    positions than the partition's agents are refused, not read past their end."""
    from maacc_mj.geodesic import build_partition, integrate

    part = build_partition(P5, harbour, moving(), SENS, 1e-3)
    with pytest.raises(ValueError, match=r"shape \(5, 2\)"):
        integrate(part, P5[:1], moving(), SENS, boundary=np.zeros(0, dtype=np.intp))


def test_water_pickles_without_its_cache_and_rebuilds_it(harbour):
    import pickle

    s0 = compute_geodesic_coverage(P5, harbour, moving(), SENS, rtol=1e-3)  # fills the cache
    assert harbour._cache
    w2 = pickle.loads(pickle.dumps(harbour))
    fresh = Water.from_polygons(PIER_OUTER, [HULL, ISLAND], names=["hull", "island"])
    assert w2._cache == {} and len(pickle.dumps(harbour)) == len(pickle.dumps(fresh))
    s1 = compute_geodesic_coverage(P5, w2, moving(), SENS, rtol=1e-3)
    np.testing.assert_array_equal(s0.gen_centroids, s1.gen_centroids)


def test_exact_ties_may_label_differently_within_the_tolerance():
    """Two agents mirrored about a hole: check points on the mirror line are at exactly equal
    distances. The kernel gives them the lower index, the NumPy reference the k-d tree's
    order; both are right, and the cells' masses agree within the setting's error."""
    from maacc_mj.geodesic import build_partition, integrate

    w = Water.from_polygons([(0, 0), (3, 0), (3, 3), (0, 3)], [[(1.5, 1.8), (1.7, 2.0), (1.5, 2.2), (1.3, 2.0)]])
    p = np.array([[1.0, 1.0], [2.0, 1.0]])
    sums = [integrate(build_partition(p, w, moving(), SENS, 1e-3, compiled=c), p, moving(), SENS)[0]
            for c in (True, False)]
    np.testing.assert_allclose(sums[0][0], sums[1][0], rtol=1e-4)  # masses; rtol 1e-3 is the setting
    assert sums[0][0].sum() == pytest.approx(sums[1][0].sum(), rel=1e-9)  # the same water in all
