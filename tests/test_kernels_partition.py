"""The compiled coverage kernel (maacc_mj._kernels.coverage) against the NumPy stages of
maacc_mj.partition, the reference (SPEC §2–3): every output of compute_coverage on many
configurations — random, touching ∂Ω, cocircular/lattice, collinear, n = 1 … 1000, the harbour
and a 1000 m square, adaptive and fixed rules.

Where no target is left out of an element (at most FEW_TARGETS targets, or φ0 = 0: nothing
left out but terms below the smallest normal double) both compute the same points and
formulas and differ only in the order of the sums: the tolerance is REL of each quantity's
scale. With many targets and φ0 > 0 they leave out different terms below the rtol cut-off
(per sub-element here, per chunk there): within CUT of the scale.
"""
from __future__ import annotations

import numpy as np
import pytest

from maacc_mj.density import RiskDensity, Sensing
from maacc_mj.geometry import Workspace
from maacc_mj.partition import KERNEL_ENV, TIGHT_RTOL, compute_coverage, resolve_kernel

from .test_voronoi import HARBOUR, SQUARE, _near_boundary, _uniform

REL = 1e-12
CUT = 1e-8
FIELDS = ("masses", "gen_masses", "areas", "dmdt", "plain_dmdt", "centroids", "gen_centroids", "dcdt",
          "plain_dcdt", "jac_blocks", "plain_jac_blocks")


def _density(ws: Workspace, seed: int, L: int, phi0: float = 0.05) -> tuple[RiskDensity, Sensing]:
    rng = np.random.default_rng(100 + seed)
    lo, hi = ws.vertices.min(axis=0), ws.vertices.max(axis=0)
    size = float((hi - lo).max())
    tp = rng.uniform(lo, hi, (L, 2))
    tv = rng.uniform(-1, 1, (L, 2)) * 0.1 * size
    if ws is SQUARE:
        return RiskDensity(phi0, (50.0, 50.0), tp, tv), Sensing(1.0, 1e-6)
    return RiskDensity(phi0, (0.4, 0.5), tp, tv), Sensing(1.0, 0.5)


def _scale(a: np.ndarray) -> float:
    return max(float(np.abs(a).max(initial=0.0)), 1e-300)


def _compare(p, ws, dens, sens, tol=REL, **kw):
    a = compute_coverage(p, ws, dens, sens, kernel="numpy", **kw)
    b = compute_coverage(p, ws, dens, sens, kernel="compiled", **kw)
    np.testing.assert_array_equal(a.jac_pairs, b.jac_pairs)
    assert len(a.neighbors) == len(b.neighbors) == len(p)
    for x, y in zip(a.neighbors, b.neighbors):
        np.testing.assert_array_equal(x, y)
    for x, y in zip(a.cells, b.cells):
        np.testing.assert_array_equal(x, y)
    for x, y in zip(a.edge_labels, b.edge_labels):
        np.testing.assert_array_equal(x, y)
    for f in FIELDS:
        u, v = getattr(a, f), getattr(b, f)
        assert u.shape == v.shape, f
        # per cell where cells differ much in scale (masses, areas), else the field's scale
        if f in ("masses", "gen_masses", "areas"):
            err = float(np.max(np.abs(u - v) / np.abs(u)))
        elif f in ("centroids", "gen_centroids"):
            err = float(np.max(np.abs(u - v) / np.sqrt(a.areas)[:, None]))
        else:
            err = float(np.max(np.abs(u - v), initial=0.0)) / _scale(u)
        assert err <= tol, f"{f}: {err:.3g} > {tol:g}"
    for f in ("H", "H_norm", "total_mass"):
        assert abs(getattr(a, f) - getattr(b, f)) <= tol * abs(getattr(a, f)), f
    return a, b


