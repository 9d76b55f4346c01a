"""What a scenario will cost, estimated before anything runs, and the refusal of what would
exhaust memory (docs/errors.md; SPEC §2 for the quadrature, §5 for the recorded series).

The estimate has four parts, each tied to the scenario keys that drive it:

* **coverage** — one :func:`~maacc_mj.partition.compute_coverage` evaluation holds every
  quadrature point's values at once. The points are counted *exactly* as the adaptive rule
  places them at the scenario's ``sim.partition_rtol`` (the partition's own
  :func:`~maacc_mj.partition.triangle_rules` / :func:`~maacc_mj.partition.edge_rules` on the
  fan triangles and shared edges of the bounded Voronoi cells): a triangle of longest edge ℓ
  at local Gaussian width s is split into m pieces per side (at most
  ``quadrature._MAX_SPLIT``), m² sub-triangles of order² points each, m and the order from
  the measured tables for rtol; s is ≈ min(β) near a target and 1/√(2λ) elsewhere. So small
  ``density.beta`` or large ``sensing.lambda`` (against the size of Ω) cost quadratically.
  Counted at the agents' start positions with the targets where their paths put them at a
  few instants of the run; the largest count is used.
* **recorder** — (N + 1) rows of per-agent series, N = ``sim.duration`` / ``sim.control_period``.
* **trace** — the MuJoCo state recorded at ``sim.trace_rate`` for re-rendering.
* **physics** — one control period's per-substep log, ``sim.control_period`` /
  ``sim.physics_step`` steps.

:func:`check` raises a :class:`~maacc_mj.schema.ScenarioError` naming the key of the largest
part when the total exceeds the limit: ``sim.max_memory_gb`` if the scenario sets it, else
:data:`AVAILABLE_FRACTION` of the memory available now (``/proc/meminfo``'s MemAvailable, else
``os.sysconf``). Bytes per item are measured constants (docs/benchmarks.md), on the
generous side.
"""
from __future__ import annotations

import math
import os
from dataclasses import dataclass
from typing import Any

import numpy as np

from .schema import ScenarioError

__all__ = ["Estimate", "estimate", "check", "available_memory", "memory_limit", "quadrature_points",
           "time_parts", "time_limit", "DEFAULT_MAX_TIME"]

#: default limit: this fraction of the memory available when the run starts
AVAILABLE_FRACTION = 0.5
#: peak working memory of compute_coverage per quadrature point (measured with tracemalloc
#: and RSS on the thesis harbour for β from 0.4 m to 1 mm: 100–200 B; rounded up)
BYTES_PER_AREA_POINT = 256
BYTES_PER_EDGE_POINT = 320
#: per recorded row and agent / target, including metrics.npz's derived series and copies
BYTES_PER_ROW_AGENT = 8 * 64
BYTES_PER_ROW_TARGET = 8 * 12
BYTES_PER_ROW = 8 * 16
#: qpos entries per agent assumed for traces and physics logs (a free joint: an upper bound)
QPOS_PER_AGENT = 7
#: instants of the run at which the quadrature is counted
SAMPLE_INSTANTS = 9


@dataclass(frozen=True)
class Estimate:
    """The resources of one run (bytes are estimates of peak memory)."""

    area_points: int       # quadrature points of one coverage evaluation, cells
    edge_points: int       # ... and shared edges
    near_fraction: float   # share of the area points placed at the targets' scale min(β)
    control_steps: int     # N
    trace_samples: int
    substeps: int          # physics steps per control period
    coverage_bytes: int
    recorder_bytes: int
    trace_bytes: int
    physics_bytes: int
    tracking_bytes: int = 0   # the filter's Monte Carlo replays (tracking.consistency_runs)
    #: seconds of computing, a lower bound per part (see :func:`time_parts`)
    seconds: tuple[tuple[str, float, str], ...] = ()

    @property
    def total_bytes(self) -> int:
        return self.coverage_bytes + self.recorder_bytes + self.trace_bytes + self.physics_bytes + self.tracking_bytes

    @property
    def total_seconds(self) -> float:
        return float(sum(s for _, s, _ in self.seconds))

    def parts(self) -> dict[str, int]:
        out = {"coverage": self.coverage_bytes, "recorder": self.recorder_bytes,
               "trace": self.trace_bytes, "physics": self.physics_bytes}
        if self.tracking_bytes:
            out["tracking"] = self.tracking_bytes
        return out


