"""Drawing non-convex water: land filled, the geodesic cells' curved boundaries
and each agent's geodesic path to its goal, for the video (:mod:`.video`) and the figure
panels (:mod:`.plots`). Convex runs never come here.

The cell boundaries are the exact points on the boundary curves that the geodesic partition
samples (:meth:`maacc_mj.geodesic.GeodesicCoverageState.boundary_segments`): curved where
they are (a boundary between an agent that sees a point and one whose path bends round a
pier's end is a hyperbola branch), drawn as the short chords between those points.

The goal path of agent i is the shortest path through the water (:meth:`Water.shortest_path`)
from p_i to its centroid point c̃_i = p_i + G_i (the recorded ``centroids``); when that point
falls on land (G_i is an average of path directions, and may point past a pier's end into
it) the path goes to the nearest water point instead.
"""
from __future__ import annotations

from typing import Any

import numpy as np

__all__ = ["rings", "geodesic_state", "cell_segments", "goal_paths", "land_shapes"]

#: samples per boundary element of the drawn cell boundaries
BOUNDARY_SAMPLES = 6
#: the drawn partition's tolerance (at least): its boundary points are exact on the curves
#: whatever the tolerance (fewer, larger boundary elements when looser); a frame needs no
#: 1e-6 integrals, and the partition is recomputed for every frame
DRAW_RTOL = 1e-3


def rings(ws: Any) -> list[np.ndarray]:
    """Closed polylines (k+1, 2): the outline, then every obstacle."""
    out = []
    for r in (ws.vertices, *(v for _, v in ws.obstacles)):
        r = np.asarray(r, float)
        out.append(np.vstack([r, r[:1]]))
    return out


def geodesic_state(scenario: Any, positions: np.ndarray, targets: np.ndarray, t: float) -> Any:
    """The geodesic coverage state of ``positions`` (the run's own partition, recomputed
    for a frame: the run does not store cells)."""
    from ..density import RiskDensity, Sensing
    from ..geodesic import compute_geodesic_coverage

    sc = scenario
    density = RiskDensity(sc.density.phi0, sc.density.beta, np.asarray(targets, float).reshape(-1, 2))
    return compute_geodesic_coverage(np.asarray(positions, float), sc.workspace.water, density,
                                     Sensing(sc.sensing.mu, sc.sensing.lam), float(t),
                                     rtol=max(sc.sim.partition_rtol, DRAW_RTOL))


def cell_segments(state: Any) -> np.ndarray:
    """(S, 2, 2) chords along the geodesic cells' boundary curves."""
    seg = getattr(state, "boundary_segments", None)
    if seg is None:
        return np.zeros((0, 2, 2))
    s = np.asarray(seg(BOUNDARY_SAMPLES), float)
    return s[np.isfinite(s).all(axis=(1, 2))]


def goal_paths(ws: Any, positions: np.ndarray, goals: np.ndarray) -> list[np.ndarray]:
    """Per agent, the shortest water path (k, 2) from its position to its goal (see module)."""
    p = np.asarray(positions, float)
    g = np.asarray(goals, float)
    out = []
    for i in range(len(p)):
        if not (np.isfinite(p[i]).all() and np.isfinite(g[i]).all()):
            out.append(p[i:i + 1])
            continue
        goal = g[i] if ws.inside(g[i][None])[0] else ws.project_inside(g[i][None])[0]
        try:
            out.append(ws.geodesic_path(p[i], goal))
        except ValueError:
            out.append(np.stack([p[i], goal]))
    return out


def land_shapes(ws: Any, pad: float) -> Any:
    """The land within ``pad`` metres of the outline's bounding box, as a shapely geometry
    (the box minus the water)."""
    import shapely

    lo, hi = np.asarray(ws.vertices).min(axis=0) - pad, np.asarray(ws.vertices).max(axis=0) + pad
    return shapely.box(lo[0], lo[1], hi[0], hi[1]).difference(ws.polygon)


def fill_land(ax: Any, ws: Any, pad: float, color: Any = (0.55, 0.50, 0.42)) -> None:
    """Fill the land (outside the outline, every obstacle) on a matplotlib axes."""
    from matplotlib.patches import PathPatch
    from matplotlib.path import Path as MplPath

    geom = land_shapes(ws, pad)
    for poly in getattr(geom, "geoms", [geom]):
        if poly.is_empty or poly.geom_type != "Polygon":
            continue
        verts, codes = [], []
        for ring in (poly.exterior, *poly.interiors):
            c = np.asarray(ring.coords)
            verts.append(c)
            codes += [MplPath.MOVETO] + [MplPath.LINETO] * (len(c) - 2) + [MplPath.CLOSEPOLY]
        ax.add_patch(PathPatch(MplPath(np.concatenate(verts), codes), fc=color, ec="none", zorder=2))
