"""Boats in the video: what a vehicle with a heading adds to the frame (docs/vehicles.md).

MuJoCo draws the hull itself, at true size, from the model's geoms (an Otter's two pontoons
and deck, oriented by its yaw joint). At harbour scale a 2 m boat is a few pixels, so each
boat also gets an outline chevron — an AIS-style symbol pointing along the heading, never
smaller than :data:`ICON_PX` pixels — and the water current is drawn as an arrow in the
upper-right corner of the harbour and written in the status line.
"""
from __future__ import annotations

import math

import numpy as np

__all__ = ["ICON_PX", "chevron", "draw_boats", "draw_threats", "draw_current", "current_label"]

#: the boat symbol's length on screen, at least (pixels)
ICON_PX = 26.0
#: and at least this many hull lengths
ICON_HULLS = 1.6


def chevron(position: np.ndarray, heading: float, length: float) -> np.ndarray:
    """Closed outline (5, 2) of a pointed boat symbol: bow at +length/2 along ``heading``."""
    c, s = math.cos(heading), math.sin(heading)
    L, W = length, 0.5 * length
    body = np.array([[0.5 * L, 0.0], [-0.5 * L, 0.5 * W], [-0.3 * L, 0.0], [-0.5 * L, -0.5 * W], [0.5 * L, 0.0]])
    R = np.array([[c, -s], [s, c]])
    return np.asarray(position, float)[None] + body @ R.T


def draw_boats(batch, positions: np.ndarray, headings: np.ndarray, colors, metres_per_px: float,
               hull_length: float, line_px: float) -> None:
    """One chevron per boat (in its colour, with a white halo so it reads on any water)."""
    L = max(ICON_PX * metres_per_px, ICON_HULLS * hull_length)
    for p, h, col in zip(positions, headings, colors):
        pts = chevron(p, float(h), L)
        batch.lines(pts, (0.05, 0.05, 0.05, 1.0), 3.6 * line_px, z=0.35)
        batch.lines(pts, (col[0], col[1], col[2], 1.0), 2.2 * line_px, z=0.36)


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
