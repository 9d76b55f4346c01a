"""Scenario files: TOML → validated, immutable :class:`Scenario` (SPEC §6).

Every error is a :class:`ScenarioError` naming the file, the key and what is wrong, raised
before anything runs.  Unknown keys are errors (a misspelt key would otherwise be silently
ignored and the run would use a default).
"""
from __future__ import annotations

import copy
import math
import tomllib
from dataclasses import dataclass, field
from pathlib import Path as FsPath
from types import MappingProxyType
from typing import Any, Mapping

import numpy as np

from .targets import (
    PATH_KINDS,
    BoundedPath,
    LinearPath,
    OscillatingPath,
    Path,
    StaticPath,
    WaypointPath,
)


class ScenarioError(ValueError):
    """A scenario file (or an override) is invalid. ``str(err)`` names file, key and reason."""

    def __init__(self, source: str, key: str, reason: str):
        self.source, self.key, self.reason = source, key, reason
        super().__init__(f"{source}: {key}: {reason}")


@dataclass(frozen=True)
class DensitySpec:
    phi0: float
    beta: tuple[float, float]


@dataclass(frozen=True)
class SensingSpec:
    mu: float
    lam: float


@dataclass(frozen=True)
class AgentsSpec:
    positions: tuple[tuple[float, float], ...]
    radius: float = 0.04
    mass: float = 1.0
    kv: float = 20.0
    max_speed: float | None = None
    max_force: float | None = None
    collide: bool = False

    @property
    def n(self) -> int:
        return len(self.positions)


@dataclass(frozen=True)
class TargetSpec:
    start: tuple[float, float]
    path: str
    velocity: tuple[float, float] = (0.0, 0.0)
    amplitude: float = 0.0
    period: float = 1.0
    axis: str = "y"
    points: tuple[tuple[float, float], ...] = ()
    speed: float = 0.0
    loop: bool = False
    on_boundary: str = "stop"


@dataclass(frozen=True)
class SimSpec:
    duration: float
    control_period: float = 1.0
    physics_step: float = 0.005
    seed: int = 0
    trace_rate: float = 10.0
    error_threshold: float = 0.01

    @property
    def substeps(self) -> int:
        return int(round(self.control_period / self.physics_step))

    @property
    def n_control_steps(self) -> int:
        return int(round(self.duration / self.control_period))


@dataclass(frozen=True)
class ControllerSpec:
    name: str
    params: Mapping[str, Any] = field(default_factory=lambda: MappingProxyType({}))


@dataclass(frozen=True)
class RenderSpec:
    width: int = 640
    height: int = 480
    fps: int = 30
    frames_per_sim_second: float = 2.0
    camera: str = "top"
    gif: bool = False
    trail_seconds: float = 30.0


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

    def target_paths(self) -> tuple[Path, ...]:
        """The targets' paths; those with ``on_boundary = "stop"`` stop where they would leave Ω."""
        out = []
        for t in self.targets:
            p = _make_path(t)
            if t.on_boundary == "stop":
                p = BoundedPath.build(
                    p, lambda q: self.workspace.contains(q, tol=1e-9), self.sim.duration
                )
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


def _make_path(t: TargetSpec) -> Path:
    if t.path == "static":
        return StaticPath(t.start)
    if t.path == "linear":
        return LinearPath(t.start, t.velocity)
    if t.path == "oscillating":
        return OscillatingPath(t.start, t.velocity, t.amplitude, t.period, 0 if t.axis == "x" else 1)
    return WaypointPath(t.start, t.points, t.speed, t.loop)


# --------------------------------------------------------------------------- validation

