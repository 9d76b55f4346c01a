"""Scenario files: TOML → validated, immutable :class:`Scenario` (SPEC §6).

Every error is a :class:`ScenarioError` naming the file, the key and what is wrong, raised
before anything runs.  Unknown keys are errors (a misspelt key would otherwise be silently
ignored and the run would use a default).

Each section is a frozen spec dataclass whose fields are its keys, declared once with
:func:`maacc_mj.schema.key` (kind, default, checks); :func:`parse_scenario` reads each section
through :func:`maacc_mj.schema.read_spec` and adds the checks that span keys. A new section,
a vehicle model's keys (:mod:`maacc_mj.vehicles`) or a target path kind
(:mod:`maacc_mj.targets`) is a new dataclass, not a parser edit.
"""
from __future__ import annotations

import copy
import math
import tomllib
import unicodedata
import warnings
from collections.abc import Callable, Mapping
from dataclasses import dataclass, field
from importlib.resources.abc import Traversable
from pathlib import Path as FsPath
from types import MappingProxyType
from typing import Any

import numpy as np

from .comms import CommsSpec, check_comms, parse_comms
from .distributed import ExecutionSpec, parse_execution
from .estimation import LocalizationSpec, TrackingSpec, check_tracking, parse_localization, parse_tracking
from .faults import FaultSpec, check_faults, parse_faults
from .quadrature import DEFAULT_RTOL, RTOL_RANGE
from .resources import bundled_scenario_files
from .safety import SafetySpec, check_safety, parse_safety
from .schema import (
    Problems,
    ScenarioError,
    ScenarioWarning,
    TableReader,
    key,
    read_section,
    read_spec,
    read_toml_file,
    spec_keys,
)
from .targets import PATHS, BoundedPath, TargetPath
from .vehicles.base import get_vehicle, vehicle_names  # the registry (the package registers the models)


@dataclass(frozen=True)
class WorkspaceSpec:
    vertices: tuple[tuple[float, float], ...] = key("points", doc="convex polygon, m")


@dataclass(frozen=True)
class DensitySpec:
    """φ(q, t) = φ0 + Σ_h exp(−½‖(q − q̄_h)/β‖²) (SPEC §2)."""

    phi0: float = key("number", 0.05, nonneg=True)
    beta: tuple[float, float] = key("point", (0.4, 0.5), positive=True, doc="m")


@dataclass(frozen=True)
class SensingSpec:
    """f(r) = μ exp(−λ r²) (SPEC §2)."""

    mu: float = key("number", 1.0, positive=True)
    lam: float = key("number", 0.5, positive=True, toml="lambda")


@dataclass(frozen=True)
class AgentsSpec:
    """``[agents]``: the keys every vehicle model shares; the model's own keys are parsed
    into ``vehicle_params`` (see :mod:`maacc_mj.vehicles`)."""

    positions: tuple[tuple[float, float], ...] = key("points", doc="m, inside Ω")
    vehicle: str = key("string", "holonomic", doc="vehicle model")
    radius: float = key("number", 0.04, positive=True, doc="hull radius, m")
    max_speed: float | None = key("number_or_none", None, positive=True, doc="m/s")
    collide: bool = key("boolean", False, doc="hulls collide with each other")
    vehicle_params: Any = None

    @property
    def n(self) -> int:
        return len(self.positions)


@dataclass(frozen=True)
class TargetSpec:
    """One ``[[targets]]`` table: a path kind with its own keys, and the boundary rule."""

    path: TargetPath  # an instance of the kind's class in maacc_mj.targets.PATHS
    on_boundary: str = key("string", "stop", choices=("stop", "leave"))

    @property
    def kind(self) -> str:
        return type(self.path).kind  # type: ignore[attr-defined]

    @property
    def start(self) -> tuple[float, float]:
        return self.path.start  # type: ignore[attr-defined]


@dataclass(frozen=True)
class SimSpec:
    duration: float = key("number", positive=True, doc="s")
    control_period: float = key("number", 1.0, positive=True, doc="s")
    #: absent: the vehicle model's ``physics_step`` (holonomic: 0.005 s), see :func:`_parse_sim`
    physics_step: float = key("number", 0.005, positive=True,
                              doc="s; default: the vehicle model's physics step (holonomic 0.005)")
    seed: int = key("integer", 0, nonneg=True)
    trace_rate: float = key("number", 10.0, positive=True, doc="Hz, recorded MuJoCo states")
    error_threshold: float = key("number", 0.01, positive=True, doc="m, settling metrics")
    max_memory_gb: float | None = key("number_or_none", None, positive=True,
                                      doc="GB a run may use (maacc_mj.budget); default half the available")
    max_time: float = key("number", 3600.0, nonneg=True,
                          doc="s of computing a run may take (maacc_mj.budget's estimate, a lower bound); 0 = no limit")
    act_timeout: float = key("number", 60.0, nonneg=True, maximum=1e6,
                             doc="s of wall clock a controller's act() may take per call; 0 = no limit")
    partition_rtol: float = key("number", DEFAULT_RTOL, positive=True,
                                doc=f"relative tolerance of the coverage integrals (maacc_mj.partition), "
                                    f"{RTOL_RANGE[0]:g} … {RTOL_RANGE[1]:g}")

    @property
    def substeps(self) -> int:
        return int(round(self.control_period / self.physics_step))

    @property
    def n_control_steps(self) -> int:
        return int(round(self.duration / self.control_period))


