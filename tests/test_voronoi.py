"""The vectorized bounded Voronoi partition against the reference clipping (SPEC §2, issue 11).

:func:`maacc_mj.voronoi.voronoi_cells` must give the cells of
:func:`maacc_mj.geometry.voronoi_cells_clipped` — same vertices (up to where each cell's
vertex list starts), same labels, same emptiness — on random configurations, cells touching
∂Ω, cocircular (degenerate Delaunay) sets, collinear sets and n = 1, 2, 3; and the coverage
quantities computed on either must agree to the quadrature's tolerance.
"""
from __future__ import annotations

import numpy as np
import pytest
from shapely.geometry import Polygon

from maacc_mj import partition as pt
from maacc_mj import voronoi as vo
from maacc_mj.density import RiskDensity, Sensing
from maacc_mj.geometry import Workspace, voronoi_cells_clipped

HARBOUR = Workspace([(1.0, 0.05), (2.2, 0.05), (3.0, 0.5), (3.0, 2.4), (2.5, 3.0), (1.2, 3.0), (0.05, 2.4),
                     (0.05, 0.4)])
SQUARE = Workspace([(0.0, 0.0), (1000.0, 0.0), (1000.0, 1000.0), (0.0, 1000.0)])


def _uniform(ws: Workspace, n: int, seed: int, margin: float = 0.0) -> np.ndarray:
    rng = np.random.default_rng(seed)
    lo, hi = ws.vertices.min(axis=0), ws.vertices.max(axis=0)
    out = np.zeros((0, 2))
    while len(out) < n:
        q = rng.uniform(lo, hi, size=(4 * n + 8, 2))
        out = np.concatenate([out, q[ws.contains(q, tol=-margin)]])
    return out[:n]


def _near_boundary(ws: Workspace, n: int, seed: int) -> np.ndarray:
    """Generators within 1 % of the size from ∂Ω (every cell touches it), plus a few inside."""
    rng = np.random.default_rng(seed)
    V = ws.vertices
    e = rng.integers(0, len(V), n)
    t = rng.uniform(0, 1, n)[:, None]
    on = V[e] + t * (np.roll(V, -1, axis=0)[e] - V[e])
    inward = ws.centroid - on
    return on + rng.uniform(1e-4, 1e-2, (n, 1)) * inward


def _same_cells(ws: Workspace, p: np.ndarray) -> None:
    got, want = vo.voronoi_cells(p, ws), voronoi_cells_clipped(p, ws)
    assert len(got) == len(want) == len(p)
    tol = 1e-11 * max(1.0, ws.diameter_scale)
    for i, (g, w) in enumerate(zip(got, want)):
        assert len(g.labels) == len(w.labels), f"cell {i}: {len(g.labels)} edges, reference {len(w.labels)}"
        if len(w.labels) == 0:
            continue
        # the same cyclic sequence of (vertex, label), starting anywhere
        k = int(np.argmin(np.sum((g.vertices - w.vertices[0]) ** 2, axis=1)))
        gv, gl = np.roll(g.vertices, -k, axis=0), np.roll(g.labels, -k)
        np.testing.assert_allclose(gv, w.vertices, atol=tol, rtol=0, err_msg=f"cell {i}")
        np.testing.assert_array_equal(gl, w.labels, err_msg=f"cell {i}")


@pytest.mark.parametrize("ws", [HARBOUR, SQUARE], ids=["harbour", "square"])
@pytest.mark.parametrize("n", [1, 2, 3, 4, 9, 17, 64, 300, 1000])
def test_random_configurations_match_reference(ws, n):
    for seed in range(3):
        _same_cells(ws, _uniform(ws, n, seed))


