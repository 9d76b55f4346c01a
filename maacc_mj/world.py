"""The MuJoCo world: harbour, walls, agents and targets, built with ``MjSpec`` (docs/architecture.md).

The world knows MuJoCo and nothing about Voronoi cells. Like dm_control's ``Physics`` it
offers named accessors (positions, velocities) and two verbs: :meth:`World.command` sets the
agents' commanded velocities, :meth:`World.advance` runs physics substeps while the targets'
mocap bodies follow their scripted paths. What an agent *is* (its bodies, actuators, low-level
control and energy accounting) is its vehicle model's business (:mod:`maacc_mj.vehicles`);
where it lives in the model is :class:`~maacc_mj.vehicles.AgentIndex`.

Facts this relies on (measured; tests/test_world.py checks them): planar bodies on slide joints, gravity off,
``implicitfast``; read ``qpos``, not ``xpos`` (it lags a substep).
"""
from __future__ import annotations

from dataclasses import dataclass
from typing import Any

import mujoco
import numpy as np

from .contacts import WallContacts
from .harbour import is_harbour
from .resources import mjcf_text
from .targets import TargetPath, targets_positions, targets_state
from .vehicles.base import WALL_BIT, VehicleModel, get_vehicle
from .vehicles.index import AgentIndex
from .vehicles.piece import PieceCopier

#: wall boxes (visual only): thickness (m, outside Ω, inner face on the edge) and half-height (m)
WALL_THICKNESS = 0.05
WALL_HEIGHT = 0.05
#: the walls' contact impedance (MuJoCo ``solimp``): harder than the default (0.9, 0.95)
WALL_SOLIMP = [0.99, 0.999, 0.001, 0.5, 2.0]
#: the half-space walls lie this many hull radii outside the edges (behind the boxes' inner faces)
WALL_PLANE_OFFSET = 0.25
#: the walls' contact time constant in physics steps (MuJoCo's stiffest stable value is 2)
WALL_TIMECONST_STEPS = 2.0
#: top camera height above the water (m; at least the workspace's extent, so the near clipping
#: plane, a fraction of the model's extent, stays above the water) and the margin of its view
TOP_CAMERA_HEIGHT = 5.0
TOP_CAMERA_MARGIN = 1.08
#: MuJoCo's compiler refuses fovy > 180 even for orthographic cameras, where fovy is the
#: visible height in metres: larger views are compiled at this value and set on the compiled
#: model (:func:`set_top_camera_fovy`)
MAX_COMPILED_FOVY = 179.0
#: oblique camera: tilt from vertical (deg), vertical field of view (deg)
OBLIQUE_TILT_DEG = 50.0
OBLIQUE_FOVY_DEG = 45.0


@dataclass
class EnergyAccumulator:
    """Physical actuator work ∫|F·v| dt and ∫‖F‖² dt per agent (SPEC §5)."""

    work: np.ndarray
    force_sq: np.ndarray

    @classmethod
    def zeros(cls, n: int) -> "EnergyAccumulator":
        return cls(np.zeros(n), np.zeros(n))


@dataclass(frozen=True)
class StepArrays:
    """What :meth:`World.advance` recorded over its physics steps (for the vehicle's accounting)."""

    t: np.ndarray  # (s,)
    qpos: np.ndarray  # (s, nq)
    qvel: np.ndarray  # (s, nv)
    v0: np.ndarray  # (n, 2) agents' velocity before the first step


@dataclass(frozen=True)
class StepLog:
    """Per-physics-step record of one :meth:`World.advance`."""

    t: np.ndarray  # (s,)
    qpos: np.ndarray  # (s, nq)
    agent_forces: np.ndarray  # (s, n, 2) force applied over each step (the vehicle's account)
    targets: np.ndarray  # (s, L, 2)
    qvel: np.ndarray | None = None  # (s, nv)
    #: hull–hull contacts MuJoCo found at each physics step (``[agents] collide = true`` only)
    hull_contacts: np.ndarray | None = None  # (s,)


def make_vehicle(scenario) -> VehicleModel:
    """The scenario's vehicle model (``[agents] vehicle``) with its parameters."""
    ag = scenario.agents
    return get_vehicle(ag.vehicle)(ag.vehicle_params, ag)


