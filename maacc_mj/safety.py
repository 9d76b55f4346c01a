"""The safety layer: the commanded velocities mapped to the closest safe ones.

``[safety] mode = "cbf"`` adds one :class:`SafetyLayer` hook to the :class:`~maacc_mj.loop.ClosedLoop`,
*after* every other command hook (the scenario's effects — faults — and the caller's hooks), so
it is the last thing between any controller and the vehicle model. Every control period it
solves, for every agent i, the small quadratic programme

    min ‖u_i − ū_i‖²   s.t.   a_k · u_i ≥ b_k   (k: i's barrier constraints)

where ū_i is the command (plus the right-hand-rule bias below when the command is unsafe) and
the constraints are the barrier certificates of Wang, Ames & Egerstedt (IEEE T-RO 2017) for
single integrators, written for a command held over a control period Δ:

* pairs, h_ij = ‖p_i − p_j‖² − D_ij²:   2 (p_i − p_j) · u_i ≥ −s_ij γ h_ij  (+ 2 (p_i − p_j) · v_j
  when j does not take part: a lost or stuck vehicle, or a COLREG stand-on vessel); s_ij + s_ji = 1
  (``priority``; ½ each by default), so the two agents' constraints add up to the pair's
  2 (p_i − p_j)·(u_i − u_j) ≥ −γ h_ij;
* walls (any list of segments, water on either side), h = d_i − D_w with d_i the distance to
  the segment and n̂ the unit normal from its nearest point: n̂ · u_i ≥ −γ h.

Because ‖e + τw‖² ≥ ‖e‖² + 2τ e·w, a segment lies behind the tangent line at its nearest
point, and h(τ) is then at least h (1 − γτ), both barriers hold for the *whole* held period
when γΔ ≤ 1: γ is capped at 1/Δ. The constraint of each agent involves only its own command,
so the programme separates into n two-variable problems; each is solved exactly
(:func:`project_halfplanes`: the optimum of a 2-D QP with linear constraints is the point
itself, its projection onto one constraint line, or a vertex of two; every candidate is
checked and the nearest feasible one kept), no iterative solver. That is what makes the layer
decentralised (each agent uses only what it knows, :class:`SafetyLayer` in distributed
execution uses its believed neighbours, the margin inflated by their information age × the
maximum speed) and linear in n (neighbour pairs from a k-d tree within the range beyond
which no constraint can be active: 4 v_max / γ + D).

A command that satisfies every constraint is returned unchanged (bit for bit). Otherwise:

* **deadlock**: a symmetric swap through one point is the classic deadlock of barrier
  certificates (the constraints cancel the approach and leave nothing); every agent whose
  command violates a pair constraint gets a deterministic bias to its right of the bearing to
  that neighbour, proportional to its approach speed (``deadlock_bias``) — two boats meeting
  head-on both turn to starboard (COLREG rule 14), a ring of agents turns into a roundabout;
* **infeasible** (boxed in, or already inside a margin after stale information or a
  fault): the constraints asking to move away (b > 0) are relaxed to "do not come closer"
  (b = 0), which holding still satisfies; the agent is recorded as infeasible at that step.

Underactuated boats do not follow their command at once (the Otter's autopilot needs
seconds to turn). The vehicle model gives a ``safety_margin`` per agent — metres the hull may
be from where the single integrator would be, from its current speed (the Otter's from its
measured stopping distance and turning, docs/safety.md) — added to D on both sides.

Metrics (``finish``): per control step in ``metrics.npz`` ``safety_min_separation`` (hull to
hull, m, the smallest over the period's physics steps), ``safety_min_clearance`` (hull to a
wall), ``safety_modified``, ``safety_deviation`` (‖u − u_cmd‖), ``safety_infeasible``,
``safety_contacts`` (hull–hull contacts MuJoCo found during the period); a ``safety`` block in
``summary.json``. docs/safety.md has the guarantee, its limits and the measured figures.
"""
from __future__ import annotations

import math
from collections.abc import Callable, Mapping
from dataclasses import dataclass, field
from typing import Any

import numpy as np

from .schema import ScenarioError, TableReader, key, read_spec, spec_keys

__all__ = ["SafetySpec", "SafetyLayer", "parse_safety", "check_safety", "safety_hooks", "project_halfplanes",
           "wall_segments", "segment_distances", "hull_radius", "ORIENT_EPS"]

#: relative tolerance of the feasibility checks of the 2-D projection
ORIENT_EPS = 1e-10
#: the speed limit as 16 half-planes −d_k · u ≥ −cos(π/16) v_max: a polygon inside the disc
_ANG = 2 * np.pi * np.arange(16) / 16
SPEED_DIRS = -np.stack([np.cos(_ANG), np.sin(_ANG)], -1)
SPEED_OFFSETS = -np.full(16, np.cos(np.pi / 16))


