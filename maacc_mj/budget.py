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

__all__ = ["Estimate", "estimate", "check", "available_memory", "memory_limit", "quadrature_points"]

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

    @property
    def total_bytes(self) -> int:
        return self.coverage_bytes + self.recorder_bytes + self.trace_bytes + self.physics_bytes

    def parts(self) -> dict[str, int]:
        return {"coverage": self.coverage_bytes, "recorder": self.recorder_bytes,
                "trace": self.trace_bytes, "physics": self.physics_bytes}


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
    return Estimate(
        area_points=area, edge_points=edge, near_fraction=near / area if area else 0.0,
        control_steps=N, trace_samples=samples, substeps=substeps,
        coverage_bytes=area * BYTES_PER_AREA_POINT + edge * BYTES_PER_EDGE_POINT,
        recorder_bytes=(N + 1) * row, trace_bytes=samples * trace_item, physics_bytes=substeps * step)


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
    return est
