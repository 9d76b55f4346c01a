"""Coverage state: integrals, Jacobians, time derivatives, H (SPEC §2–3, §7 checks 2–6)."""
from __future__ import annotations

import dataclasses

import numpy as np
import pytest

from maacc_mj.density import RiskDensity, Sensing
from maacc_mj.geometry import Workspace
from maacc_mj.partition import DEFAULT_RTOL, TIGHT_RTOL, CoverageState, compute_coverage, coverage_errors
from maacc_mj.quadrature import triangle_quadrature

HARBOUR = [(1.0, 0.05), (2.2, 0.05), (3.0, 0.5), (3.0, 2.4), (2.5, 3.0), (1.2, 3.0), (0.05, 2.4), (0.05, 0.4)]
AGENTS = np.array([(0.20, 2.20), (0.80, 1.78), (0.70, 1.35), (0.50, 0.93), (0.30, 0.50)])
W = Workspace(HARBOUR)
V1 = np.array([-1.0, -1.0]) / np.sqrt(2) * 0.01
THESIS_DENSITY = RiskDensity(0.05, (0.4, 0.5), [(2.2, 3.0)], [V1])
# three targets; velocities larger than the thesis's so that ∂t terms are well above round-off
DENSITY3 = RiskDensity(
    0.05, (0.4, 0.5), [(1.1, 0.1), (0.2, 2.4), (2.2, 3.0)],
    np.array([(1.0, 1.0), (1.0, -1.0), (-1.0, -1.0)]) / np.sqrt(2) * 0.3)
SENS = Sensing(1.0, 0.5)


def tight(*args, **kw) -> CoverageState:
    """compute_coverage at TIGHT_RTOL: what finite differences (error ε → ε / h) need."""
    return compute_coverage(*args, rtol=TIGHT_RTOL, **kw)


def _random_agents(seed: int, n: int) -> np.ndarray:
    rng = np.random.default_rng(seed)
    pts = rng.uniform(0.05, 3.0, size=(10 * n, 2))
    return pts[W.contains(pts, tol=-0.05)][:n]


CONFIGS = [
    ("thesis-start", AGENTS, THESIS_DENSITY),
    ("thesis-start-3", AGENTS, DENSITY3),
    ("n2", _random_agents(11, 2), DENSITY3),
    ("n7", _random_agents(12, 7), DENSITY3),
    ("n12", _random_agents(13, 12), DENSITY3),  # n > 8: Delaunay candidates
]


def _fan(cell: np.ndarray) -> np.ndarray:
    k = len(cell)
    return np.stack([np.repeat(cell[:1], k - 2, 0), cell[1:-1], cell[2:]], axis=1)


def _integrate(poly: np.ndarray, fn, h=0.05, order=8) -> np.ndarray:
    """Independent fine quadrature of fn(q) (P, K) over one convex polygon."""
    q, w, _ = triangle_quadrature(_fan(poly), h, order)
    return np.einsum("p,pk->k", w, fn(q))


# ---------------------------------------------------------------------- check 2
def test_unit_square_uniform_centroid():
    sq = Workspace([(0, 0), (1, 0), (1, 1), (0, 1)])
    s = compute_coverage(np.array([[0.5, 0.5]]), sq, RiskDensity(1.0, (0.4, 0.5)))
    np.testing.assert_allclose(s.centroids, [[0.5, 0.5]], atol=1e-14)
    np.testing.assert_allclose(s.gen_centroids, [[0.5, 0.5]], atol=1e-14)
    assert s.masses[0] == pytest.approx(1.0, abs=1e-14)
    # four agents at the quarter points: each cell a quarter square with its centroid on the agent
    p4 = np.array([[0.25, 0.25], [0.75, 0.25], [0.75, 0.75], [0.25, 0.75]])
    s4 = compute_coverage(p4, sq, RiskDensity(1.0, (0.4, 0.5)))
    np.testing.assert_allclose(s4.centroids, p4, atol=1e-14)
    np.testing.assert_allclose(s4.masses, 0.25, atol=1e-14)


def test_harbour_uniform_area_centroid():
    s = compute_coverage(np.array([[1.0, 1.0]]), W, RiskDensity(1.0, (0.4, 0.5)))
    assert abs(s.masses[0] - 7.86125) < 1e-12
    np.testing.assert_allclose(s.centroids[0], [1.544774, 1.503782], atol=5e-7)
    np.testing.assert_allclose(s.centroids[0], W.centroid, atol=1e-12)


