#!/usr/bin/env python3
"""A current field that respects the land: potential flow around obstacles, as an .npz grid
for ``[environment] current_field`` (docs/vehicles.md). Deterministic: the same input gives the same
bytes.

    python scripts/make_potential_flow.py scripts/pier_harbour_flow.json -o pier_harbour_current.npz

The input (JSON, or TOML with the same keys):

    bounds      = [x_min, y_min, x_max, y_max]   # m, the grid's rectangle (cover the water)
    resolution  = 2.0                            # m, grid spacing
    flow        = [0.3, 0.0]                     # m/s, the free stream the open sides impose
    obstacles   = [[[x, y], ...], ...]           # land polygons (piers, breakwaters, islands)
    outline     = [[x, y], ...]                  # optional: the water's outline; beyond it is land
    open        = ["west", "east"]               # the rectangle's sides where the stream enters and
                                                 # leaves (default all four); the others are shore
    # or, instead of obstacles and outline: scenario = "my_harbour.toml" — its water exactly as
    # maacc-mj reads it ([workspace] vertices + obstacles, or its GeoJSON chart, in metres):
    # land beyond the outline and inside every obstacle; bounds default to the outline's box

The flow is irrotational and incompressible, V = ∇φ, ∇²φ = 0 in the water (the five-point
Laplacian on the grid's water nodes), φ = flow · p on the open sides' water nodes, and no flow
through the land: a node on a shore (within 1e-6 of a spacing of an edge) is water and the
wall passes through it — a land (or closed side's) neighbour is replaced by the mirror image
of the opposite one, ∂φ/∂n = 0 there (vertex-centred finite volumes with half cells on the
shore; a shore between grid lines becomes a staircase through the nearest water nodes). The
sparse system is solved directly (SciPy's ``spsolve``). V is the central difference of φ with
the same mirror, so its normal component is exactly zero on the shore nodes (one-sided on the
open sides). Land nodes are NaN in ``u`` and ``v`` (zero current there when loaded). The .npz
members carry a fixed timestamp (np.savez stamps the clock), so the bytes depend only on the
input.

Measured (tests/test_potential_flow.py): past a circular island of radius a on an a/10 grid in
a box of ±10 a, the speed along its flank is the exact U (1 + a²/r²) to −3.5 % at r = 1.5 a,
−0.8 % at 2 a and −0.5 % at 4 a, upstream U (1 − a²/r²) to −4.9 % at 2 a (the staircase shore
is first order in the spacing). In harbour_otter_piers_tide's water (2 m grid): the normal
component on every shore along the grid lines is 0 to rounding (< 1e-12 U), at most 0.15 U on
the ships' slanted bows (staircases); the discharge through every cross-section x = const
agrees to 1.3 % (trapezoid rule over the nodes). Convex corners of the land are singular in
potential flow: the speed peaks there (3 to 4.5 × the free stream at the pier heads).
"""
from __future__ import annotations

import argparse
import io
import json
import sys
import tomllib
import zipfile
from pathlib import Path

import numpy as np
from scipy.sparse import coo_matrix
from scipy.sparse.linalg import spsolve

SIDES = ("west", "east", "south", "north")


def inside_polygon(points: np.ndarray, poly: np.ndarray) -> np.ndarray:
    """Even-odd rule (ray casting) for points (m, 2) in a simple polygon (k, 2)."""
    x, y = points[:, 0], points[:, 1]
    inside = np.zeros(len(points), bool)
    px, py = poly[:, 0], poly[:, 1]
    for i in range(len(poly)):
        x1, y1, x2, y2 = px[i - 1], py[i - 1], px[i], py[i]
        crosses = (y1 > y) != (y2 > y)
        with np.errstate(divide="ignore", invalid="ignore"):
            xc = x1 + (y - y1) * (x2 - x1) / (y2 - y1)
        inside ^= crosses & (x < xc)
    return inside


def on_polygon(points: np.ndarray, poly: np.ndarray, tol: float) -> np.ndarray:
    """Points (m, 2) within ``tol`` of the closed polygon's edges."""
    a, b = poly, np.roll(poly, -1, axis=0)
    out = np.zeros(len(points), bool)
    for p0, p1 in zip(a, b):
        d = p1 - p0
        t = np.clip(((points - p0) @ d) / max(float(d @ d), 1e-300), 0.0, 1.0)
        out |= np.hypot(*(points - (p0 + t[:, None] * d)).T) <= tol
    return out


