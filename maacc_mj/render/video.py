"""Headless videos of a run from its recorded MuJoCo states.

One frame function, :meth:`FrameRenderer.frame`, turns a time ``t`` into an RGB array from
the run's *recorded* states (``trace_qpos`` / ``trace_targets`` of ``metrics.npz``, linearly
interpolated to ``t``) — it never simulates. ``maacc-mj run --video`` and
``maacc-mj render RUN_DIR`` both call :func:`render_run` on the finished run folder, so the
frames are identical whatever produced them.

Per frame: set ``qpos`` and the targets' ``mocap_pos``, ``mj_kinematics``, re-colour the water
plane's texture with φ(·, t) and upload it, ``update_scene``, append overlay geoms (harbour
outline, Voronoi edges, centroids, trails, risk ellipses), ``render``, then the text line.
Rendering runs in this thread; text + encoding (an ``ffmpeg`` subprocess fed through a pipe)
run in a worker thread, so the two cores overlap. Shadows, MSAA, reflections, skybox off.

Outputs (in the run folder unless ``out`` is given): ``video.mp4`` (H.264, yuv420p, even
dimensions) and, with ``gif=True``, ``video.gif``. Files are written under a temporary name
and renamed when complete.
"""
from __future__ import annotations

import os
import queue
import threading
import warnings
from collections.abc import Callable, Iterator
from dataclasses import asdict, dataclass, field, replace
from pathlib import Path
from typing import Any

import numpy as np

from ..scenario import RenderSpec
from ..schema import MaaccWarning
from .backend import RenderUnavailable, ensure_backend

__all__ = ["RenderOptions", "Recording", "FrameRenderer", "render_run", "iter_frames",
           "frame_times", "RenderUnavailable", "RenderWarning", "warn_trace_rate"]

CAMERAS = ("top", "oblique")
#: the oblique view's sky (MuJoCo's gradient skybox): zenith and horizon colours
SKY_TOP = (0.42, 0.58, 0.78)
SKY_HORIZON = (0.86, 0.90, 0.94)


_SPEC = RenderSpec()


#: metrics.npz keys of maacc_mj.effects the video draws (lost agents, beliefs, estimates)
EFFECT_KEYS = ("alive", "belief_positions", "target_estimates", "target_covariances")


@dataclass(frozen=True)
class RenderOptions:
    """What to render; defaults come from the scenario's ``[render]`` table."""

    # the scenario's [render] keys, with its defaults (one place: scenario.RenderSpec)
    width: int = _SPEC.width
    height: int = _SPEC.height
    fps: int = _SPEC.fps
    frames_per_sim_second: float = _SPEC.frames_per_sim_second
    camera: str = _SPEC.camera
    gif: bool = _SPEC.gif
    trail_seconds: float | None = _SPEC.trail_seconds  # None: by team size (RenderSpec.trails)
    line_scale: float = _SPEC.line_scale
    centroid_scale: float = _SPEC.centroid_scale
    paths: bool = _SPEC.paths  # non-convex water: each agent's geodesic path to its goal
    # renderer-only options
    mp4: bool = True
    trail_step: float = 1.0  # seconds between trail vertices (geoms cost render time)
    texture_size: int = 256
    heatmap: bool = True
    overlays: bool = True
    text: bool = True
    crf: int = 20
    preset: str = "veryfast"
    gif_width: int = 320  # GIFs are large: scaled down to this width (never up) ...
    gif_fps: int = 15     # ... and at most this many frames per second
    believed_cells: bool = False  # faults/comms runs: each agent's own (believed) cell too
    safety_radii: bool = True  # safety-layer runs: each vehicle's safety radius

    @classmethod
    def from_scenario(cls, scenario, **overrides) -> "RenderOptions":
        opts = cls(**asdict(scenario.render)).with_(**overrides)
        return opts.for_team(scenario.agents.n)

    def for_team(self, n_agents: int) -> "RenderOptions":
        """These options with the defaults that depend on the team size filled in."""
        if self.trail_seconds is not None:
            return self
        return replace(self, trail_seconds=RenderSpec(trail_seconds=None).trails(n_agents))

    def with_(self, **overrides) -> "RenderOptions":
        o = replace(self, **{k: v for k, v in overrides.items() if v is not None})
        if o.camera not in CAMERAS:
            raise ValueError(f"camera must be one of {', '.join(CAMERAS)}, got {o.camera!r}")
        if o.width < 2 or o.height < 2 or o.fps <= 0 or o.frames_per_sim_second <= 0:
            raise ValueError(f"bad render size/rate: {o.width}x{o.height}, fps {o.fps}, "
                             f"frames per simulated second {o.frames_per_sim_second}")
        # H.264 with yuv420p needs even dimensions: round up.
        return replace(o, width=o.width + o.width % 2, height=o.height + o.height % 2)