@pytest.mark.slow  # brute-force reference integrals
@pytest.mark.parametrize("n, seed", [(5, 0), (50, 1), (300, 2)])
def test_partition_sums(n, seed):
    p = _random_agents(seed, n)
    s = tight(p, W, DENSITY3)
    assert abs(s.areas.sum() - W.area) < 1e-10
    whole = _integrate(W.vertices, lambda q: DENSITY3.phi(q)[:, None], h=0.02, order=10)[0]
    assert abs(s.masses.sum() - whole) < 1e-10
    assert abs(s.total_mass - whole) < 1e-10


@pytest.mark.slow  # brute-force reference integrals
def test_H_equals_direct_integral_and_norm():
    for _, p, d in CONFIGS:
        s = tight(p, W, d, SENS)
        direct = sum(
            _integrate(c, lambda q, pi=pi, d=d: (SENS.f(np.sum((q - pi) ** 2, 1)) * d.phi(q))[:, None])[0]
            for c, pi in zip(s.cells, p))
        assert abs(s.H - direct) < 1e-10
        assert 0 < s.H_norm <= 1
        assert s.H_norm == pytest.approx(s.H / (SENS.mu * s.total_mass), rel=1e-15)
        # plain moments against the independent integration as well
        for i, c in enumerate(s.cells):
            m, mx, my = _integrate(c, lambda q, d=d: d.phi(q)[:, None] * np.c_[np.ones(len(q)), q])
            assert abs(s.masses[i] - m) < 1e-11
            np.testing.assert_allclose(s.centroids[i], [mx / m, my / m], atol=1e-10)


SQUARE = Workspace([(0.0, 0.0), (1000.0, 0.0), (1000.0, 1000.0), (0.0, 1000.0)])


def harbour_case(seed: int, n: int):
    """n agents in the harbour, 3 targets at random, moving at 0.3 m/s; fixed fine reference rule."""
    rng = np.random.default_rng(seed)
    tp = rng.uniform(0.3, 2.7, (3, 2))
    ang = rng.uniform(0, 2 * np.pi, 3)
    dens = RiskDensity(0.05, (0.4, 0.5), tp, 0.3 * np.c_[np.cos(ang), np.sin(ang)])
    return _random_agents(100 + seed, n), W, dens, SENS, dict(h_max=0.04, order=9, edge_order=10)


def square_case(seed: int, n: int):
    """n agents in a 1000 m square, 32 targets β = 50 m at up to 2 m/s, λ = 1e-6."""
    rng = np.random.default_rng(1000 + seed)
    p = rng.uniform(5.0, 995.0, (n, 2))
    dens = RiskDensity(0.05, (50.0, 50.0), rng.uniform(0.0, 1000.0, (32, 2)),
                       rng.uniform(-2.0, 2.0, (32, 2)) / np.sqrt(2))
    return p, SQUARE, dens, Sensing(1.0, 1e-6), dict(h_max=20.0, order=10, edge_order=11)


ACCURACY_CASES = [(harbour_case, 0, 12), (harbour_case, 1, 5), (square_case, 0, 32)]


@pytest.mark.parametrize("rtol", [DEFAULT_RTOL, 1e-4, TIGHT_RTOL])
@pytest.mark.parametrize("make, seed, n", ACCURACY_CASES)
def test_accuracy_setting_holds(make, seed, n, rtol):
    """Each setting's stated accuracy (coverage_errors ≤ rtol: masses, centroids, Jacobian
    blocks, ∂t c, plain and generalized) against a converged reference (fixed fine rule,
    rtol = 1e-12) on random configurations of the harbour (3 targets) and of a 1000 m square
    (32 targets, β = 50, λ = 1e-6)."""
    p, ws, dens, sens, fine = make(seed, n)
    ref = compute_coverage(p, ws, dens, sens, rtol=1e-12, **fine)
    s = compute_coverage(p, ws, dens, sens, rtol=rtol)
    err = coverage_errors(s, ref, dens)
    assert max(err.values()) <= rtol, err
    # the check has teeth: a coarser setting is measurably worse
    if rtol < 1e-4:
        coarse = coverage_errors(compute_coverage(p, ws, dens, sens, rtol=1e-3), ref, dens)
        assert max(coarse.values()) > 10 * max(err.values())


