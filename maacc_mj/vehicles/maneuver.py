"""Open-loop manoeuvres: one vehicle, constant actuator commands, the way hulls are characterised.

:func:`open_loop` builds a one-vehicle world in open water (a square harbour far larger than
the track), holds the given thrusts (N, port and starboard) from rest, and returns the time
series of the physics steps in the world frame (z up): position, heading, body-frame ground
velocities (surge, sway to port) and yaw rate (rad/s about +z: a clockwise turn seen from
above is negative). ``maacc-mj maneuver`` is its command line.
"""
from __future__ import annotations

import math
from dataclasses import dataclass
from typing import Any

import numpy as np

__all__ = ["Maneuver", "open_loop"]


@dataclass(frozen=True)
class Maneuver:
    """An open-loop run: arrays over the physics steps, t[0] = 0 at rest."""

    vehicle: str
    thrust: tuple[float, float]
    current: tuple[float, float]
    t: np.ndarray
    x: np.ndarray
    y: np.ndarray
    heading: np.ndarray    # rad, counter-clockwise from +x, unwrapped
    surge: np.ndarray      # m/s, body x (ground velocity)
    sway: np.ndarray       # m/s, body y (to port)
    yaw_rate: np.ndarray   # rad/s about +z
    thrusts: np.ndarray    # (len(t), 2) propeller thrusts, N

    def steady(self, window: float = 5.0) -> dict[str, float]:
        """Means over the last ``window`` seconds: surge, sway, speed, yaw rate (deg/s) and the
        turning radius U/|r| (m; inf when not turning)."""
        k = self.t >= self.t[-1] - window
        u, v, r = (float(np.mean(a[k])) for a in (self.surge, self.sway, self.yaw_rate))
        U = math.hypot(u, v)
        return {"surge": u, "sway": v, "speed": U, "yaw_rate_deg": math.degrees(r),
                "turning_radius": (U / abs(r)) if abs(r) > 1e-9 else math.inf}

    def as_arrays(self) -> dict[str, np.ndarray]:
        return {"t": self.t, "x": self.x, "y": self.y, "heading": self.heading, "surge": self.surge,
                "sway": self.sway, "yaw_rate": self.yaw_rate, "thrust": self.thrusts}


def _scenario(vehicle: str, duration: float, current: tuple[float, float], heading: float,
              physics_step: float, vehicle_params: dict[str, Any] | None):
    from ..scenario import parse_scenario

    reach = max(500.0, 5.0 * duration * (3.5 + math.hypot(*current)))
    agents: dict[str, Any] = {"positions": [[0.0, 0.0]], "vehicle": vehicle}
    if vehicle == "otter":
        agents["heading"] = math.degrees(heading)
        # thrusts are held: the autopilot does not run; its rate only has to be a valid one
        agents["autopilot_rate"] = 1.0 / (physics_step * max(1, round(0.1 / physics_step)))
    agents.update(vehicle_params or {})
    raw = {
        "name": f"open-loop-{vehicle}",
        "workspace": {"vertices": [[-reach, -reach], [reach, -reach], [reach, reach], [-reach, reach]]},
        "agents": agents,
        "sim": {"duration": duration, "control_period": duration, "physics_step": physics_step},
        "environment": {"current": list(current)},
        "render": {"trail_seconds": 0.0},
    }
    return parse_scenario(raw, f"<open_loop {vehicle}>")


def open_loop(vehicle: str = "otter", thrust: tuple[float, float] = (60.0, 60.0), duration: float = 60.0,
              current: tuple[float, float] = (0.0, 0.0), *, heading: float = 0.0, physics_step: float = 0.05,
              vehicle_params: dict[str, Any] | None = None) -> Maneuver:
    """Hold ``thrust`` = (port, starboard) N for ``duration`` s from rest at heading ``heading``
    (rad), in a uniform ``current`` (m/s, world frame). ``physics_step`` (s) must divide
    ``duration``; ``vehicle_params`` are extra ``[agents]`` keys of the vehicle model."""
    from ..guards import mujoco_warnings, raise_mujoco_warnings, warning_counts
    from ..world import World

    sc = _scenario(vehicle, float(duration), (float(current[0]), float(current[1])), float(heading),
                   float(physics_step), vehicle_params)
    w = World(sc)
    w.set_command_kind("thrust")
    w.command(np.asarray(thrust, float).reshape(1, 2))
    ix, d = w.index, w.data
    q0, v0 = d.qpos.copy(), d.qvel.copy()
    before = warning_counts(d)
    with mujoco_warnings() as caught:   # never MuJoCo's raw message (or MUJOCO_LOG.TXT): an error
        log = w.advance(duration)
    raise_mujoco_warnings(w, before, caught, "open loop", 0.0, sc.source)
    assert log.qvel is not None
    qpos, qvel = np.vstack([q0[None], log.qpos]), np.vstack([v0[None], log.qvel])
    t = np.concatenate([[0.0], log.t])
    psi = qpos[:, ix.qpos_yaw[0]]
    vx, vy = qvel[:, ix.dof_xy[0, 0]], qvel[:, ix.dof_xy[0, 1]]
    c, s = np.cos(psi), np.sin(psi)
    return Maneuver(vehicle=vehicle, thrust=(float(thrust[0]), float(thrust[1])),
                    current=(float(current[0]), float(current[1])), t=t, x=qpos[:, ix.qpos_xy[0, 0]],
                    y=qpos[:, ix.qpos_xy[0, 1]], heading=psi, surge=c * vx + s * vy, sway=-s * vx + c * vy,
                    yaw_rate=qvel[:, ix.dof_yaw[0]], thrusts=w.vehicle.thrust_trace(w, len(log.t)))