@dataclass
class Recording:
    """The recorded states of a finished run, interpolated to any time in [0, T]."""

    scenario: Any  # maacc_mj.scenario.Scenario
    controller: str
    trace_t: np.ndarray        # (T,)
    trace_qpos: np.ndarray     # (T, nq)
    trace_targets: np.ndarray  # (T, L, 2)
    t: np.ndarray              # (K,) control instants
    centroids: np.ndarray      # (K, n, 2)
    H_norm: np.ndarray         # (K,)
    team_energy: np.ndarray    # (K,) Σ_i ∫‖u_i‖² dt so far
    positions: np.ndarray | None = field(repr=False, default=None)  # (K, n, 2)
    #: faults, comms, estimation (maacc_mj.effects): alive, belief_positions, target estimates
    extras: dict = field(repr=False, default_factory=dict)
    #: a boat model's own per-row arrays (``boat_*`` of metrics.npz; empty for holonomic runs)
    boat: dict = field(repr=False, default_factory=dict)
    #: the safety layer's (maacc_mj.safety): ``modified`` (K, n) and ``radius`` (m, half the
    #: centre-to-centre distance it keeps); empty without the layer
    safety: dict = field(repr=False, default_factory=dict)

    @classmethod
    def from_run_dir(cls, run_dir, scenario=None, run=None) -> "Recording":
        """The recording of a finished run folder (``run`` = (summary, metrics) when they
        are not on disk yet)."""
        from ..outputs import OutputError, load_run

        summary, m = load_run(run_dir) if run is None else run
        missing = [k for k in ("trace_t", "trace_targets", "t", "centroids", "H_norm",
                               "energy_cumulative", "positions") if k not in m]
        if "scenario_definition" not in summary and scenario is None:
            raise OutputError(Path(run_dir) / "summary.json", "is damaged: no scenario_definition")
        if scenario is None:
            from ..scenario import scenario_from_summary

            scenario = scenario_from_summary(summary, str(run_dir))
        if "trace_qpos" not in m:
            raise ValueError(f"{run_dir}: metrics.npz has no trace_qpos (recorded states)")
        if missing:
            raise OutputError(Path(run_dir) / "metrics.npz", f"is damaged: no {', '.join(missing)}")
        return cls(scenario=scenario, controller=str(summary.get("controller", "?")),
                   trace_t=m["trace_t"], trace_qpos=m["trace_qpos"],
                   trace_targets=m["trace_targets"].reshape(len(m["trace_t"]), -1, 2),
                   t=m["t"], centroids=m["centroids"], H_norm=m["H_norm"],
                   team_energy=m["energy_cumulative"].sum(axis=1), positions=m["positions"],
                   extras={k: m[k] for k in EFFECT_KEYS if k in m},
                   boat={k: m[k] for k in m if k.startswith("boat_")},
                   safety=_safety_extras(summary, m))

    @property
    def duration(self) -> float:
        return float(self.trace_t[-1])

    def modified_at(self, t: float) -> np.ndarray | None:
        """Which vehicles' commands the safety layer changed for the period containing t."""
        a = self.safety.get("modified")
        return None if a is None else np.asarray(a[self.row_at(t)], bool)

    def row_at(self, t: float) -> int:
        """The last control instant at or before t."""
        return int(np.clip(np.searchsorted(self.t, t + 1e-9, side="right") - 1, 0, len(self.t) - 1))

    def alive_at(self, t: float) -> np.ndarray | None:
        a = self.extras.get("alive")
        return None if a is None else np.asarray(a[self.row_at(t)], bool)

    def _interp_index(self, t: float) -> tuple[int, float]:
        tt = self.trace_t
        j = int(np.clip(np.searchsorted(tt, t, side="right") - 1, 0, len(tt) - 2)) if len(tt) > 1 else 0
        if len(tt) == 1:
            return 0, 0.0
        w = float(np.clip((t - tt[j]) / (tt[j + 1] - tt[j]), 0.0, 1.0))
        return j, w

    def state_at(self, t: float) -> tuple[np.ndarray, np.ndarray]:
        """(qpos (nq,), targets (L, 2)) at time t, linear between recorded samples."""
        j, w = self._interp_index(t)
        if len(self.trace_t) == 1:
            return self.trace_qpos[0].copy(), self.trace_targets[0].copy()
        q = (1 - w) * self.trace_qpos[j] + w * self.trace_qpos[j + 1]
        p = (1 - w) * self.trace_targets[j] + w * self.trace_targets[j + 1]
        return q, p

    def target_velocity_at(self, t: float) -> np.ndarray:
        """(L, 2) the targets' velocities at t, from the recorded positions around it."""
        tt = self.trace_t
        if len(tt) < 2:
            return np.zeros_like(self.trace_targets[0])
        j, _ = self._interp_index(t)
        return (self.trace_targets[j + 1] - self.trace_targets[j]) / (tt[j + 1] - tt[j])

    def control_at(self, t: float) -> tuple[np.ndarray, float, float]:
        """(centroids (n, 2), H_norm, team energy so far), linear between control instants."""
        tk = self.t
        j = int(np.clip(np.searchsorted(tk, t, side="right") - 1, 0, max(len(tk) - 2, 0)))
        if len(tk) == 1:
            return self.centroids[0], float(self.H_norm[0]), float(self.team_energy[0])
        w = float(np.clip((t - tk[j]) / (tk[j + 1] - tk[j]), 0.0, 1.0))
        lerp = lambda a: (1 - w) * a[j] + w * a[j + 1]
        return lerp(self.centroids), float(lerp(self.H_norm)), float(lerp(self.team_energy))