@pytest.mark.slow  # a dozen converged references in the 1000 m square
@pytest.mark.parametrize("seed", [1, 2, 3])
def test_accuracy_setting_holds_more_configurations(seed):
    for make, n in ((harbour_case, 32), (square_case, 32), (square_case, 128)):
        p, ws, dens, sens, fine = make(seed, n)
        ref = compute_coverage(p, ws, dens, sens, rtol=1e-12, **fine)
        for rtol in (1e-3, 1e-6, 1e-8, TIGHT_RTOL):
            err = coverage_errors(compute_coverage(p, ws, dens, sens, rtol=rtol), ref, dens)
            assert max(err.values()) <= rtol, (make.__name__, n, rtol, err)


def test_default_setting_is_the_documented_one():
    from maacc_mj import partition as pt
    from maacc_mj.scenario import SimSpec

    assert pt.DEFAULT_RTOL == 1e-6 and pt.TIGHT_RTOL == 1e-10
    assert SimSpec(duration=1.0).partition_rtol == pt.DEFAULT_RTOL


@pytest.mark.parametrize("bad", [0.0, -1e-6, 1e-13, 0.1, float("nan"), "x"])
def test_bad_rtol_is_refused(bad):
    with pytest.raises(ValueError, match="rtol"):
        compute_coverage(AGENTS, W, DENSITY3, rtol=bad)


def test_fixed_rule_overrides_still_apply():
    """h_max / order / edge_order give the fixed rule whatever rtol is (rtol then only sets the
    density cut-off, which is far below the rule's error here)."""
    from maacc_mj import partition as pt

    cells = pt.partition_cells(AGENTS, W)
    q = pt.area_quadrature(pt.fan_triangles(cells), DENSITY3, SENS, h_max=0.3, order=4, rtol=1e-3)
    assert {g.points_per_triangle % 16 for g in q.groups} == {0}
    a = compute_coverage(AGENTS, W, DENSITY3, SENS, h_max=0.1, order=6, edge_order=7, rtol=1e-3)
    b = compute_coverage(AGENTS, W, DENSITY3, SENS, h_max=0.1, order=6, edge_order=7, rtol=1e-10)
    np.testing.assert_allclose(a.jac_blocks, b.jac_blocks, rtol=0, atol=1e-9)


# ---------------------------------------------------------------------- check 3
def _fd_jacobians(p, d, h=1e-5):
    n = len(p)
    Jg = np.zeros((2 * n, 2 * n))
    Jp = np.zeros((2 * n, 2 * n))
    for j in range(n):
        for b in range(2):
            pp, pm = p.copy(), p.copy()
            pp[j, b] += h
            pm[j, b] -= h
            sp, sm = tight(pp, W, d), tight(pm, W, d)
            Jg[:, 2 * j + b] = ((sp.gen_centroids - sm.gen_centroids) / (2 * h)).ravel()
            Jp[:, 2 * j + b] = ((sp.centroids - sm.centroids) / (2 * h)).ravel()
    return Jg, Jp


@pytest.fixture(scope="module")
def fd_results():
    out = {}
    for name, p, d in CONFIGS:
        out[name] = (tight(p, W, d), *_fd_jacobians(p, d))
    return out


@pytest.mark.parametrize("name", [c[0] for c in CONFIGS])
def test_jacobian_blocks_vs_finite_differences(fd_results, name):
    s, Jg_fd, Jp_fd = fd_results[name]
    n = s.n
    assert np.abs(s.jacobian - Jg_fd).max() < 1e-6
    assert np.abs(s.plain_jacobian - Jp_fd).max() < 1e-6
    # the Jacobian is not trivially small: the check has teeth
    assert np.abs(Jg_fd).max() > 0.1 and np.abs(Jp_fd).max() > 0.1
    # non-neighbour blocks: exactly zero in ours, and ~0 by finite differences
    for i in range(n):
        for j in range(n):
            if i == j or j in s.neighbors[i]:
                continue
            for J, Jfd in ((s.jacobian, Jg_fd), (s.plain_jacobian, Jp_fd)):
                blk = J[2 * i:2 * i + 2, 2 * j:2 * j + 2]
                assert np.all(blk == 0.0)
                assert np.abs(Jfd[2 * i:2 * i + 2, 2 * j:2 * j + 2]).max() < 1e-8