def build_spec(scenario, vehicle: VehicleModel | None = None) -> mujoco.MjSpec:
    """Assemble the MjSpec from the bundled MJCF pieces and the scenario (no compile)."""
    vehicle = make_vehicle(scenario) if vehicle is None else vehicle
    spec = mujoco.MjSpec.from_string(mjcf_text("scene.xml"))
    spec.option.timestep = scenario.sim.physics_step
    ws = scenario.workspace
    verts = np.asarray(ws.vertices)  # non-convex water: its outline
    center = verts.mean(axis=0)
    extent = float(np.max(verts.max(axis=0) - verts.min(axis=0)))

    water = spec.geom("water")
    water.size = [extent, extent, 0.1]
    water.pos = [center[0], center[1], 0.0]

    if is_harbour(ws):  # non-convex water: finite walls on the land side of every edge
        add_land_walls(spec, ws, scenario.sim.physics_step, scenario.agents.radius)
        verts = np.zeros((0, 2))
    # One box wall outside each edge: inner face on the edge, overlapping corners.
    for k in range(len(verts)):
        a, b = verts[k], verts[(k + 1) % len(verts)]
        d = b - a
        length = float(np.linalg.norm(d))
        normal_out = np.array([d[1], -d[0]]) / length  # CCW polygon: outward is right of the edge
        mid = 0.5 * (a + b) + normal_out * (WALL_THICKNESS / 2)
        ang = float(np.arctan2(d[1], d[0]))
        spec.worldbody.add_geom(
            name=f"wall{k}", type=mujoco.mjtGeom.mjGEOM_BOX,
            size=[length / 2 + WALL_THICKNESS, WALL_THICKNESS / 2, WALL_HEIGHT],
            pos=[mid[0], mid[1], WALL_HEIGHT], quat=[np.cos(ang / 2), 0, 0, np.sin(ang / 2)],
            rgba=[0.45, 0.42, 0.38, 1], contype=WALL_BIT, conaffinity=0,
        )
    if len(verts):
        add_containment_walls(spec, verts, scenario.sim.physics_step, WALL_PLANE_OFFSET * scenario.agents.radius)

    vehicle.add_agents(spec, mujoco.MjSpec.from_string(mjcf_text(vehicle.mjcf)), scenario.agents.n)

    targets = PieceCopier(mujoco.MjSpec.from_string(mjcf_text("target.xml")), spec, "target", "target")
    for h in range(len(scenario.targets)):
        targets.add(h)
    targets.flush()

    # Cameras: orthographic top view fitted to the workspace, and an oblique perspective one.
    top = spec.worldbody.add_camera(name="top", pos=[center[0], center[1], max(TOP_CAMERA_HEIGHT, extent)])
    top.proj = mujoco.mjtProjection.mjPROJ_ORTHOGRAPHIC
    # orthographic: fovy is the visible height in metres (see set_top_camera_fovy beyond 179 m)
    top.fovy = min(extent * TOP_CAMERA_MARGIN, MAX_COMPILED_FOVY)
    obl = spec.worldbody.add_camera(name="oblique", pos=[center[0], center[1] - 1.3 * extent, 2.2 * extent / 2])
    tilt = np.deg2rad(OBLIQUE_TILT_DEG)
    obl.quat = [np.cos(tilt / 2), np.sin(tilt / 2), 0, 0]
    obl.fovy = OBLIQUE_FOVY_DEG
    vehicle.finish_spec(spec, scenario)
    return spec


def set_top_camera_fovy(spec: mujoco.MjSpec, fovy: float) -> float:
    """Set the orthographic top camera's visible height (m) on the spec, clamped to what the
    compiler accepts; returns the value to write into the compiled ``model.cam_fovy``."""
    spec.camera("top").fovy = min(float(fovy), MAX_COMPILED_FOVY)
    return float(fovy)


def _top_fovy(scenario) -> float:
    verts = np.asarray(scenario.workspace.vertices)
    return float(np.max(verts.max(axis=0) - verts.min(axis=0))) * TOP_CAMERA_MARGIN


