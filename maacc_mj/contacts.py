"""Contacts only where they can happen (docs/benchmarks.md, "World at scale"): a broad phase for walls that scales.

MuJoCo pairs the world body (which holds the harbour's walls) with *every* body that can
collide, at every physics step, and runs its mid-phase on each pair; hulls that may collide
with each other also enter its sweep-and-prune. At n = 1000 in the harbour that is ≈ 450 µs
of a ≈ 930 µs step, for a few dozen hulls that are near a wall (``benchmarks/bench_world.py``).

:class:`WallContacts` decides, before each :meth:`World.advance <maacc_mj.world.World.advance>`,
which hulls can reach a wall during it: a hull whose distance to every edge line of the convex
Ω exceeds its collision extent plus the displacement bound its vehicle model gives
(:meth:`VehicleModel.reach <maacc_mj.vehicles.base.VehicleModel.reach>`) cannot touch a wall
box, all of which lie outside those lines. Such a hull loses the wall bit of its
``conaffinity`` (MuJoCo then rejects its pair with the world body on the bitmask, before the
mid-phase) and, when hulls do not collide with each other (``[agents] collide = false``), its
``contype`` too (it leaves the sweep-and-prune altogether). The contacts MuJoCo finds are the
same, in the same order, as without the filter, so results are bit-identical
(``tests/test_contacts.py``). Vehicle models without a bound (``reach`` returns None) keep
every hull's bits as compiled.

Contact bits (``contype`` / ``conaffinity``): walls carry :data:`WALL_BIT` (type) and nothing
(affinity); a hull has type :data:`HULL_BIT` and affinity ``WALL_BIT`` (+ ``HULL_BIT`` with
``collide = true``): see :func:`~maacc_mj.vehicles.base.hull_contacts`.
"""
from __future__ import annotations

from typing import TYPE_CHECKING

import numpy as np

from .vehicles.base import HULL_BIT, WALL_BIT

if TYPE_CHECKING:
    import mujoco

    from .vehicles import AgentIndex

__all__ = ["WallContacts", "WALL_BIT", "HULL_BIT", "REACH_SAFETY"]

#: the vehicle's displacement bound is multiplied by this before it is trusted (it neglects
#: the small couplings of the rigid body: offset bow mass, yaw damping)
REACH_SAFETY = 2.0


class WallContacts:
    """Which hulls may touch a wall during the next advance; sets their contact bits.

    ``model`` is changed in place (``geom_contype`` / ``geom_conaffinity`` of the agents'
    collidable geoms and ``body_contype`` / ``body_conaffinity`` of their bodies, the
    bitwise OR MuJoCo's broad phase reads).
    """

    def __init__(self, model: "mujoco.MjModel", index: "AgentIndex", workspace, collide: bool):
        self.model, self.collide = model, bool(collide)
        n = index.n_agents
        A, b = workspace.halfplanes()  # unit outward normals: q ∈ Ω ⇔ A q ≤ b
        self._A, self._b = A, b
        bodies = np.asarray(index.bodies)
        geoms, owner = [], []
        for i, body in enumerate(bodies):
            adr, num = int(model.body_geomadr[body]), int(model.body_geomnum[body])
            for g in range(adr, adr + num):
                if model.geom_contype[g] or model.geom_conaffinity[g]:
                    geoms.append(g)
                    owner.append(i)
        self.geoms = np.asarray(geoms, dtype=int)
        self.owner = np.asarray(owner, dtype=int)
        self.bodies = bodies
        self._type0 = model.geom_contype[self.geoms].copy()
        self._aff0 = model.geom_conaffinity[self.geoms].copy()
        self._btype0 = model.body_contype[bodies].copy()
        self._baff0 = model.body_conaffinity[bodies].copy()
        # collision extent of each agent around its body origin: offset + bounding radius + margin
        ext = np.zeros(n)
        if len(self.geoms):
            off = np.linalg.norm(model.geom_pos[self.geoms, :2], axis=1)
            r = off + model.geom_rbound[self.geoms] + model.geom_margin[self.geoms] + model.geom_gap[self.geoms]
            np.maximum.at(ext, self.owner, r)
        self.extent = ext
        #: hulls that may touch a wall in the current advance (all, until the first update)
        self.near = np.ones(n, dtype=bool)

    def clearance(self, positions: np.ndarray) -> np.ndarray:
        """(n,) distance (m) from each agent's collision extent to the nearest edge line of Ω
        (negative when it overlaps one)."""
        p = np.asarray(positions, float)
        return (self._b[None, :] - p @ self._A.T).min(axis=1) - self.extent

    def update(self, positions: np.ndarray, reach: np.ndarray | None) -> None:
        """Set the bits for an advance in which agent i moves at most ``reach[i]`` metres
        (``None``: unknown, every hull keeps its compiled bits)."""
        m = self.model
        if reach is None:
            near = np.ones(len(self.extent), dtype=bool)
        else:
            reach = np.asarray(reach, float)
            if self.collide and len(reach):  # a push from another hull: at most the fastest one's reach
                reach = np.full_like(reach, reach.max())
            # written so that a NaN (a state gone bad) keeps the hull's contacts
            near = ~(self.clearance(positions) > REACH_SAFETY * reach)
        if np.array_equal(near, self.near):
            return
        self.near = near
        g_near = near[self.owner]
        aff = np.where(g_near, self._aff0, self._aff0 & ~WALL_BIT)
        typ = self._type0 if self.collide else np.where(g_near, self._type0, 0)
        if not self.collide:
            aff = np.where(g_near, aff, 0)
        m.geom_contype[self.geoms] = typ
        m.geom_conaffinity[self.geoms] = aff
        # a body's bits are the OR of its geoms' (its other geoms have none)
        btype = np.zeros_like(self._btype0)
        baff = np.zeros_like(self._baff0)
        np.bitwise_or.at(btype, self.owner, typ)
        np.bitwise_or.at(baff, self.owner, aff)
        m.body_contype[self.bodies] = btype
        m.body_conaffinity[self.bodies] = baff
