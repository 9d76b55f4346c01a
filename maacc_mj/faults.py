"""Agent faults, ``[[faults]]``: loss, actuator, stuck, sensor_bias (docs/faults.md).

Each fault has ``at`` (s), ``agent`` (index) and ``kind``; it takes effect at the first control
instant at or after ``at`` (agents act at control instants; commands are held for a period).

=============  ============================================================================
kind           effect (own keys)
=============  ============================================================================
loss           the vehicle stops (commanded velocity 0) and stops broadcasting; the others
               notice through ``[comms] timeout``, or at once with ``announce = true``
               (in centralized execution the centre knows at once). It no longer covers Ω.
actuator       its commanded velocity is multiplied by ``scale`` and capped at ``max_speed``
               (m/s, optional) — a weakened or limited actuator
stuck          it ignores its controller and drifts at ``drift`` (m/s, default [0, 0]); it
               keeps measuring and talking, so the others keep it in the partition
sensor_bias    its own position estimate is offset by ``offset`` (m); it acts on, and
               broadcasts, the biased position
=============  ============================================================================

:class:`FaultState` is the faults' state during a run; its :meth:`FaultState.command` is a pure
function of that state, so the plant probe's rollouts see the same vehicles as the run.
"""
from __future__ import annotations

from collections.abc import Mapping
from dataclasses import dataclass
from typing import Any

import numpy as np

from .schema import ScenarioError, TableReader, key, read_spec, spec_keys

__all__ = ["FaultSpec", "FaultState", "FAULT_KINDS", "parse_faults", "check_faults", "ACTIVATION_EPS"]

#: a fault at ``at`` is active from the first control instant t ≥ at − ACTIVATION_EPS
ACTIVATION_EPS = 1e-9


@dataclass(frozen=True)
class LossParams:
    announce: bool = key("boolean", False, doc="the others learn of the loss at once")


@dataclass(frozen=True)
class ActuatorParams:
    scale: float = key("number", 1.0, nonneg=True, doc="factor on the commanded velocity")
    max_speed: float | None = key("number_or_none", None, positive=True, doc="m/s cap")


@dataclass(frozen=True)
class StuckParams:
    drift: tuple[float, float] = key("point", (0.0, 0.0), doc="m/s, the velocity it is driven at")


@dataclass(frozen=True)
class SensorBiasParams:
    offset: tuple[float, float] = key("point", doc="m, added to its own position estimate")


FAULT_KINDS: dict[str, type] = {"loss": LossParams, "actuator": ActuatorParams, "stuck": StuckParams,
                                "sensor_bias": SensorBiasParams}


@dataclass(frozen=True)
class FaultSpec:
    """One ``[[faults]]`` table; ``params`` is the kind's own keys (see the module docstring)."""

    at: float = key("number", nonneg=True, doc="s")
    agent: int = key("integer", nonneg=True, doc="index of the agent, from 0")
    kind: str = key("string", choices=tuple(FAULT_KINDS))
    params: Any = None


def parse_faults(source: str, raw: Mapping[str, Any]) -> tuple[FaultSpec, ...]:
    """``[[faults]]`` → specs (the kind's own keys only; :func:`check_faults` checks them
    against the agents and the run)."""
    fr = raw.get("faults", [])
    if not isinstance(fr, list):
        raise ScenarioError(source, "faults", "must be an array of tables ([[faults]])")
    out: list[FaultSpec] = []
    for i, t in enumerate(fr):
        r = TableReader(source, f"faults[{i}]", t)
        kind = r.string("kind", None, tuple(FAULT_KINDS))
        pcls = FAULT_KINDS[kind]
        r.check_keys({*spec_keys(FaultSpec), *spec_keys(pcls)})
        spec = read_spec(r, FaultSpec, params=read_spec(r, pcls))
        if kind == "actuator" and spec.params.scale > 1.0:
            raise r.err("scale", f"must be in [0, 1] (a weakened actuator), got {spec.params.scale}")
        out.append(spec)
    return tuple(out)