@dataclass(frozen=True)
class SafetySpec:
    """``[safety]``: the safety layer below every controller (off by default)."""

    mode: str = key("string", "off", choices=("off", "cbf"), doc="off | cbf (barrier certificates)")
    min_separation: float | None = key("number_or_none", None, nonneg=True, maximum=1e9,
                                       doc="m, hull to hull; default one hull radius")
    obstacle_clearance: float = key("number", 0.0, nonneg=True, maximum=1e9,
                                    doc="m, hull to walls, land, obstacles")
    gamma: float | None = key("number_or_none", None, positive=True,
                              doc="1/s, barrier rate; default and cap 1/control_period")
    colregs: bool = key("boolean", False, doc="boats give way per COLREG rules 13-17")
    deadlock_bias: float = key("number", 1.0, nonneg=True,
                               doc="right-hand-rule bias per m/s of approach (0: none)")
    sensing_range: float | None = key("number_or_none", None, nonneg=True,
                                      doc="m, distributed: others seen directly (radar, AIS) within it; "
                                          "default none (only what the radio delivers)")
    reference: bool = key("boolean", False,
                          doc="also run the scenario without the layer (same seed) for the coverage cost")
    #: "equal" or one positive weight per agent (more weight: more right of way)
    priority: Any = "equal"


def parse_safety(source: str, raw: Mapping[str, Any]) -> SafetySpec:
    r = TableReader(source, "safety", raw.get("safety", {}))
    r.check_keys({*spec_keys(SafetySpec), "priority"})
    pr: Any = r.table.get("priority", "equal")
    if isinstance(pr, str):
        if pr != "equal":
            raise r.err("priority", f'must be "equal" or a list of positive weights, one per agent; got {pr!r}')
    elif isinstance(pr, list) and pr and all(isinstance(x, (int, float)) and not isinstance(x, bool) for x in pr):
        if not all(math.isfinite(x) and x > 0 for x in pr):
            raise r.err("priority", f"weights must be positive and finite, got {pr}")
        pr = tuple(float(x) for x in pr)
    else:
        raise r.err("priority", f'must be "equal" or a list of positive weights, one per agent; got {pr!r}')
    return read_spec(r, SafetySpec, priority=pr)


def check_safety(source: str, parts: Mapping[str, Any]) -> None:
    spec, n = parts["safety"], parts["agents"].n
    if isinstance(spec.priority, tuple) and len(spec.priority) != n:
        raise ScenarioError(source, "safety.priority", f"has {len(spec.priority)} weights for {n} agents")


def safety_hooks(scenario: Any) -> tuple:
    spec = getattr(scenario, "safety", None)
    return (SafetyLayer(scenario),) if spec is not None and spec.mode != "off" else ()


# --------------------------------------------------------------------------- geometry

def wall_segments(workspace: Any) -> np.ndarray:
    """(k, 2, 2) wall segments of a workspace: its ``edges`` (a property of today's convex
    :class:`~maacc_mj.geometry.Workspace`, or a method ``edges()`` of water with land)."""
    e = workspace.edges
    return np.asarray(e() if callable(e) else e, float).reshape(-1, 2, 2)


