"""Boats in the video: what a vehicle with a heading adds to the frame (docs/vehicles.md).

MuJoCo draws the hull itself, at true size, from the model's geoms (an Otter's two pontoons
and deck, oriented by its yaw joint). Whenever the hull is at least :data:`HULL_MIN_PX`
pixels long it is outlined at true size in the boat's colour (so it reads on any water);
only a hull smaller than that — a 2 m boat in a kilometre harbour — gets an AIS-style
chevron instead, pointing along the heading, :data:`ICON_PX` pixels long. The water current
is drawn as an arrow in the upper-right corner of the harbour and written in the status line;
a current that varies in space is drawn as arrows on the water (a grid over Ω, at the frame's
time), and the wind as a yellow arrow in the upper-left corner.
"""
from __future__ import annotations

import math

import numpy as np

__all__ = ["HULL_MIN_PX", "ICON_PX", "chevron", "hull_outline", "draw_boats", "draw_threats", "draw_current",
           "current_label", "draw_field", "draw_wind", "wind_label", "field_arrows"]

#: a hull at least this many pixels long is drawn at true size; a smaller one as a symbol
HULL_MIN_PX = 5.0
#: the boat symbol's length on screen (pixels), for hulls below HULL_MIN_PX
ICON_PX = 26.0
#: beam / length of the true-size outline (the Otter: 1.04 m over its 2 m pontoons)
BEAM_RATIO = 0.52


def chevron(position: np.ndarray, heading: float, length: float) -> np.ndarray:
    """Closed outline (5, 2) of a pointed boat symbol: bow at +length/2 along ``heading``."""
    c, s = math.cos(heading), math.sin(heading)
    L, W = length, 0.5 * length
    body = np.array([[0.5 * L, 0.0], [-0.5 * L, 0.5 * W], [-0.3 * L, 0.0], [-0.5 * L, -0.5 * W], [0.5 * L, 0.0]])
    R = np.array([[c, -s], [s, c]])
    return np.asarray(position, float)[None] + body @ R.T


def hull_outline(position: np.ndarray, heading: float, length: float, beam: float) -> np.ndarray:
    """Closed outline (6, 2) of a hull's footprint at true size: square stern, bow tapering
    over its last 15 % to the point at +length/2 along ``heading``."""
    c, s = math.cos(heading), math.sin(heading)
    L, B = 0.5 * length, 0.5 * beam
    body = np.array([[L, 0.0], [0.7 * L, B], [-L, B], [-L, -B], [0.7 * L, -B], [L, 0.0]])
    return np.asarray(position, float)[None] + body @ np.array([[c, -s], [s, c]]).T


def boat_style(metres_per_px: float, hull_length: float) -> str:
    """``"hull"`` (true size) when the hull is at least :data:`HULL_MIN_PX` pixels long, else
    ``"symbol"``."""
    return "hull" if hull_length / metres_per_px >= HULL_MIN_PX else "symbol"


def draw_boats(batch, positions: np.ndarray, headings: np.ndarray, colors, metres_per_px: float,
               hull_length: float, line_px: float) -> str:
    """Each boat in its colour with a dark halo: its true-size outline, or (hull below
    :data:`HULL_MIN_PX` pixels) a chevron symbol. Returns :func:`boat_style`."""
    style = boat_style(metres_per_px, hull_length)
    hull_px = hull_length / metres_per_px
    # lines no wider than a sixth of the hull, so a small hull is an outline, not a blob
    lw = line_px if style == "symbol" else min(line_px, max(0.6, hull_px / 12.0))
    for p, h, col in zip(positions, headings, colors):
        if style == "hull":
            pts = hull_outline(p, float(h), hull_length, BEAM_RATIO * hull_length)
        else:
            pts = chevron(p, float(h), ICON_PX * metres_per_px)
        batch.lines(pts, (0.05, 0.05, 0.05, 1.0), 3.6 * lw, z=0.35)
        batch.lines(pts, (col[0], col[1], col[2], 1.0), 2.2 * lw, z=0.36)
    return style


def draw_threats(batch, positions: np.ndarray, velocities: np.ndarray, metres_per_px: float,
                 line_px: float) -> None:
    """Moving targets as red boat symbols pointing where they go (still ones are left as is)."""
    L = 1.3 * ICON_PX * metres_per_px
    for p, v in zip(positions, velocities):
        if np.hypot(*v) < 1e-6:
            continue
        pts = chevron(p, math.atan2(v[1], v[0]), L)
        batch.lines(pts, (0.05, 0.05, 0.05, 1.0), 3.6 * line_px, z=0.35)
        batch.lines(pts, (0.9, 0.12, 0.12, 1.0), 2.2 * line_px, z=0.36)


