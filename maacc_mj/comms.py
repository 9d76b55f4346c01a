"""The communication model of ``[comms]``: who hears whom, when, and how stale it is.

Every ``period`` seconds each live agent broadcasts one message (its own *measured*
position and velocity and the time stamp). Each (sender, receiver) pair is one message:

* it is **out of range** when the vehicles are farther apart than ``range`` (a disk graph on
  the true positions), or when ``line_of_sight`` is on and the straight segment between them
  leaves Ω;
* otherwise it is **dropped** with probability ``drop`` (Bernoulli, independent per message);
* otherwise it is **delivered** ``latency`` seconds later (``latency_distribution``: fixed,
  ``uniform`` on [0, 2·latency] or ``exponential`` with mean ``latency``). Agents act at control
  instants, so a message is used from the first control instant at or after its arrival.

A receiver keeps, per sender, the newest message it has received (older ones arriving late
are ignored); it forgets a sender whose newest message is older than ``timeout`` (default: 10 or more
broadcast periods + 4 mean latencies, :meth:`CommsSpec.effective_timeout`; 0 = never). The age of
agent i's information about j is t − (stamp of that message).

The random numbers come from generators of their own (:func:`maacc_mj.effects.effect_rng`),
drawn for every ordered pair at every broadcast whether or not the pair is in range, so
changing ``range`` does not shift the drops or delays of the other pairs.
"""
from __future__ import annotations

import heapq
import math
from collections.abc import Mapping
from dataclasses import dataclass, field
from typing import Any

import numpy as np

from .schema import ScenarioError, key, read_section

__all__ = ["CommsSpec", "Network", "parse_comms", "check_comms", "DELIVERY_EPS"]

#: a message arriving within this many seconds after a control instant counts as arrived
DELIVERY_EPS = 1e-9
#: the default timeout: this many broadcast periods plus this many mean latencies
TIMEOUT_PERIODS = 10
TIMEOUT_LATENCIES = 4
#: ... and at most this probability that a live sender's every message in it is dropped
TIMEOUT_MISS = 1e-4


@dataclass(frozen=True)
class CommsSpec:
    """``[comms]``: the radio between the agents (only with ``[execution] mode = "distributed"``)."""

    range: float | None = key("number_or_none", None, positive=True, doc="m, disk graph; none = unlimited")
    line_of_sight: bool = key("boolean", False, doc="the segment between two vehicles must stay inside Ω")
    latency: float = key("number", 0.0, nonneg=True, doc="s, delay of every message (mean when random)")
    latency_distribution: str = key("string", "fixed", choices=("fixed", "uniform", "exponential"))
    drop: float = key("number", 0.0, nonneg=True, doc="probability that a message is lost")
    period: float | None = key("number_or_none", None, positive=True,
                               doc="s between broadcasts; none = every control period")
    timeout: float | None = key("number_or_none", None, nonneg=True,
                                doc="s after which an unheard agent is forgotten; default "
                                    "10+ broadcast periods + 4 mean latencies; 0 = never")
    known_start: bool = key("boolean", True, doc="every agent knows the others' start positions at t = 0")

    def period_steps(self, control_period: float) -> int:
        """Control periods between broadcasts."""
        return 1 if self.period is None else int(round(self.period / control_period))

    def effective_timeout(self, control_period: float) -> float | None:
        """The timeout in force (s; None = never): ``timeout`` if given (0 = never), else
        m broadcast periods + :data:`TIMEOUT_LATENCIES` mean latencies, m the number of
        broadcasts a live sender loses all of with probability at most :data:`TIMEOUT_MISS`
        (drop^m ≤ 1e-4), at least :data:`TIMEOUT_PERIODS` — finite, so a silent loss is noticed,
        and long enough that a live sender is rarely forgotten (10 periods up to
        40 % drops, 14 at 50 %, 42 at 80 %). With every message dropped there is nothing to
        time out: never."""
        if self.timeout is not None:
            return None if self.timeout == 0 else float(self.timeout)
        if self.drop >= 1.0:
            return None
        m = TIMEOUT_PERIODS
        if self.drop > 0:
            m = max(m, math.ceil(math.log(TIMEOUT_MISS) / math.log(self.drop)))
        period = self.period_steps(control_period) * control_period
        return m * period + TIMEOUT_LATENCIES * self.latency


