"""A test plug-in controller for the safety layer (issue 20): every agent heads for the point
reflection of its start through the centre of the starts — antipodal points of a ring, so
every transit path crosses every other one at the centre (the hardest case for barrier
certificates: a symmetric swap through one point)."""
from __future__ import annotations

import numpy as np


class SwapController:
    """u_i = k (g_i − p_i), at most ``speed``; g_i = 2 c − p_i(0) (c the starts' centroid),
    or the ``goals`` given."""

    name = "swap"
    centroid = "generalized"

    def __init__(self, speed: float = 0.1, k: float = 1.0, goals=None):
        self.speed, self.k = float(speed), float(k)
        self.given = None if goals is None else np.asarray(goals, float)
        self.goals: np.ndarray | None = None

    def reset(self, ctx) -> None:
        self.goals = self.given

    def act(self, obs) -> np.ndarray:
        p = np.asarray(obs.positions, float)
        if self.goals is None:
            self.goals = 2.0 * p.mean(axis=0) - p
        u = self.k * (self.goals - p)
        s = np.linalg.norm(u, axis=1, keepdims=True)
        return u * np.minimum(1.0, self.speed / np.maximum(s, 1e-12))


def ring(n: int, centre=(1.5, 1.5), radius: float = 0.8, phase: float = 0.0) -> list[list[float]]:
    """n start positions on a ring (antipodal goals)."""
    a = phase + 2 * np.pi * np.arange(n) / n
    return (np.asarray(centre) + radius * np.stack([np.cos(a), np.sin(a)], -1)).round(6).tolist()