class RenderWarning(MaaccWarning):
    """A video that will not look like the run (too few recorded states for its frames)."""


def _safety_extras(summary, m) -> dict:
    s = summary.get("safety") if isinstance(summary, dict) else None
    if not s or "safety_modified" not in m:
        return {}
    return {"modified": m["safety_modified"],
            "radius": float(s["hull_radius"]) + 0.5 * float(s["min_separation_required"])}


def warn_trace_rate(trace_t: np.ndarray, frames_per_sim_second: float) -> None:
    """A :class:`RenderWarning` when the run recorded its MuJoCo state less often than the
    video shows frames (``sim.trace_rate`` < ``frames_per_sim_second``): frames in between
    are interpolated, and a single recorded state makes a still."""
    tt = np.asarray(trace_t, float)
    if len(tt) < 2:
        warnings.warn("the run recorded a single MuJoCo state (sim.trace_rate is too low for its "
                      "duration): the video is a still; raise sim.trace_rate", RenderWarning, stacklevel=3)
        return
    rate = 1.0 / float(np.max(np.diff(tt)))
    if rate < frames_per_sim_second * (1 - 1e-9):
        warnings.warn(f"the run recorded its MuJoCo state at {rate:.3g} Hz (sim.trace_rate), fewer times than "
                      f"the video's {frames_per_sim_second:g} frames per simulated second: frames in between "
                      f"are interpolated; raise sim.trace_rate to at least {frames_per_sim_second:g}",
                      RenderWarning, stacklevel=3)


def frame_times(duration: float, frames_per_sim_second: float) -> np.ndarray:
    """Frame instants k/f for k = 0..⌊T·f⌋ (both ends included when T·f is whole)."""
    n = int(np.floor(duration * frames_per_sim_second + 1e-9))
    return np.arange(n + 1) / frames_per_sim_second


def text_strip_height(opts: RenderOptions) -> int:
    """Pixels at the top of each frame taken by the status line (0 without text)."""
    return int(max(10, round(opts.height / 30)) * 1.5) if opts.text else 0


def _fit_top_camera(spec, scenario, opts: RenderOptions, margin: float = 0.04) -> float:
    """Fit the orthographic "top" camera to the workspace for this image size, leaving the
    status line's strip free above it (orthographic: ``fovy`` is the visible height, m).
    Returns the visible height, to be set on the compiled model (the compiler refuses more
    than 180, see :func:`maacc_mj.world.set_top_camera_fovy`)."""
    from ..world import set_top_camera_fovy

    v = np.asarray(scenario.workspace.vertices, float)
    lo, hi = v.min(axis=0), v.max(axis=0)
    ext = (hi - lo) * (1 + 2 * margin) + 2 * 0.05  # walls
    f = text_strip_height(opts) / opts.height
    fovy = max(ext[1] / (1 - f), ext[0] * opts.height / opts.width)
    cam = spec.camera("top")
    mid = 0.5 * (lo + hi)
    cam.pos = [mid[0], mid[1] + 0.5 * f * fovy, float(cam.pos[2])]
    return set_top_camera_fovy(spec, fovy)


#: more scene geoms for non-convex water: its cells' boundary chords and the agents' paths
HARBOUR_EXTRA_GEOMS = 20000


def scene_capacity(model, n_agents: int, opts: RenderOptions, safety: bool = False) -> int:
    """Scene geoms a frame needs: the model's, the outline and risk ellipses, ≈ 3 Voronoi
    edges and 2 centroid discs per agent, the trails' segments, and with the safety layer
    two rings of :data:`~maacc_mj.render.effects.RING_SEGMENTS` per agent (at least 4000)."""
    trail = int(np.ceil(opts.trail_seconds / opts.trail_step)) + 1 if opts.trail_seconds else 0
    from .effects import RING_SEGMENTS

    ring = 2 * RING_SEGMENTS if safety else 0
    return max(4000, int(model.ngeom) + 200 + 33 * int(model.nmocap) + n_agents * (6 + trail + ring))


