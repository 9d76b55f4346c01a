#!/usr/bin/env python3
"""A current field that respects the land: potential flow around obstacles, as an .npz grid
for ``[environment] current_field`` (docs/vehicles.md). Deterministic: the same input gives the same
bytes.

    python scripts/make_potential_flow.py scripts/pier_harbour_flow.json -o pier_harbour_current.npz

The input (JSON, or TOML with the same keys):

    bounds      = [x_min, y_min, x_max, y_max]   # m, the grid's rectangle (cover the water)
    resolution  = 2.0                            # m, grid spacing
    flow        = [0.3, 0.0]                     # m/s, the free stream the rectangle's edges impose
    obstacles   = [[[x, y], ...], ...]           # land polygons (piers, breakwaters, islands)
    # or: scenario = "my_harbour.toml" — its [workspace] obstacles (the non-convex water of the
    # harbours issue) become the land, its vertices' bounding box the rectangle

The flow is irrotational and incompressible, V = ∇φ, ∇²φ = 0 in the water, with no flow
through the land (∂φ/∂n = 0 on the obstacles: the five-point Laplacian on the grid's water
nodes, a land neighbour's flux term dropped, i.e. finite volumes with a staircase shore) and
φ = flow · p on the rectangle's edges (the free stream enters and leaves there). The sparse
system is solved directly (SciPy's ``spsolve``); V is the central difference of φ between
water nodes (one-sided next to land). Land nodes are NaN in ``u`` and ``v`` (zero current
there when loaded). Past a circular island of radius a on an a/10 grid in a box of ±10 a the
speed along its flank is the exact U (1 + a²/r²) to −3.7 % at r = 1.5 a, −1.4 % at 2 a and
−0.8 % at 4 a (the staircase shore is first order in the spacing; tests/test_potential_flow.py).
Convex corners of the land are singular in potential flow: the speed peaks there (3 to 4 × the
free stream at the pier heads of scripts/pier_harbour_flow.json at 2 m spacing).
"""
from __future__ import annotations

import argparse
import json
import sys
import tomllib
from pathlib import Path

import numpy as np
from scipy.sparse import coo_matrix
from scipy.sparse.linalg import spsolve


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


def potential_flow(bounds, resolution: float, flow, obstacles) -> dict[str, np.ndarray]:
    """The field (x, y, u, v) of the module docstring."""
    x0, y0, x1, y1 = (float(b) for b in bounds)
    if not (x1 > x0 and y1 > y0 and resolution > 0):
        raise ValueError(f"bounds must be [x_min, y_min, x_max, y_max] with x_max > x_min, y_max > y_min, "
                         f"resolution > 0; got {list(bounds)}, {resolution}")
    nx = int(round((x1 - x0) / resolution)) + 1
    ny = int(round((y1 - y0) / resolution)) + 1
    x, y = np.linspace(x0, x1, nx), np.linspace(y0, y1, ny)
    X, Y = np.meshgrid(x, y)
    pts = np.stack([X.ravel(), Y.ravel()], -1)
    land = np.zeros(len(pts), bool)
    for poly in obstacles:
        land |= inside_polygon(pts, np.asarray(poly, float))
    land = land.reshape(ny, nx)
    U = np.asarray(flow, float)
    edge = np.zeros((ny, nx), bool)
    edge[0, :] = edge[-1, :] = edge[:, 0] = edge[:, -1] = True
    fixed = edge & ~land
    free = ~edge & ~land
    idx = -np.ones((ny, nx), int)
    idx[free] = np.arange(int(free.sum()))
    phi_fixed = U[0] * X + U[1] * Y
    rows, cols, vals = [], [], []
    rhs = np.zeros(int(free.sum()))
    J, I = np.nonzero(free)
    k = idx[J, I]
    diag = np.zeros(len(k))
    for dj, di in ((0, 1), (0, -1), (1, 0), (-1, 0)):
        jn, in_ = J + dj, I + di
        water = ~land[jn, in_]
        diag += water
        f = water & free[jn, in_]
        rows.append(k[f])
        cols.append(idx[jn[f], in_[f]])
        vals.append(np.full(int(f.sum()), -1.0))
        d = water & fixed[jn, in_]
        np.add.at(rhs, k[d], phi_fixed[jn[d], in_[d]])
    rows.append(k)
    cols.append(k)
    vals.append(diag)
    n = len(k)
    # a water node walled in on all sides has no equation: pin it (its speed is zero anyway)
    lonely = diag == 0
    if lonely.any():
        rows.append(k[lonely])
        cols.append(k[lonely])
        vals.append(np.ones(int(lonely.sum())))
    A = coo_matrix((np.concatenate(vals), (np.concatenate(rows), np.concatenate(cols))), shape=(n, n)).tocsr()
    phi = np.full((ny, nx), np.nan)
    phi[fixed] = phi_fixed[fixed]
    phi[free] = spsolve(A.tocsc(), rhs)

    def gradient(axis: int, h: float) -> np.ndarray:
        plus = np.roll(phi, -1, axis=axis)
        minus = np.roll(phi, 1, axis=axis)
        if axis == 1:
            plus[:, -1] = np.nan
            minus[:, 0] = np.nan
        else:
            plus[-1, :] = np.nan
            minus[0, :] = np.nan
        central = (plus - minus) / (2 * h)
        fwd, bwd = (plus - phi) / h, (phi - minus) / h
        one_sided = np.where(np.isfinite(fwd), fwd, np.where(np.isfinite(bwd), bwd, 0.0))
        g = np.where(np.isfinite(central), central, one_sided)
        return np.where(land, np.nan, g)

    u = gradient(1, x[1] - x[0])
    v = gradient(0, y[1] - y[0])
    return {"x": x, "y": y, "u": u, "v": v}


def read_input(path: Path) -> dict:
    text = path.read_text()
    cfg = tomllib.loads(text) if path.suffix == ".toml" else json.loads(text)
    if "scenario" in cfg:  # a scenario's non-convex water (its [workspace] obstacles) as the land
        sc_path = (path.parent / cfg["scenario"]).resolve()
        ws = tomllib.loads(sc_path.read_text())["workspace"]
        v = np.asarray(ws["vertices"], float)
        cfg.setdefault("bounds", [*v.min(0).tolist(), *v.max(0).tolist()])
        cfg.setdefault("obstacles", ws.get("obstacles", []))
    for k in ("bounds", "resolution", "flow"):
        if k not in cfg:
            raise SystemExit(f"{path}: {k!r} is required (keys: bounds, resolution, flow, obstacles | scenario)")
    return cfg


def main(argv: list[str] | None = None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    ap.add_argument("input", type=Path, help="JSON or TOML: bounds, resolution, flow, obstacles (or scenario)")
    ap.add_argument("-o", "--out", type=Path, required=True, help="the .npz to write")
    a = ap.parse_args(argv)
    cfg = read_input(a.input)
    f = potential_flow(cfg["bounds"], float(cfg["resolution"]), cfg["flow"], cfg.get("obstacles", []))
    with open(a.out, "wb") as fh:  # np.savez to a handle: no timestamps, the same bytes every time
        np.savez(fh, **f)
    speed = np.hypot(f["u"], f["v"])
    print(f"{a.out}: {len(f['x'])} x {len(f['y'])} grid, {int(np.isnan(f['u']).sum())} land nodes, "
          f"speed {np.nanmin(speed):.3f} … {np.nanmax(speed):.3f} m/s")
    return 0


if __name__ == "__main__":
    sys.exit(main())
