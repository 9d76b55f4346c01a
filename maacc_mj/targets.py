"""Scripted target (threat) paths: static, linear, oscillating, waypoints (SPEC §6).

A path is a pure function of time, ``state(t) -> (position, velocity)``, so the density
snapshot at any instant is exact (no integration drift) and a run stays a pure function of
its scenario.  A target that reaches the workspace boundary stops there or leaves, by option
(SPEC §6: it never moves the density outside Ω unannounced).

Path kinds are a registry: a new kind is one frozen dataclass decorated with
:func:`register_path`, declaring its ``kind`` and its scenario keys as :func:`~maacc_mj.schema.key`
fields (the TOML ``[[targets]]`` keys besides ``path`` and ``on_boundary``; defaults live on the
fields, nowhere else).
"""
from __future__ import annotations

from dataclasses import dataclass, field
from typing import ClassVar, Protocol, TypeVar

import numpy as np

from .schema import key

#: kind name → path class, filled by :func:`register_path`
PATHS: dict[str, type] = {}


class TargetPath(Protocol):
    """What every path offers (the runner and the world use nothing else)."""

    def state(self, t: float) -> tuple[np.ndarray, np.ndarray]:
        """Position (2,) and velocity (2,) at time ``t`` (s)."""

    def positions(self, ts: np.ndarray) -> np.ndarray:
        """Positions (len(ts), 2) at many times (vectorized; used every physics step)."""


_P = TypeVar("_P", bound=type)


def register_path(cls: _P) -> _P:
    """Class decorator: make ``cls`` (with a ``kind`` class attribute) a scenario path kind."""
    kind = getattr(cls, "kind", None)
    if not isinstance(kind, str) or not kind:
        raise TypeError(f"{cls.__name__} needs a class attribute kind = '...'")
    if kind in PATHS and PATHS[kind] is not cls:
        raise ValueError(f"path kind {kind!r} is already registered by {PATHS[kind].__name__}")
    PATHS[kind] = cls
    return cls


def path_kinds() -> tuple[str, ...]:
    return tuple(PATHS)


class _LoopPositions:
    def positions(self, ts: np.ndarray) -> np.ndarray:
        return np.array([self.state(float(t))[0] for t in np.atleast_1d(ts)]).reshape(-1, 2)  # type: ignore[attr-defined]


@register_path
@dataclass(frozen=True)
class StaticPath:
    """q̄(t) = q̄₀."""

    kind: ClassVar[str] = "static"
    #: positions(ts)[i] is state(ts[i])[0] bit for bit (the same arithmetic, elementwise)
    positions_are_states: ClassVar[bool] = True
    start: tuple[float, float] = key("point")

    def positions(self, ts: np.ndarray) -> np.ndarray:
        return np.broadcast_to(np.array(self.start, float), (len(np.atleast_1d(ts)), 2)).copy()

    def state(self, t: float) -> tuple[np.ndarray, np.ndarray]:
        return np.array(self.start, float), np.zeros(2)


@register_path
@dataclass(frozen=True)
class LinearPath:
    """q̄(t) = q̄₀ + v t."""

    kind: ClassVar[str] = "linear"
    positions_are_states: ClassVar[bool] = True
    start: tuple[float, float] = key("point")
    velocity: tuple[float, float] = key("point", (0.0, 0.0), doc="m/s")

    def state(self, t: float) -> tuple[np.ndarray, np.ndarray]:
        v = np.array(self.velocity, float)
        return np.array(self.start, float) + v * t, v

    def positions(self, ts: np.ndarray) -> np.ndarray:
        ts = np.atleast_1d(np.asarray(ts, float))
        return np.array(self.start, float) + np.array(self.velocity, float) * ts[:, None]


@register_path
@dataclass(frozen=True)
class OscillatingPath:
    """q̄(t) = q̄₀ + v t + A sin(2π t / P) ê_axis (SPEC §6, the thesis's oscillating target;
    the thesis gives no numbers: the defaults drift 0.01 m/s along x and swing 0.5 m in y
    with a 50 s period)."""

    kind: ClassVar[str] = "oscillating"
    start: tuple[float, float] = key("point")
    velocity: tuple[float, float] = key("point", (0.01, 0.0), doc="drift, m/s")
    amplitude: float = key("number", 0.5, nonneg=True, doc="m")
    period: float = key("number", 50.0, positive=True, doc="s")
    axis: str = key("string", "y", choices=("x", "y"))

    @property
    def axis_index(self) -> int:
        return 0 if self.axis == "x" else 1

    def state(self, t: float) -> tuple[np.ndarray, np.ndarray]:
        w = 2.0 * np.pi / self.period
        pos = np.array(self.start, float) + np.array(self.velocity, float) * t
        vel = np.array(self.velocity, float)
        pos[self.axis_index] += self.amplitude * np.sin(w * t)
        vel[self.axis_index] += self.amplitude * w * np.cos(w * t)
        return pos, vel

    def positions(self, ts: np.ndarray) -> np.ndarray:
        ts = np.atleast_1d(np.asarray(ts, float))
        pos = np.array(self.start, float) + np.array(self.velocity, float) * ts[:, None]
        pos[:, self.axis_index] += self.amplitude * np.sin(2.0 * np.pi / self.period * ts)
        return pos