def check_faults(source: str, parts: Mapping[str, Any]) -> None:
    """Across sections: each fault's agent exists, it happens within the run, and no agent has
    a fault after its loss."""
    out, n_agents, duration = parts["faults"], parts["agents"].n, parts["sim"].duration
    lost_at: dict[int, float] = {}
    for i, spec in enumerate(out):
        if spec.agent >= n_agents:
            raise ScenarioError(source, f"faults[{i}].agent",
                                f"no agent {spec.agent}: the scenario has {n_agents} (indices 0..{n_agents - 1})")
        if spec.at > duration:
            raise ScenarioError(source, f"faults[{i}].at", f"{spec.at} s is after the end of the run ({duration} s)")
    for i, f in sorted(enumerate(out), key=lambda x: (x[1].at, x[0])):
        if f.agent in lost_at:
            raise ScenarioError(source, f"faults[{i}].at",
                                f"agent {f.agent} is already lost at t = {lost_at[f.agent]} s")
        if f.kind == "loss":
            lost_at[f.agent] = f.at
            if len(lost_at) == n_agents:
                raise ScenarioError(source, f"faults[{i}]",
                                    f"loses the last agent: all {n_agents} agents are lost by t = {f.at} s, "
                                    f"after which nothing covers Ω (no partition, no coverage); keep at least "
                                    f"one agent without a loss in [[faults]]")


class FaultState:
    """The faults' state of a run: who is alive, biased, stuck or weakened (from control instant
    to control instant, :meth:`activate`)."""

    def __init__(self, faults: tuple[FaultSpec, ...], n: int):
        self.faults = tuple(sorted(faults, key=lambda f: f.at))
        self.n = n
        self.reset()

    def reset(self) -> None:
        n = self.n
        self.alive = np.ones(n, dtype=bool)
        self.announced = np.zeros(n, dtype=bool)    # loss announced to everyone
        self.lost_at = np.full(n, np.nan)
        self.bias = np.zeros((n, 2))
        self.scale = np.ones(n)
        self.cap = np.full(n, np.inf)
        self.stuck = np.zeros(n, dtype=bool)
        self.drift = np.zeros((n, 2))
        self._next = 0
        self.activated: list[tuple[FaultSpec, float]] = []   # (fault, time it took effect)

    def activate(self, t: float) -> list[FaultSpec]:
        """Apply every fault due by ``t``; the ones that took effect now."""
        new = []
        while self._next < len(self.faults) and self.faults[self._next].at <= t + ACTIVATION_EPS:
            f = self.faults[self._next]
            self._next += 1
            i, p = f.agent, f.params
            if f.kind == "loss":
                self.alive[i] = False
                self.announced[i] = p.announce
                self.lost_at[i] = t
            elif f.kind == "actuator":
                self.scale[i] = p.scale
                self.cap[i] = np.inf if p.max_speed is None else p.max_speed
            elif f.kind == "stuck":
                self.stuck[i] = True
                self.drift[i] = p.drift
            elif f.kind == "sensor_bias":
                self.bias[i] = p.offset
            self.activated.append((f, t))
            new.append(f)
        return new

    def command(self, u: np.ndarray) -> np.ndarray:
        """The velocities the faulty vehicles are actually commanded with (before the vehicle
        model): 0 for lost agents, the drift for stuck ones, scaled and capped for weakened ones."""
        u = np.array(u, dtype=float, copy=True)
        u *= self.scale[:, None]
        norm = np.linalg.norm(u, axis=1)
        over = norm > self.cap
        if over.any():
            u[over] *= (self.cap[over] / norm[over])[:, None]
        u[self.stuck] = self.drift[self.stuck]
        u[~self.alive] = 0.0
        return u

    @property
    def modifies_commands(self) -> bool:
        return any(f.kind in ("loss", "actuator", "stuck") for f in self.faults)