def test_single_agent_jacobian():
    """n = 1: the cell is Ω, so the plain centroid does not move; the generalized one does (area term)."""
    p = np.array([[1.2, 1.7]])
    s = tight(p, W, DENSITY3)
    assert np.all(s.plain_jacobian == 0.0)
    Jg, _ = _fd_jacobians(p, DENSITY3)
    assert np.abs(s.jacobian - Jg).max() < 1e-6 and np.abs(Jg).max() > 0.05


def test_thesis_area_integral_form_fails(fd_results):
    """Thesis 3.18 as printed (area integrals over V_i, summed over neighbours) is wrong."""
    s, _, Jp_fd = fd_results["thesis-start"]
    p = AGENTS
    d = THESIS_DENSITY
    worst = 0.0
    for i in range(s.n):
        cell = s.cells[i]

        def fn(q, i=i):
            ph = d.phi(q)
            dq = q - p[i]
            return np.c_[ph, ph * q[:, 0], ph * q[:, 1],
                         ph * dq[:, 0], ph * dq[:, 1],
                         ph * q[:, 0] * dq[:, 0], ph * q[:, 0] * dq[:, 1],
                         ph * q[:, 1] * dq[:, 0], ph * q[:, 1] * dq[:, 1]]

        I = _integrate(cell, fn)
        m, Mq = I[0], I[1:3]
        Id, IqD = I[3:5], I[5:9].reshape(2, 2)
        blk = np.zeros((2, 2))
        for j in s.neighbors[i]:
            dij = np.linalg.norm(p[j] - p[i])
            blk += IqD / dij / m - np.outer(Mq, Id / dij) / m**2
        worst = max(worst, np.abs(blk - Jp_fd[2 * i:2 * i + 2, 2 * i:2 * i + 2]).max())
    assert worst > 1e-2  # fails the 1e-6 check by orders of magnitude


# ---------------------------------------------------------------------- check 4
@pytest.mark.parametrize("name", [c[0] for c in CONFIGS])
def test_time_derivatives_vs_finite_differences(name):
    _, p, d = next(c for c in CONFIGS if c[0] == name)
    h = 1e-4
    s = tight(p, W, d)
    sp = tight(p, W, d.advanced(h), t=h)
    sm = tight(p, W, d.advanced(-h), t=-h)
    for an, fd in [(s.dcdt, (sp.gen_centroids - sm.gen_centroids) / (2 * h)),
                   (s.dmdt, (sp.gen_masses - sm.gen_masses) / (2 * h)),
                   (s.plain_dcdt, (sp.centroids - sm.centroids) / (2 * h)),
                   (s.plain_dmdt, (sp.masses - sm.masses) / (2 * h))]:
        assert np.abs(an - fd).max() < 1e-8
        assert np.abs(fd).max() > 1e-4 or d is THESIS_DENSITY
    assert sp.t == h


@pytest.mark.parametrize("name", [c[0] for c in CONFIGS])
def test_grad_H_vs_finite_differences(name):
    _, p, d = next(c for c in CONFIGS if c[0] == name)
    s = tight(p, W, d)
    h = 1e-5
    g = np.zeros_like(p)
    for j in range(len(p)):
        for b in range(2):
            pp, pm = p.copy(), p.copy()
            pp[j, b] += h
            pm[j, b] -= h
            g[j, b] = (tight(pp, W, d).H - tight(pm, W, d).H) / (2 * h)
    np.testing.assert_allclose(s.grad_H, s.gen_masses[:, None] * (s.gen_centroids - p))
    assert np.abs(s.grad_H - g).max() < 1e-8 * max(1.0, np.abs(g).max())


# ---------------------------------------------------------------------- checks 5 and 6
@pytest.fixture(scope="module")
def converged_cvt():
    d = RiskDensity(0.05, (0.4, 0.5), [(2.2, 3.0)])  # static
    p = AGENTS.copy()
    Hs = []
    for _ in range(5000):
        s = tight(p, W, d)
        Hs.append(s.H)
        if np.abs(s.gen_centroids - p).max() < 1e-10:
            break
        p = s.gen_centroids.copy()
    return s, np.array(Hs)


def test_lloyd_monotone_and_converges(converged_cvt):
    s, Hs = converged_cvt
    assert np.abs(s.gen_centroids - s.positions).max() < 1e-10
    assert np.all(np.diff(Hs) >= -1e-12)
    assert Hs[-1] > Hs[0] + 0.1


