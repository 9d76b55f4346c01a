"""Overlays drawn over the MuJoCo scene: extra scene geoms and a text line.

Geoms are appended to ``mujoco.MjvScene`` after ``update_scene`` (like mujoco_playground's
``modify_scene_fns``): harbour outline, Voronoi edges, centroids, agent trails, the targets'
risk ellipses. The risk density φ is not a geom: :class:`HeatTexture` colours the water
plane's texture each frame. ``mujoco.Renderer`` has no text, so :class:`TextOverlay` draws the
status line into the RGB array with Pillow (only a strip at the top is touched).
"""
from __future__ import annotations

from dataclasses import dataclass
from functools import lru_cache
from typing import Any

import mujoco
import numpy as np

__all__ = ["GeomBatch", "HeatTexture", "TextOverlay", "ellipse_points", "voronoi_edges",
           "RISK_COLORS"]

#: The heat map's colours, low → high risk (chosen not to clash with the agents' colours).
RISK_COLORS = np.array([
    [0.10, 0.18, 0.30], [0.22, 0.33, 0.46], [0.47, 0.52, 0.60], [0.76, 0.70, 0.66],
    [0.93, 0.83, 0.76],
])
LAND = np.array([0.36, 0.34, 0.30])

_LINE = int(mujoco.mjtGeom.mjGEOM_LINE)
_CYL = int(mujoco.mjtGeom.mjGEOM_CYLINDER)
_EYE9 = np.eye(3).ravel()
_ZERO3 = np.zeros(3)


class GeomBatch:
    """Append decoration geoms to a scene, up to its capacity (``maxgeom``).

    Keep them opaque: transparent geoms are depth-sorted and cost ≈ 2× to render."""

    def __init__(self, scene: mujoco.MjvScene):
        self.scene = scene

    def _next(self):
        s = self.scene
        if s.ngeom >= s.maxgeom:
            return None
        g = s.geoms[s.ngeom]
        s.ngeom += 1
        return g

    def lines(self, pts: np.ndarray, rgba, width: float, z: float = 0.002) -> None:
        """Line segments between consecutive rows of ``pts`` (m, 2) (a polyline)."""
        rgba = np.asarray(rgba, np.float32)
        p = np.asarray(pts, float)
        for a, b in zip(p[:-1], p[1:]):
            g = self._next()
            if g is None:
                return
            mujoco.mjv_initGeom(g, _LINE, _ZERO3, _ZERO3, _EYE9, rgba)
            mujoco.mjv_connector(g, _LINE, width, np.array([a[0], a[1], z]), np.array([b[0], b[1], z]))

    def segments(self, seg: np.ndarray, rgba, width: float, z: float = 0.002) -> None:
        """Separate segments ``seg`` (m, 2, 2)."""
        rgba = np.asarray(rgba, np.float32)
        for a, b in np.asarray(seg, float):
            g = self._next()
            if g is None:
                return
            mujoco.mjv_initGeom(g, _LINE, _ZERO3, _ZERO3, _EYE9, rgba)
            mujoco.mjv_connector(g, _LINE, width, np.array([a[0], a[1], z]), np.array([b[0], b[1], z]))

    def disc(self, xy, radius: float, rgba, z: float = 0.003, height: float = 0.001) -> None:
        g = self._next()
        if g is None:
            return
        mujoco.mjv_initGeom(g, _CYL, np.array([radius, radius, height]),
                            np.array([xy[0], xy[1], z]), _EYE9, np.asarray(rgba, np.float32))


def ellipse_points(center, beta, n: int = 48) -> np.ndarray:
    """Closed polyline (n+1, 2) of the ellipse with semi-axes (β_x, β_y) around ``center``."""
    a = np.linspace(0.0, 2 * np.pi, n + 1)
    return np.stack([center[0] + beta[0] * np.cos(a), center[1] + beta[1] * np.sin(a)], axis=1)


