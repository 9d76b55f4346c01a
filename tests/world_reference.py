"""The holonomic world as it was built before issue 11 — one ``MjsFrame.attach_body`` per agent
(O(n²) in MuJoCo's spec API) — the reference the linear build is compared with
(``tests/test_world.py``) and timed against (``benchmarks/bench_world.py``)."""
from __future__ import annotations

import mujoco

from maacc_mj.palette import agent_color
from maacc_mj.vehicles import Holonomic


class AttachPerAgent(Holonomic):
    """The holonomic model built with one ``attach_body`` per agent."""

    def add_agent(self, spec, piece, i):
        ag, pr = self.agents, self.params
        spec.worldbody.add_frame().attach_body(piece.copy().body("agent"), f"agent{i}/", "")
        hull = spec.geom(f"agent{i}/hull")
        hull.size = [ag.radius, 0.02, 0]
        hull.mass = pr.mass
        hull.rgba = agent_color(i)
        hull.contype = 2
        hull.conaffinity = 3 if ag.collide else 1
        bow = spec.geom(f"agent{i}/bow")
        bow.size = [ag.radius / 2, ag.radius / 5, 0.021]
        bow.pos = [ag.radius * 0.75, 0, 0]
        for axis in ("x", "y"):
            act = spec.actuator(f"agent{i}/v{axis}")
            act.set_to_velocity(kv=pr.kv)
            act.trntype = mujoco.mjtTrn.mjTRN_JOINT
            if ag.max_speed is not None:
                act.ctrlrange = [-ag.max_speed, ag.max_speed]
                act.ctrllimited = mujoco.mjtLimited.mjLIMITED_TRUE
            if pr.max_force is not None:
                act.forcerange = [-pr.max_force, pr.max_force]
                act.forcelimited = mujoco.mjtLimited.mjLIMITED_TRUE
