"""STAND-IN for geo19's ``Water`` (issue 19): replaced by theirs at merge; only what
maacc_mj.harbour needs to progress (shapely validation, containment, a straight-line path)."""
from __future__ import annotations

from collections.abc import Sequence
from typing import Any

import numpy as np


class Water:
    def __init__(self, outer: np.ndarray, holes: Sequence[np.ndarray], names: Sequence[str]):
        import shapely

        self.outer = np.asarray(outer, float)
        self.holes = [np.asarray(h, float) for h in holes]
        self.names = list(names)
        self.polygon = shapely.Polygon(self.outer, [h for h in self.holes])
        shapely.prepare(self.polygon)

    @classmethod
    def from_polygons(cls, outer: Any, holes: Sequence[Any] = (), names: Sequence[str] | None = None) -> "Water":
        import shapely

        names = list(names) if names is not None else [f"obstacle {i}" for i in range(len(holes))]
        if not shapely.Polygon(outer).is_valid:
            raise ValueError("the water's outline is not a simple polygon")
        for i, h in enumerate(holes):
            if not shapely.Polygon(h).is_valid:
                raise ValueError(f"obstacle {names[i]!r} is not a simple polygon")
        return cls(np.asarray(outer, float), [np.asarray(h, float) for h in holes], names)

    @property
    def is_convex(self) -> bool:
        return not self.holes and bool(self.polygon.convex_hull.area - self.polygon.area <= 1e-12 * self.polygon.area)

    def contains(self, points: np.ndarray) -> np.ndarray:
        import shapely

        q = np.asarray(points, float)
        return shapely.intersects_xy(self.polygon, q[..., 0], q[..., 1])

    def shortest_path(self, a: np.ndarray, b: np.ndarray) -> np.ndarray:
        return np.array([a, b], float)