@pytest.mark.parametrize("ws", [HARBOUR, SQUARE], ids=["harbour", "square"])
@pytest.mark.parametrize("n", [3, 12, 80])
def test_cells_touching_the_boundary_match_reference(ws, n):
    for seed in range(3):
        p = np.concatenate([_near_boundary(ws, n, seed), _uniform(ws, n // 3 + 1, seed + 7, margin=0.05)])
        _same_cells(ws, p)


def test_cocircular_grid_and_lattices_match_reference():
    """Regular grids (every unit square cocircular: Qhull picks either diagonal), a
    hexagonal lattice, a ring with its centre; zero-length Voronoi edges must merge away."""
    g = np.linspace(50.0, 950.0, 12)
    grid = np.stack(np.meshgrid(g, g), -1).reshape(-1, 2)
    _same_cells(SQUARE, grid)
    cells = vo.voronoi_cells(grid, SQUARE)
    h = g[1] - g[0]
    for i, c in enumerate(cells):  # only the 4-neighbours: diagonal cells meet in a point
        for j in c.labels[c.labels >= 0]:
            assert np.isclose(np.linalg.norm(grid[i] - grid[j]), h)
        assert np.isclose(Polygon(c.vertices).area, h * h) or np.any(c.labels < 0)
    rows = [(x + (0.5 if r % 2 else 0.0), r * np.sqrt(3) / 2) for r in range(10) for x in range(10)]
    hexa = np.array(rows) * 80.0 + 100.0
    _same_cells(SQUARE, hexa)
    ang = np.linspace(0, 2 * np.pi, 24, endpoint=False)
    ring = np.concatenate([[[1.5, 1.5]], 1.5 + 1.0 * np.stack([np.cos(ang), np.sin(ang)], 1)])
    _same_cells(HARBOUR, ring)
    _same_cells(HARBOUR, ring[1:])  # all cocircular: one Delaunay fan of slivers, or none


def test_collinear_generators_fall_back_to_clipping():
    p = np.stack([np.linspace(0.4, 2.6, 12), np.full(12, 1.5)], axis=1)
    _same_cells(HARBOUR, p)


def test_most_cells_take_the_interior_path(monkeypatch):
    """At n = 1000 only the cells near ∂Ω (and the hull) are clipped."""
    seen = []
    real = vo.clip_cells

    def spy(p, cells, *a):
        seen.append(len(cells))
        return real(p, cells, *a)

    monkeypatch.setattr(vo, "clip_cells", spy)
    vo.bounded_voronoi(_uniform(HARBOUR, 1000, 0), HARBOUR)
    assert len(seen) == 1 and 0 < seen[0] < 200


def test_errors_and_empty_cells():
    p = _uniform(HARBOUR, 40, 1)
    p[31] = p[4]
    with pytest.raises(ValueError, match="coincident generators 4 and 31"):
        vo.bounded_voronoi(p, HARBOUR)
    with pytest.raises(ValueError, match="finite"):
        vo.bounded_voronoi(np.full((20, 2), np.nan), HARBOUR)
    far = np.concatenate([_uniform(HARBOUR, 30, 2), [[40.0, 40.0]]])
    fc = vo.bounded_voronoi(far, HARBOUR)
    assert fc.size[-1] == 0 and (fc.size[:-1] >= 3).all()
    ref = voronoi_cells_clipped(far, HARBOUR)
    assert [len(c.labels) for c in ref] == fc.size.tolist()


def test_flat_cells_are_consistent():
    p = _uniform(SQUARE, 200, 5)
    fc = vo.bounded_voronoi(p, SQUARE)
    assert fc.vertices.shape == (fc.size.sum(), 2) and fc.labels.shape == (fc.size.sum(),)
    np.testing.assert_array_equal(fc.start, np.cumsum(fc.size) - fc.size)
    areas = [Polygon(c.vertices).area for c in fc.polygons()]
    assert abs(sum(areas) - SQUARE.area) < 1e-9 * SQUARE.area
    for c in fc.polygons():  # counter-clockwise
        v = c.vertices
        assert np.sum(v[:, 0] * np.roll(v[:, 1], -1) - np.roll(v[:, 0], -1) * v[:, 1]) > 0


def _reference_partition(p, workspace):
    return vo._flatten(voronoi_cells_clipped(p, workspace))


@pytest.mark.parametrize("n", [1, 2, 3, 12, 150])
def test_coverage_on_new_cells_matches_reference_cells(monkeypatch, n):
    """compute_coverage on the vectorized cells and on the reference's: the same neighbours,
    areas, masses, centroids, Jacobian blocks and ∂t c up to the quadrature's tolerance (the
    cells' vertex lists may start elsewhere, so the fan triangles and points differ)."""
    dens = RiskDensity(0.05, (0.4, 0.5), [(1.1, 0.1), (0.2, 2.4), (2.2, 3.0)],
                       np.array([(1.0, 1.0), (1.0, -1.0), (-1.0, -1.0)]) / np.sqrt(2) * 0.3)
    sens = Sensing(1.0, 0.5)
    p = _uniform(HARBOUR, n, 3, margin=0.02)
    # at TIGHT_RTOL: the tolerances below are the tight setting's (1e-9 and finer)
    new = pt.compute_coverage(p, HARBOUR, dens, sens, rtol=pt.TIGHT_RTOL)
    monkeypatch.setattr(pt, "bounded_voronoi", _reference_partition)
    old = pt.compute_coverage(p, HARBOUR, dens, sens, rtol=pt.TIGHT_RTOL)
    assert [x.tolist() for x in new.neighbors] == [x.tolist() for x in old.neighbors]
    np.testing.assert_array_equal(new.jac_pairs, old.jac_pairs)
    for name in ("areas", "masses", "gen_masses"):
        np.testing.assert_allclose(getattr(new, name), getattr(old, name), rtol=1e-9, err_msg=name)
    for name in ("centroids", "gen_centroids"):
        np.testing.assert_allclose(getattr(new, name), getattr(old, name), atol=1e-9, rtol=0, err_msg=name)
    for name in ("jac_blocks", "plain_jac_blocks", "dcdt", "plain_dcdt"):
        a, b = getattr(new, name), getattr(old, name)
        assert np.abs(a - b).max() <= 1e-8 * max(1.0, np.abs(b).max()), name


def _grid_in(ws: Workspace, k: int) -> np.ndarray:
    lo, hi = ws.vertices.min(axis=0), ws.vertices.max(axis=0)
    g = np.stack(np.meshgrid(np.linspace(lo[0], hi[0], k), np.linspace(lo[1], hi[1], k)), -1).reshape(-1, 2)
    return g[ws.contains(g, tol=-0.02 * ws.diameter_scale)]


@pytest.mark.parametrize("config", ["grid", "boundary", "random"])
def test_coverage_error_on_either_cells_within_the_default_tolerance(monkeypatch, config):
    """At the default rtol, the coverage quantities on the vectorized cells and on the
    reference's each lie within rtol of a converged reference (the fixed fine rule on the
    reference's cells), in the errors rtol is stated for (``partition.coverage_errors``):
    cocircular grids, cells touching ∂Ω, random."""
    dens = RiskDensity(0.05, (0.4, 0.5), [(1.1, 0.1), (0.2, 2.4), (2.2, 3.0)],
                       np.array([(1.0, 1.0), (1.0, -1.0), (-1.0, -1.0)]) / np.sqrt(2) * 0.3)
    sens = Sensing(1.0, 0.5)
    p = {"grid": lambda: _grid_in(HARBOUR, 9),
         "boundary": lambda: np.concatenate([_near_boundary(HARBOUR, 30, 4), _uniform(HARBOUR, 10, 5, 0.1)]),
         "random": lambda: _uniform(HARBOUR, 60, 6)}[config]()
    assert len(p) > 20
    new = pt.compute_coverage(p, HARBOUR, dens, sens)
    monkeypatch.setattr(pt, "bounded_voronoi", _reference_partition)
    old = pt.compute_coverage(p, HARBOUR, dens, sens)
    ref = pt.compute_coverage(p, HARBOUR, dens, sens, h_max=0.04, order=9, edge_order=10)
    assert [x.tolist() for x in new.neighbors] == [x.tolist() for x in ref.neighbors]
    for got in (new, old):
        errs = pt.coverage_errors(got, ref, dens)
        assert max(errs.values()) <= pt.DEFAULT_RTOL, errs