def segment_distances(p: np.ndarray, seg: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """Distances (n, k) from points (n, 2) to segments (k, 2, 2) and the unit vectors (n, k, 2)
    from each segment's nearest point to the point."""
    a, b = seg[:, 0], seg[:, 1]
    ab = b - a
    L2 = np.maximum((ab ** 2).sum(-1), 1e-300)
    t = np.clip(((p[:, None, :] - a[None]) * ab[None]).sum(-1) / L2[None], 0.0, 1.0)
    c = a[None] + t[..., None] * ab[None]
    d_vec = p[:, None, :] - c
    d = np.sqrt((d_vec ** 2).sum(-1))
    with np.errstate(invalid="ignore", divide="ignore"):
        nrm = d_vec / d[..., None]
    # a point on the segment: the normal of the segment (to its left, the water side of an edge
    # of a counter-clockwise polygon)
    left = np.stack([-ab[:, 1], ab[:, 0]], -1) / np.sqrt(L2)[:, None]
    nrm = np.where((d > 1e-12)[..., None], nrm, left[None])
    return d, nrm


def hull_radius(world: Any) -> float:
    """The planar radius of the smallest disc about a hull's origin that holds every collidable
    geom of agent 0 (cylinders and spheres exactly, other geoms by their bounding box)."""
    import mujoco

    m = world.model
    body = int(world.index.bodies[0])
    r = float(world.scenario.agents.radius) if hasattr(world, "scenario") else 0.0
    out = 0.0
    for g in range(int(m.body_geomadr[body]), int(m.body_geomadr[body] + m.body_geomnum[body])):
        if not (m.geom_contype[g] or m.geom_conaffinity[g]):
            continue
        pos = m.geom_pos[g]
        typ = int(m.geom_type[g])
        if typ in (int(mujoco.mjtGeom.mjGEOM_CYLINDER), int(mujoco.mjtGeom.mjGEOM_SPHERE)):
            out = max(out, float(np.hypot(*pos[:2]) + m.geom_size[g, 0]))
            continue
        R9 = np.zeros(9)
        mujoco.mju_quat2Mat(R9, m.geom_quat[g])
        R = R9.reshape(3, 3)
        if typ == int(mujoco.mjtGeom.mjGEOM_CAPSULE):   # its axis' end points, plus its radius
            ends = pos[None, :] + np.outer([-1.0, 1.0], R[:, 2] * m.geom_size[g, 1])
            out = max(out, float(np.hypot(ends[:, 0], ends[:, 1]).max() + m.geom_size[g, 0]))
            continue
        c, h = m.geom_aabb[g, :3], m.geom_aabb[g, 3:]
        corners = np.array([[sx, sy, sz] for sx in (-1, 1) for sy in (-1, 1) for sz in (-1, 1)]) * h + c
        xy = pos[:2] + (corners @ R.T)[:, :2]
        out = max(out, float(np.hypot(xy[:, 0], xy[:, 1]).max()))
    return out if out > 0 else r


# --------------------------------------------------------------------------- the 2-D projection

def project_halfplanes(u0: np.ndarray, A: np.ndarray, b: np.ndarray) -> np.ndarray | None:
    """argmin ‖u − u0‖² subject to A u ≥ b (u ∈ R², A (m, 2) with unit rows), exactly, or None
    when the constraints have no common point. The optimum is u0, its projection onto one
    constraint line, or the intersection of two (KKT: at most two active constraints in 2-D,
    except for degenerate repeats, which give the same point); each candidate is checked and
    the nearest feasible one returned."""
    u0 = np.asarray(u0, float)
    A = np.asarray(A, float).reshape(-1, 2)
    b = np.asarray(b, float).reshape(-1)
    m = len(b)
    scale = 1.0 + float(np.abs(b).max(initial=0.0)) + float(np.abs(u0).max())
    tol = ORIENT_EPS * scale

    def ok(c: np.ndarray) -> np.ndarray:
        return (c @ A.T >= b - tol).all(axis=-1)

    if m == 0 or ok(u0[None])[0]:
        return u0.copy()
    r = b - A @ u0
    cand = [u0[None] + np.maximum(r, 0.0)[:, None] * A]   # onto each violated line
    if m >= 2:
        i, j = np.triu_indices(m, 1)
        det = A[i, 0] * A[j, 1] - A[i, 1] * A[j, 0]
        good = np.abs(det) > 1e-12
        i, j, det = i[good], j[good], det[good]
        x = (b[i] * A[j, 1] - A[i, 1] * b[j]) / det
        y = (A[i, 0] * b[j] - b[i] * A[j, 0]) / det
        cand.append(np.stack([x, y], -1))
    c = np.concatenate(cand)
    feas = ok(c)
    if not feas.any():
        return None
    c = c[feas]
    return c[int(np.argmin(((c - u0) ** 2).sum(-1)))].copy()


def project_batch(u0: np.ndarray, A: np.ndarray, b: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """:func:`project_halfplanes` for k problems at once: ``u0`` (k, 2), ``A`` (k, M, 2) unit
    rows, ``b`` (k, M) (rows with b = −inf are padding). Returns (solutions (k, 2), feasible
    (k,)); an infeasible problem's solution is 0."""
    u0 = np.asarray(u0, float)
    k, M = b.shape
    real = np.isfinite(b)
    bf = np.where(real, b, 0.0)
    scale = 1.0 + np.abs(bf).max(axis=1, initial=0.0) + np.abs(u0).max(axis=1, initial=0.0)
    tol = (ORIENT_EPS * scale)[:, None, None]
    r = np.where(real, bf - (A[..., 0] * u0[:, :1] + A[..., 1] * u0[:, 1:]), 0.0)
    cands = [u0[:, None, :], u0[:, None, :] + np.maximum(r, 0.0)[..., None] * A]
    okc = [np.ones((k, 1), bool), real]
    if M >= 2:
        i, j = np.triu_indices(M, 1)
        Ai, Aj = A[:, i], A[:, j]
        det = Ai[..., 0] * Aj[..., 1] - Ai[..., 1] * Aj[..., 0]
        good = (np.abs(det) > 1e-12) & real[:, i] & real[:, j]
        dsafe = np.where(good, det, 1.0)
        x = (bf[:, i] * Aj[..., 1] - Ai[..., 1] * bf[:, j]) / dsafe
        y = (Ai[..., 0] * bf[:, j] - bf[:, i] * Aj[..., 0]) / dsafe
        cands.append(np.stack([x, y], -1))
        okc.append(good)
    c = np.concatenate(cands, axis=1)                      # (k, C, 2)
    valid = np.concatenate(okc, axis=1)
    lhs = c[..., None, 0] * A[:, None, :, 0] + c[..., None, 1] * A[:, None, :, 1]   # (k, C, M)
    feas = valid & ((lhs >= b[:, None, :] - tol) | ~real[:, None, :]).all(axis=-1)
    d2 = np.where(feas, ((c - u0[:, None, :]) ** 2).sum(-1), np.inf)
    best = np.argmin(d2, axis=1)
    ok = feas.any(axis=1)
    sol = np.where(ok[:, None], c[np.arange(k), best], 0.0)
    return sol, ok


def project_many(u0: np.ndarray, A: np.ndarray, b: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """:func:`project_batch` by cutting planes, for many rows per problem: solve with a working
    set of rows, add the row the solution violates most, repeat. Exact: a solution of a subset
    that meets every row is the optimum of the whole (the subset's feasible set contains the
    whole's), and a subset without a solution proves the whole has none; the working set only
    grows, so it ends. A crowd of hundreds of neighbour rows needs a handful of them."""
    u0 = np.asarray(u0, float)
    k, M = b.shape
    real = np.isfinite(b)
    bf = np.where(real, b, 0.0)
    scale = 1.0 + np.abs(bf).max(axis=1, initial=0.0) + np.abs(u0).max(axis=1, initial=0.0)
    tol = (ORIENT_EPS * scale)[:, None]
    W = np.zeros((k, M), bool)
    sol = u0.copy()
    ok = np.ones(k, bool)
    rows = np.arange(k)
    for _ in range(M + 1):
        gap = np.where(real & ~W & ok[:, None], bf - (A[..., 0] * sol[:, :1] + A[..., 1] * sol[:, 1:]), 0.0)
        worst = np.argmax(gap, axis=1)
        idx = np.flatnonzero(gap[rows, worst] > tol[:, 0])
        if len(idx) == 0:
            break
        W[idx, worst[idx]] = True
        Wi = W[idx]
        Mw = int(Wi.sum(axis=1).max())
        order = np.argsort(~Wi, axis=1, kind="stable")[:, :Mw]
        As = np.take_along_axis(A[idx], order[..., None], axis=1)
        bs = np.where(np.take_along_axis(Wi, order, axis=1), np.take_along_axis(bf[idx], order, axis=1), -np.inf)
        s_, o = project_batch(u0[idx], As, bs)
        sol[idx] = s_
        ok[idx[~o]] = False
    sol[~ok] = 0.0
    return sol, ok


#: all pairs up to this many agents (a k-d tree above)
PAIR_ALL_MAX = 64
#: physics steps per period the separation metric looks at above PAIR_ALL_MAX agents (all below)
SEP_SAMPLES = 10

#: bisection steps of the infeasible fallback (the fraction of the "move away" rows kept)
BISECTIONS = 12


# --------------------------------------------------------------------------- the hook

@dataclass
class Constraints:
    """Every agent's barrier rows of one control period (flat arrays, ``agent`` ascending)."""

    agent: np.ndarray = field(default_factory=lambda: np.zeros(0, int))
    A: np.ndarray = field(default_factory=lambda: np.zeros((0, 2)))
    b: np.ndarray = field(default_factory=lambda: np.zeros(0))
    other: np.ndarray = field(default_factory=lambda: np.zeros(0, int))  # neighbour, −1: a wall


def _right(v: np.ndarray) -> np.ndarray:
    return np.stack([v[..., 1], -v[..., 0]], -1)


def _wrap(a: np.ndarray) -> np.ndarray:
    return (a + np.pi) % (2 * np.pi) - np.pi


class SafetyLayer:
    """The ``[safety]`` loop hook (see the module docstring)."""

    def __init__(self, scenario: Any):
        self.scenario = scenario
        self.spec: SafetySpec = scenario.safety
        self.n = scenario.agents.n
        self.distributed = scenario.execution.mode == "distributed"
        pr = self.spec.priority
        self.weights = np.ones(self.n) if pr == "equal" else np.asarray(pr, float)
        #: the smallest share of a pair's budget an agent can get
        self.min_share = float(self.weights.min() / (self.weights.min() + self.weights.max()))

    # ------------------------------------------------------------------ setup
    def reset(self, loop: Any) -> None:
        sc, sp = self.scenario, self.spec
        w = loop.world
        self.dt = loop.dt
        self.r_hull = hull_radius(w)
        self.min_sep = self.r_hull if sp.min_separation is None else float(sp.min_separation)
        self.D = 2.0 * self.r_hull + self.min_sep          # centre to centre
        self.Dw = self.r_hull + sp.obstacle_clearance       # centre to wall
        self.gamma = min(sp.gamma or math.inf, 1.0 / self.dt)
        self.segments = wall_segments(sc.workspace)
        self.vmax = sc.agents.max_speed
        self.margin_fn: Callable[..., np.ndarray] | None = getattr(w.vehicle, "safety_margin", None)
        self.boats = bool(getattr(w.vehicle, "underactuated", False))
        self.effects = next((h for h in loop.hooks if type(h).__name__ == "Effects"), None)
        K = loop.n_steps + 1
        n = self.n
        self.rows = {
            "safety_min_separation": np.full(K, np.nan), "safety_min_clearance": np.full(K, np.nan),
            "safety_modified": np.zeros((K, n), bool), "safety_deviation": np.zeros((K, n)),
            "safety_infeasible": np.zeros((K, n), bool), "safety_contacts": np.zeros(K, np.int64),
            "safety_commands": np.zeros((K, n, 2)),
        }
        self.solve_time = 0.0
        self.metrics_time = 0.0
        self._sep_k(loop, 0, w.positions()[None])

    # ------------------------------------------------------------------ what each agent knows
    def _views(self, loop: Any) -> tuple[np.ndarray, Any, Any, Any]:
        """(own positions (n, 2); believed positions (n, n, 2), their ages (n, n) and believed
        velocities (n, n, 2), or None in centralized execution). Within ``sensing_range`` an
        agent sees the others directly (radar, AIS): their true positions and velocities, age 0."""
        w = loop.world
        eff = self.effects
        if eff is not None and getattr(eff, "_obs", None) is not None and eff._k == loop.k:
            own = np.asarray(eff._obs.positions, float)
        else:
            own = np.asarray(w.positions(), float)
        if not self.distributed or eff is None or eff.network is None:
            return own, None, None, None
        net = eff.network
        t = loop.t
        bel = net.believed(t, self.scenario.execution.predict)
        age = net.ages(t)
        bvel = np.where(net.known[..., None], net.vel, np.nan)
        rng = self.spec.sensing_range
        if rng is not None and rng > 0:
            p, v = np.asarray(w.positions(), float), np.asarray(w.velocities(), float)
            seen = np.linalg.norm(p[:, None] - p[None], axis=-1) <= rng
            bel = np.where(seen[..., None], p[None], bel)
            bvel = np.where(seen[..., None], v[None], bvel)
            age = np.where(seen, 0.0, age)
        gone = eff.known_dead[..., None]
        return own, np.where(gone, np.nan, bel), age, np.where(gone, np.nan, bvel)

    def _fixed(self) -> np.ndarray:
        """Agents that cannot take part (lost, stuck): their command is theirs, the others yield."""
        fs = getattr(self.effects, "faults", None)
        if fs is None:
            return np.zeros(self.n, bool)
        return ~fs.alive | fs.stuck

    # ------------------------------------------------------------------ hook: command
    def command(self, loop: Any, u: np.ndarray) -> np.ndarray:
        import time

        t0 = time.perf_counter()
        u_cmd = np.asarray(u, float).reshape(self.n, 2)
        out, modified, infeasible = self.safe(loop, u_cmd)
        k = loop.k
        if k < len(self.rows["safety_modified"]):
            r = self.rows
            r["safety_modified"][k] = modified
            r["safety_deviation"][k] = np.linalg.norm(out - u_cmd, axis=1)
            r["safety_infeasible"][k] = infeasible
            r["safety_commands"][k] = out
        self.solve_time += time.perf_counter() - t0
        return out

    def safe(self, loop: Any, u_cmd: np.ndarray) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
        n = self.n
        own, bel, age, bvel = self._views(loop)
        vel = np.asarray(loop.world.velocities(), float)
        speed = np.linalg.norm(vel, axis=1)
        cspeed = np.linalg.norm(u_cmd, axis=1)
        vbound = self.vmax if self.vmax is not None else loop.speed_bound
        margin = (np.zeros(n) if self.margin_fn is None
                  else np.asarray(self.margin_fn(loop.world, np.minimum(np.maximum(speed, cspeed), vbound)), float))
        fixed = self._fixed()
        vtop = float(max(cspeed.max(initial=0.0), speed.max(initial=0.0)))
        # stale information: how far a neighbour may have gone since its message — its age ×
        # [agents] max_speed when there is one (a bound), else × the speed it reported (a guess)
        self._roam = None
        extra = 0.0
        if age is not None:
            roam = np.nan_to_num(np.hypot(bvel[..., 0], bvel[..., 1])) if bvel is not None else np.zeros_like(age)
            self._roam = np.nan_to_num(age) * (self.vmax if self.vmax is not None else roam)
            extra = float(self._roam.max(initial=0.0))
        # a row with b ≤ −v_max is implied by the speed limit: s γ h ≥ 2 d v_max for a shared
        # row, γ h ≥ 2 d (v_max + ‖v_j‖) for one that accounts j's velocity; both hold beyond
        # d = D + 2 c, c = v / (s γ)
        base = self.D + 2.0 * float(margin.max(initial=0.0)) + extra

        def reach(v: float) -> float:
            return base + 2.0 * max(v / self.min_share, v + vtop) / self.gamma

        headings = np.asarray(loop.world.headings(), float) if self.boats and self.spec.colregs else None
        args = (own, bel, age, vel, u_cmd, margin, fixed)
        out = u_cmd.copy()
        modified = np.zeros(n, bool)
        infeasible = np.zeros(n, bool)
        # 1. is the command safe? Only rows it could violate (b > −‖u_cmd‖ ≥ −v_top) matter
        pairs = _pairs(own, reach(vtop)) if bel is None else _belief_pairs(own, bel, reach(vtop))
        if bel is None and not (self.spec.colregs and self.boats):
            todo = self._quick_check(own, u_cmd, margin, fixed, pairs)   # the same rows, only tested
        else:
            cons = self._constraints(*args, pairs, vtop, headings, bvel)
            viol = ((cons.A * u_cmd[cons.agent]).sum(-1) < cons.b) & ~fixed[cons.agent]
            todo = np.unique(cons.agent[viol])
        if len(todo) == 0:
            return out, modified, infeasible
        # 2. the agents to change: every row a command within the speed limit could violate
        r2 = reach(max(vbound, vtop))
        pairs = _pairs_of(own, todo, r2) if bel is None else _belief_pairs(own, bel, r2, todo)
        cons = self._constraints(*args, pairs, max(vbound, vtop), headings, bvel)
        sel = np.isin(cons.agent, todo)
        ag, A, b, other = cons.agent[sel], cons.A[sel], cons.b[sel], cons.other[sel]
        if len(b) == 0:
            return out, modified, infeasible
        # every agent to change, its rows padded to one (k, M) block
        row = np.searchsorted(todo, ag)
        slot = np.arange(len(ag)) - np.searchsorted(ag, ag)   # position within its agent's rows
        k, M = len(todo), int(slot.max()) + 1
        AA = np.zeros((k, M + len(SPEED_DIRS), 2))
        bb = np.full((k, M + len(SPEED_DIRS)), -np.inf)
        AA[row, slot], bb[row, slot] = A, b
        AA[:, M:], bb[:, M:] = SPEED_DIRS, SPEED_OFFSETS * vbound   # the speed limit (a 16-gon)
        u0 = u_cmd[todo].copy()
        # right-hand rule: a bias to the right of the bearing to each neighbour approached
        # through a violated constraint, proportional to the approach speed
        if self.spec.deadlock_bias > 0:
            hit = ((A * u_cmd[ag]).sum(-1) < b) & (other >= 0)
            nb = -A[hit]                                     # unit bearing to the neighbour
            close = np.maximum((u_cmd[ag[hit]] * nb).sum(-1), 0.0)
            np.add.at(u0, row[hit], self.spec.deadlock_bias * close[:, None] * _right(nb))
        sol, ok = project_many(u0, AA, bb)
        bad = np.flatnonzero(~ok)
        if len(bad):
            # no safe command within the speed limit (boxed in, or inside a margin and unable
            # to leave it at once): the "move away" rows (b > 0) are scaled down to the largest
            # fraction that can be met (0: "do not come closer", which holding still meets);
            # the agent is recorded as infeasible
            infeasible[todo[bad]] = True
            Ab, b0 = AA[bad], bb[bad]
            pos = b0 > 0
            lo, hi = np.zeros(len(bad)), np.ones(len(bad))
            best, _ = project_many(u0[bad], Ab, np.where(pos, 0.0, b0))
            for _ in range(BISECTIONS):
                mid = 0.5 * (lo + hi)
                trial, tok = project_many(u0[bad], Ab, np.where(pos, mid[:, None] * b0, b0))
                best[tok] = trial[tok]
                lo, hi = np.where(tok, mid, lo), np.where(tok, hi, mid)
            sol[bad] = best
        # no faster than commanded where every row is b ≤ 0 (scaling then keeps A u ≥ b)
        s_ = np.hypot(sol[:, 0], sol[:, 1])
        cap = cspeed[todo]
        calm = ~(bb[:, :M] > 0).any(axis=1) & (s_ > cap)
        sol[calm] *= (cap[calm] / s_[calm])[:, None]
        out[todo] = sol
        modified[todo] = True
        return out, modified, infeasible

    def _quick_check(self, own, u_cmd, margin, fixed, pairs) -> np.ndarray:
        """The agents whose command violates a row, in centralized execution without COLREG
        roles: the rows of :meth:`_constraints` evaluated at the command, not built."""
        g = self.gamma
        bad = np.zeros(self.n, bool)
        if len(pairs):
            i, j = pairs[:, 0], pairs[:, 1]
            e = own[i] - own[j]
            D = self.D + margin[i] + margin[j]
            h = (e ** 2).sum(-1) - D ** 2
            wi, wj = self.weights[i], self.weights[j]
            for a_, b_, sgn, share in ((i, j, 1.0, wi / (wi + wj)), (j, i, -1.0, wj / (wi + wj))):
                lhs = 2.0 * sgn * (e * u_cmd[a_]).sum(-1)
                rhs = np.where(fixed[b_], -g * h + 2.0 * sgn * (e * u_cmd[b_]).sum(-1), -share * g * h)
                bad[a_[lhs < rhs]] = True
        if len(self.segments):
            d, nrm = segment_distances(own, self.segments)
            hw = d - (self.Dw + margin[:, None])
            bad |= ((nrm * u_cmd[:, None, :]).sum(-1) < -g * hw).any(axis=1)
        return np.flatnonzero(bad & ~fixed)

    def _constraints(self, own, bel, age, vel, u_cmd, margin, fixed, pairs, vbound, headings=None,
                     bvel=None) -> Constraints:
        """Every agent's rows: pair barriers (split by priority, COLREG roles, faults) and walls,
        without the rows every ‖u‖ ≤ ``vbound`` meets."""
        g = self.gamma
        ag, Ar, br, ot = [], [], [], []
        if len(pairs):
            i, j = pairs[:, 0], pairs[:, 1]
            # each agent, in its own view of the other
            for a_, b_ in ((i, j), (j, i)):
                if bel is None:
                    q = own[b_]
                    infl = np.zeros(len(a_))
                    vj = u_cmd[b_]
                else:
                    q = bel[a_, b_]
                    known = np.isfinite(q).all(-1)
                    a_, b_, q = a_[known], b_[known], q[known]
                    infl = self._roam[a_, b_] if self._roam is not None else np.zeros(len(a_))
                    vj = np.nan_to_num(bvel[a_, b_]) if bvel is not None else np.zeros((len(a_), 2))
                e = own[a_] - q
                d2 = (e ** 2).sum(-1)
                Dij = self.D + margin[a_] + margin[b_] + infl
                h = d2 - Dij ** 2
                wa, wb = self.weights[a_], self.weights[b_]
                share = wa / (wa + wb)
                # the other does not take part: all of the budget, its velocity accounted
                stand = fixed[b_].copy()
                if self.spec.colregs and self.boats:
                    # −1: a gives way to b (b stands on: a takes the whole budget, b's command
                    # accounted); +1: a stands on (keeps its course) ...
                    role = _colregs_roles(own[a_], q, headings, a_, b_, vel)
                    # ... until rule 17: when the give-way vessel alone can no longer avoid it
                    # (closer than half-way into the margins), both manoeuvre (equal shares)
                    critical = np.sqrt(d2) < 0.5 * (self.D + Dij)
                    stand |= (role == -1) & ~critical
                    ignore = (role == 1) & ~critical & ~fixed[b_]
                else:
                    ignore = np.zeros(len(a_), bool)
                bb = np.where(stand, -g * h + 2.0 * (e * np.where(stand[:, None], vj, 0.0)).sum(-1), -share * g * h)
                A = 2.0 * e
                nr = np.sqrt((A ** 2).sum(-1))
                # a row that every ‖u‖ ≤ v_max meets (b ≤ −v_max) is implied by the speed limit
                keep = (nr > 0) & ~ignore & (bb > -vbound * nr)
                ag.append(a_[keep])
                Ar.append(A[keep] / nr[keep, None])
                br.append(bb[keep] / nr[keep])
                ot.append(b_[keep])
        if len(self.segments):
            d, nrm = segment_distances(own, self.segments)
            hw = d - (self.Dw + margin[:, None])
            near = g * hw < vbound   # otherwise implied by the speed limit
            ii, kk = np.nonzero(near)
            ag.append(ii)
            Ar.append(nrm[ii, kk])
            br.append(-g * hw[ii, kk])
            ot.append(np.full(len(ii), -1))
        if not ag:
            return Constraints()
        agent = np.concatenate(ag)
        order = np.argsort(agent, kind="stable")
        return Constraints(agent[order], np.concatenate(Ar)[order], np.concatenate(br)[order],
                           np.concatenate(ot)[order])

    # ------------------------------------------------------------------ hook: after_advance
    def after_advance(self, loop: Any, log: Any) -> None:
        import time

        t0 = time.perf_counter()
        qp = loop.world.index.positions_of_steps(log.qpos).reshape(len(log.t), self.n, 2)
        self._sep_k(loop, loop.k, qp)
        self.metrics_time += time.perf_counter() - t0
        hc = getattr(log, "hull_contacts", None)
        if hc is not None:
            self.rows["safety_contacts"][loop.k - 1] = int(np.asarray(hc).sum())

    def _sep_k(self, loop: Any, k: int, qp: np.ndarray) -> None:
        """Row k's smallest hull-to-hull separation and wall clearance over the positions
        ``qp`` (s, n, 2) of the physics steps that led to it."""
        s, n = qp.shape[:2]
        if n > PAIR_ALL_MAX and s > SEP_SAMPLES:   # large fleets: SEP_SAMPLES instants of the period
            qp = qp[np.unique(np.linspace(0, s - 1, SEP_SAMPLES).round().astype(int))]
            s = len(qp)
        sep = math.inf
        if n > 1:
            last = qp[-1]
            disp = float(np.linalg.norm(qp - last[None], axis=-1).max())
            cut = 2.0 * self.r_hull + 2.0 * self.min_sep + 2.0 * disp
            pr = _pairs(last, cut)
            if len(pr):
                dd = np.linalg.norm(qp[:, pr[:, 0]] - qp[:, pr[:, 1]], axis=-1)
                sep = float(dd.min()) - 2.0 * self.r_hull
            else:
                from scipy.spatial import cKDTree

                dist, _ = cKDTree(last).query(last, k=2)
                sep = float(dist[:, 1].min()) - 2.0 * self.r_hull
        self.rows["safety_min_separation"][k] = sep
        if len(self.segments):
            sub = qp[:: max(1, s // 20)] if s > 40 else qp
            d, _ = segment_distances(sub.reshape(-1, 2), self.segments)
            self.rows["safety_min_clearance"][k] = float(d.min()) - self.r_hull

    # ------------------------------------------------------------------ results
    def finish(self, loop: Any, metrics: dict[str, np.ndarray], summary: dict[str, Any],
               rerun: Callable[[Any], Any] | None = None) -> None:
        r = self.rows
        N, dt = loop.n_steps, self.dt
        dev = r["safety_deviation"][:N]
        sep = r["safety_min_separation"]
        near = np.isfinite(sep) & (sep < self.min_sep - 1e-9)
        inf_steps: np.ndarray = np.asarray(r["safety_infeasible"].any(axis=1))
        out: dict[str, Any] = {
            "mode": self.spec.mode,
            "execution": "distributed" if self.distributed else "centralized",
            "min_separation_required": self.min_sep,
            "hull_radius": self.r_hull,
            "gamma": self.gamma,
            "min_separation": _finite_min(sep),
            "min_clearance": _finite_min(r["safety_min_clearance"]),
            "steps_modified": int(r["safety_modified"][:N].any(axis=1).sum()),
            "agent_steps_modified": int(r["safety_modified"][:N].sum()),
            "deviation_integral": float(dev.sum() * dt),
            # hull–hull contacts MuJoCo found (contact × physics step); None: hulls do not collide
            "contacts": int(r["safety_contacts"].sum()) if self.scenario.agents.collide else None,
            "near_misses": int(near.sum()),
            "infeasible_steps": int(inf_steps[:N].sum()),
            "infeasible_periods": _periods(loop, inf_steps),
            "solve_seconds": self.solve_time,
            "metrics_seconds": self.metrics_time,
        }
        if self.spec.reference and rerun is not None:
            ref = rerun(self.scenario.with_overrides({"safety.mode": "off", "safety.reference": False}))
            if ref is not None:
                hn = np.asarray(ref.get("H_norm_true", ref["H_norm"]), float)
                mine = np.asarray(metrics.get("H_norm_true", metrics["H_norm"]), float)
                out["reference_H_norm_final"] = float(hn[-1])
                out["H_norm_final"] = float(mine[-1])
                out["H_norm_cost_final"] = float(hn[-1] - mine[-1])
                out["coverage_cost"] = float(((hn - mine)[:N]).sum() * dt)
                r["safety_reference_H_norm"] = hn
        metrics.update({k: v.copy() for k, v in r.items()})
        summary["safety"] = out


def _finite_min(x: np.ndarray) -> float | None:
    x = np.asarray(x, float)
    return float(np.nanmin(x)) if np.isfinite(x).any() else None


def _periods(loop: Any, flag: np.ndarray) -> list[list[float]]:
    """[start, end) times (s) of the runs of consecutive flagged control steps."""
    out = []
    k = np.flatnonzero(flag)
    if len(k):
        breaks = np.flatnonzero(np.diff(k) > 1)
        for s, e in zip(np.r_[0, breaks + 1], np.r_[breaks, len(k) - 1]):
            out.append([float(k[s] * loop.dt), float((k[e] + 1) * loop.dt)])
    return out


def _pairs(p: np.ndarray, r: float) -> np.ndarray:
    """(m, 2) index pairs i < j at most ``r`` apart (all pairs up to 64 points, a k-d tree above)."""
    n = len(p)
    if n < 2 or not math.isfinite(r):
        if n >= 2:
            i, j = np.triu_indices(n, 1)
            return np.stack([i, j], -1)
        return np.zeros((0, 2), int)
    if n <= PAIR_ALL_MAX:
        d2 = ((p[:, None] - p[None]) ** 2).sum(-1)
        i, j = np.nonzero(np.triu(d2 <= r * r, 1))
        return np.stack([i, j], -1)
    from scipy.spatial import cKDTree

    return cKDTree(p).query_pairs(r, output_type="ndarray").astype(int).reshape(-1, 2)


def _belief_pairs(own: np.ndarray, bel: np.ndarray, r: float, agents: np.ndarray | None = None) -> np.ndarray:
    """(m, 2) pairs i < j where one of them believes the other within ``r`` of itself (distributed
    execution: what each agent knows decides its neighbours), optionally only with i or j among
    ``agents``."""
    with np.errstate(invalid="ignore"):
        d = np.linalg.norm(own[:, None, :] - bel, axis=-1)
    near = np.nan_to_num(d, nan=np.inf) <= r
    np.fill_diagonal(near, False)
    if agents is not None:
        keep = np.zeros(len(own), bool)
        keep[agents] = True
        near &= keep[:, None] | keep[None, :]
    near |= near.T
    i, j = np.nonzero(np.triu(near, 1))
    return np.stack([i, j], -1)


def _pairs_of(p: np.ndarray, agents: np.ndarray, r: float) -> np.ndarray:
    """(m, 2) pairs i < j at most ``r`` apart with i or j among ``agents``."""
    if len(p) <= PAIR_ALL_MAX or not math.isfinite(r):
        pr = _pairs(p, r)
        return pr[np.isin(pr, agents).any(axis=1)]
    from scipy.spatial import cKDTree

    nb = cKDTree(p).query_ball_point(p[agents], r)
    i = np.repeat(agents, [len(x) for x in nb])
    j = np.concatenate([np.asarray(x, int) for x in nb]) if len(nb) else np.zeros(0, int)
    pr = np.stack([np.minimum(i, j), np.maximum(i, j)], -1)[i != j]
    return np.unique(pr, axis=0) if len(pr) else np.zeros((0, 2), int)


def _colregs_roles(p_i: np.ndarray, p_j: np.ndarray, headings: np.ndarray, i: np.ndarray, j: np.ndarray,
                   vel: np.ndarray) -> np.ndarray:
    """Per pair row (i, j): +1 when j must give way to i (i stands on), −1 when i gives way
    and j stands on, 0 when both manoeuvre (head-on, rule 14, or no encounter rule)."""
    e = p_j - p_i
    bij = _wrap(np.arctan2(e[:, 1], e[:, 0]) - headings[i])    # bearing of j from i's bow
    bji = _wrap(np.arctan2(-e[:, 1], -e[:, 0]) - headings[j])  # bearing of i from j's bow
    d15, d112 = np.radians(15.0), np.radians(112.5)
    role = np.zeros(len(i), int)
    head_on = (np.abs(bij) < d15) & (np.abs(bji) < d15)
    # rule 15: the vessel with the other on her starboard side (bearing in [−112.5°, −15°]) gives way
    i_gives = (bij <= -d15) & (bij >= -d112) & (bji >= d15) & (bji <= d112)
    j_gives = (bji <= -d15) & (bji >= -d112) & (bij >= d15) & (bij <= d112)
    # rule 13: the overtaking vessel (coming from more than 22.5° abaft the other's beam) gives way
    si, sj = np.linalg.norm(vel[i], axis=1), np.linalg.norm(vel[j], axis=1)
    i_overtakes = (np.abs(bji) > d112) & (np.abs(bij) < d15 + d112 - np.pi / 2) & (si > sj)
    j_overtakes = (np.abs(bij) > d112) & (np.abs(bji) < d15 + d112 - np.pi / 2) & (sj > si)
    role[i_gives | i_overtakes] = -1
    role[j_gives | j_overtakes] = 1
    role[head_on] = 0
    return role


def _hull_contacts_metric(scenario: Any, metrics: Any, world: Any) -> dict[str, Any]:
    """``hull_contacts`` in ``summary.json`` when hulls collide (contact × physics step), layer on or off."""
    if not scenario.agents.collide or world is None:
        return {}
    return {"hull_contacts": int(getattr(world, "hull_contacts_total", 0))}


def _register() -> None:
    from .metrics import register_summary_metric

    register_summary_metric(_hull_contacts_metric)


_register()
