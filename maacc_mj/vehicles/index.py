"""Where the agents and targets live in a compiled MuJoCo model (one place for every reader).

Every vehicle model names agent ``i``'s joints ``agent{i}/x``, ``agent{i}/y`` (slides, metres,
absolute) and ``agent{i}/yaw`` (hinge, rad), and its actuators ``agent{i}/<name>`` for the
names the model declares; target ``h`` is the mocap body ``target{h}/target``. The world, the
video renderer and the test helpers all read positions through :class:`AgentIndex`.
"""
from __future__ import annotations

from collections.abc import Sequence
from dataclasses import dataclass
from typing import TYPE_CHECKING, Any

import numpy as np

if TYPE_CHECKING:
    import mujoco


def _ids(model: "mujoco.MjModel", obj: Any, names: Sequence[str]) -> np.ndarray:
    import mujoco

    out = np.array([mujoco.mj_name2id(model, obj, nm) for nm in names], dtype=int)
    missing = [nm for nm, i in zip(names, out) if i < 0]
    if missing:
        raise ValueError(f"model has no {obj.name[6:].lower()} named {missing[0]!r}")
    return out


#: :meth:`AgentIndex.positions_of_steps` returns a view for qpos blocks of at least this many
#: numbers (below, NumPy's gather is faster than assembling a strided view)
VIEW_MIN_SIZE = 4096


@dataclass(frozen=True)
class AgentIndex:
    """Addresses of the agents' state and actuators, and of the targets' mocap bodies.

    qpos_xy   : (n, 2) qpos addresses of the x and y slides
    dof_xy    : (n, 2) qvel addresses of the same
    qpos_yaw  : (n,) qpos address of the yaw hinge
    dof_yaw   : (n,) qvel address of the yaw hinge
    actuators : (n, k) actuator ids, columns in the vehicle model's ``actuator_names`` order
    bodies    : (n,) body ids of the agents
    mocap     : (L,) mocap ids of the targets
    """

    qpos_xy: np.ndarray
    dof_xy: np.ndarray
    qpos_yaw: np.ndarray
    dof_yaw: np.ndarray
    actuators: np.ndarray
    bodies: np.ndarray
    mocap: np.ndarray

    @property
    def n_agents(self) -> int:
        return len(self.qpos_xy)

    @classmethod
    def from_model(cls, model: "mujoco.MjModel", n_agents: int, n_targets: int,
                   actuator_names: Sequence[str] = ()) -> "AgentIndex":
        import mujoco

        J, A, B = mujoco.mjtObj.mjOBJ_JOINT, mujoco.mjtObj.mjOBJ_ACTUATOR, mujoco.mjtObj.mjOBJ_BODY
        jx = _ids(model, J, [f"agent{i}/x" for i in range(n_agents)])
        jy = _ids(model, J, [f"agent{i}/y" for i in range(n_agents)])
        jyaw = _ids(model, J, [f"agent{i}/yaw" for i in range(n_agents)])
        acts = np.array([_ids(model, A, [f"agent{i}/{a}" for a in actuator_names])
                         for i in range(n_agents)], dtype=int).reshape(n_agents, len(actuator_names))
        bodies = model.jnt_bodyid[jx]
        tb = _ids(model, B, [f"target{h}/target" for h in range(n_targets)])
        idx = cls(
            qpos_xy=np.stack([model.jnt_qposadr[jx], model.jnt_qposadr[jy]], axis=1),
            dof_xy=np.stack([model.jnt_dofadr[jx], model.jnt_dofadr[jy]], axis=1),
            qpos_yaw=model.jnt_qposadr[jyaw].copy(), dof_yaw=model.jnt_dofadr[jyaw].copy(),
            actuators=acts, bodies=np.asarray(bodies, int).copy(),
            mocap=np.asarray(model.body_mocapid[tb], dtype=int),
        )
        for a in (idx.qpos_xy, idx.dof_xy, idx.qpos_yaw, idx.dof_yaw, idx.actuators, idx.bodies, idx.mocap):
            a.flags.writeable = False
        return idx

    # ------------------------------------------------------------------ readers
    def positions(self, qpos: np.ndarray) -> np.ndarray:
        """(n, 2) agent positions from one qpos (nq,), or (S, n, 2) from a trace (S, nq)."""
        return np.asarray(qpos)[..., self.qpos_xy]

    def positions_of_steps(self, qpos: np.ndarray) -> np.ndarray:
        """(S, n, 2) agent positions of a block of qpos rows (S, nq), read-only: a strided view
        (no copy) when the slides sit at ``offset + stride·i`` and ``+ 1`` in every row (the
        models the package builds), else :meth:`positions`'s copy."""
        q = np.asarray(qpos)
        if q.ndim != 2 or q.size < VIEW_MIN_SIZE or q.dtype != np.float64 or not q.flags.c_contiguous:
            return self.positions(q)  # small blocks: the gather is cheaper than building a view
        lay = self.__dict__.get("_xy_layout", False)
        if lay is False:  # computed once per index (not a field: equality and hashing ignore it)
            lay = _regular_pairs(self.qpos_xy)
            object.__setattr__(self, "_xy_layout", lay)
        if lay is None:
            return self.positions(q)
        off, stride = lay
        n = len(self.qpos_xy)
        out = np.lib.stride_tricks.as_strided(q[:, off:], shape=(len(q), n, 2),
                                              strides=(q.strides[0], stride * q.itemsize, q.itemsize),
                                              writeable=False)
        return out

    def headings(self, qpos: np.ndarray) -> np.ndarray:
        """(n,) yaw angles (rad) from one qpos, or (S, n) from a trace."""
        return np.asarray(qpos)[..., self.qpos_yaw]

    def velocities(self, qvel: np.ndarray) -> np.ndarray:
        return np.asarray(qvel)[..., self.dof_xy]


def _regular_pairs(addr: np.ndarray) -> tuple[int, int] | None:
    """(offset, stride) when ``addr`` (n, 2) is ``[offset + stride·i, offset + stride·i + 1]``
    for every row i, else None."""
    a = np.asarray(addr)
    if a.ndim != 2 or a.shape[1] != 2 or len(a) == 0:
        return None
    off = int(a[0, 0])
    stride = int(a[1, 0] - a[0, 0]) if len(a) > 1 else 2
    if stride < 2:
        return None
    want = off + stride * np.arange(len(a))[:, None] + np.arange(2)[None]
    return (off, stride) if np.array_equal(a, want) else None
