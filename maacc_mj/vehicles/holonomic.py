"""The holonomic vehicle: a planar disc whose velocity follows the command (facts checked in tests/test_world.py).

Slide x, slide y and a damped yaw hinge; one ``velocity`` actuator per axis under
``implicitfast``, so the velocity tracks the command with time constant ≈ mass/kv + dt.
``max_speed`` (common ``[agents]`` key) scales ‖u_i‖ keeping its direction; ``max_force``
bounds each axis' force (``forcerange``). It ignores water currents. This is the model the
thesis's tables are reproduced with.
"""
from __future__ import annotations

from dataclasses import dataclass
from typing import TYPE_CHECKING, ClassVar

import numpy as np

from ..palette import agent_color
from ..schema import key
from .base import VehicleModel, hull_contacts, register_vehicle

if TYPE_CHECKING:

    from ..world import StepArrays, World
    from .piece import PieceCopy


@dataclass(frozen=True)
class HolonomicParams:
    """``[agents]`` keys of the holonomic vehicle."""

    mass: float = key("number", 1.0, positive=True, doc="kg")
    kv: float = key("number", 20.0, positive=True, doc="velocity-servo gain, N s/m")
    max_force: float | None = key("number_or_none", None, positive=True, doc="N per axis")


@register_vehicle
class Holonomic(VehicleModel):
    name: ClassVar[str] = "holonomic"
    Params: ClassVar[type] = HolonomicParams
    mjcf: ClassVar[str] = "agent.xml"
    actuator_names: ClassVar[tuple[str, ...]] = ("vx", "vy")
    physics_step: ClassVar[float] = 0.005  # the thesis tables' step
    instability_keys: ClassVar[tuple[str, ...]] = ("sim.physics_step", "agents.kv", "agents.mass")
    params: HolonomicParams

    def configure_agent(self, agent: "PieceCopy", i: int) -> None:
        import mujoco

        ag, pr = self.agents, self.params
        hull, bow = agent.geoms["hull"], agent.geoms["bow"]
        hull.size = [ag.radius, 0.02, 0]
        hull.mass = pr.mass
        hull.rgba = agent_color(i)
        hull.contype, hull.conaffinity = hull_contacts(ag.collide)
        bow.size = [ag.radius / 2, ag.radius / 5, 0.021]
        bow.pos = [ag.radius * 0.75, 0, 0]
        for axis in ("x", "y"):
            act = agent.actuators[f"v{axis}"]
            act.set_to_velocity(kv=pr.kv)
            act.trntype = mujoco.mjtTrn.mjTRN_JOINT
            if ag.max_speed is not None:
                act.ctrlrange = [-ag.max_speed, ag.max_speed]
                act.ctrllimited = mujoco.mjtLimited.mjLIMITED_TRUE
            if pr.max_force is not None:
                act.forcerange = [-pr.max_force, pr.max_force]
                act.forcelimited = mujoco.mjtLimited.mjLIMITED_TRUE

    def bind(self, world: "World") -> None:
        m, u = world.model, world.index.actuators
        self._kv = m.actuator_gainprm[u, 0]  # (n, 2)
        flim = m.actuator_forcelimited[u].astype(bool)
        self._flim = np.where(flim, m.actuator_forcerange[u, 1], np.inf) if flim.any() else None

    def reach(self, world: "World", duration: float) -> np.ndarray:
        # The implicit velocity servo moves each axis' velocity from v towards the command u
        # without overshoot (forcerange only slows it), so |v_axis| ≤ max(|v|, |u|) per axis.
        v = np.abs(world.velocities())
        u = np.abs(world.data.ctrl[world.index.actuators])
        return duration * np.linalg.norm(np.maximum(v, u), axis=1)

    def command(self, world: "World", u: np.ndarray) -> np.ndarray:
        vmax = self.agents.max_speed
        if vmax is not None:
            norm = np.linalg.norm(u, axis=1, keepdims=True)
            u = u * np.minimum(1.0, vmax / np.maximum(norm, 1e-300))
        world.data.ctrl[world.index.actuators] = u
        return u

    def safety_margin(self, world: "World", speeds: np.ndarray) -> np.ndarray:
        """How far (m) the disc may be from the single integrator the safety layer assumes: the
        servo lags the command by its time constant τ = m/kv (+ one step), so a velocity change
        from v to u costs at most τ ‖v − u‖ ≤ 2 τ max(‖v‖, ‖u‖) of track (maacc_mj.safety)."""
        tau = self.params.mass / self.params.kv + world.model.opt.timestep
        return 2.0 * tau * np.asarray(speeds, float)

    def containment_speed(self, physics_step: float) -> float:
        """The base bound, divided by the servo's stiffness per step kv·h/m when it exceeds 1: a
        servo that reaches the command within a step pushes a hull into the wall with up to
        kv·u (measured in docs/errors.md; the thesis's kv·h/m = 0.1)."""
        stiff = self.params.kv * physics_step / self.params.mass
        return super().containment_speed(physics_step) / max(1.0, stiff)

    def _scratch(self, steps: int, width: int) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
        """:meth:`account`'s work buffers for (steps, width) rows, kept while the shape holds.
        Column-major, as NumPy lays out ``qvel[:, dof_xy]``: the sums over the steps then run
        along contiguous columns (pairwise), as they always have (the pinned energies)."""
        buf = getattr(self, "_buffers", None)
        if buf is None or buf[0].shape != (steps, width):
            buf = (np.empty((steps, width), order="F"), np.empty((steps, width), order="F"),
                   np.empty((steps, width // 2), order="F"))
            self._buffers = buf
        return buf

    def account(self, world: "World", log: "StepArrays") -> np.ndarray:
        # implicitfast integrates the velocity servo implicitly: the force it applies over a
        # step is kv (u − v_{k+1}) (clamped to forcerange), not the kv (u − v_k) that
        # actuator_force reports. With it and the step's mean velocity, ∫F·v dt equals the
        # kinetic energy gained exactly (tested).
        # The same arithmetic on (steps, 2n) rows [x0, y0, x1, y1, ...]: NumPy broadcasts
        # (n, 2) against (steps, n, 2) with an inner loop of length 2 (≈ 10× slower at
        # n = 1000), and a sum over a length-2 axis is the same a_x + a_y as adding the even
        # and odd columns. The temporaries live in buffers kept between calls: at n = 1000
        # each is 1.6 MB, and fresh pages (page faults) cost more than the arithmetic.
        ctrl = world.data.ctrl[world.index.actuators].reshape(-1)
        steps = len(log.qvel)
        v, v_mid, pair = self._scratch(steps, ctrl.size)
        np.take(log.qvel, world.index.dof_xy.reshape(-1), axis=1, out=v)
        f = np.subtract(ctrl, v)  # returned (the log keeps it): a new array, column-major as v
        f *= self._kv.reshape(-1)  # kv (u − v)
        if self._flim is not None:
            lim = self._flim.reshape(-1)
            np.clip(f, -lim, lim, out=f)
        np.add(v[1:], v[:-1], out=v_mid[1:])  # ½ (v_k + v_{k−1}), v_{−1} = v0
        if steps:
            np.add(v[0], log.v0.reshape(-1), out=v_mid[0])
        v_mid *= 0.5
        dt = world.model.opt.timestep
        p = np.multiply(f, v_mid, out=v_mid)  # F·v per axis
        np.add(p[:, 0::2], p[:, 1::2], out=pair)
        world.energy.work += np.abs(pair, out=pair).sum(axis=0) * dt
        f2 = np.multiply(f, f, out=p)
        np.add(f2[:, 0::2], f2[:, 1::2], out=pair)
        world.energy.force_sq += pair.sum(axis=0) * dt
        return f.reshape(steps, -1, 2)