def quadrature_points(positions: np.ndarray, workspace: Any, density: Any, sensing: Any,
                      rtol: float | None = None) -> tuple[int, int, int]:
    """(area points, edge points, area points at the targets' scale) that
    :func:`~maacc_mj.partition.compute_coverage` would place for this configuration at
    accuracy ``rtol`` (default DEFAULT_RTOL) — counted through the partition's own stages and
    rule functions, nothing allocated per point."""
    from . import partition as pt
    from .quadrature import segment_point_count, triangle_point_count

    rtol = pt.DEFAULT_RTOL if rtol is None else rtol
    cells = pt.partition_cells(np.asarray(positions, float), workspace)
    tri = pt.fan_triangles(cells).vertices
    edges = pt.shared_edges(cells)
    pts = triangle_point_count(tri, *pt.triangle_rules(tri, density, sensing, rtol=rtol))
    epts = segment_point_count(edges.a, edges.b, *pt.edge_rules(edges, density, sensing, rtol=rtol))
    ctr, rad, _ = pt.triangle_discs(tri)
    scale = pt.local_scale(ctr, rad, density, sensing, rtol)
    far = 1.0 / math.sqrt(2.0 * sensing.lam)
    # points the targets (not f) make fine: near a target whose width is below f's
    near = int(pts[scale < far].sum()) if density.n_targets and density.length_scale < far else 0
    return int(pts.sum()), int(epts.sum()), near


def _target_positions(scenario, t: float) -> np.ndarray:
    """The targets at time t, without building the bounded paths (a "stop" target outside Ω
    is put on ∂Ω, near where it would have stopped)."""
    ws = scenario.workspace
    out = []
    for tgt in scenario.targets:
        q = np.asarray(tgt.path.positions(np.array([t])), float).reshape(2)
        if tgt.on_boundary == "stop" and not ws.inside(q) and ws.inside(np.asarray(tgt.start, float)):
            q = ws.project_inside(q)
        out.append(q)
    return np.array(out).reshape(-1, 2)


def estimate(scenario) -> Estimate:
    """The :class:`Estimate` of a parsed scenario (no world is built)."""
    from .density import RiskDensity, Sensing

    sim, n, L = scenario.sim, scenario.agents.n, len(scenario.targets)
    sensing = Sensing(scenario.sensing.mu, scenario.sensing.lam)
    p0 = np.asarray(scenario.agents.positions, float)
    area = edge = near = 0
    for t in np.linspace(0.0, sim.duration, SAMPLE_INSTANTS if L else 1):
        tp = _target_positions(scenario, float(t))
        if not np.isfinite(tp).all():
            continue
        dens = RiskDensity(scenario.density.phi0, scenario.density.beta, tp)
        a, e, nr = quadrature_points(p0, scenario.workspace, dens, sensing, sim.partition_rtol)
        if a + e > area + edge:
            area, edge, near = a, e, nr
    N = sim.n_control_steps
    substeps = sim.substeps
    trace_every = max(1, int(round(1.0 / (sim.trace_rate * sim.physics_step))))
    samples = N * substeps // trace_every + 1
    nq = QPOS_PER_AGENT * n
    row = BYTES_PER_ROW + BYTES_PER_ROW_AGENT * n + BYTES_PER_ROW_TARGET * L
    trace_item = 2 * (112 + 8 * nq) + 2 * (112 + 16 * max(L, 0))  # list of arrays, then a copy
    step = 8 * 2 * (1 + 2 * L + 2 * nq + 2 * n)  # t, targets, qpos, qvel, forces; temporaries
    tracking = getattr(scenario, "tracking", None)
    runs = tracking.consistency_runs if tracking is not None else 0
    return Estimate(
        area_points=area, edge_points=edge, near_fraction=near / area if area else 0.0,
        control_steps=N, trace_samples=samples, substeps=substeps,
        coverage_bytes=area * BYTES_PER_AREA_POINT + edge * BYTES_PER_EDGE_POINT,
        recorder_bytes=(N + 1) * row, trace_bytes=samples * trace_item, physics_bytes=substeps * step,
        tracking_bytes=runs * (N + 1) * max(L, 1) * 8 * 2,
        seconds=time_parts(scenario, area + edge))