@register_path
@dataclass(frozen=True)
class WaypointPath(_LoopPositions):
    """Constant speed along a polyline start → points[0] → …; holds at the last point
    (or loops back to the start when ``loop``)."""

    kind: ClassVar[str] = "waypoints"
    start: tuple[float, float] = key("point")
    points: tuple[tuple[float, float], ...] = key("points", nonempty=True)
    speed: float = key("number", 0.01, positive=True, doc="m/s")
    loop: bool = key("boolean", False)
    _knots: np.ndarray = field(init=False, repr=False, compare=False)
    _s: np.ndarray = field(init=False, repr=False, compare=False)

    def __post_init__(self) -> None:
        pts = [self.start, *self.points]
        if self.loop:
            pts.append(self.start)
        knots = np.asarray(pts, float)
        seg = np.linalg.norm(np.diff(knots, axis=0), axis=1)
        object.__setattr__(self, "_knots", knots)
        object.__setattr__(self, "_s", np.concatenate([[0.0], np.cumsum(seg)]))

    def state(self, t: float) -> tuple[np.ndarray, np.ndarray]:
        total = self._s[-1]
        if total <= 0.0:
            return self._knots[0].copy(), np.zeros(2)
        s = self.speed * t
        if self.loop:
            s = s % total
        elif s >= total:
            return self._knots[-1].copy(), np.zeros(2)
        k = int(np.searchsorted(self._s, s, side="right") - 1)
        k = min(k, len(self._s) - 2)
        d = self._knots[k + 1] - self._knots[k]
        u = d / np.linalg.norm(d)
        return self._knots[k] + u * (s - self._s[k]), u * self.speed


@dataclass(frozen=True)
class BoundedPath:
    """Wraps a path so the target stops where it would first leave the workspace.

    The exit time is found once, by sampling at ``resolution`` s and bisection, over
    ``[0, horizon]``; after it the target holds still (velocity 0).
    """

    inner: TargetPath
    exit_time: float  # inf when it never leaves within the horizon
    MAX_SAMPLES: ClassVar[int] = 200_000

    @staticmethod
    def build(inner: TargetPath, contains, horizon: float, resolution: float = 0.05) -> "BoundedPath":
        # at most MAX_SAMPLES samples (a long horizon is sampled more coarsely, not in gigabytes)
        resolution = max(resolution, horizon / BoundedPath.MAX_SAMPLES)
        ts = np.arange(0.0, horizon + resolution, resolution)
        if getattr(inner, "positions_are_states", False):  # one call instead of one per sample
            pos = inner.positions(ts)
        else:  # e.g. a sine: NumPy's vectorised sin may differ from the scalar one in the last bit
            pos = np.array([inner.state(float(t))[0] for t in ts])
        inside = contains(pos)
        # A target may start on the boundary; it "leaves" only once it has been inside.
        first_in = np.argmax(inside) if inside.any() else len(ts)
        out = np.nonzero(~inside[first_in:])[0]
        if len(out) == 0:
            return BoundedPath(inner, float("inf"))
        k = first_in + int(out[0])
        lo, hi = float(ts[k - 1]) if k > 0 else 0.0, float(ts[k])
        for _ in range(40):
            mid = 0.5 * (lo + hi)
            if contains(inner.state(mid)[0][None, :])[0]:
                lo = mid
            else:
                hi = mid
        return BoundedPath(inner, lo)

    def state(self, t: float) -> tuple[np.ndarray, np.ndarray]:
        if t >= self.exit_time:
            return self.inner.state(self.exit_time)[0], np.zeros(2)
        return self.inner.state(t)

    def positions(self, ts: np.ndarray) -> np.ndarray:
        ts = np.atleast_1d(np.asarray(ts, float))
        return self.inner.positions(np.minimum(ts, self.exit_time))


def targets_positions(paths: tuple[TargetPath, ...], ts: np.ndarray) -> np.ndarray:
    """All targets' positions at many times: (len(ts), L, 2)."""
    ts = np.atleast_1d(np.asarray(ts, float))
    if not paths:
        return np.zeros((len(ts), 0, 2))
    return np.stack([p.positions(ts) for p in paths], axis=1)


def targets_state(paths: tuple[TargetPath, ...], t: float) -> tuple[np.ndarray, np.ndarray]:
    """Stack every target's (position, velocity) at time t into (L, 2) arrays."""
    if not paths:
        return np.zeros((0, 2)), np.zeros((0, 2))
    states = [p.state(t) for p in paths]
    return np.array([s[0] for s in states]), np.array([s[1] for s in states])