@dataclass(frozen=True)
class ControllerSpec:
    name: str = key("string", "cortes")
    params: Mapping[str, Any] = field(default_factory=lambda: MappingProxyType({}))


@dataclass(frozen=True)
class RenderSpec:
    width: int = key("integer", 640, positive=True, doc="px")
    height: int = key("integer", 480, positive=True, doc="px")
    fps: int = key("integer", 30, positive=True)
    frames_per_sim_second: float = key("number", 2.0, positive=True)
    camera: str = key("string", "top", choices=("top", "oblique"))
    gif: bool = key("boolean", False)
    #: absent: :data:`TRAIL_SECONDS` up to :data:`TRAILS_MAX_AGENTS` agents, none beyond (a
    #: thousand trails hide the cells); 0 turns trails off
    trail_seconds: float | None = key("number_or_none", None, nonneg=True,
                                      doc="s; default 30 up to 100 agents, 0 above")
    line_scale: float = key("number", 1.0, positive=True,
                            doc="multiplies the overlay line widths (cell edges, outline, trails)")
    centroid_scale: float = key("number", 1.0, nonneg=True,
                                doc="multiplies the centroid markers' size (0 hides them)")

    def trails(self, n_agents: int) -> float:
        """The trail length (s) for ``n_agents`` agents: ``trail_seconds`` or its default."""
        if self.trail_seconds is not None:
            return self.trail_seconds
        return TRAIL_SECONDS if n_agents <= TRAILS_MAX_AGENTS else 0.0


#: default trail length (s) and the team size above which trails are off by default
TRAIL_SECONDS = 30.0
TRAILS_MAX_AGENTS = 100


@dataclass(frozen=True)
class EnvironmentSpec:
    """``[environment]``: the water current and the wind (world frame, m/s).

        V_c(p, t) = U(t) + s(t) · F(p, t),
        U(t) = current + current_amplitude · sin(2π t / current_period + current_phase)

    U is the uniform (optionally tidal) current of before; F is a field — ``kind`` =
    ``shear`` | ``vortex`` | ``channel`` (analytic) or ``current_field`` (an .npz grid) — times
    the tide's factor s(t) = tide[0] + tide[1] sin(2π t / current_period + current_phase)
    (formulas: :mod:`maacc_mj.environment`, docs/vehicles.md). ``wind`` (at 10 m) with
    optional Davenport gusts (``wind_gusts`` = κ > 0, seeded by ``wind_seed``) pushes the
    hull's above-water area. Vehicle models with hydrodynamics (``otter``) feel both; the
    holonomic model ignores them."""

    current: tuple[float, float] = key("point", (0.0, 0.0), doc="m/s, steady part")
    current_amplitude: tuple[float, float] = key("point", (0.0, 0.0), doc="m/s, tidal part")
    current_period: float = key("number", 44712.0, positive=True, doc="s (M2 tide: 12.42 h)")
    current_phase: float = key("number", 0.0, doc="deg")
    # fields (maacc_mj.environment): all off by default
    kind: str = key("string", "uniform", choices=("uniform", "shear", "vortex", "channel"),
                    doc="analytic current field added to the uniform part")
    speed: float = key("number", 0.0, doc="m/s: shear/channel centre speed, vortex speed at its radius")
    direction: float = key("number", 0.0, doc="deg: the stream's direction (shear, channel)")
    center: tuple[float, float] = key("point", (0.0, 0.0), doc="m: the field's reference point")
    radius: float = key("number", 10.0, positive=True, doc="m: the vortex's core radius")
    width: float = key("number", 50.0, positive=True, doc="m: the channel's width")
    shear_rate: float = key("number", 0.0, doc="1/s: speed gained per metre across the stream")
    tide: tuple[float, float] = key("point", (1.0, 0.0), doc="s(t) = tide[0] + tide[1] sin(...) on the field")
    current_field: str = key("string", "", doc="an .npz grid (x, y, [t], u, v), relative to the scenario file")
    outside: str = key("string", "zero", choices=("zero", "error"),
                       doc="the grid's current outside it: zero, or an error")
    wind: tuple[float, float] = key("point", (0.0, 0.0), doc="m/s at 10 m, the mean wind (where it blows to)")
    wind_gusts: float = key("number", 0.0, nonneg=True,
                            doc="Davenport's surface drag coefficient kappa (0: steady; 0.0026 open sea)")
    wind_seed: int = key("integer", 0, nonneg=True, doc="the gusts' random phases")
    #: the loaded ``current_field`` grid (set by the parser)
    grid: Any = field(default=None, compare=False, repr=False)

    @property
    def steady(self) -> bool:
        """True when the uniform current does not change with time."""
        return self.current_amplitude == (0.0, 0.0)

    @property
    def has_current(self) -> bool:
        """True when there is a uniform current (MuJoCo's ``opt.wind`` carries it)."""
        return not (self.steady and self.current == (0.0, 0.0))

    @property
    def has_field(self) -> bool:
        """True when the current varies in space (each boat feels its own, per physics step)."""
        return self.kind != "uniform" or self.grid is not None

    def field(self) -> Any:
        """The whole current as a :class:`maacc_mj.environment.CurrentField`."""
        from .environment import CurrentField

        return CurrentField(kind=self.kind, current=self.current, current_amplitude=self.current_amplitude,
                            current_period=self.current_period, current_phase=self.current_phase, tide=self.tide,
                            speed=self.speed, direction=self.direction, center=self.center, radius=self.radius,
                            width=self.width, shear_rate=self.shear_rate, grid=self.grid)

    def wind_model(self) -> Any:
        """The wind as a :class:`maacc_mj.environment.Wind`."""
        from .environment import Wind

        return Wind(mean=self.wind, kappa=self.wind_gusts, seed=self.wind_seed)

    def current_at(self, t: Any) -> np.ndarray:
        """U(t), the uniform part: shape (2,) for a time or (*t.shape, 2) for an array of times (m/s)."""
        t = np.asarray(t, float)
        v = np.broadcast_to(np.array(self.current, float), (*t.shape, 2)).copy()
        if not self.steady:
            w = 2.0 * math.pi / self.current_period
            v += np.multiply.outer(np.sin(w * t + math.radians(self.current_phase)), self.current_amplitude)
        return v

    def current_rate(self, t: Any) -> np.ndarray:
        """dU/dt, shaped like :meth:`current_at` (m/s²)."""
        t = np.asarray(t, float)
        if self.steady:
            return np.zeros((*t.shape, 2))
        w = 2.0 * math.pi / self.current_period
        return np.multiply.outer(w * np.cos(w * t + math.radians(self.current_phase)), self.current_amplitude)