def parse_comms(source: str, raw: Mapping[str, Any]) -> CommsSpec | None:
    """``[comms]`` → :class:`CommsSpec` (None when the section is absent)."""
    spec = read_section(source, raw, "comms", CommsSpec, optional=True)
    if spec is not None and spec.drop > 1.0:
        raise ScenarioError(source, "comms.drop", f"is a probability, must be in [0, 1], got {spec.drop}")
    return spec


def check_comms(source: str, parts: Mapping[str, Any]) -> None:
    """Across sections: a radio only for distributed execution, broadcasting at control instants."""
    spec, dt = parts["comms"], parts["sim"].control_period
    if parts["execution"].mode != "distributed":
        raise ScenarioError(source, "comms", 'needs [execution] mode = "distributed" (centralized '
                            "execution assumes perfect, instantaneous communication)")
    if spec.period is not None:
        ratio = spec.period / dt
        if abs(ratio - round(ratio)) > 1e-9 * max(1.0, ratio) or round(ratio) < 1:
            raise ScenarioError(source, "comms.period", f"{spec.period} s is not a whole number of control "
                                f"periods of {dt} s (agents broadcast at control instants)")


@dataclass(order=True)
class _Message:
    arrival: float
    seq: int
    sender: int = field(compare=False)
    receiver: int = field(compare=False)
    stamp: float = field(compare=False)
    position: np.ndarray = field(compare=False)
    velocity: np.ndarray = field(compare=False)


@dataclass
class StepCounts:
    """Messages of one control instant."""

    sent: int = 0
    delivered: int = 0
    dropped: int = 0
    out_of_range: int = 0