def _render_spec(scenario, opts: RenderOptions):
    """The world's MjSpec plus a dynamic texture on the water plane (no World is built), and
    the top camera's visible height (m) to set on the compiled model."""
    import mujoco

    from ..world import build_spec

    spec = build_spec(scenario)
    g = spec.visual.global_
    g.offwidth = max(int(g.offwidth), opts.width)
    g.offheight = max(int(g.offheight), opts.height)
    spec.visual.quality.shadowsize = 0
    spec.visual.quality.offsamples = 0
    top_fovy = _fit_top_camera(spec, scenario, opts)
    if opts.heatmap:
        N = opts.texture_size
        spec.add_texture(name="risk", type=mujoco.mjtTexture.mjTEXTURE_2D, width=N, height=N,
                         nchannel=3, builtin=mujoco.mjtBuiltin.mjBUILTIN_FLAT,
                         rgb1=[0.16, 0.32, 0.5], rgb2=[0.16, 0.32, 0.5])
        mat = spec.add_material(name="risk")
        mat.textures[mujoco.mjtTextureRole.mjTEXROLE_RGB] = "risk"
        mat.texuniform = False
        mat.texrepeat = [1, 1]
        mat.specular = 0.0
        mat.shininess = 0.0
        mat.reflectance = 0.0
        mat.emission = 1.0  # texture colours shown as they are, independent of the light
        spec.geom("water").material = "risk"
    # a sky above the horizon, so the oblique view does not end in a black void
    spec.add_texture(name="sky", type=mujoco.mjtTexture.mjTEXTURE_SKYBOX, builtin=mujoco.mjtBuiltin.mjBUILTIN_GRADIENT,
                     rgb1=SKY_TOP, rgb2=SKY_HORIZON, width=64, height=64)
    return spec, top_fovy