@dataclass(frozen=True)
class Scenario:
    """A whole scenario. A run is a pure function of (Scenario, seed)."""

    name: str
    source: str
    description: str
    workspace: Any  # maacc_mj.geometry.Workspace
    density: DensitySpec
    sensing: SensingSpec
    agents: AgentsSpec
    targets: tuple[TargetSpec, ...]
    sim: SimSpec
    controller: ControllerSpec
    render: RenderSpec
    raw: Mapping[str, Any] = field(repr=False, compare=False, default_factory=dict)
    # faults, communication and estimation (maacc_mj.effects); the defaults are "all off"
    execution: ExecutionSpec = field(default_factory=ExecutionSpec)
    comms: CommsSpec | None = None
    faults: tuple[FaultSpec, ...] = ()
    localization: LocalizationSpec | None = None
    tracking: TrackingSpec | None = None
    environment: EnvironmentSpec = field(default_factory=EnvironmentSpec)
    # the safety layer below every controller (maacc_mj.safety); off by default
    safety: SafetySpec = field(default_factory=SafetySpec)

    def target_paths(self) -> tuple[TargetPath, ...]:
        """The targets' paths; those with ``on_boundary = "stop"`` stop where they would leave Ω."""
        out: list[TargetPath] = []
        for t in self.targets:
            p = t.path
            if t.on_boundary == "stop":
                p = BoundedPath.build(p, self.workspace.inside, self.sim.duration)
            out.append(p)
        return tuple(out)

    def with_overrides(self, overrides: Mapping[str, Any]) -> "Scenario":
        """A new, re-validated scenario with dotted-key overrides applied (``controller.kp``)."""
        raw = copy.deepcopy(dict(self.raw))
        apply_overrides(raw, overrides, self.source)
        return parse_scenario(raw, self.source)

    def to_dict(self) -> dict[str, Any]:
        """The validated scenario as plain TOML-like data (for ``summary.json``)."""
        return _plain(self.raw)


def _plain(x: Any) -> Any:
    if isinstance(x, Mapping):
        return {k: _plain(v) for k, v in x.items()}
    if isinstance(x, (list, tuple)):
        return [_plain(v) for v in x]
    return x


# --------------------------------------------------------------------------- sections

#: top-level tables and keys; sections absent from the file take their dataclass defaults
SECTIONS: dict[str, type] = {"workspace": WorkspaceSpec, "density": DensitySpec,
                             "sensing": SensingSpec, "agents": AgentsSpec, "sim": SimSpec,
                             "controller": ControllerSpec, "render": RenderSpec,
                             "execution": ExecutionSpec, "comms": CommsSpec,
                             "localization": LocalizationSpec, "tracking": TrackingSpec,
                             "environment": EnvironmentSpec, "safety": SafetySpec}
REQUIRED_SECTIONS = ("workspace", "agents", "sim")
_TOP = {"name", "description", "targets", "faults", *SECTIONS}


def _section(source: str, raw: Mapping[str, Any], name: str) -> TableReader:
    return TableReader(source, name, raw.get(name, {}))