def land_mask(pts: np.ndarray, outline, obstacles, tol: float) -> np.ndarray:
    """Land: outside the outline (when given) or inside an obstacle; a node on a shore (an edge
    of either, within ``tol``) is water: the wall passes through it."""
    land = np.zeros(len(pts), bool)
    if outline is not None:
        o = np.asarray(outline, float)
        land |= ~inside_polygon(pts, o) & ~on_polygon(pts, o, tol)
    for poly in obstacles:
        q = np.asarray(poly, float)
        land |= inside_polygon(pts, q) & ~on_polygon(pts, q, tol)
    return land


def potential_flow(bounds, resolution: float, flow, obstacles, outline=None,
                   open_sides=SIDES) -> dict[str, np.ndarray]:
    """The field (x, y, u, v) of the module docstring."""
    x0, y0, x1, y1 = (float(b) for b in bounds)
    if not (x1 > x0 and y1 > y0 and resolution > 0):
        raise ValueError(f"bounds must be [x_min, y_min, x_max, y_max] with x_max > x_min, y_max > y_min, "
                         f"resolution > 0; got {list(bounds)}, {resolution}")
    bad = [s for s in open_sides if s not in SIDES]
    if bad:
        raise ValueError(f"open sides must be among {SIDES}; got {bad}")
    nx = int(round((x1 - x0) / resolution)) + 1
    ny = int(round((y1 - y0) / resolution)) + 1
    x, y = np.linspace(x0, x1, nx), np.linspace(y0, y1, ny)
    hx, hy = x[1] - x[0], y[1] - y[0]
    X, Y = np.meshgrid(x, y)
    pts = np.stack([X.ravel(), Y.ravel()], -1)
    land = land_mask(pts, outline, obstacles, 1e-6 * min(hx, hy)).reshape(ny, nx)
    U = np.asarray(flow, float)
    side = {"west": (slice(None), 0), "east": (slice(None), -1), "south": (0, slice(None)), "north": (-1, slice(None))}
    opened = np.zeros((ny, nx), bool)
    for s in open_sides:
        opened[side[s]] = True
    fixed = opened & ~land
    free = ~opened & ~land
    idx = -np.ones((ny, nx), int)
    idx[free] = np.arange(int(free.sum()))
    phi_fixed = U[0] * X + U[1] * Y
    # water[j, i] padded by one dry ring: beyond the rectangle is wall unless the side is open
    # (open sides' nodes are fixed, so their outer neighbours are never asked for)
    wet = np.zeros((ny + 2, nx + 2), bool)
    wet[1:-1, 1:-1] = ~land
    J, I = np.nonzero(free)
    k = idx[J, I]
    rows, cols, vals = [], [], []
    rhs = np.zeros(len(k))
    diag = np.zeros(len(k))

    def couple(jn, in_, sel, w):
        """w · φ(neighbour) on the rows sel: into the matrix or, for fixed nodes, the rhs."""
        f = sel & free[jn, in_]
        rows.append(k[f])
        cols.append(idx[jn[f], in_[f]])
        vals.append(-w[f])
        d = sel & fixed[jn, in_]
        np.add.at(rhs, k[d], w[d] * phi_fixed[jn[d], in_[d]])

    for dj, di, hh in ((0, 1, hx), (1, 0, hy)):
        w = np.full(len(k), 1.0 / hh ** 2)
        plus, minus = wet[J + dj + 1, I + di + 1], wet[J - dj + 1, I - di + 1]
        # a wall on one side: the mirror image φ(ghost) = φ(the other side), ∂φ/∂n = 0 at this node
        both, only_p, only_m = plus & minus, plus & ~minus, minus & ~plus
        jp, ip = np.clip(J + dj, 0, ny - 1), np.clip(I + di, 0, nx - 1)
        jm, im = np.clip(J - dj, 0, ny - 1), np.clip(I - di, 0, nx - 1)
        couple(jp, ip, both, w)
        couple(jm, im, both, w)
        couple(jp, ip, only_p, 2 * w)
        couple(jm, im, only_m, 2 * w)
        diag += 2 * w * (plus | minus)
    # a water node walled in on all sides has no equation: pin it (its speed is zero anyway)
    lonely = diag == 0
    diag[lonely] = 1.0
    rows.append(k)
    cols.append(k)
    vals.append(diag)
    n = len(k)
    A = coo_matrix((np.concatenate(vals), (np.concatenate(rows), np.concatenate(cols))), shape=(n, n)).tocsr()
    phi = np.full((ny, nx), np.nan)
    phi[fixed] = phi_fixed[fixed]
    phi[free] = spsolve(A.tocsc(), rhs)

    def gradient(axis: int, h: float) -> np.ndarray:
        """Central differences; at a wall node the mirror makes the normal component 0; at an
        open side's node (no neighbour beyond the rectangle) one-sided."""
        P = np.pad(phi, 1, constant_values=np.nan)
        if axis == 1:
            plus, minus = P[1:-1, 2:], P[1:-1, :-2]
            beyond_p, beyond_m = np.zeros((ny, nx), bool), np.zeros((ny, nx), bool)
            beyond_p[:, -1], beyond_m[:, 0] = "east" in open_sides, "west" in open_sides
        else:
            plus, minus = P[2:, 1:-1], P[:-2, 1:-1]
            beyond_p, beyond_m = np.zeros((ny, nx), bool), np.zeros((ny, nx), bool)
            beyond_p[-1, :], beyond_m[0, :] = "north" in open_sides, "south" in open_sides
        fp, fm = np.isfinite(plus), np.isfinite(minus)
        g = np.zeros((ny, nx))
        c = fp & fm
        g[c] = (plus[c] - minus[c]) / (2 * h)
        f = fp & ~fm & beyond_m
        g[f] = (plus[f] - phi[f]) / h
        b = fm & ~fp & beyond_p
        g[b] = (phi[b] - minus[b]) / h
        return np.where(land, np.nan, g)

    u = gradient(1, hx)
    v = gradient(0, hy)
    return {"x": x, "y": y, "u": u, "v": v}