class FrameRenderer:
    """The frame function: ``frame(t) -> (H, W, 3) uint8`` from a :class:`Recording`.

    Use as a context manager (or call :meth:`close`): the GL context is released explicitly,
    never left to interpreter shutdown.
    """

    def __init__(self, recording: Recording, options: RenderOptions | None = None):
        ensure_backend()
        import mujoco

        from ..density import RiskDensity
        from .backend import check_image_size
        from .overlays import HeatTexture, TextOverlay

        self.rec = recording
        sc = recording.scenario
        self.opts = opts = (options or RenderOptions.from_scenario(sc)).for_team(sc.agents.n)
        check_image_size(opts.width, opts.height)
        self.spec, top_fovy = _render_spec(sc, opts)
        self.model = m = self.spec.compile()
        m.cam_fovy[mujoco.mj_name2id(m, mujoco.mjtObj.mjOBJ_CAMERA, "top")] = top_fovy
        self.data = mujoco.MjData(m)
        if m.nq != recording.trace_qpos.shape[1]:
            raise ValueError(f"recorded qpos has {recording.trace_qpos.shape[1]} entries, the "
                             f"scenario's model {m.nq}: the run folder does not match its scenario")
        self._mj = mujoco
        self._RiskDensity = RiskDensity
        n = sc.agents.n
        from ..world import agent_index

        self.index = agent_index(m, sc)
        from ..harbour import is_harbour

        #: non-convex water (docs/harbours.md): its rings (outline, obstacles) and geodesic cells
        self._harbour = is_harbour(sc.workspace)
        extra = HARBOUR_EXTRA_GEOMS if self._harbour else 0  # curved cell boundaries, paths
        self.renderer = mujoco.Renderer(m, opts.height, opts.width,
                                        max_geom=scene_capacity(m, n, opts, bool(recording.safety)) + extra)
        self._closed = False
        scn = self.renderer.scene
        for flag in (mujoco.mjtRndFlag.mjRND_SHADOW, mujoco.mjtRndFlag.mjRND_REFLECTION,
                     mujoco.mjtRndFlag.mjRND_SKYBOX, mujoco.mjtRndFlag.mjRND_FOG):
            scn.flags[flag] = False
        # the top view sees only water; the oblique one sees the horizon: a sky behind it
        scn.flags[mujoco.mjtRndFlag.mjRND_SKYBOX] = opts.camera == "oblique"
        self.camera = opts.camera
        self.vopt = mujoco.MjvOption()
        verts = np.asarray(sc.workspace.vertices, float)
        self._outline = np.vstack([verts, verts[:1]])
        if self._harbour:
            from .land import rings

            self._rings = rings(sc.workspace)
        self.heat = None
        if opts.heatmap:
            center = np.asarray(m.geom_pos[mujoco.mj_name2id(m, mujoco.mjtObj.mjOBJ_GEOM, "water")][:2])
            half = float(m.geom_size[mujoco.mj_name2id(m, mujoco.mjtObj.mjOBJ_GEOM, "water")][0])
            vmax = sc.density.phi0 + 1.0
            self.heat = HeatTexture(opts.texture_size, center, half, sc.workspace, vmax)
            self._texid = mujoco.mj_name2id(m, mujoco.mjtObj.mjOBJ_TEXTURE, "risk")
            a = int(m.tex_adr[self._texid])
            self._texslice = slice(a, a + opts.texture_size ** 2 * 3)
        self.text = TextOverlay(opts.width, opts.height) if opts.text else None
        from ..palette import agent_color

        self._colors = [np.asarray(agent_color(i), float) for i in range(n)]
        self._px = opts.height / 240.0  # line widths scale with the image
        hulls = [mujoco.mj_name2id(m, mujoco.mjtObj.mjOBJ_GEOM, f"agent{i}/hull") for i in range(n)]
        self._hull_of = np.array([i for i, g in enumerate(hulls) if g >= 0], dtype=int)  # agents with a hull
        self._hulls = np.array([g for g in hulls if g >= 0], dtype=int)
        self._hull_rgba = m.geom_rgba[self._hulls].copy()
        # boats (a vehicle with a heading and boat metrics): symbols, current, thrust energy
        self._boats = "boat_heading" in recording.boat
        self._mpp = float(m.cam_fovy[mujoco.mj_name2id(m, mujoco.mjtObj.mjOBJ_CAMERA, "top")]) / opts.height
        self._qpos = np.zeros(m.nq)
        markers = [mujoco.mj_name2id(m, mujoco.mjtObj.mjOBJ_GEOM, f"target{h}/marker") for h in range(len(sc.targets))]
        #: a target's marker is drawn this far inside Ω at least (a target stopped at the wall)
        self._marker_r = max([float(m.geom_size[g][0]) for g in markers if g >= 0], default=0.0)

    # ------------------------------------------------------------------ pieces
    def marker_positions(self, targets: np.ndarray) -> np.ndarray:
        """Where the targets' markers are drawn: the targets, moved inside Ω by the marker's
        radius where they are nearer the boundary (a target stopped at the wall keeps its
        whole marker on the water; the density and its ellipse stay at the true position)."""
        if len(targets) == 0 or self._marker_r <= 0:
            return targets
        ws = self.rec.scenario.workspace
        try:
            return ws.project_inside(targets, margin=self._marker_r)
        except ValueError:  # a workspace thinner than the marker
            return targets

    def set_state(self, t: float) -> tuple[np.ndarray, np.ndarray]:
        """Put the recorded state at t into ``data``; return (agent positions, targets)."""
        qpos, targets = self.rec.state_at(t)
        self._qpos = qpos
        d = self.data
        d.qpos[:] = qpos
        if len(self.index.mocap):
            d.mocap_pos[self.index.mocap, :2] = self.marker_positions(targets)
        self._mj.mj_kinematics(self.model, d)
        self._mj.mj_camlight(self.model, d)  # cameras and lights: not part of mj_kinematics
        return self.index.positions(qpos), targets

    def heat_image(self, t: float) -> np.ndarray | None:
        """The water texture (N, N, 3) at time t: φ(·, t) through the colour map (pure; may
        run in another thread, see :func:`render_run`)."""
        if self.heat is None:
            return None
        sc = self.rec.scenario
        _, targets = self.rec.state_at(t)
        return self.heat.image(self._RiskDensity(sc.density.phi0, sc.density.beta, targets))

    def _upload_heat(self, image: np.ndarray) -> None:
        self.model.tex_data[self._texslice] = image.reshape(-1)
        r = self.renderer
        r._gl_context.make_current()
        self._mj.mjr_uploadTexture(self.model, r._mjr_context, self._texid)

    def _trail(self, i: int, t: float, p_now: np.ndarray) -> np.ndarray:
        rec, o = self.rec, self.opts
        t0 = max(0.0, t - (o.trail_seconds or 0.0))
        ts = np.arange(np.ceil(t0 / o.trail_step) * o.trail_step, t, o.trail_step)
        if len(ts) == 0:
            return p_now[None]
        qx, qy = self.index.qpos_xy[i]
        xs = np.interp(ts, rec.trace_t, rec.trace_qpos[:, qx])
        ys = np.interp(ts, rec.trace_t, rec.trace_qpos[:, qy])
        return np.vstack([np.stack([xs, ys], axis=1), p_now[None]])

    def _add_overlays(self, t: float, pos: np.ndarray, targets: np.ndarray) -> None:
        from .overlays import GeomBatch, ellipse_points, voronoi_edges

        sc = self.rec.scenario
        b = GeomBatch(self.renderer.scene)
        w = self._px * self.opts.line_scale
        alive = self.rec.alive_at(t)
        live = np.ones(len(pos), bool) if alive is None else alive
        cents, _, _ = self.rec.control_at(t)
        if self._harbour:
            from .land import cell_segments, geodesic_state, goal_paths

            for ring in self._rings:
                b.lines(ring, (1.0, 1.0, 1.0, 1.0), 2.0 * w, z=0.004)
            try:
                edges = cell_segments(geodesic_state(sc, pos[live], targets, t))
            except ValueError:
                edges = np.zeros((0, 2, 2))
            if self.opts.paths:
                for a, path in zip(np.flatnonzero(live).tolist(), goal_paths(sc.workspace, pos[live], cents[live])):
                    c = self._colors[a]
                    b.lines(path, (0.5 + 0.5 * c[0], 0.5 + 0.5 * c[1], 0.5 + 0.5 * c[2], 1.0), 1.0 * w, z=0.0045)
        else:
            b.lines(self._outline, (1.0, 1.0, 1.0, 1.0), 2.0 * w, z=0.004)
            try:
                edges = voronoi_edges(pos[live], sc.workspace)
            except ValueError:
                edges = np.zeros((0, 2, 2))
        b.segments(edges, (0.95, 0.95, 0.95, 1.0), 1.5 * w, z=0.003)
        for h in range(len(targets)):
            b.lines(ellipse_points(targets[h], sc.density.beta, 32), (0.9, 0.15, 0.15, 1.0), 1.5 * w, z=0.004)
        r = sc.agents.radius
        if self._boats:
            from .boats import draw_boats, draw_current, draw_field, draw_threats, draw_wind

            r = max(r, 9.0 * self._mpp)  # centroid markers a few pixels wide at any scale
            draw_boats(b, pos, self.index.headings(self._qpos), self._colors, self._mpp,
                       2.0 * sc.agents.radius, w)
            env = sc.environment
            if env.has_field:  # a current that varies in space: arrows on the water
                field = self._field_cache()
                draw_field(b, field, t, sc.workspace, self._mpp, w, self._field_vmax)
            else:
                draw_current(b, self._boat_row("boat_current", t), self._outline, self._mpp, w)
            if "boat_wind" in self.rec.boat:
                draw_wind(b, np.asarray(self._boat_row("boat_wind", t))[0], self._outline, self._mpp, w)
            draw_threats(b, self.marker_positions(targets), self.rec.target_velocity_at(t), self._mpp, w)
        r *= self.opts.centroid_scale
        for i, c in enumerate(self._colors):
            if (self.opts.trail_seconds or 0.0) > 0:
                # boats: thinner than the true-size hull they lead to
                b.lines(self._trail(i, t, pos[i]), (c[0], c[1], c[2], 1.0), (0.6 if self._boats else 1.5) * w,
                        z=0.002)
            if not live[i] or r <= 0:
                continue
            b.disc(cents[i], 0.45 * r, (1.0, 1.0, 1.0, 1.0), z=0.005)
            b.disc(cents[i], 0.30 * r, (c[0] * 0.7, c[1] * 0.7, c[2] * 0.7, 1.0), z=0.006)
        if self.rec.safety:
            from .effects import add_safety_overlays

            add_safety_overlays(b, self.rec, t, pos, self._colors, w, radii=self.opts.safety_radii)
        if self.rec.extras:
            from .effects import add_video_overlays

            add_video_overlays(b, self.rec, t, self._colors, w, believed=self.opts.believed_cells)

    def _field_cache(self):
        """The scenario's current field and its top speed over the arrows' grid (once)."""
        if getattr(self, "_field", None) is None:
            from .boats import field_arrows

            sc = self.rec.scenario
            self._field = sc.environment.field()
            ts = np.linspace(0.0, sc.sim.duration, 5)
            self._field_vmax = max(float(np.hypot(*field_arrows(self._field, t, sc.workspace)[1].T).max(initial=0.0))
                                   for t in ts)
        return self._field

    def _boat_row(self, key: str, t: float) -> np.ndarray:
        """A ``boat_*`` array at time t, linear between control instants."""
        a, tk = self.rec.boat[key], self.rec.t
        k = int(np.clip(np.searchsorted(tk, t, side="right") - 1, 0, len(tk) - 1))
        if k + 1 >= len(tk):
            return np.asarray(a[k])
        w = float(np.clip((t - tk[k]) / (tk[k + 1] - tk[k]), 0.0, 1.0))
        return (1 - w) * np.asarray(a[k]) + w * np.asarray(a[k + 1])

    def status(self, t: float) -> str:
        _, hn, energy = self.rec.control_at(t)
        if self._boats:
            from .boats import current_label, wind_label

            kj = float(np.nansum(self._boat_row("boat_thrust_energy", t))) / 1e3
            env = self.rec.scenario.environment
            if env.has_field or "boat_wind" in self.rec.boat and np.any(self.rec.boat["boat_wind"]):
                # varying water and air: a shorter line with the current at the boats and the wind
                if env.has_field and "boat_local_current" in self.rec.boat:
                    sp = np.hypot(*np.asarray(self._boat_row("boat_local_current", t)).T)
                    cur = f"current {sp.min():.2f}-{sp.max():.2f} m/s"
                else:
                    cur = current_label(self._boat_row("boat_current", t))
                wind = wind_label(self._boat_row("boat_wind", t)[0]) if "boat_wind" in self.rec.boat else ""
                return f"t = {t:.0f} s  {self.rec.controller}  H {hn:.3f}  {kj:.1f} kJ  {cur}  {wind}".rstrip()
            return (f"t = {t:.0f} s  {self.rec.controller}  H_norm {hn:.3f}  "
                    f"thrust energy {kj:.1f} kJ  {current_label(self._boat_row('boat_current', t))}")
        return (f"t = {t:6.1f} s   {self.rec.controller}   H_norm = {hn:.4f}   "
                f"team energy = {energy:.3f} m²/s")

    # ------------------------------------------------------------------ the frame function
    def scene_rgb(self, t: float, heat: np.ndarray | None = None) -> np.ndarray:
        """The rendered image at t, before the text line (``heat``: ``heat_image(t)`` if
        already computed)."""
        pos, targets = self.set_state(t)
        if self.heat is not None:
            img = self.heat_image(t) if heat is None else heat
            assert img is not None  # self.heat is set
            self._upload_heat(img)
        alive = self.rec.alive_at(t)
        if alive is not None:  # a lost agent is greyed out
            from .effects import LOST_RGBA

            self.model.geom_rgba[self._hulls] = np.where(alive[self._hull_of, None], self._hull_rgba, LOST_RGBA)
        r = self.renderer
        r.update_scene(self.data, camera=self.camera, scene_option=self.vopt)
        if self.opts.overlays:
            self._add_overlays(t, pos, targets)
        return r.render()

    def finish(self, t: float, rgb: np.ndarray) -> np.ndarray:
        """Add the text line (in place) — the part that may run in another thread."""
        if self.text is not None:
            self.text.draw(rgb, self.status(t))
            from .overlays import draw_legend, draw_scale_bar

            if self.camera == "top":  # orthographic: one scale for the whole frame
                draw_scale_bar(rgb, self._mpp, self.text.size)
            draw_legend(rgb, self._legend_items(), self.text.size)
        return rgb

    def _legend_items(self) -> list[tuple[str, str, tuple]]:
        """(kind, label, rgb) rows of the frame's small legend."""
        items: list[tuple[str, str, tuple]] = [("dot", "agent" if not self._boats else "boat", (240, 200, 60)),
                                               ("ring", "centroid", (255, 255, 255)),
                                               ("line", "Voronoi cell", (242, 242, 242)),
                                               ("ring", "risk ellipse (β)", (230, 38, 38))]
        if self._boats:
            from .boats import boat_style

            style = boat_style(self._mpp, 2.0 * self.rec.scenario.agents.radius)
            items[0] = ("dot", "boat, true size" if style == "hull" else "boat (symbol, not to scale)", (240, 200, 60))
        return items

    def frame(self, t: float) -> np.ndarray:
        """The complete frame at time t: (height, width, 3) uint8."""
        return self.finish(t, self.scene_rgb(t))

    def close(self) -> None:
        if not self._closed:
            self._closed = True
            self.renderer.close()

    def __enter__(self) -> "FrameRenderer":
        return self

    def __exit__(self, *exc) -> None:
        self.close()

    def __del__(self) -> None:  # pragma: no cover - safety net
        try:
            self.close()
        except Exception:
            pass