def add_containment_walls(spec: mujoco.MjSpec, verts: np.ndarray, physics_step: float, offset: float = 0.0) -> None:
    """The walls agents collide with: one half-space (a MuJoCo plane, normal pointing into Ω)
    per edge of the convex polygon ``verts`` (CCW), invisible (group 3, transparent).

    A half-space cannot be tunnelled: its contact always pushes back into Ω however deep a
    hull has gone in one step (a box's contact turns vertical or flips past its mid-plane:
    the thin box walls let an agent commanded 8 m/s through, docs/errors.md). Ω is convex,
    so no half-space cuts into it. The contact is as stiff as MuJoCo allows
    (``solref`` time constant = :data:`WALL_TIMECONST_STEPS` physics steps) and the walls'
    ``priority`` makes their parameters the contact's, so a hull stops within about one
    step's travel; :func:`maacc_mj.guards.containment_speed` bounds the speed accordingly."""
    solref = [WALL_TIMECONST_STEPS * physics_step, 1.0]
    for k in range(len(verts)):
        a, b = verts[k], verts[(k + 1) % len(verts)]
        d = (b - a) / float(np.linalg.norm(b - a))
        x = np.array([d[0], d[1], 0.0])
        z = np.array([-d[1], d[0], 0.0])  # inward normal of a CCW edge
        frame = np.column_stack([x, np.cross(z, x), z]).ravel()
        quat = np.empty(4)
        mujoco.mju_mat2Quat(quat, frame)
        spec.worldbody.add_geom(
            name=f"boundary{k}", type=mujoco.mjtGeom.mjGEOM_PLANE, size=[0.0, 0.0, 1.0],
            pos=[*(0.5 * (a + b) - offset * z[:2]), 0.0], quat=quat, contype=WALL_BIT, conaffinity=0, group=3,
            rgba=[0, 0, 0, 0], priority=1, solref=solref, solimp=WALL_SOLIMP,
        )


#: land walls (non-convex water): wanted thickness in hull radii (thinner where the land is,
#: :meth:`~maacc_mj.harbour.Harbour.wall_boxes`), the largest setback of the second, thick box
#: behind an acute land corner's edge in hull radii, and the half-height in hull radii (at least WALL_HEIGHT)
LAND_WALL_RADII = 4.0
LAND_WALL_TIP_TRIM = 0.5
LAND_WALL_HEIGHT_RADII = 1.0
#: land walls' colour (also the renderer's land)
LAND_RGBA = [0.55, 0.50, 0.42, 1.0]


def add_land_walls(spec: mujoco.MjSpec, harbour: Any, physics_step: float, radius: float) -> int:
    """The walls of non-convex water: one box per edge of the outline and of every obstacle,
    its water face exactly on the edge, spanning the edge, extending into the land by
    :data:`LAND_WALL_RADII` hull radii or less where the land is thinner (a pier narrower
    than that: the box never sticks out into the water beyond), and a second, thick box set
    back from an acute land corner, where the first comes out thin
    (:meth:`~maacc_mj.harbour.Harbour.wall_boxes`). Half-spaces cannot be used (they would
    cut the water on the other side of a pier).

    Nothing tunnels at the containment speed: a box's contact pushes a hull back to the
    water side until the hull's centre passes the box's mid-plane, i.e. for a penetration
    up to r + thickness/2, while commands are clamped so that one step moves a hull at most
    0.5 r (:func:`maacc_mj.guards.containment_speed`; measured deepest penetration ≈ 0.9 ×
    a step's travel ≈ 0.45 r with these stiff contacts). The contacts are as stiff as the
    half-space walls' (``solref``, ``solimp``, ``priority``). Returns the number of boxes."""
    solref = [WALL_TIMECONST_STEPS * physics_step, 1.0]
    want = max(WALL_THICKNESS, LAND_WALL_RADII * radius)
    half_h = max(WALL_HEIGHT, LAND_WALL_HEIGHT_RADII * radius)
    boxes = harbour.wall_boxes(want, LAND_WALL_TIP_TRIM * radius)
    for k, (a, b, th) in enumerate(boxes):
        d = b - a
        length = float(np.linalg.norm(d))
        n = np.array([d[1], -d[0]]) / length
        mid = 0.5 * (a + b) + n * (th / 2)
        ang = float(np.arctan2(d[1], d[0]))
        spec.worldbody.add_geom(
            name=f"land{k}", type=mujoco.mjtGeom.mjGEOM_BOX, size=[length / 2, th / 2, half_h],
            pos=[mid[0], mid[1], half_h], quat=[np.cos(ang / 2), 0, 0, np.sin(ang / 2)],
            rgba=LAND_RGBA, contype=WALL_BIT, conaffinity=0, priority=1, solref=solref, solimp=WALL_SOLIMP,
        )
    return len(boxes)


def agent_index(model: mujoco.MjModel, scenario, vehicle: VehicleModel | None = None) -> AgentIndex:
    """The :class:`AgentIndex` of a model built from ``scenario`` (by :func:`build_spec`)."""
    vehicle = make_vehicle(scenario) if vehicle is None else vehicle
    return AgentIndex.from_model(model, scenario.agents.n, len(scenario.targets), vehicle.actuator_names)


