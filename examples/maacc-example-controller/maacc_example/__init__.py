"""An example maacc-mj controller plug-in (see docs/controllers.md in maacc-mj).

``SaturatedLloyd`` is a distributed law: each agent uses only its own local view
(:meth:`maacc_mj.controllers.base.Observation.local_view`) —

    u_i = sat_{u_max}( k_p (c_i − p_i) + γ ∂_t c_i ),

Lloyd's proportional law (thesis 2.9) plus a feed-forward of its own centroid's drift
(γ = ``feedforward``, 0 turns it off), with ‖u_i‖ limited to ``u_max`` m/s keeping the
direction. ``info()`` reports, per step, which agents were saturated and their speeds; the
recorder stores them as ``info_saturated`` and ``info_speed`` in ``metrics.npz``.
"""
from __future__ import annotations

import numpy as np

from maacc_mj.controllers.base import BaseController, ControllerContext, Observation

__all__ = ["SaturatedLloyd"]
__version__ = "0.1.0"


class SaturatedLloyd(BaseController):
    """Distributed, speed-limited Lloyd with centroid feed-forward.

    Parameters (scenario ``[controller]`` keys, or ``--set controller.KEY=VALUE``):
    kp: proportional gain (1/s); u_max: speed limit (m/s, > 0);
    feedforward: weight γ of ∂_t c_i (dimensionless); centroid: "generalized" | "plain".
    """

    name = "saturated_lloyd"

    def __init__(self, *, kp: float = 1.0, u_max: float = 0.3, feedforward: float = 1.0,
                 centroid: str = "generalized"):
        super().__init__(centroid=centroid, kp=kp)
        if not u_max > 0:
            raise ValueError(f"u_max must be > 0 m/s, got {u_max!r}")
        self.u_max = float(u_max)
        self.feedforward = float(feedforward)
        self._saturated = np.zeros(0, bool)
        self._speed = np.zeros(0)

    def reset(self, context: ControllerContext) -> None:
        super().reset(context)
        self._saturated = np.zeros(context.n_agents, bool)
        self._speed = np.zeros(context.n_agents)

    def act(self, obs: Observation) -> np.ndarray:
        u = np.empty((obs.n_agents, 2))
        for i in range(obs.n_agents):
            view = obs.local_view(i, self.centroid)  # own cell + Voronoi neighbours only
            u[i] = self.kp * view.error + self.feedforward * view.dcdt
        speed = np.linalg.norm(u, axis=1)
        self._saturated = speed > self.u_max
        u[self._saturated] *= (self.u_max / speed[self._saturated])[:, None]
        self._speed = np.minimum(speed, self.u_max)
        return u

    def info(self) -> dict[str, np.ndarray]:
        return {"saturated": self._saturated.copy(), "speed": self._speed.copy()}
