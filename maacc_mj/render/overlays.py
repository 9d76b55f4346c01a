"""Overlays drawn over the MuJoCo scene: extra scene geoms and a text line.

Geoms are appended to ``mujoco.MjvScene`` after ``update_scene`` (like mujoco_playground's
``modify_scene_fns``): harbour outline, Voronoi edges, centroids, agent trails, the targets'
risk ellipses. The risk density φ is not a geom: :class:`HeatTexture` colours the water
plane's texture each frame. ``mujoco.Renderer`` has no text, so :class:`TextOverlay` draws the
status line into the RGB array with Pillow (only a strip at the top is touched).
"""
from __future__ import annotations

import math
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


def nice_length(target: float) -> float:
    """The 1, 2 or 5 × 10^k at or below ``target`` (> 0): a scale bar's length."""
    k = math.floor(math.log10(target))
    for m in (5.0, 2.0, 1.0):
        if m * 10 ** k <= target * (1 + 1e-9):
            return m * 10 ** k
    return 10 ** k


def _length_label(m: float) -> str:
    if m >= 1000:
        return f"{m / 1000:g} km"
    if m >= 1:
        return f"{m:g} m"
    if m >= 0.01:
        return f"{m * 100:g} cm"
    return f"{m * 1000:g} mm"


def draw_scale_bar(rgb: np.ndarray, metres_per_px: float, font_px: int) -> float:
    """A scale bar (about a fifth of the width, a round length) at the bottom left, in place;
    returns its length in metres."""
    from PIL import Image, ImageDraw

    h, w = rgb.shape[:2]
    length = nice_length(0.2 * w * metres_per_px)
    px = int(round(length / metres_per_px))
    size = max(8, int(font_px * 0.7))
    x0, y1 = int(0.4 * font_px), h - int(0.5 * font_px)
    im = Image.fromarray(rgb)
    d = ImageDraw.Draw(im)
    bar = max(2, size // 4)
    d.rectangle([x0 - 1, y1 - bar - 1, x0 + px + 1, y1 + 1], fill=(0, 0, 0))
    d.rectangle([x0, y1 - bar, x0 + px, y1], fill=(255, 255, 255))
    label = _length_label(length)
    d.text((x0 + 1, y1 - bar - size - 3), label, fill=(0, 0, 0), font=_font(size))
    d.text((x0, y1 - bar - size - 4), label, fill=(255, 255, 255), font=_font(size))
    rgb[...] = np.asarray(im)
    return length


def draw_legend(rgb: np.ndarray, items, font_px: int) -> tuple[int, int, int, int]:
    """A small legend box at the bottom right, in place: ``items`` = (kind, label, rgb) with
    kind ``dot``, ``ring`` or ``line``. Returns its box (x0, y0, x1, y1) in pixels."""
    from PIL import Image, ImageDraw

    h, w = rgb.shape[:2]
    size = max(8, int(font_px * 0.6))
    font = _font(size)
    row = int(size * 1.35)
    im = Image.fromarray(rgb)
    d = ImageDraw.Draw(im)
    text_w = max(int(d.textlength(label, font=font)) for _, label, _ in items)
    box_w, box_h = size * 2 + text_w + size, row * len(items) + size // 2
    x1, y1 = w - int(0.4 * font_px), h - int(0.4 * font_px)
    x0, y0 = x1 - box_w, y1 - box_h
    overlay = Image.new("RGBA", im.size, (0, 0, 0, 0))
    ImageDraw.Draw(overlay).rectangle([x0, y0, x1, y1], fill=(20, 20, 20, 150))
    im = Image.alpha_composite(im.convert("RGBA"), overlay).convert("RGB")
    d = ImageDraw.Draw(im)
    for k, (kind, label, col) in enumerate(items):
        cy = y0 + size // 4 + k * row + row // 2
        cx, r = x0 + size, max(2, size // 3)
        if kind == "dot":
            d.ellipse([cx - r, cy - r, cx + r, cy + r], fill=tuple(col))
        elif kind == "ring":
            d.ellipse([cx - r, cy - r, cx + r, cy + r], outline=tuple(col), width=max(1, r // 2))
        else:
            d.line([cx - size // 2, cy, cx + size // 2, cy], fill=tuple(col), width=max(1, size // 6))
        d.text((x0 + 2 * size, cy - size // 2 - 1), label, fill=(255, 255, 255), font=font)
    rgb[...] = np.asarray(im)
    return x0, y0, x1, y1