def _mocap_rows(data: mujoco.MjData, mocap: np.ndarray) -> Any:
    """Where :meth:`World.advance` writes the targets' x, y each physics step
    (``rows[...] = xy``, ``xy`` of shape (L, 2) in target order): a view of ``mocap_pos``
    when the mocap ids are consecutive (the models :func:`build_spec` makes), a
    :class:`_MocapScatter` otherwise; None without targets."""
    if len(mocap) == 0:
        return None
    ids = np.asarray(mocap, dtype=int)
    if np.array_equal(ids, np.arange(ids[0], ids[0] + len(ids))):
        return data.mocap_pos[ids[0]:ids[0] + len(ids), :2]
    return _MocapScatter(data.mocap_pos, ids)  # type: ignore[return-value]


class _MocapScatter:
    """``rows[...] = xy`` for mocap ids that are not consecutive (fancy-index assignment)."""

    def __init__(self, mocap_pos: np.ndarray, ids: np.ndarray):
        self._pos, self._ids = mocap_pos, ids

    def __setitem__(self, key: Any, xy: np.ndarray) -> None:
        self._pos[self._ids, :2] = xy


class World:
    """A compiled MuJoCo model of one scenario and its data.

    Agents' positions are the slide joints' ``qpos`` (absolute, metres); commands are
    world-frame velocities (m/s) that the vehicle model turns into actuator controls.
    """

    def __init__(self, scenario, paths: tuple[TargetPath, ...] | None = None):
        self.scenario = scenario
        self.vehicle = make_vehicle(scenario)
        self.spec = build_spec(scenario, self.vehicle)
        self.model = self.spec.compile()
        self.data = mujoco.MjData(self.model)
        self.paths = scenario.target_paths() if paths is None else paths
        self.n_agents = scenario.agents.n
        self.index = agent_index(self.model, scenario, self.vehicle)
        self.model.cam_fovy[mujoco.mj_name2id(self.model, mujoco.mjtObj.mjOBJ_CAMERA, "top")] = (
            _top_fovy(scenario))
        env = scenario.environment
        feels = self.vehicle.feels_current
        #: the uniform water current as MuJoCo's ``opt.wind``, for vehicle models that feel it
        self.current = env if (feels and env.has_current and not env.has_field) else None
        #: a current that varies in space (maacc_mj.environment.CurrentField): the vehicle model
        #: gives each boat its own every physics step (``opt.wind`` stays 0)
        self.field = env.field() if (feels and env.has_field) else None
        #: the wind (maacc_mj.environment.Wind), for vehicle models that feel the current
        self.wind = env.wind_model() if (feels and env.wind_model().on) else None
        #: which hulls may touch a wall in the current advance (contact bits, maacc_mj.contacts)
        self.contacts = WallContacts(self.model, self.index, scenario.workspace, scenario.agents.collide)
        self.vehicle.bind(self)
        self.energy = EnergyAccumulator.zeros(self.n_agents)
        self.reset()

    # ----------------------------------------------------------------- state access
    @property
    def time(self) -> float:
        return float(self.data.time)

    def positions(self) -> np.ndarray:
        return self.data.qpos[self.index.qpos_xy]

    def velocities(self) -> np.ndarray:
        return self.data.qvel[self.index.dof_xy]

    def headings(self) -> np.ndarray:
        """(n,) yaw angles (rad, counter-clockwise from +x)."""
        return self.data.qpos[self.index.qpos_yaw]

    def targets(self, t: float | None = None) -> tuple[np.ndarray, np.ndarray]:
        return targets_state(self.paths, self.time if t is None else t)

    # ----------------------------------------------------------------- verbs
    def reset(self) -> None:
        mujoco.mj_resetData(self.model, self.data)
        #: hull–hull contacts (contact × physics step) since the reset, ``collide = true`` only
        self.hull_contacts_total = 0
        p0 = np.asarray(self.scenario.agents.positions, float)
        self.data.qpos[self.index.qpos_xy] = p0
        self._move_targets(0.0)
        if self.current is not None:
            self.model.opt.wind[:2] = self.current.current_at(0.0)
        self.vehicle.reset(self)
        mujoco.mj_forward(self.model, self.data)
        self.energy = EnergyAccumulator.zeros(self.n_agents)

    def set_positions(self, positions: np.ndarray) -> None:
        """Place the agents (at rest) — for tests and for restoring snapshots."""
        self.data.qpos[self.index.qpos_xy] = positions
        self.data.qvel[self.index.dof_xy] = 0.0
        mujoco.mj_forward(self.model, self.data)

    def set_command_kind(self, kind: str) -> None:
        """What :meth:`command` will be given: ``"velocity"`` (world-frame m/s, the default) or
        another kind the vehicle model accepts (``otter``: ``"thrust"``, N per propeller)."""
        self.vehicle.set_command_kind(kind)

    def command(self, u: np.ndarray) -> np.ndarray:
        """Set commanded velocities (n, 2) through the vehicle model (a speed limit scales
        ‖u_i‖ keeping direction). Returns the command actually applied."""
        u = np.asarray(u, float).reshape(self.n_agents, 2)
        return self.vehicle.command(self, u)

    def advance(self, duration: float) -> StepLog:
        """Step the physics for ``duration`` seconds (a whole number of steps), moving the
        targets' mocap bodies every step and accumulating physical energy (SPEC §5).

        Returns the per-substep log (time, qpos, actuator forces, target positions) so the
        caller can keep traces without a Python callback per physics step."""
        m, d = self.model, self.data
        dt = m.opt.timestep
        steps = int(round(duration / dt))
        ts = d.time + dt * np.arange(1, steps + 1)
        tpos = targets_positions(self.paths, ts)
        # one allocation for both (C-contiguous halves): at n = 1000 it is ≥ 4 MiB, which NumPy
        # asks the kernel to back with huge pages (one fault per 2 MiB, not per 4 kB page)
        block = np.empty(steps * (m.nq + m.nv))
        qpos = block[:steps * m.nq].reshape(steps, m.nq)
        qvel = block[steps * m.nq:].reshape(steps, m.nv)
        mocap = self.index.mocap
        v0 = d.qvel[self.index.dof_xy]
        self.contacts.update(self.positions(), self.vehicle.reach(self, steps * dt))
        # views into MjData's buffers, taken once: an attribute access builds a new array
        # object (≈ 0.3 µs), a per-step cost as large as the copy it feeds
        qp, qv = d.qpos, d.qvel
        mp = _mocap_rows(d, mocap)
        step = mujoco.mj_step
        hook = self.vehicle.substep
        count = self.scenario.agents.collide
        hulls = np.zeros(steps, np.int64) if count else None
        if hook is None:
            for s in range(steps):
                if mp is not None:
                    mp[...] = tpos[s]
                step(m, d)
                qpos[s] = qp
                qvel[s] = qv
                if count and d.ncon:
                    hulls[s] = self._hull_contacts()  # type: ignore[index]
        else:  # the vehicle's per-step hook between the force and the integration stages
            cur = self.current
            winds = None if cur is None or cur.steady else cur.current_at(ts - dt)
            wind = m.opt.wind
            for s in range(steps):
                if mp is not None:
                    mp[...] = tpos[s]
                if winds is not None:
                    wind[:2] = winds[s]
                mujoco.mj_step1(m, d)
                hook(self, s, steps)
                mujoco.mj_step2(m, d)
                qpos[s] = qp
                qvel[s] = qv
                if count and d.ncon:
                    hulls[s] = self._hull_contacts()  # type: ignore[index]
        if hulls is not None:
            self.hull_contacts_total += int(hulls.sum())
        f = self.vehicle.account(self, StepArrays(t=ts, qpos=qpos, qvel=qvel, v0=v0))
        return StepLog(t=ts, qpos=qpos, agent_forces=f, targets=tpos, qvel=qvel, hull_contacts=hulls)

    def _hull_contacts(self) -> int:
        """Contacts of the current step between two different agents' geoms (not walls)."""
        d, m = self.data, self.model
        g = d.contact.geom[: d.ncon]
        b = m.body_rootid[m.geom_bodyid[g]]
        return int(((b[:, 0] != 0) & (b[:, 1] != 0) & (b[:, 0] != b[:, 1])).sum())

    def _move_targets(self, t: float) -> None:
        if len(self.index.mocap) == 0:
            return
        pos, _ = targets_state(self.paths, t)
        self.data.mocap_pos[self.index.mocap, :2] = pos

    # ----------------------------------------------------------------- snapshots
    def get_state(self) -> np.ndarray:
        spec = mujoco.mjtState.mjSTATE_FULLPHYSICS
        out = np.empty(mujoco.mj_stateSize(self.model, spec))
        mujoco.mj_getState(self.model, self.data, out, spec)
        return out

    def set_state(self, state: np.ndarray) -> None:
        mujoco.mj_setState(self.model, self.data, state, mujoco.mjtState.mjSTATE_FULLPHYSICS)
        mujoco.mj_forward(self.model, self.data)