def draw_current(batch, current: np.ndarray, workspace_vertices: np.ndarray, metres_per_px: float,
                 line_px: float) -> None:
    """An arrow for the current, its length proportional to the speed (60 px at 0.5 m/s)."""
    v = np.asarray(current, float)
    speed = float(np.hypot(*v))
    if speed < 1e-9:
        return
    verts = np.asarray(workspace_vertices, float)
    hi = verts.max(axis=0)
    L = min(160.0, 100.0 * speed / 0.5) * metres_per_px
    d = v / speed
    anchor = np.array([hi[0], hi[1]]) - (0.5 * L + 25 * metres_per_px)
    a, b = anchor - 0.5 * L * d, anchor + 0.5 * L * d
    n = np.array([-d[1], d[0]])
    head = 14 * metres_per_px
    col = (0.95, 0.95, 0.95, 1.0)
    batch.lines(np.array([a, b]), col, 2.5 * line_px, z=0.37)
    batch.lines(np.array([b - head * d + 0.6 * head * n, b, b - head * d - 0.6 * head * n]), col,
                2.5 * line_px, z=0.37)


_ARROWS = "→↗↑↖←↙↓↘"


def current_label(current: np.ndarray) -> str:
    """``current 0.30 m/s ↗45°`` (direction the water flows, counter-clockwise from +x)."""
    v = np.asarray(current, float)
    speed = float(np.hypot(*v))
    if speed < 5e-3:
        return "no current"
    ang = math.degrees(math.atan2(v[1], v[0])) % 360.0
    return f"current {speed:.2f} m/s {_ARROWS[int(round(ang / 45.0)) % 8]}{ang:.0f}°"


#: arrows of a current field: about this many across the harbour, this long at the field's top speed (px)
FIELD_ARROWS = 14
FIELD_ARROW_PX = 34.0


def field_arrows(field, t: float, workspace, n: int = FIELD_ARROWS) -> tuple[np.ndarray, np.ndarray, float]:
    """Anchor points inside Ω (k, 2), the current there (k, 2) and the grid spacing (m)."""
    verts = np.asarray(workspace.vertices, float)
    lo, hi = verts.min(axis=0), verts.max(axis=0)
    step = float(max(hi - lo)) / n
    xs = np.arange(lo[0] + 0.5 * step, hi[0], step)
    ys = np.arange(lo[1] + 0.5 * step, hi[1], step)
    X, Y = np.meshgrid(xs, ys)
    q = np.stack([X.ravel(), Y.ravel()], -1)
    q = q[workspace.contains(q, tol=1e-9)]
    return q, field.at(q, float(t)), step


def draw_field(batch, field, t: float, workspace, metres_per_px: float, line_px: float, vmax: float) -> None:
    """Light-blue arrows of the current over the water, length ∝ speed (FIELD_ARROW_PX at ``vmax``)."""
    q, V, step = field_arrows(field, t, workspace)
    col = (0.55, 0.85, 1.0, 1.0)
    scale = min(FIELD_ARROW_PX * metres_per_px, 0.9 * step) / max(vmax, 1e-9)
    for p, v in zip(q, V):
        sp = float(np.hypot(*v))
        if sp < 1e-3:
            continue
        d = v / sp
        L = sp * scale
        a, b = p - 0.5 * L * d, p + 0.5 * L * d
        nrm = np.array([-d[1], d[0]])
        head = min(0.35 * L, 8 * metres_per_px)
        batch.lines(np.array([a, b]), col, 1.4 * line_px, z=0.33)
        batch.lines(np.array([b - head * d + 0.6 * head * nrm, b, b - head * d - 0.6 * head * nrm]), col,
                    1.4 * line_px, z=0.33)


def draw_wind(batch, wind: np.ndarray, workspace_vertices: np.ndarray, metres_per_px: float, line_px: float) -> None:
    """A yellow arrow for the wind in the upper-left corner (60 px at 10 m/s)."""
    v = np.asarray(wind, float)
    speed = float(np.hypot(*v))
    if speed < 1e-9:
        return
    verts = np.asarray(workspace_vertices, float)
    lo, hi = verts.min(axis=0), verts.max(axis=0)
    L = min(160.0, 60.0 * speed / 10.0) * metres_per_px
    d = v / speed
    anchor = np.array([lo[0], hi[1]]) + np.array([1.0, -1.0]) * (0.5 * L + 25 * metres_per_px)
    a, b = anchor - 0.5 * L * d, anchor + 0.5 * L * d
    n = np.array([-d[1], d[0]])
    head = 14 * metres_per_px
    col = (1.0, 0.85, 0.2, 1.0)
    batch.lines(np.array([a, b]), col, 2.5 * line_px, z=0.37)
    batch.lines(np.array([b - head * d + 0.6 * head * n, b, b - head * d - 0.6 * head * n]), col, 2.5 * line_px,
                z=0.37)


def wind_label(wind: np.ndarray) -> str:
    """``wind 8.5 m/s ↗20°`` (where it blows to), or "" when calm."""
    v = np.asarray(wind, float)
    speed = float(np.hypot(*v))
    if speed < 5e-3:
        return ""
    ang = math.degrees(math.atan2(v[1], v[0])) % 360.0
    return f"wind {speed:.1f} m/s {_ARROWS[int(round(ang / 45.0)) % 8]}{ang:.0f}°"