class Network:
    """The messages in flight and what every agent last heard (see the module docstring).

    ``known[i, j]`` says whether i currently holds information about j (j ≠ i);
    ``pos[i, j]``, ``vel[i, j]``, ``stamp[i, j]`` are that information.
    """

    def __init__(self, spec: CommsSpec, n: int, control_period: float, workspace: Any,
                 rng_drop: np.random.Generator, rng_latency: np.random.Generator):
        self.spec, self.n, self.dt, self.workspace = spec, n, control_period, workspace
        self.rng_drop, self.rng_latency = rng_drop, rng_latency
        self.every = spec.period_steps(control_period)
        self.timeout = spec.effective_timeout(control_period)
        self.queue: list[_Message] = []
        self._seq = 0
        self.known = np.zeros((n, n), dtype=bool)
        self.pos = np.full((n, n, 2), np.nan)
        self.vel = np.full((n, n, 2), np.nan)
        self.stamp = np.full((n, n), -np.inf)

    def start(self, positions: np.ndarray) -> None:
        """t = 0: with ``known_start`` every agent knows every start position (stamp 0)."""
        if self.spec.known_start:
            off = ~np.eye(self.n, dtype=bool)
            self.known[:] = off
            self.pos[:] = np.asarray(positions, float)[None, :, :]
            self.vel[:] = 0.0
            self.stamp[off] = 0.0

    # ------------------------------------------------------------------ radio
    def reachable(self, true_positions: np.ndarray) -> np.ndarray:
        """(n, n) bool: the pair can hear each other now (range and line of sight)."""
        p = np.asarray(true_positions, float)
        ok = ~np.eye(self.n, dtype=bool)
        if self.spec.range is not None:
            d = np.linalg.norm(p[:, None, :] - p[None, :, :], axis=-1)
            ok &= d <= self.spec.range
        if self.spec.line_of_sight:
            ok &= _line_of_sight(p, self.workspace, ok)
        return ok

    def _delays(self) -> np.ndarray:
        n, lat = self.n, self.spec.latency
        kind = self.spec.latency_distribution
        if kind == "uniform":
            return self.rng_latency.uniform(0.0, 2.0 * lat, size=(n, n))
        if kind == "exponential":
            return self.rng_latency.exponential(lat, size=(n, n)) if lat > 0 else np.zeros((n, n))
        self.rng_latency.random(size=(n, n))  # keep the stream aligned across distributions
        return np.full((n, n), lat)

    def step(self, k: int, t: float, alive: np.ndarray, measured_p: np.ndarray, measured_v: np.ndarray,
             true_p: np.ndarray) -> StepCounts:
        """Control instant k (time t): broadcast (every ``period``), deliver what has arrived,
        forget timed-out senders. Returns the counts of this instant."""
        c = StepCounts()
        if k % self.every == 0:
            u_drop = self.rng_drop.random(size=(self.n, self.n))
            delay = self._delays()
            reach = self.reachable(true_p)
            pairs = alive[:, None] & alive[None, :] & ~np.eye(self.n, dtype=bool)  # [sender, receiver]
            c.sent = int(pairs.sum())
            c.out_of_range = int((pairs & ~reach).sum())
            lost = pairs & reach & (u_drop < self.spec.drop)
            c.dropped = int(lost.sum())
            go = pairs & reach & ~lost
            for s, r in zip(*np.nonzero(go)):
                self._seq += 1
                heapq.heappush(self.queue, _Message(t + float(delay[s, r]), self._seq, int(s), int(r), t,
                                                    measured_p[s].copy(), measured_v[s].copy()))
        while self.queue and self.queue[0].arrival <= t + DELIVERY_EPS:
            m = heapq.heappop(self.queue)
            if not alive[m.receiver]:
                continue
            c.delivered += 1
            if m.stamp > self.stamp[m.receiver, m.sender]:
                self.known[m.receiver, m.sender] = True
                self.stamp[m.receiver, m.sender] = m.stamp
                self.pos[m.receiver, m.sender] = m.position
                self.vel[m.receiver, m.sender] = m.velocity
        if self.timeout is not None:
            stale = self.known & (t - self.stamp > self.timeout + DELIVERY_EPS)
            self.known[stale] = False
        return c

    def ages(self, t: float) -> np.ndarray:
        """(n, n) age (s) of i's information about j; NaN when i knows nothing; 0 on the diagonal."""
        a = np.where(self.known, t - self.stamp, np.nan)
        np.fill_diagonal(a, 0.0)
        return a

    def believed(self, t: float, predict: str) -> np.ndarray:
        """(n, n, 2) where i believes j is (NaN when unknown): the last received position, or
        with ``predict = "velocity"`` moved on by the received velocity for its age."""
        p = np.where(self.known[..., None], self.pos, np.nan)
        if predict == "velocity":
            age = np.where(self.known, t - self.stamp, 0.0)
            p = p + np.where(self.known[..., None], self.vel, 0.0) * age[..., None]
        return p


def _line_of_sight(p: np.ndarray, workspace: Any, ask: np.ndarray | None = None) -> np.ndarray:
    """(n, n) bool: the segment p_i–p_j stays inside Ω (checked at its end points and 16
    interior points; exact for the convex workspaces of today, where it is always true for
    agents inside Ω). In non-convex water the segment must not cross land or an obstacle
    (exactly, with shapely; a segment along the shore is clear). Only the pairs ``ask`` marks
    (default: all) are tested, each unordered pair once (the relation is symmetric); the others
    are False."""
    n = len(p)
    ask = np.ones((n, n), bool) if ask is None else np.asarray(ask, bool)
    i, j = np.nonzero(np.triu(ask | ask.T, k=1))
    clear = np.zeros((n, n), bool)
    if len(i):
        if hasattr(workspace, "segments_clear"):  # non-convex water: land and obstacles block (exact)
            vis = np.asarray(workspace.segments_clear(p[i], p[j]), bool)
        else:
            s = np.linspace(0.0, 1.0, 18)
            seg = p[i, None, :] + s[None, :, None] * (p[j, None, :] - p[i, None, :])
            vis = workspace.contains(seg.reshape(-1, 2), tol=1e-9).reshape(len(i), len(s)).all(axis=-1)
        clear[i, j] = clear[j, i] = vis
    d = np.arange(n)
    clear[d, d] = ask[d, d] & np.asarray(workspace.contains(p, tol=1e-9), bool)
    return clear