# --------------------------------------------------------------------------- time
#: lower bounds of the wall-clock cost of one unit of work (s; measured on a 2-core Intel Xeon
#: and an AMD EPYC, then divided by about 3, so the estimate refuses only what surely takes longer)
SECONDS_PER_PARTITION = 5e-4
SECONDS_PER_QUADRATURE_POINT = 2e-7
SECONDS_PER_PHYSICS_STEP = 2e-6
SECONDS_PER_AGENT_STEP = 2e-6
SECONDS_PER_MEASUREMENT = 5e-5        # one tracking instant (every target, every agent)
SECONDS_PER_DETECTION_PAIR = 1e-6     # ... per (agent, target) pair
#: the default of ``sim.max_time`` (s)
DEFAULT_MAX_TIME = 3600.0


def time_parts(scenario, quadrature_points: int) -> tuple[tuple[str, float, str], ...]:
    """(key, seconds, what) for each part of a run's computing that a key scales: the
    partitions (``sim.duration`` / ``sim.control_period``; ×(n + 1) in distributed execution
    with a lossy radio, every agent partitioning its own beliefs), the physics
    (``sim.physics_step``), the tracker's measurement instants (``tracking.rate``) and its Monte
    Carlo replays (``tracking.consistency_runs``); ×2 with a reference run (``[execution]
    reference``). Lower bounds (:data:`SECONDS_PER_PARTITION` ...)."""
    sim, n, L = scenario.sim, scenario.agents.n, len(scenario.targets)
    N = sim.n_control_steps
    ex = getattr(scenario, "execution", None)
    from .effects import has_effects

    effects = has_effects(scenario)
    comms = getattr(scenario, "comms", None)
    lossy = comms is not None and (comms.drop > 0 or comms.latency > 0 or comms.range is not None
                                   or comms.period is not None or comms.timeout is not None)
    per_step = (n + 1) if (ex is not None and ex.mode == "distributed" and lossy) else (2 if effects else 1)
    again = 2.0 if effects and ex is not None and ex.reference != "none" else 1.0
    part = (N + 1) * per_step * (SECONDS_PER_PARTITION + quadrature_points * SECONDS_PER_QUADRATURE_POINT) * again
    steps = float(N) * sim.substeps
    phys = steps * (SECONDS_PER_PHYSICS_STEP + n * SECONDS_PER_AGENT_STEP) * again
    out = [("sim.duration", part, f"{(N + 1) * per_step:.3g} partitions ({N + 1:.3g} control instants × "
            f"{per_step}) of {quadrature_points:.3g} quadrature points; shorten sim.duration or lengthen "
            f"sim.control_period"),
           ("sim.physics_step", phys, f"{steps:.3g} physics steps of {n} agents (sim.duration / "
            f"sim.physics_step = {sim.duration:g} / {sim.physics_step:g}); raise sim.physics_step or "
            f"shorten sim.duration")]
    tracking = getattr(scenario, "tracking", None)
    if tracking is not None:
        instants = sim.duration * tracking.rate + 1.0
        one = instants * (SECONDS_PER_MEASUREMENT + n * L * SECONDS_PER_DETECTION_PAIR)
        out.append(("tracking.rate", one * again, f"{instants:.3g} measurement instants (tracking.rate = "
                    f"{tracking.rate:g} Hz over {sim.duration:g} s); lower tracking.rate"))
        if tracking.consistency_runs:
            out.append(("tracking.consistency_runs", one * tracking.consistency_runs,
                        f"{tracking.consistency_runs} Monte Carlo replays of {instants:.3g} measurement "
                        f"instants each; lower tracking.consistency_runs (50-100 make the χ² test)"))
    return tuple(out)


def time_limit(scenario) -> tuple[float | None, str]:
    """(seconds, where the limit comes from): ``sim.max_time``; None = no limit (0)."""
    s = getattr(scenario.sim, "max_time", DEFAULT_MAX_TIME)
    if s is None or s == 0:
        return None, "sim.max_time = 0 (no limit)"
    return float(s), f"sim.max_time = {s:g} s"


def _duration(s: float) -> str:
    if s >= 7200:
        return f"{s / 3600:.3g} h"
    if s >= 120:
        return f"{s / 60:.3g} min"
    return f"{s:.3g} s"