class _Reader:
    """Typed access to one TOML table that remembers which keys were used."""

    def __init__(self, source: str, prefix: str, table: Any):
        self.source, self.prefix = source, prefix
        if not isinstance(table, Mapping):
            raise ScenarioError(source, prefix or "<top>", f"must be a table, got {type(table).__name__}")
        self.table = table

    def key(self, k: str) -> str:
        return f"{self.prefix}.{k}" if self.prefix else k

    def err(self, k: str, reason: str) -> ScenarioError:
        return ScenarioError(self.source, self.key(k), reason)

    def check_keys(self, allowed: set[str]) -> None:
        for k in self.table:
            if k not in allowed:
                hint = _close(k, allowed)
                raise self.err(k, "unknown key" + (f" (did you mean '{hint}'?)" if hint else "")
                               + f"; allowed: {', '.join(sorted(allowed))}")

    def has(self, k: str) -> bool:
        return k in self.table

    def number(self, k: str, default: float | None = None, *, positive: bool = False,
               nonneg: bool = False, required: bool = False) -> float | None:
        if k not in self.table:
            if required:
                raise self.err(k, "is required")
            return default
        v = self.table[k]
        if isinstance(v, bool) or not isinstance(v, (int, float)):
            raise self.err(k, f"must be a number, got {type(v).__name__} {v!r}")
        v = float(v)
        if not math.isfinite(v):
            raise self.err(k, f"must be finite, got {v}")
        if positive and v <= 0:
            raise self.err(k, f"must be positive, got {v}")
        if nonneg and v < 0:
            raise self.err(k, f"must be non-negative, got {v}")
        return v

    def integer(self, k: str, default: int) -> int:
        if k not in self.table:
            return default
        v = self.table[k]
        if isinstance(v, bool) or not isinstance(v, int):
            raise self.err(k, f"must be an integer, got {type(v).__name__} {v!r}")
        return int(v)

    def string(self, k: str, default: str | None = None, choices: tuple[str, ...] | None = None) -> str:
        if k not in self.table:
            if default is None:
                raise self.err(k, "is required")
            return default
        v = self.table[k]
        if not isinstance(v, str):
            raise self.err(k, f"must be a string, got {type(v).__name__} {v!r}")
        if choices and v not in choices:
            raise self.err(k, f"must be one of {', '.join(choices)}; got {v!r}")
        return v

    def boolean(self, k: str, default: bool) -> bool:
        if k not in self.table:
            return default
        v = self.table[k]
        if not isinstance(v, bool):
            raise self.err(k, f"must be true or false, got {v!r}")
        return v

    def point(self, k: str, value: Any = None, label: str | None = None) -> tuple[float, float]:
        v = self.table.get(k) if value is None else value
        where = label or k
        if (not isinstance(v, (list, tuple)) or len(v) != 2
                or any(isinstance(x, bool) or not isinstance(x, (int, float)) for x in v)):
            raise self.err(where, f"must be a pair of numbers [x, y], got {v!r}")
        x, y = float(v[0]), float(v[1])
        if not (math.isfinite(x) and math.isfinite(y)):
            raise self.err(where, f"must be finite, got {v!r}")
        return x, y

    def points(self, k: str, required: bool = True) -> tuple[tuple[float, float], ...]:
        if k not in self.table:
            if required:
                raise self.err(k, "is required")
            return ()
        v = self.table[k]
        if not isinstance(v, list):
            raise self.err(k, f"must be a list of [x, y] pairs, got {type(v).__name__}")
        return tuple(self.point(k, p, label=f"{k}[{i}]") for i, p in enumerate(v))


def _close(word: str, options: set[str]) -> str | None:
    import difflib

    m = difflib.get_close_matches(word, sorted(options), n=1, cutoff=0.6)
    return m[0] if m else None


_TOP = {"name", "description", "workspace", "density", "sensing", "agents", "targets",
        "sim", "controller", "render"}