def test_lloyd_partial_step_monotone():
    """SPEC check 5 with step 0.5 and three static targets: H never decreases (tol 1e-12)."""
    d = RiskDensity(0.05, (0.4, 0.5), DENSITY3.target_positions)
    p = _random_agents(21, 9)
    Hs = []
    for _ in range(60):
        s = tight(p, W, d)
        Hs.append(s.H)
        p = p + 0.5 * (s.gen_centroids - p)
    assert np.all(np.diff(Hs) >= -1e-12) and Hs[-1] > Hs[0]


def test_cvt_hessian(converged_cvt):
    s, _ = converged_cvt
    n = s.n
    J = s.jacobian
    Hess = np.kron(np.diag(s.gen_masses), np.eye(2)) @ (J - np.eye(2 * n))
    assert np.abs(Hess - Hess.T).max() < 1e-10
    assert np.linalg.eigvalsh(0.5 * (Hess + Hess.T)).max() <= 1e-12
    ev = np.linalg.eigvals(J)
    assert np.abs(ev.imag).max() < 1e-8
    assert ev.real.max() < 1.0
    # the plain Jacobian is not the Hessian of H: the generalized one is needed here
    Hp = np.kron(np.diag(s.gen_masses), np.eye(2)) @ (s.plain_jacobian - np.eye(2 * n))
    assert np.abs(Hp - Hp.T).max() > 1e-6


# ---------------------------------------------------------------------- API
def test_state_api():
    p = _random_agents(5, 20)
    s = compute_coverage(p, W, DENSITY3, t=3.5)
    assert isinstance(s, CoverageState) and s.t == 3.5 and s.n == 20
    with pytest.raises(dataclasses.FrozenInstanceError):
        s.H = 0.0  # type: ignore[misc]
    with pytest.raises(ValueError):
        s.masses[0] = 1.0
    # the per-cell sequences are tuples of read-only views (observations need not re-freeze them)
    for seq in (s.cells, s.edge_labels, s.neighbors):
        assert isinstance(seq, tuple) and len(seq) == s.n
        assert not any(a.flags.writeable for a in seq)
    for kind, blocks, cen, m, dcdt, dmdt in [
            ("generalized", s.jac_blocks, s.gen_centroids, s.gen_masses, s.dcdt, s.dmdt),
            ("plain", s.plain_jac_blocks, s.centroids, s.masses, s.plain_dcdt, s.plain_dmdt)]:
        cs = s.centroid_set(kind)
        assert cs.kind == kind and cs.centroids is cen and cs.masses is m
        assert cs.dcdt is dcdt and cs.dmdt is dmdt and cs.jacobian_blocks is blocks
        dense = s.jacobian if kind == "generalized" else s.plain_jacobian
        np.testing.assert_array_equal(s.jacobian_sparse(kind).toarray(), dense)
        for i in range(s.n):
            np.testing.assert_array_equal(cs.jac_diag[i], dense[2 * i:2 * i + 2, 2 * i:2 * i + 2])
            np.testing.assert_array_equal(s.jac_block(i, i, kind), cs.jac_diag[i])
    with pytest.raises(ValueError, match="kind"):
        s.centroid_set("other")  # type: ignore[arg-type]
    # pairs: sorted, the diagonal once each, off-diagonals exactly the neighbour lists
    pairs = [tuple(x) for x in s.jac_pairs.tolist()]
    assert pairs == sorted(pairs) and len(set(pairs)) == len(pairs)
    assert s.jac_blocks.shape == (len(pairs), 2, 2) and s.plain_jac_blocks.shape == (len(pairs), 2, 2)
    expect = sorted([(i, i) for i in range(s.n)] + [(i, int(j)) for i in range(s.n) for j in s.neighbors[i]])
    assert pairs == expect
    for i in range(s.n):
        assert list(s.neighbors[i]) == sorted({int(x) for x in s.edge_labels[i] if x >= 0})
        assert len(s.edge_labels[i]) == len(s.cells[i])
        for j in s.neighbors[i]:
            assert i in s.neighbors[j]


def test_bad_inputs():
    with pytest.raises(ValueError, match="coincident"):
        compute_coverage(np.array([[1.0, 1.0], [1.0, 1.0]]), W, DENSITY3)
    with pytest.raises(ValueError, match="empty Voronoi cell"):
        compute_coverage(np.array([[1.0, 1.0], [1.5, 1.5], [30.0, 30.0]]), W, DENSITY3)
    with pytest.raises(ValueError, match="shape"):
        compute_coverage(np.zeros(4), W, DENSITY3)