def scenario_water(path: Path) -> tuple[np.ndarray, list[np.ndarray]]:
    """A scenario's water as the package reads it (vertices + obstacles, or a GeoJSON chart,
    in metres): (outline, [obstacle, ...])."""
    sys.path.insert(0, str(Path(__file__).resolve().parents[1]))
    from maacc_mj.scenario import _parse_workspace

    raw = tomllib.loads(path.read_text())
    ws = _parse_workspace(str(path), raw)
    return np.asarray(ws.vertices, float), [np.asarray(h, float) for _, h in getattr(ws, "obstacles", ())]


def read_input(path: Path) -> dict:
    text = path.read_text()
    cfg = tomllib.loads(text) if path.suffix == ".toml" else json.loads(text)
    if "scenario" in cfg:  # a scenario's water: land beyond its outline and inside its obstacles
        if "obstacles" in cfg or "outline" in cfg:
            raise SystemExit(f"{path}: give either scenario or obstacles (and outline), not both")
        outline, holes = scenario_water((path.parent / cfg["scenario"]).resolve())
        cfg.setdefault("bounds", [*outline.min(0).tolist(), *outline.max(0).tolist()])
        cfg["outline"] = outline.tolist()
        cfg["obstacles"] = [h.tolist() for h in holes]
    for k in ("bounds", "resolution", "flow"):
        if k not in cfg:
            raise SystemExit(f"{path}: {k!r} is required (keys: bounds, resolution, flow, obstacles, outline, "
                             f"open | scenario)")
    return cfg


def field_of(cfg: dict) -> dict[str, np.ndarray]:
    return potential_flow(cfg["bounds"], float(cfg["resolution"]), cfg["flow"], cfg.get("obstacles", []),
                          outline=cfg.get("outline"), open_sides=tuple(cfg.get("open", SIDES)))


def write_npz(path: Path, arrays: dict[str, np.ndarray]) -> None:
    """An .npz (np.load reads it) with fixed member timestamps: np.savez stamps each member
    with the clock, so two runs a few seconds apart would differ in bytes."""
    with zipfile.ZipFile(path, "w", compression=zipfile.ZIP_STORED) as z:
        for name in sorted(arrays):
            info = zipfile.ZipInfo(f"{name}.npy", date_time=(1980, 1, 1, 0, 0, 0))
            buf = io.BytesIO()
            np.lib.format.write_array(buf, np.ascontiguousarray(arrays[name]), allow_pickle=False)
            z.writestr(info, buf.getvalue())


def main(argv: list[str] | None = None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    ap.add_argument("input", type=Path, help="JSON or TOML: bounds, resolution, flow, obstacles (or scenario)")
    ap.add_argument("-o", "--out", type=Path, required=True, help="the .npz to write")
    a = ap.parse_args(argv)
    cfg = read_input(a.input)
    f = field_of(cfg)
    write_npz(a.out, f)
    speed = np.hypot(f["u"], f["v"])
    print(f"{a.out}: {len(f['x'])} x {len(f['y'])} grid, {int(np.isnan(f['u']).sum())} land nodes, "
          f"speed {np.nanmin(speed):.3f} … {np.nanmax(speed):.3f} m/s")
    return 0


if __name__ == "__main__":
    sys.exit(main())