def available_memory() -> int | None:
    """Bytes of memory available now (MemAvailable), or None if unknown."""
    try:
        with open("/proc/meminfo") as fh:
            for line in fh:
                if line.startswith("MemAvailable:"):
                    return int(line.split()[1]) * 1024
    except (OSError, ValueError, IndexError):
        pass
    try:
        return int(os.sysconf("SC_AVPHYS_PAGES")) * int(os.sysconf("SC_PAGE_SIZE"))
    except (ValueError, OSError, AttributeError):
        return None


def memory_limit(scenario) -> tuple[int | None, str]:
    """(bytes, where the limit comes from); None when nothing is known (no check)."""
    gb = getattr(scenario.sim, "max_memory_gb", None)
    if gb is not None:
        return int(gb * 1e9), f"sim.max_memory_gb = {gb:g}"
    avail = available_memory()
    if avail is None:
        return None, "unknown"
    return int(AVAILABLE_FRACTION * avail), (f"{AVAILABLE_FRACTION:.0%} of the {_gb(avail)} available; "
                                             f"set sim.max_memory_gb to change it")


def _gb(b: float) -> str:
    return f"{b / 1e9:.3g} GB" if b >= 1e8 else f"{b / 1e6:.3g} MB"


def _advice(scenario, est: Estimate, part: str) -> tuple[str, str]:
    """(key, what the part is and how to lower it)."""
    sim = scenario.sim
    if part == "coverage":
        pts = f"{est.area_points + est.edge_points:.3g} quadrature points per coverage evaluation"
        if est.near_fraction >= 0.5:
            return "density.beta", (f"{pts}, most of them resolving the targets' Gaussians of width "
                                    f"β = {list(scenario.density.beta)} m; raise density.beta")
        return "sensing.lambda", (f"{pts}, resolving the sensing function's width 1/√(2λ) = "
                                  f"{1 / math.sqrt(2 * scenario.sensing.lam):.3g} m across Ω; "
                                  f"lower sensing.lambda (or use a smaller workspace)")
    if part == "tracking":
        return "tracking.consistency_runs", (f"the filter's {scenario.tracking.consistency_runs} Monte Carlo "
                                             f"replays (their NEES at every instant); lower "
                                             f"tracking.consistency_runs")
    if part == "recorder":
        return "sim.duration", (f"{est.control_steps + 1:.3g} recorded control steps "
                                f"(sim.duration / sim.control_period = {sim.duration:g} / "
                                f"{sim.control_period:g}); shorten sim.duration or lengthen "
                                f"sim.control_period")
    if part == "trace":
        return "sim.trace_rate", (f"{est.trace_samples:.3g} recorded MuJoCo states (sim.trace_rate = "
                                  f"{sim.trace_rate:g} Hz over {sim.duration:g} s); lower sim.trace_rate or "
                                  f"shorten sim.duration")
    return "sim.physics_step", (f"{est.substeps:.3g} physics steps per control period "
                                f"(sim.control_period / sim.physics_step = {sim.control_period:g} / "
                                f"{sim.physics_step:g}); raise sim.physics_step")


def check(scenario, est: Estimate | None = None) -> Estimate:
    """The scenario's :class:`Estimate`, or a :class:`ScenarioError` (file, the key of the
    largest part, the estimate, the limit) if it needs more memory than :func:`memory_limit`."""
    est = estimate(scenario) if est is None else est
    limit, why = memory_limit(scenario)
    if limit is not None and est.total_bytes > limit:
        parts = est.parts()
        # the recorded rows grow with sim.duration alone: name it when they alone are too many
        part = "recorder" if parts["recorder"] > limit else max(parts, key=parts.__getitem__)
        key, what = _advice(scenario, est, part)
        raise ScenarioError(scenario.source, key,
                            f"the run would need about {_gb(est.total_bytes)} of memory, more than the "
                            f"limit of {_gb(limit)} ({why}): {_gb(parts[part])} for {what}")
    tlimit, twhy = time_limit(scenario)
    if tlimit is not None and est.seconds and est.total_seconds > tlimit:
        key, secs, what = max(est.seconds, key=lambda x: x[1])
        alone = [p for p in est.seconds if p[0] == "tracking.rate" and p[1] > tlimit]
        if alone:  # the measurement instants alone are too many: the rate is the culprit, not the replays
            key, secs, what = alone[0]
        raise ScenarioError(scenario.source, key,
                            f"the run would take at least {_duration(est.total_seconds)} of computing, more "
                            f"than the limit of {_duration(tlimit)} ({twhy}; set it higher, or 0 for no "
                            f"limit): {_duration(secs)} for {what}")
    return est