def test_deterministic():
    p = _random_agents(7, 40)
    a, b = compute_coverage(p, W, DENSITY3), compute_coverage(p, W, DENSITY3)
    np.testing.assert_array_equal(a.jac_blocks, b.jac_blocks)
    np.testing.assert_array_equal(a.dcdt, b.dcdt)
    assert a.H == b.H


@pytest.mark.parametrize("n", [5, 300])
def test_results_do_not_share_scratch_buffers(n):
    """compute_coverage reuses per-thread work buffers: a later call must not change an
    earlier result."""
    ws = Workspace(np.array(HARBOUR))
    rho = RiskDensity(0.05, (0.4, 0.5), [[2.0, 2.0], [1.0, 1.0]], [[0.01, 0.0], [0.0, -0.01]])
    rng = np.random.default_rng(7)
    pts = rng.uniform([0.1, 0.1], [2.9, 2.9], size=(4 * n, 2))
    p = pts[ws.contains(pts)][:n]
    first = compute_coverage(p, ws, rho, Sensing())
    fields = ("masses", "centroids", "gen_masses", "gen_centroids", "jac_blocks", "plain_jac_blocks",
              "dcdt", "dmdt", "plain_dcdt", "plain_dmdt")
    saved = {f: np.array(getattr(first, f)) for f in fields}
    compute_coverage(p[::-1] * 0.99 + 0.01, ws, rho, Sensing())
    for f in fields:
        np.testing.assert_array_equal(getattr(first, f), saved[f], err_msg=f)


# ---------------------------------------------------------------------- stages
def test_stages_one_by_one_reproduce_compute_coverage():
    """The stage functions, called in compute_coverage's order with fresh arrays (no work
    buffers), give its results bit for bit; the grouped area points are triangle_quadrature's."""
    from maacc_mj import partition as pt

    p = _random_agents(3, 12)
    s = compute_coverage(p, W, DENSITY3, SENS, kernel="numpy")  # the stages are the NumPy path
    cells = pt.partition_cells(p, W)
    tris, edges = pt.fan_triangles(cells), pt.shared_edges(cells)
    area_q = pt.area_quadrature(tris, DENSITY3, SENS)
    edge_q = pt.edge_quadrature(edges, DENSITY3, SENS)
    vals = pt.evaluate_density(p, tris, area_q, edges, edge_q, DENSITY3, SENS)
    cint = pt.area_integrals(tris, area_q, vals, SENS)
    dc, gdc = pt.centroids(cint.masses, cint.moments), pt.centroids(cint.gen_masses, cint.gen_moments)
    pairs, perm = pt.jacobian_pairs(len(p), edges)
    plain, gen = pt.centroid_jacobians(cint, pt.edge_integrals(p, edges, edge_q, vals, SENS), dc, gdc, pairs, perm)
    H, H_norm, total = pt.coverage_metric(cint, SENS)
    for got, want in [(p + dc, s.centroids), (p + gdc, s.gen_centroids), (cint.masses, s.masses),
                      (cint.areas, s.areas),
                      (pt.centroid_rates(cint.gen_masses, gdc, cint.gen_dmdt, cint.gen_dMdt), s.dcdt),
                      (pt.centroid_rates(cint.masses, dc, cint.dmdt, cint.dMdt), s.plain_dcdt),
                      (pairs, s.jac_pairs), (plain, s.plain_jac_blocks), (gen, s.jac_blocks)]:
        assert np.asarray(got).tobytes() == np.asarray(want).tobytes()
    assert (H, H_norm, total) == (s.H, s.H_norm, s.total_mass)
    assert [list(x) for x in pt.neighbour_lists(cells)] == [list(x) for x in s.neighbors]
    assert len(area_q.groups) > 1  # the regrouping is exercised
    # grouped layout: the same points as triangle_quadrature's, each triangle's contiguous
    h, order = pt.triangle_rules(tris.vertices, DENSITY3, SENS)
    q, w, own = triangle_quadrature(tris.vertices, h, order)
    back = np.argsort(area_q.owner, kind="stable")
    np.testing.assert_array_equal(area_q.xy.T[back], q)
    np.testing.assert_array_equal(area_q.weights[back], w)
    np.testing.assert_array_equal(area_q.owner[back], own)
    for start, stop, first, last, K in area_q.groups:
        np.testing.assert_array_equal(area_q.owner[start:stop], np.repeat(area_q.perm[first:last], K))