def parse_scenario(raw: Mapping[str, Any], source: str = "<scenario>") -> Scenario:
    """Validate a TOML-like mapping into a :class:`Scenario` (see the module docstring)."""
    from .geometry import Workspace

    top = _Reader(source, "", raw)
    top.check_keys(_TOP)
    name = top.string("name")
    description = top.string("description", "")

    for section in ("workspace", "agents", "sim"):
        if section not in raw:
            raise ScenarioError(source, section, "section is required")

    ws = _Reader(source, "workspace", raw["workspace"])
    ws.check_keys({"vertices"})
    verts = ws.points("vertices")
    if len(verts) < 3:
        raise ws.err("vertices", f"a polygon needs at least 3 vertices, got {len(verts)}")
    try:
        workspace = Workspace(np.array(verts))
    except ValueError as exc:
        raise ws.err("vertices", str(exc)) from None

    den = _Reader(source, "density", raw.get("density", {}))
    den.check_keys({"phi0", "beta"})
    phi0 = den.number("phi0", 0.05, nonneg=True)
    beta = den.point("beta") if den.has("beta") else (0.4, 0.5)
    if beta[0] <= 0 or beta[1] <= 0:
        raise den.err("beta", f"both components must be positive, got {list(beta)}")
    density = DensitySpec(phi0, beta)

    sen = _Reader(source, "sensing", raw.get("sensing", {}))
    sen.check_keys({"mu", "lambda"})
    sensing = SensingSpec(sen.number("mu", 1.0, positive=True), sen.number("lambda", 0.5, positive=True))

    ag = _Reader(source, "agents", raw["agents"])
    ag.check_keys({"positions", "radius", "mass", "kv", "max_speed", "max_force", "collide"})
    pos = ag.points("positions")
    if len(pos) < 1:
        raise ag.err("positions", "at least one agent is required")
    parr = np.array(pos)
    inside = workspace.contains(parr, tol=0.0)
    for i, ok in enumerate(inside):
        if not ok:
            raise ag.err(f"positions[{i}]", f"agent {i} at {list(pos[i])} is outside the workspace polygon")
    if len(pos) > 1:
        from scipy.spatial import cKDTree

        pairs = cKDTree(parr).query_pairs(1e-9)
        if pairs:
            i, j = sorted(min(pairs))
            raise ag.err("positions", f"agents {i} and {j} are at the same point {list(pos[i])}")
    agents = AgentsSpec(
        positions=pos,
        radius=ag.number("radius", 0.04, positive=True),
        mass=ag.number("mass", 1.0, positive=True),
        kv=ag.number("kv", 20.0, positive=True),
        max_speed=ag.number("max_speed", None, positive=True),
        max_force=ag.number("max_force", None, positive=True),
        collide=ag.boolean("collide", False),
    )

    traw = raw.get("targets", [])
    if not isinstance(traw, list):
        raise ScenarioError(source, "targets", "must be an array of tables ([[targets]])")
    targets = tuple(_parse_target(source, i, t) for i, t in enumerate(traw))

    sim_r = _Reader(source, "sim", raw["sim"])
    sim_r.check_keys({"duration", "control_period", "physics_step", "seed", "trace_rate", "error_threshold"})
    sim = SimSpec(
        duration=sim_r.number("duration", positive=True, required=True),
        control_period=sim_r.number("control_period", 1.0, positive=True),
        physics_step=sim_r.number("physics_step", 0.005, positive=True),
        seed=sim_r.integer("seed", 0),
        trace_rate=sim_r.number("trace_rate", 10.0, positive=True),
        error_threshold=sim_r.number("error_threshold", 0.01, positive=True),
    )
    ratio = sim.control_period / sim.physics_step
    if abs(ratio - round(ratio)) > 1e-9 * max(1.0, ratio) or round(ratio) < 1:
        raise sim_r.err("control_period", f"{sim.control_period} s is not a whole number of physics "
                        f"steps of {sim.physics_step} s (ratio {ratio:.6g})")
    nsteps = sim.duration / sim.control_period
    if abs(nsteps - round(nsteps)) > 1e-9 * max(1.0, nsteps):
        raise sim_r.err("duration", f"{sim.duration} s is not a whole number of control periods of "
                        f"{sim.control_period} s")

    ctrl_raw = raw.get("controller", {"name": "cortes"})
    cr = _Reader(source, "controller", ctrl_raw)
    cname = cr.string("name", "cortes")
    params = {k: v for k, v in ctrl_raw.items() if k != "name"}
    for k, v in params.items():
        _check_finite(source, f"controller.{k}", v)
    controller = ControllerSpec(cname, MappingProxyType(dict(params)))

    rr = _Reader(source, "render", raw.get("render", {}))
    rr.check_keys({"width", "height", "fps", "frames_per_sim_second", "camera", "gif", "trail_seconds"})
    render = RenderSpec(
        width=rr.integer("width", 640), height=rr.integer("height", 480), fps=rr.integer("fps", 30),
        frames_per_sim_second=rr.number("frames_per_sim_second", 2.0, positive=True),
        camera=rr.string("camera", "top", ("top", "oblique")), gif=rr.boolean("gif", False),
        trail_seconds=rr.number("trail_seconds", 30.0, nonneg=True),
    )
    for k in ("width", "height", "fps"):
        if getattr(render, k) <= 0:
            raise rr.err(k, f"must be a positive integer, got {getattr(render, k)}")

    return Scenario(name, source, description, workspace, density, sensing, agents, targets, sim,
                    controller, render, raw=MappingProxyType(copy.deepcopy(dict(raw))))