@pytest.mark.parametrize("ws", [HARBOUR, SQUARE], ids=["harbour", "square"])
@pytest.mark.parametrize("n", [1, 2, 3, 5, 8, 9, 17, 64, 300, 1000])
def test_random_configurations_match_numpy(ws, n):
    for seed in range(2 if n < 300 else 1):
        p = _uniform(ws, n, seed)
        _compare(p, ws, *_density(ws, seed, 3))                 # ≤ FEW_TARGETS: every target everywhere
        _compare(p, ws, *_density(ws, seed, 9, phi0=0.0))     # many targets, nothing left out


@pytest.mark.parametrize("ws", [HARBOUR, SQUARE], ids=["harbour", "square"])
@pytest.mark.parametrize("n", [3, 12, 80])
def test_cells_touching_the_boundary_match_numpy(ws, n):
    for seed in range(2):
        p = np.concatenate([_near_boundary(ws, n, seed), _uniform(ws, n // 3 + 1, seed + 7, margin=0.05)])
        _compare(p, ws, *_density(ws, seed, 2))


def test_cocircular_lattice_and_collinear_match_numpy():
    g = np.linspace(50.0, 950.0, 12)
    grid = np.stack(np.meshgrid(g, g), -1).reshape(-1, 2)
    _compare(grid, SQUARE, *_density(SQUARE, 0, 3))
    rows = [(x + (0.5 if r % 2 else 0.0), r * np.sqrt(3) / 2) for r in range(10) for x in range(10)]
    _compare(np.array(rows) * 80.0 + 100.0, SQUARE, *_density(SQUARE, 1, 3))
    ang = np.linspace(0, 2 * np.pi, 24, endpoint=False)
    ring = np.concatenate([[[1.5, 1.5]], 1.5 + 1.0 * np.stack([np.cos(ang), np.sin(ang)], 1)])
    _compare(ring, HARBOUR, *_density(HARBOUR, 2, 3))
    _compare(ring[1:], HARBOUR, *_density(HARBOUR, 3, 3))
    _compare(ring[1:7], HARBOUR, *_density(HARBOUR, 3, 3))     # n ≤ SMALL_N, cocircular
    line = np.stack([np.linspace(0.4, 2.6, 12), np.full(12, 1.5)], axis=1)
    _compare(line, HARBOUR, *_density(HARBOUR, 4, 3))
    _compare(line[:5], HARBOUR, *_density(HARBOUR, 4, 3))


@pytest.mark.parametrize("rtol", [1e-3, 1e-6, TIGHT_RTOL])
def test_rtol_settings_and_fixed_rules_match_numpy(rtol):
    p = _uniform(HARBOUR, 20, 5)
    dens, sens = _density(HARBOUR, 5, 3)
    _compare(p, HARBOUR, dens, sens, rtol=rtol)
    _compare(p, HARBOUR, dens, sens, rtol=rtol, order=4, edge_order=5)          # capped orders
    _compare(p, HARBOUR, dens, sens, rtol=rtol, h_max=0.3, order=5, edge_order=6)
    _compare(p, HARBOUR, RiskDensity(0.3, (0.4, 0.5)), sens, rtol=rtol)          # no targets


@pytest.mark.parametrize("n", [32, 128])
def test_many_targets_within_the_cutoff(n):
    """32 targets, φ0 > 0: the two leave out different terms below the cut-off; agree to CUT
    (far inside rtol = 1e-6), and exactly as REL when nothing may be left out (φ0 = 0)."""
    p = _uniform(SQUARE, n, 9)
    dens, sens = _density(SQUARE, 9, 32)
    _compare(p, SQUARE, dens, sens, tol=CUT)
    _compare(p, SQUARE, *_density(SQUARE, 9, 32, phi0=0.0))


def test_deterministic_and_read_only():
    p = _uniform(SQUARE, 200, 3)
    dens, sens = _density(SQUARE, 3, 32)
    a = compute_coverage(p, SQUARE, dens, sens, kernel="compiled")
    b = compute_coverage(p, SQUARE, dens, sens, kernel="compiled")
    for f in FIELDS + ("jac_pairs",):
        assert getattr(a, f).tobytes() == getattr(b, f).tobytes(), f
        assert not getattr(a, f).flags.writeable
    assert a.H == b.H


def test_errors_match_numpy():
    for kernel in ("numpy", "compiled"):
        with pytest.raises(ValueError, match="coincident"):
            compute_coverage(np.array([[1.0, 1.0], [1.0, 1.0]]), HARBOUR, *_density(HARBOUR, 0, 1), kernel=kernel)
        with pytest.raises(ValueError, match="empty Voronoi cell"):
            compute_coverage(np.array([[1.0, 1.0], [1.2, 1.0], [50.0, 50.0]]), HARBOUR, *_density(HARBOUR, 0, 1),
                             kernel=kernel)
        with pytest.raises(ValueError, match="h_max"):
            compute_coverage(np.array([[1.0, 1.0]]), HARBOUR, *_density(HARBOUR, 0, 1), h_max=-1.0, kernel=kernel)


def test_kernel_switch(monkeypatch):
    monkeypatch.delenv(KERNEL_ENV, raising=False)
    assert resolve_kernel() == "compiled"
    assert resolve_kernel("numpy") == "numpy"
    monkeypatch.setenv(KERNEL_ENV, "numpy")
    assert resolve_kernel() == "numpy"
    assert resolve_kernel("compiled") == "compiled"
    monkeypatch.setenv(KERNEL_ENV, "fortran")
    with pytest.raises(ValueError, match=KERNEL_ENV):
        resolve_kernel()
    with pytest.raises(ValueError, match="kernel"):
        compute_coverage(np.array([[1.0, 1.0]]), HARBOUR, *_density(HARBOUR, 0, 1), kernel="fast")  # type: ignore[arg-type]


def test_kernel_exp_within_a_few_ulp():
    """The kernel's table-driven e^x against NumPy's over the range the integrands use."""
    from maacc_mj._kernels.coverage import exp_values

    x = -np.concatenate([np.linspace(0.0, 760.0, 200001), np.random.default_rng(0).exponential(5.0, 200000)])
    got, want = exp_values(x), np.exp(x)
    normal = want > 1e-300
    assert np.max(np.abs(got[normal] - want[normal]) / want[normal]) <= 4 * np.finfo(float).eps
    assert np.max(np.abs(got[~normal] - want[~normal])) <= 1e-300   # underflow: both (nearly) zero
    assert exp_values(np.array([0.0]))[0] == 1.0


def test_batched_entry_point_equals_single_calls():
    from maacc_mj.partition import compute_coverage_many

    configs = [(_uniform(ws, n, seed), ws, *_density(ws, seed, L))
               for seed, (ws, n, L) in enumerate([(HARBOUR, 5, 3), (SQUARE, 200, 32), (HARBOUR, 40, 1),
                                                  (SQUARE, 12, 0)])]
    for threads in (None, 1, 2):
        got = compute_coverage_many([c[0] for c in configs], [c[1] for c in configs], [c[2] for c in configs],
                                    [c[3] for c in configs], t=1.5, threads=threads)
        for c, s in zip(configs, got):
            want = compute_coverage(*c, t=1.5)
            for f in FIELDS + ("jac_pairs",):
                assert getattr(s, f).tobytes() == getattr(want, f).tobytes(), f
            assert s.t == 1.5 and s.H == want.H
    same = compute_coverage_many([configs[0][0]] * 3, HARBOUR, configs[0][2], configs[0][3], kernel="numpy")
    assert len(same) == 3 and all(s.H == same[0].H for s in same)
    with pytest.raises(ValueError, match="density"):
        compute_coverage_many([configs[0][0]] * 2, HARBOUR, [configs[0][2]] * 3)
    assert compute_coverage_many([], HARBOUR, configs[0][2]) == []
    for t in (np.float32(1.5), np.int64(1), np.array(1.5)):  # one time for all, as a Python float is
        two = compute_coverage_many([configs[0][0]] * 2, HARBOUR, configs[0][2], configs[0][3], t=t)
        assert [s.t for s in two] == [float(t)] * 2


def test_errors_for_many_generators_match_numpy():
    p = _uniform(HARBOUR, 20, 4)
    dup = np.concatenate([p, p[7:8]])
    far = np.concatenate([p, [[40.0, 40.0]]])
    for kernel in ("numpy", "compiled"):
        with pytest.raises(ValueError, match="coincident generators 7 and 20"):
            compute_coverage(dup, HARBOUR, *_density(HARBOUR, 0, 1), kernel=kernel)
        with pytest.raises(ValueError, match="agent 20 .* empty Voronoi cell"):
            compute_coverage(far, HARBOUR, *_density(HARBOUR, 0, 1), kernel=kernel)


@pytest.mark.parametrize("n", [3, 20])
def test_non_finite_and_coincident_messages_match_numpy(n):
    p = _uniform(HARBOUR, n, 6)
    bad = p.copy()
    bad[1, 0] = np.nan
    dup = p.copy()
    dup[2] = dup[0]
    msgs = []
    for kernel in ("numpy", "compiled"):
        with pytest.raises(ValueError, match="finite"):
            compute_coverage(bad, HARBOUR, *_density(HARBOUR, 0, 1), kernel=kernel)
        with pytest.raises(ValueError, match="coincident generators 0 and 2") as e:
            compute_coverage(dup, HARBOUR, *_density(HARBOUR, 0, 1), kernel=kernel)
        msgs.append(str(e.value))
    assert msgs[0] == msgs[1]


@pytest.mark.parametrize("rtol", [1e-3, 1e-6, TIGHT_RTOL])
def test_the_kernel_places_the_numpy_rules_points(rtol):
    """The same rule per element: the kernel's area and edge point counts are the NumPy
    stages' (area_quadrature / edge_quadrature), adaptive, capped and fixed."""
    from maacc_mj import partition as pt
    from maacc_mj._kernels.coverage import integrate

    for ws, n, L in ((HARBOUR, 30, 3), (SQUARE, 60, 32), (SQUARE, 9, 0)):
        p = _uniform(ws, n, 8)
        dens, sens = _density(ws, 8, L)
        for kw in ({}, {"order": 4, "edge_order": 5}, {"h_max": 0.2 if ws is HARBOUR else 90.0}):
            cells = pt.partition_cells(p, ws)
            want_a = pt.area_quadrature(pt.fan_triangles(cells), dens, sens, kw.get("h_max"), kw.get("order"),
                                        rtol).weights.size
            want_e = pt.edge_quadrature(pt.shared_edges(cells), dens, sens, kw.get("h_max"), kw.get("edge_order"),
                                        rtol).weights.size
            cut = pt.density_cutoff(dens, rtol)
            out = integrate(cells.vertices, cells.labels, cells.size, cells.start, p, dens.phi0, dens.beta[0],
                            dens.beta[1], dens.target_positions, dens.target_velocities, cut,
                            pt._skip_reach(dens.beta, cut), sens.mu, sens.lam, pt.FEW_TARGETS,
                            *pt._compiled_rules(dens, sens, kw.get("h_max"), kw.get("order"), kw.get("edge_order"),
                                                rtol))
            assert (out[4], out[5]) == (want_a, want_e), (ws, n, kw)


def test_an_unbuilt_kernel_falls_back_by_default_and_fails_by_name(monkeypatch):
    from maacc_mj import partition as pt

    monkeypatch.delenv(KERNEL_ENV, raising=False)
    monkeypatch.setattr(pt, "_kernel_import_error", lambda: "No module named 'maacc_mj._kernels.coverage'")
    pt._warn_not_built.cache_clear()
    p = _uniform(HARBOUR, 6, 1)
    dens, sens = _density(HARBOUR, 1, 2)
    with pytest.warns(RuntimeWarning, match="not built"):
        s = compute_coverage(p, HARBOUR, dens, sens)
    assert s.H == compute_coverage(p, HARBOUR, dens, sens, kernel="numpy").H
    with pytest.raises(ImportError, match="build_ext"):
        compute_coverage(p, HARBOUR, dens, sens, kernel="compiled")
    pt._warn_not_built.cache_clear()