def voronoi_edges(positions: np.ndarray, workspace) -> np.ndarray:
    """Interior Voronoi edges (m, 2, 2), each shared edge once (labels j > i)."""
    from ..voronoi import voronoi_cells

    out = []
    for i, cell in enumerate(voronoi_cells(np.asarray(positions, float), workspace)):
        v, lab = cell.vertices, cell.labels
        k = len(v)
        for e in range(k):
            j = int(lab[e])
            if j > i:
                out.append((v[e], v[(e + 1) % k]))
    return np.asarray(out, float).reshape(-1, 2, 2)


@dataclass
class HeatTexture:
    """The risk density φ as the water plane's RGB texture, over the plane's full extent.

    Texel (row, col) ↔ world (x, y): col = (x − x0)/(2s)·N, row = N − (y − y0)/(2s)·N with
    x0 = cx − s, y0 = cy − s (measured: MuJoCo maps a texrepeat-1 texture over a whole plane
    of half-size s, row 0 at +y). Outside Ω the water is coloured as land.
    """

    size: int
    center: np.ndarray
    half: float
    workspace: Any  # maacc_mj.geometry.Workspace
    vmax: float

    def __post_init__(self) -> None:
        N, s = self.size, self.half
        xs = self.center[0] - s + (np.arange(N) + 0.5) * (2 * s / N)
        ys = self.center[1] + s - (np.arange(N) + 0.5) * (2 * s / N)  # row 0 is +y
        X, Y = np.meshgrid(xs, ys)
        self.grid = np.stack([X, Y], axis=-1)
        self.inside = self.workspace.contains(self.grid.reshape(-1, 2), tol=0.0).reshape(N, N)
        lut_x = np.linspace(0, 1, len(RISK_COLORS))
        t = np.linspace(0, 1, 256)
        lut = np.stack([np.interp(t, lut_x, RISK_COLORS[:, c]) for c in range(3)], axis=1)
        self.lut = np.vstack([(lut * 255).round(), (LAND * 255).round()]).astype(np.uint8)  # 257 rows
        self._xs, self._ys = xs, ys

    def image(self, density) -> np.ndarray:
        """(N, N, 3) uint8 texture of φ for ``density`` (a :class:`~maacc_mj.density.RiskDensity`).

        φ is a sum of separable Gaussians, so it is evaluated as outer products of 1-D factors
        (the same formula as ``RiskDensity.phi``, thesis 2.10–2.12) — O(N·L) exponentials."""
        bx, by = density.beta
        phi = np.full((self.size, self.size), density.phi0)
        for qx, qy in np.asarray(density.target_positions):
            gx = np.exp(-0.5 * ((self._xs - qx) / bx) ** 2)
            gy = np.exp(-0.5 * ((self._ys - qy) / by) ** 2)
            phi += np.outer(gy, gx)
        idx = np.clip(phi * (255.0 / self.vmax), 0, 255).astype(np.intp)
        idx[~self.inside] = 256
        return self.lut[idx]


@lru_cache(maxsize=8)
def _font(size: int):
    from PIL import ImageFont

    try:
        import matplotlib

        path = f"{matplotlib.get_data_path()}/fonts/ttf/DejaVuSans.ttf"
        return ImageFont.truetype(path, size)
    except Exception:  # pragma: no cover - no matplotlib fonts
        return ImageFont.load_default()


class TextOverlay:
    """Draw one status line on a dark translucent strip at the top of an RGB frame."""

    def __init__(self, width: int, height: int):
        self.size = max(10, int(round(height / 30)))
        self.strip = int(self.size * 1.5)  # = video.text_strip_height
        self.width = width

    def draw(self, rgb: np.ndarray, text: str) -> np.ndarray:
        from PIL import Image, ImageDraw

        h = min(self.strip, rgb.shape[0])
        band = rgb[:h].astype(np.uint16)
        band = (band * 2 // 5).astype(np.uint8)  # darken the strip to 40 %
        im = Image.fromarray(band)
        ImageDraw.Draw(im).text((int(self.size * 0.4), int(self.size * 0.2)), text,
                                fill=(255, 255, 255), font=_font(self.size))
        rgb[:h] = np.asarray(im)
        return rgb