def _check_finite(source: str, key: str, v: Any) -> None:
    if isinstance(v, float) and not math.isfinite(v):
        raise ScenarioError(source, key, f"must be finite, got {v}")
    if isinstance(v, list):
        for i, x in enumerate(v):
            _check_finite(source, f"{key}[{i}]", x)


_TARGET_KEYS = {
    "static": {"start", "path", "on_boundary"},
    "linear": {"start", "path", "velocity", "on_boundary"},
    "oscillating": {"start", "path", "velocity", "amplitude", "period", "axis", "on_boundary"},
    "waypoints": {"start", "path", "points", "speed", "loop", "on_boundary"},
}


def _parse_target(source: str, i: int, t: Any) -> TargetSpec:
    r = _Reader(source, f"targets[{i}]", t)
    kind = r.string("path", "static")
    if kind not in PATH_KINDS:
        raise r.err("path", f"unknown path kind {kind!r}; known: {', '.join(PATH_KINDS)}")
    r.check_keys(_TARGET_KEYS[kind])
    if not r.has("start"):
        raise r.err("start", "is required")
    spec = TargetSpec(
        start=r.point("start"),
        path=kind,
        velocity=r.point("velocity") if r.has("velocity") else ((0.01, 0.0) if kind == "oscillating" else (0.0, 0.0)),
        amplitude=r.number("amplitude", 0.5, nonneg=True),
        period=r.number("period", 50.0, positive=True),
        axis=r.string("axis", "y", ("x", "y")),
        points=r.points("points", required=(kind == "waypoints")),
        speed=r.number("speed", 0.01, positive=True),
        loop=r.boolean("loop", False),
        on_boundary=r.string("on_boundary", "stop", ("stop", "leave")),
    )
    if kind == "waypoints" and not spec.points:
        raise r.err("points", "a waypoints path needs at least one point")
    return spec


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


def load_scenario(path: str | FsPath, overrides: Mapping[str, Any] | None = None) -> Scenario:
    """Read, override and validate a scenario file. Bundled names (``thesis_one_target_linear``) work too."""
    p = resolve_scenario_path(path)
    source = str(path)
    try:
        with open(p, "rb") as fh:
            raw = tomllib.load(fh)
    except FileNotFoundError:
        raise ScenarioError(source, "<file>", "no such file") from None
    except tomllib.TOMLDecodeError as exc:
        raise ScenarioError(source, "<syntax>", f"not valid TOML: {exc}") from None
    if overrides:
        apply_overrides(raw, overrides, source)
    return parse_scenario(raw, source)


def bundled_scenarios() -> dict[str, FsPath]:
    """Name → path of the scenarios shipped in ``scenarios/``."""
    from .resources import scenarios_dir

    return {p.stem: p for p in sorted(scenarios_dir().glob("*.toml"))}


def resolve_scenario_path(path: str | FsPath) -> FsPath:
    p = FsPath(path)
    if p.exists():
        return p
    bundled = bundled_scenarios()
    key = p.stem if p.suffix == ".toml" else str(path)
    key = key.replace("-", "_")
    return bundled.get(key, p)


__all__ = ["Scenario", "ScenarioError", "load_scenario", "parse_scenario", "parse_value",
           "apply_overrides", "bundled_scenarios"]