def iter_frames(run_dir, *, scenario=None, options: RenderOptions | None = None,
                **overrides) -> Iterator[tuple[float, np.ndarray]]:
    """Yield (t, rgb) for every frame of a finished run (single-threaded, for tests/tools)."""
    rec = Recording.from_run_dir(run_dir, scenario)
    opts = options or RenderOptions.from_scenario(rec.scenario, **overrides)
    with FrameRenderer(rec, opts) as fr:
        for t in frame_times(rec.duration, opts.frames_per_sim_second):
            yield float(t), fr.frame(float(t))


def _gif_filter(opts: RenderOptions) -> str:
    gw = min(opts.width, opts.gif_width)
    chain = [] if opts.fps <= opts.gif_fps else [f"fps={opts.gif_fps}"]
    if gw < opts.width:
        chain.append(f"scale={gw}:-2:flags=area")
    pal = "split[a][b];[a]palettegen=max_colors=128:stats_mode=diff[p];[b][p]paletteuse=dither=bayer"
    return ",".join(chain + [pal])


class _Sink:
    """ffmpeg writers for MP4 (libx264, yuv420p) and GIF, to temporary names."""

    def __init__(self, targets: list[tuple[Path, str]], opts: RenderOptions):
        import imageio_ffmpeg

        self.items = []
        for final, kind in targets:
            final.parent.mkdir(parents=True, exist_ok=True)
            tmp = final.with_name(f".{final.stem}.partial{final.suffix}")
            if kind == "mp4":
                gen = imageio_ffmpeg.write_frames(
                    str(tmp), (opts.width, opts.height), fps=opts.fps, codec="libx264",
                    pix_fmt_out="yuv420p", quality=None, macro_block_size=2,
                    ffmpeg_log_level="error",
                    output_params=["-preset", opts.preset, "-crf", str(opts.crf),
                                   "-movflags", "+faststart"])
            else:
                gen = imageio_ffmpeg.write_frames(
                    str(tmp), (opts.width, opts.height), fps=opts.fps, codec="gif",
                    pix_fmt_out="rgb8", quality=None, macro_block_size=1,
                    ffmpeg_log_level="error",
                    output_params=["-vf", _gif_filter(opts), "-loop", "0"])
            gen.send(None)
            self.items.append((gen, tmp, final))

    def write(self, rgb: np.ndarray) -> None:
        buf = np.ascontiguousarray(rgb)
        for gen, _, _ in self.items:
            gen.send(buf)

    def close(self, ok: bool) -> list[Path]:
        done = []
        for gen, tmp, final in self.items:
            try:
                gen.close()
            finally:
                if ok and tmp.exists():
                    os.replace(tmp, final)
                    done.append(final)
                elif tmp.exists():
                    tmp.unlink()
        return done