def _read_section(r: TableReader, cls: type, allowed: Any = None, **fixed: Any) -> Any:
    """Unknown keys and bad values of one table, all reported together."""
    return read_section(r.source, {r.prefix: r.table}, r.prefix, cls, allowed=allowed, **fixed)


def _simple_section(source: str, raw: Mapping[str, Any], name: str) -> Any:
    """A section that is exactly its dataclass's keys."""
    return read_section(source, raw, name, SECTIONS[name])


def _simple(name: str) -> Callable[[str, Mapping[str, Any]], Any]:
    """The parser of a section that is exactly its dataclass's keys (for :data:`PARSERS`)."""
    return lambda source, raw: _simple_section(source, raw, name)


#: characters a scenario ``name`` may not contain: it names results folders
_NAME_FORBIDDEN = ("/", "\\")


def _parse_name(top: TableReader) -> str:
    """``name``: it becomes part of results folder names, so it cannot climb out of the
    results root or hide there (no path separators, ``..``, leading dot, control characters)."""
    name = top.string("name")
    if not name.strip():
        raise top.err("name", "must not be empty")
    bad = [c for c in name if c in _NAME_FORBIDDEN or unicodedata.category(c) in ("Cc", "Cf", "Zl", "Zp")]
    if bad:
        raise top.err("name", f"must not contain path separators or control characters, got {name!r} "
                      f"(it names the results folder)")
    if name.startswith("."):
        raise top.err("name", f"must not start with '.', got {name!r} (it names the results folder)")
    if len(name.encode("utf-8")) > NAME_MAX_BYTES:
        raise top.err("name", f"is {len(name.encode('utf-8'))} bytes long; at most {NAME_MAX_BYTES} "
                      f"(it names the results folder)")
    return name


#: longest scenario name (bytes of UTF-8): a results folder name must stay below the usual 255
NAME_MAX_BYTES = 120


def _parse_workspace(source: str, raw: Mapping[str, Any]) -> Any:
    from .geometry import Workspace

    r = _section(source, raw, "workspace")
    verts = _read_section(r, WorkspaceSpec).vertices
    if len(verts) < 3:
        raise r.err("vertices", f"a polygon needs at least 3 vertices, got {len(verts)}")
    try:
        return Workspace(np.array(verts))
    except ValueError as exc:
        raise r.err("vertices", str(exc)) from None


def _coincident_pairs(p: np.ndarray, r: float) -> set[tuple[int, int]]:
    """Index pairs (i < j) of points at most ``r`` apart: all pairs with NumPy up to 512 points
    (importing SciPy's k-d tree costs ≈ 0.3 s of a short run), ``cKDTree`` above."""
    if len(p) > 512:
        from scipy.spatial import cKDTree

        return set(cKDTree(p).query_pairs(r))
    d2 = ((p[:, None, :] - p[None, :, :]) ** 2).sum(axis=-1)
    i, j = np.nonzero(np.triu(d2 <= r * r, k=1))
    return set(zip(i.tolist(), j.tolist()))


def _parse_agents(source: str, raw: Mapping[str, Any]) -> AgentsSpec:
    r = _section(source, raw, "agents")
    common = spec_keys(AgentsSpec)
    vname = r.string("vehicle", AgentsSpec.vehicle, vehicle_names())
    vcls = get_vehicle(vname)
    own = spec_keys(vcls.Params)
    problems = Problems()
    problems.call(r.check_keys, set(common) | set(own))
    pos = problems.call(r.points, "positions")
    if pos is not None and len(pos) < 1:
        problems.add(r.err("positions", "at least one agent is required"))
    elif pos is not None and len(pos) > 1:
        parr = np.array(pos)
        pairs = _coincident_pairs(parr, 1e-9)
        if pairs:
            i, j = sorted(min(pairs))
            problems.add(r.err("positions", f"agents {i} and {j} are at the same point {list(pos[i])}"))
    upgrade = getattr(vcls.Params, "upgrade", None)  # a model's older spellings of its keys
    params = problems.call(read_spec, r if upgrade is None else TableReader(source, "agents", upgrade(r.table)),
                           vcls.Params)
    # ``collide`` absent: the vehicle model's default (holonomic false, as the thesis; otter true)
    fixed = {} if r.has("collide") else {"collide": bool(getattr(vcls, "collide_default", AgentsSpec.collide))}
    spec = problems.call(read_spec, r, AgentsSpec, positions=pos or (), vehicle=vname,
                         vehicle_params=params, **fixed)
    problems.raise_if_any()
    return spec


def _parse_target(source: str, i: int, t: Any) -> TargetSpec:
    r = TableReader(source, f"targets[{i}]", t)
    kind = r.string("path", "static")
    if kind not in PATHS:
        raise r.err("path", f"unknown path kind {kind!r}; known: {', '.join(PATHS)}")
    cls = PATHS[kind]
    problems = Problems()
    problems.call(r.check_keys, {"path", *spec_keys(TargetSpec), *spec_keys(cls)})
    path = problems.call(read_spec, r, cls)  # a missing start is "is required" here
    spec = problems.call(read_spec, r, TargetSpec, path=path)
    problems.raise_if_any()
    return spec


def _parse_targets(source: str, raw: Mapping[str, Any]) -> tuple[TargetSpec, ...]:
    traw = raw.get("targets", [])
    if not isinstance(traw, list):
        raise ScenarioError(source, "targets", "must be an array of tables ([[targets]])")
    problems = Problems()
    out = tuple(problems.call(_parse_target, source, i, t) for i, t in enumerate(traw))
    problems.raise_if_any()
    return out


def _vehicle_physics_step(raw: Mapping[str, Any]) -> float:
    """The physics step of the scenario's vehicle model (the holonomic one's when the
    vehicle is missing or unknown: ``[agents]`` reports that)."""
    agents = raw.get("agents", {})
    name = agents.get("vehicle", AgentsSpec.vehicle) if isinstance(agents, Mapping) else AgentsSpec.vehicle
    if not isinstance(name, str) or name not in vehicle_names():
        name = AgentsSpec.vehicle
    return float(get_vehicle(name).physics_step)


def _parse_sim(source: str, raw: Mapping[str, Any]) -> SimSpec:
    """``[sim]``; without ``physics_step`` the vehicle model's own step (``VehicleModel.physics_step``)."""
    r = _section(source, raw, "sim")
    fixed = {} if r.has("physics_step") else {"physics_step": _vehicle_physics_step(raw)}
    sim = _read_section(r, SimSpec, **fixed)
    problems = Problems()
    ratio = sim.control_period / sim.physics_step
    if abs(ratio - round(ratio)) > 1e-9 * max(1.0, ratio) or round(ratio) < 1:
        problems.add(r.err("control_period", f"{sim.control_period} s is not a whole number of physics "
                           f"steps of {sim.physics_step} s (ratio {ratio:.6g})"))
    nsteps = sim.duration / sim.control_period
    if abs(nsteps - round(nsteps)) > 1e-9 * max(1.0, nsteps):
        problems.add(r.err("duration", f"{sim.duration} s is not a whole number of control periods of "
                           f"{sim.control_period} s"))
    if not RTOL_RANGE[0] <= sim.partition_rtol <= RTOL_RANGE[1]:
        problems.add(r.err("partition_rtol", f"{sim.partition_rtol:g} is outside [{RTOL_RANGE[0]:g}, "
                           f"{RTOL_RANGE[1]:g}] (the measured quadrature tables' range)"))
    problems.raise_if_any()
    return sim


def _parse_controller(source: str, raw: Mapping[str, Any]) -> ControllerSpec:
    ctrl_raw = raw.get("controller", {})
    r = TableReader(source, "controller", ctrl_raw)
    cname = r.string("name", ControllerSpec.name)
    params = {k: v for k, v in ctrl_raw.items() if k != "name"}
    problems = Problems()
    for k, v in params.items():
        problems.call(_check_finite, source, f"controller.{k}", v)
    problems.raise_if_any()
    return ControllerSpec(cname, MappingProxyType(dict(params)))


def _scenario_dir(source: str) -> FsPath:
    """The folder relative paths in a scenario are taken from (its file's; a bundled one's)."""
    try:
        resolved = resolve_scenario_path(source)
    except Exception:  # noqa: BLE001 - any unresolvable source: the working folder
        return FsPath(".")
    return FsPath(str(resolved)).parent


def _parse_environment(source: str, raw: Mapping[str, Any]) -> EnvironmentSpec:
    """``[environment]``: its keys, and the ``current_field`` grid loaded and checked (the path
    is relative to the scenario file)."""
    import dataclasses

    from .environment import FieldError, GridField

    spec = _simple_section(source, raw, "environment")
    if not spec.current_field:
        return spec
    if spec.kind != "uniform":
        raise ScenarioError(source, "environment.current_field",
                            f"give either kind = {spec.kind!r} or a current_field, not both")
    path = FsPath(spec.current_field)
    if not path.is_absolute():
        path = _scenario_dir(source) / path
    try:
        grid = GridField.load(path, outside=spec.outside, source=str(spec.current_field))
    except FieldError as exc:
        raise ScenarioError(source, "environment.current_field", str(exc)) from None
    return dataclasses.replace(spec, grid=grid)


#: Scenario field → parser(source, raw) of its section; each runs on its own, so one pass
#: reports every section's problems. A new section is one line here (and one in SECTIONS).
PARSERS: dict[str, Callable[[str, Mapping[str, Any]], Any]] = {
    "workspace": _parse_workspace,
    "density": _simple("density"),
    "sensing": _simple("sensing"),
    "agents": _parse_agents,
    "targets": _parse_targets,
    "sim": _parse_sim,
    "controller": _parse_controller,
    "render": _simple("render"),
    # faults, communication and estimation (maacc_mj.effects)
    "execution": parse_execution,
    "comms": parse_comms,
    "faults": parse_faults,
    "localization": parse_localization,
    "tracking": parse_tracking,
    "environment": _parse_environment,
    "safety": parse_safety,
}