def render_run(run_dir, *, scenario=None, out: str | Path | None = None,
               width: int | None = None, height: int | None = None, fps: int | None = None,
               frames_per_sim_second: float | None = None, camera: str | None = None,
               gif: bool | None = None, mp4: bool = True, trail_seconds: float | None = None,
               believed_cells: bool | None = None, safety_radii: bool | None = None,
               options: RenderOptions | None = None,
               on_frame: Callable[[int, float, np.ndarray], None] | None = None,
               progress: bool = False, run=None) -> list[Path]:
    """Render a finished run folder to ``video.mp4`` (and ``video.gif``); return the paths.

    ``scenario`` (the run's own, as ``maacc-mj run`` passes it) defaults to the one rebuilt
    from ``summary.json``'s ``scenario_definition``; the keyword options override its
    ``[render]`` table. ``out`` names the MP4 (the GIF gets the same stem). ``on_frame(k, t,
    rgb)`` sees every final RGB frame before encoding (from the encoding thread, in order).
    ``run`` = (summary, metrics) when they are not on disk yet (a folder being written).
    """
    run_dir = Path(run_dir)
    rec = Recording.from_run_dir(run_dir, scenario, run)
    opts = options or RenderOptions.from_scenario(
        rec.scenario, width=width, height=height, fps=fps,
        frames_per_sim_second=frames_per_sim_second, camera=camera, gif=gif,
        trail_seconds=trail_seconds, believed_cells=believed_cells, safety_radii=safety_radii)
    opts = replace(opts, mp4=mp4)
    mp4_path = Path(out) if out is not None else run_dir / "video.mp4"
    from ..outputs import check_out_file

    check_out_file(mp4_path)
    if opts.gif:
        check_out_file(mp4_path.with_suffix(".gif"))
    warn_trace_rate(rec.trace_t, opts.frames_per_sim_second)
    targets = []
    if opts.mp4:
        targets.append((mp4_path, "mp4"))
    if opts.gif:
        targets.append((mp4_path.with_suffix(".gif"), "gif"))
    times = frame_times(rec.duration, opts.frames_per_sim_second)

    with FrameRenderer(rec, opts) as fr:
        sink = _Sink(targets, opts) if targets else None
        q: queue.Queue = queue.Queue(maxsize=4)
        errors: list[BaseException] = []

        def worker() -> None:
            while True:
                item = q.get()
                if item is None:
                    return
                if errors:
                    continue
                k, t, rgb = item
                try:
                    rgb = fr.finish(t, rgb)
                    if on_frame is not None:
                        on_frame(k, t, rgb)
                    if sink is not None:
                        sink.write(rgb)
                except BaseException as exc:  # surfaced in the main thread
                    errors.append(exc)

        th = threading.Thread(target=worker, name="maacc-encode", daemon=True)
        th.start()
        ok = False
        bar = None
        if progress:
            from tqdm import tqdm

            bar = tqdm(total=len(times), desc="render", unit="frame", leave=False)
        try:
            # φ's texture for frame k+1 is computed in a helper thread while frame k renders.
            from concurrent.futures import ThreadPoolExecutor

            with ThreadPoolExecutor(1, thread_name_prefix="maacc-heat") as pool:
                nxt = pool.submit(fr.heat_image, float(times[0])) if len(times) else None
                for k, t in enumerate(times):
                    if errors:
                        break
                    heat = nxt.result() if nxt is not None else None
                    if k + 1 < len(times):
                        nxt = pool.submit(fr.heat_image, float(times[k + 1]))
                    q.put((k, float(t), fr.scene_rgb(float(t), heat)))
                if bar is not None:
                    bar.update(1)
            ok = not errors
        finally:
            q.put(None)
            th.join()
            if bar is not None:
                bar.close()
            paths = sink.close(ok and not errors) if sink is not None else []
        if errors:
            raise errors[0]
    return paths