# --------------------------------------------------------------------------- checks across sections

def _check_agents_inside(source: str, p: Mapping[str, Any]) -> None:
    """Agents start in Ω; a point on ∂Ω (a vertex, an edge) is inside, to the workspace's
    :attr:`~maacc_mj.geometry.Workspace.boundary_tol` (the same rule as everywhere)."""
    ws, pos = p["workspace"], p["agents"].positions
    inside = ws.inside(np.array(pos))
    problems = Problems()
    for i in np.flatnonzero(~inside).tolist():
        problems.add(ScenarioError(source, f"agents.positions[{i}]",
                                   f"agent {i} at {list(pos[i])} is outside the workspace polygon "
                                   f"(by {ws.distance_outside(np.array(pos[i])):.3g} m)"))
    problems.raise_if_any()


#: samples of each target path checked for finite positions over [0, sim.duration]
PATH_SAMPLES = 513


def _check_targets(source: str, p: Mapping[str, Any]) -> None:
    """Every path gives finite positions and velocities over the run; a target that starts
    so far outside Ω that its risk is invisible there gets a :class:`ScenarioWarning`."""
    ws, dens, T = p["workspace"], p["density"], p["sim"].duration
    from .partition import NEAR_SIGMAS

    reach = NEAR_SIGMAS * max(dens.beta)
    ts = np.linspace(0.0, T, PATH_SAMPLES)
    problems = Problems()
    for h, tgt in enumerate(p["targets"]):
        keys = ", ".join(k for k in spec_keys(type(tgt.path)))
        with np.errstate(all="ignore"):
            pos = np.asarray(tgt.path.positions(ts), float)
            vel = np.array([tgt.path.state(float(t))[1] for t in ts[:: max(1, PATH_SAMPLES // 32)]])
        for what, arr, tt in (("position", pos, ts), ("velocity", vel, ts[:: max(1, PATH_SAMPLES // 32)])):
            bad = ~np.isfinite(arr).all(axis=1)
            if bad.any():
                k = int(np.argmax(bad))
                problems.add(ScenarioError(source, f"targets[{h}]",
                                           f"the {tgt.kind!r} path's {what} is not finite at t = {tt[k]:.6g} s "
                                           f"({arr[k].tolist()}): check its keys ({keys})"))
                break
        else:
            d0 = float(ws.distance_outside(np.asarray(tgt.start, float)))
            if d0 > reach:
                dmin = float(ws.distance_outside(pos).min())
                t_near = ts[np.argmax(ws.distance_outside(pos) <= reach)]
                fate = (f"it comes within {reach:.3g} m of Ω at t = {t_near:.4g} s"
                        if dmin <= reach else "and never comes near Ω during the run")
                warnings.warn(f"{source}: targets[{h}].start: {list(tgt.start)} is {d0:.3g} m outside the "
                              f"workspace, beyond the reach of its risk ({NEAR_SIGMAS:g} β = {reach:.3g} m): it is "
                              f"invisible at t = 0, {fate}", ScenarioWarning, stacklevel=2)
    problems.raise_if_any()


#: the coverage integrals (∫φ, ∫qφ, ∫f φ q qᵀ, ... over Ω) must stay far from float overflow
OVERFLOW_LOG10 = 150.0


def _check_density(source: str, p: Mapping[str, Any]) -> None:
    """The density can be integrated: not zero everywhere, and its integrals finite."""
    ws, dens, sens, targets = p["workspace"], p["density"], p["sensing"], p["targets"]
    if dens.phi0 == 0.0 and not targets:
        raise ScenarioError(source, "density.phi0", "is 0 and there are no [[targets]]: the risk density is "
                            "zero everywhere, so no cell has a centroid; give phi0 > 0 or add a target")
    R = float(np.abs(ws.vertices).max())
    T = p["sim"].duration
    speeds = [0.0]
    for tgt in targets:  # |∂tφ| ≤ Σ_h |v_h| / β (x e^{-x²/2} ≤ 1)
        with np.errstate(all="ignore"):
            v = [np.abs(tgt.path.state(float(t))[1]).max() for t in np.linspace(0.0, T, 17)]
        speeds.append(float(np.max(v)) if np.isfinite(v).all() else math.inf)
    h = int(np.argmax(speeds)) - 1
    terms = {  # log10 of each factor of a bound on the largest integrand × area
        "density.phi0": math.log10(max(1.0, dens.phi0 + len(targets))),
        "sensing.mu": math.log10(max(1.0, sens.mu, 2.0 * sens.lam * sens.mu)),
        "workspace.vertices": math.log10(max(1.0, ws.area)) + 2.0 * math.log10(1.0 + R),
        f"targets[{h}]": math.log10(max(1.0, min(max(speeds), 1e300) / min(dens.beta))),
    }
    if sum(terms.values()) > OVERFLOW_LOG10:
        key = max(terms, key=terms.__getitem__)
        what = {"density.phi0": f"phi0 = {dens.phi0:g} is", "sensing.mu": f"mu = {sens.mu:g} (with lambda) is",
                "workspace.vertices": "the workspace's size or coordinates are",
                f"targets[{h}]": f"its speed ({max(speeds):.3g} m/s against β) is"}[key]
        raise ScenarioError(source, key, f"{what} too large: the coverage integrals over Ω would reach "
                            f"about 1e{sum(terms.values()):.0f}, beyond what double precision computes "
                            f"reliably (1e{OVERFLOW_LOG10:.0f}); use smaller values or units")


def _check_vehicle(source: str, p: Mapping[str, Any]) -> None:
    """The vehicle model's own checks across sections (``VehicleModel.check_scenario``: an
    autopilot's rate against the physics step, say)."""
    check = getattr(get_vehicle(p["agents"].vehicle), "check_scenario", None)
    if check is not None:
        check(source, p)


def _check_tide(source: str, p: Mapping[str, Any]) -> None:
    """A tidal current is sampled every physics step: a period shorter than a few steps
    aliases it (to ≈ 0 at one step per period) — refused."""
    env, h = p["environment"], p["sim"].physics_step
    if not env.steady and env.current_period < TIDE_MIN_STEPS * h:
        raise ScenarioError(source, "environment.current_period",
                            f"{env.current_period:g} s is shorter than {TIDE_MIN_STEPS} physics steps of {h:g} s "
                            f"(sim.physics_step): the tidal current would be sampled too coarsely to be a "
                            f"sinusoid (aliased to about 0 at one step per period)")


#: physics steps a tidal period needs at least
TIDE_MIN_STEPS = 4

#: (Scenario fields it needs, check(source, parts)): run when those sections parsed
def _distance_to_polygon(points: np.ndarray, verts: np.ndarray) -> np.ndarray:
    """(m,) distance from each point to the closed polygon's edges."""
    a, b = verts, np.roll(verts, -1, axis=0)
    d = b - a
    t = np.clip(((points[:, None, :] - a[None]) * d[None]).sum(-1) / np.maximum((d * d).sum(-1), 1e-300), 0.0, 1.0)
    near = a[None] + t[..., None] * d[None]
    return np.sqrt(((points[:, None, :] - near) ** 2).sum(-1)).min(axis=1)


def _check_environment(source: str, p: Mapping[str, Any]) -> None:
    """A current field covers the water, has no land (NaN) in it, and a boat can hold station
    in it (a warning when the field is faster than the Otter's top speed)."""
    env, ws, ag = p["environment"], p["workspace"], p["agents"]
    if not env.has_field:
        return
    name = "environment.current_field" if env.grid is not None else "environment.kind"
    verts = np.asarray(ws.vertices, float)
    g = env.grid
    if g is not None:
        what = f"{env.current_field}: "
        lo, hi = verts.min(axis=0), verts.max(axis=0)
        if lo[0] < g.x[0] or lo[1] < g.y[0] or hi[0] > g.x[-1] or hi[1] > g.y[-1]:
            msg = (f"{what}the grid x [{g.x[0]:g}, {g.x[-1]:g}], y [{g.y[0]:g}, {g.y[-1]:g}] does not cover "
                   f"the water x [{lo[0]:g}, {hi[0]:g}], y [{lo[1]:g}, {hi[1]:g}]")
            if env.outside == "error":
                raise ScenarioError(source, name, msg + " (outside = \"error\"; \"zero\" accepts still water there)")
            warnings.warn(f"{source}: {name}: {msg}; the current is zero beyond it (outside = \"zero\")",
                          ScenarioWarning, stacklevel=2)
        if g.land.any():
            X, Y = np.meshgrid(g.x, g.y)
            nodes = np.stack([X[g.land], Y[g.land]], axis=-1)
            wet = ws.inside(nodes)
            # nodes within one grid cell of the shore may be land (the grid's resolution)
            cell = float(max(np.diff(g.x).max(), np.diff(g.y).max()))
            depth = _distance_to_polygon(nodes, verts)
            bad = np.nonzero(wet & (depth > cell))[0]
            if len(bad):
                q = nodes[bad[0]]
                raise ScenarioError(source, name, f"{what}NaN (land) at ({q[0]:g}, {q[1]:g}), inside the water "
                                    f"({len(bad)} such grid points)")
    vmax = env.field().max_speed(verts)
    if ag.vehicle == "otter":
        from .vehicles.otter import OTTER

        if vmax > OTTER.U_max:
            warnings.warn(f"{source}: {name}: the current reaches {vmax:.2f} m/s, faster than the Otter's top "
                          f"speed {OTTER.U_max:.2f} m/s: no boat can hold station there", ScenarioWarning,
                          stacklevel=2)


CHECKS: tuple[tuple[tuple[str, ...], Callable[[str, Mapping[str, Any]], None]], ...] = (
    (("workspace", "agents"), _check_agents_inside),
    (("workspace", "density", "targets", "sim"), _check_targets),
    (("workspace", "density", "sensing", "targets", "sim"), _check_density),
    (("comms", "execution", "sim"), check_comms),
    (("faults", "agents", "sim"), check_faults),
    (("tracking", "targets"), check_tracking),
    (("agents", "sim"), _check_vehicle),
    (("environment", "sim"), _check_tide),
    (("environment", "workspace", "agents"), _check_environment),
    (("safety", "agents"), check_safety),
)


def parse_scenario(raw: Mapping[str, Any], source: str = "<scenario>") -> Scenario:
    """Validate a TOML-like mapping into a :class:`Scenario` (see the module docstring).

    Every section is parsed on its own and the checks across sections run on those that
    parsed, so one :class:`ScenarioError` lists every problem found (``err.errors``)."""
    top = TableReader(source, "", raw)
    problems = Problems()
    problems.call(top.check_keys, _TOP)
    name = problems.call(_parse_name, top)
    description = problems.call(top.string, "description", "")
    missing = [s for s in REQUIRED_SECTIONS if s not in raw]
    for section in missing:
        problems.add(ScenarioError(source, section, "section is required"))
    parts = {field_: problems.call(parse, source, raw)
             for field_, parse in PARSERS.items() if field_ not in missing}
    for needs, check in CHECKS:
        if all(parts.get(f) is not None for f in needs):
            problems.call(check, source, parts)
    problems.raise_if_any()
    return Scenario(name=name, source=source, description=description,
                    raw=MappingProxyType(copy.deepcopy(dict(raw))), **parts)


def _check_finite(source: str, key: str, v: Any) -> None:
    if isinstance(v, float) and not math.isfinite(v):
        raise ScenarioError(source, key, f"must be finite, got {v}")
    if isinstance(v, list):
        for i, x in enumerate(v):
            _check_finite(source, f"{key}[{i}]", x)


# --------------------------------------------------------------------------- loading

def parse_value(text: str) -> Any:
    """A command-line override value: TOML syntax (``0.5``, ``true``, ``[1, 2]``, ``"s"``), else a bare string."""
    try:
        return tomllib.loads(f"v = {text}")["v"]
    except tomllib.TOMLDecodeError:
        return text


def apply_overrides(raw: dict[str, Any], overrides: Mapping[str, Any], source: str) -> None:
    """Set dotted keys (``sim.duration``, ``targets.0.velocity``) in a raw scenario mapping, in place."""
    for dotted, value in overrides.items():
        parts = dotted.split(".")
        node: Any = raw
        for depth, part in enumerate(parts[:-1]):
            key = ".".join(parts[: depth + 1])
            if isinstance(node, list):
                if not part.isdigit() or int(part) >= len(node):
                    raise ScenarioError(source, f"--set {dotted}", f"{key}: no such list element")
                node = node[int(part)]
            else:
                if part not in node:
                    node[part] = {}
                node = node[part]
                if not isinstance(node, (dict, list)):
                    raise ScenarioError(source, f"--set {dotted}", f"{key} is not a table")
        last = parts[-1]
        if isinstance(node, list):
            if not last.isdigit() or int(last) >= len(node):
                raise ScenarioError(source, f"--set {dotted}", "no such list element")
            node[int(last)] = value
        else:
            node[last] = value


def load_scenario(path: str | FsPath | Traversable, overrides: Mapping[str, Any] | None = None) -> Scenario:
    """Read, override and validate a scenario file. Bundled names (``thesis_one_target_linear``) work too."""
    source = str(path)
    raw = read_toml_file(resolve_scenario_path(path), source)
    if overrides:
        apply_overrides(raw, overrides, source)
    return parse_scenario(raw, source)


def as_scenario(scenario: "str | FsPath | Scenario", overrides: Mapping[str, Any] | None = None) -> Scenario:
    """A bundled name, a TOML path or a :class:`Scenario`, with dotted-key overrides applied."""
    if isinstance(scenario, Scenario):
        return scenario.with_overrides(dict(overrides)) if overrides else scenario
    return load_scenario(scenario, dict(overrides or {}))


def bundled_scenarios() -> dict[str, Traversable]:
    """Name → file of the scenarios shipped in the package (``maacc_mj/assets/scenarios``)."""
    return bundled_scenario_files()


def resolve_scenario_path(path: str | FsPath | Traversable) -> FsPath | Traversable:
    """A path that exists as given, else the bundled scenario of that name (``-`` or ``_``,
    with or without ``.toml``), else the path as given (reading it then fails clearly)."""
    if not isinstance(path, (str, FsPath)):
        return path  # a bundled file already
    p = FsPath(path)
    if p.exists():
        return p
    bundled = bundled_scenarios()
    key = p.stem if p.suffix == ".toml" else str(path)
    key = key.replace("-", "_")
    return bundled.get(key, p)


__all__ = ["Scenario", "ScenarioError", "load_scenario", "parse_scenario", "parse_value",
           "apply_overrides", "bundled_scenarios", "as_scenario", "AgentsSpec", "DensitySpec",
           "SensingSpec", "SimSpec", "ControllerSpec", "RenderSpec", "TargetSpec", "WorkspaceSpec",
           "EnvironmentSpec"]
