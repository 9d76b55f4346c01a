"""Execution on beliefs: every agent partitions Ω from what *it* knows (docs/faults.md).

``[execution] mode = "centralized"`` (default) is the thesis's assumption: one partition of the
measured positions, known to all at once. ``mode = "distributed"``: agent i computes its own
cell, centroid, ∂_t c and Jacobian blocks with :func:`maacc_mj.partition.compute_coverage`
from its own measured position and the positions it last received from the others
(:mod:`maacc_mj.comms`), leaving out those it has forgotten (timeout) or knows are lost.
With perfect communication every agent's generators are the measured positions in the same
order, so its numbers are the centralized ones exactly (tested to 1e-12; in fact bit for bit).

What a controller gets (:func:`believed_coverage`): an ordinary
:class:`~maacc_mj.partition.CoverageState` whose row i is *agent i's own belief* — its
cell, masses, centroids, ∂_t c, ∂_t m and Jacobian row (∂c_i/∂p_j for its believed
neighbours) — so ``obs.coverage``, ``obs.errors()`` and the TVD Jacobians act on beliefs
unchanged. ``obs.positions`` are the agents' own measured positions. :func:`believed_coverage`
sets ``H``/``H_norm`` to what the team believes it achieves (Σ_i of each agent's own-cell term);
the loop hook (:mod:`maacc_mj.effects`) replaces them with the coverage actually achieved (the
team-level truth, which rewards use) and records the believed one as ``H_believed``.
``obs.local_view(i)`` is built from agent i's whole belief (:class:`Belief`): its neighbours'
positions are the ones *i* believes.
A lost agent's row is a placeholder: zero error, its last mass, no neighbours and an empty
cell (its commands are zeroed by the fault anyway).

TVD-C's ``(I − J)⁻¹`` couples every agent; on beliefs it mixes rows of different partitions,
which no real team could compute — it is offered as is, not as a distributed law.
"""
from __future__ import annotations

import dataclasses
from collections.abc import Mapping, Sequence
from dataclasses import dataclass
from typing import Any

import numpy as np

from .schema import key, read_section

__all__ = ["ExecutionSpec", "Belief", "believed_coverage", "parse_execution", "PartitionCache"]


@dataclass(frozen=True)
class ExecutionSpec:
    """``[execution]``: who computes the partition, and the reference for coverage loss."""

    mode: str = key("string", "centralized", choices=("centralized", "distributed"))
    predict: str = key("string", "hold", choices=("hold", "velocity"),
                       doc="use a received position as is, or moved on by its velocity for its age")
    reference: str = key("string", "effects_off", choices=("effects_off", "faults_off", "none"),
                         doc="the run coverage loss is measured against")


def parse_execution(source: str, raw: Mapping[str, Any]) -> ExecutionSpec:
    return read_section(source, raw, "execution", ExecutionSpec)


def _ro(a: np.ndarray) -> np.ndarray:
    a = np.ascontiguousarray(a)
    a.flags.writeable = False
    return a


@dataclass(frozen=True)
class Belief:
    """Agent ``agent``'s partition: generators ``members`` (global indices, ascending; the agent
    itself among them) at ``positions`` (what it believes), and their ``coverage``."""

    agent: int
    members: np.ndarray
    positions: np.ndarray
    coverage: Any  # CoverageState over the members
    #: age (s) of the information on each member (0 for the agent itself); None if unknown
    ages: np.ndarray | None = None

    @property
    def max_age(self) -> float:
        """The oldest information this partition uses (s; 0 with no other member)."""
        if self.ages is None or len(self.ages) < 2:
            return 0.0
        return float(np.max(self.ages))

    @property
    def mean_age(self) -> float:
        """The mean age of the information on the other members (s; 0 with none)."""
        if self.ages is None or len(self.ages) < 2:
            return 0.0
        return float((np.sum(self.ages) - self.ages[self.own]) / (len(self.ages) - 1))

    @property
    def own(self) -> int:
        return int(np.searchsorted(self.members, self.agent))

    def local_view(self, kind: str = "generalized"):
        """Agent i's :class:`~maacc_mj.controllers.base.LocalView` from its own belief."""
        from .controllers.base import Observation

        cov = self.coverage
        obs = Observation(t=cov.t, positions=cov.positions, velocities=np.zeros_like(cov.positions),
                          target_positions=np.zeros((0, 2)), target_velocities=np.zeros((0, 2)),
                          coverage=cov, control_period=0.0)
        v = obs.local_view(self.own, kind)
        return dataclasses.replace(v, agent=self.agent, neighbors=self.members[v.neighbors])


class PartitionCache:
    """``compute_coverage`` once per distinct generator set of an instant (with perfect
    communication all agents share one)."""

    def __init__(self, compute):
        self.compute = compute
        self._memo: dict[bytes, Any] = {}

    def __call__(self, members: np.ndarray, positions: np.ndarray):
        k = members.tobytes() + b"|" + np.ascontiguousarray(positions).tobytes()
        hit = self._memo.get(k)
        if hit is None:
            hit = self._memo[k] = self.compute(positions)
        return hit


def believed_coverage(beliefs: Sequence[Belief | None], template: Any, positions: np.ndarray,
                      last_masses: tuple[np.ndarray, np.ndarray] | None = None) -> Any:
    """The :class:`CoverageState` whose row i is agent i's own belief (see the module
    docstring); ``beliefs[i]`` None for a lost agent (placeholder row with its ``last_masses`` =
    (plain, generalized), default 1). ``template`` is any CoverageState of the instant (for the
    fields not per agent: t, μ, λ)."""
    n = len(beliefs)
    last_m, last_gm = (np.ones(n), np.ones(n)) if last_masses is None else last_masses
    pos = np.asarray(positions, float)
    masses = np.empty(n)
    gmasses = np.empty(n)
    cen = pos.copy()
    gcen = pos.copy()
    dcdt = np.zeros((n, 2))
    dmdt = np.zeros(n)
    pdcdt = np.zeros((n, 2))
    pdmdt = np.zeros(n)
    areas = np.zeros(n)
    cells: list[np.ndarray] = []
    labels: list[np.ndarray] = []
    nbrs: list[np.ndarray] = []
    pairs, blocks, pblocks = [], [], []
    total = None
    zero = np.zeros((1, 2, 2))
    for i, b in enumerate(beliefs):
        if b is None:
            masses[i], gmasses[i] = last_m[i], last_gm[i]
            cells.append(_ro(np.zeros((0, 2))))
            labels.append(_ro(np.zeros(0, dtype=np.intp)))
            nbrs.append(_ro(np.zeros(0, dtype=np.intp)))
            pairs.append(np.array([[i, i]], dtype=np.intp))
            blocks.append(zero)
            pblocks.append(zero)
            continue
        c, a, g = b.coverage, b.own, b.members
        total = c.total_mass if total is None else total
        masses[i], gmasses[i] = c.masses[a], c.gen_masses[a]
        cen[i], gcen[i] = c.centroids[a], c.gen_centroids[a]
        dcdt[i], dmdt[i] = c.dcdt[a], c.dmdt[a]
        pdcdt[i], pdmdt[i] = c.plain_dcdt[a], c.plain_dmdt[a]
        areas[i] = c.areas[a]
        cells.append(c.cells[a])
        lab = np.asarray(c.edge_labels[a])
        labels.append(_ro(np.where(lab >= 0, g[np.maximum(lab, 0)], lab)))
        nbrs.append(_ro(g[np.asarray(c.neighbors[a], dtype=np.intp)]))
        rows = np.flatnonzero(c.jac_pairs[:, 0] == a)
        pr = np.empty((rows.size, 2), dtype=np.intp)
        pr[:, 0] = i
        pr[:, 1] = g[c.jac_pairs[rows, 1]]
        pairs.append(pr)
        blocks.append(c.jac_blocks[rows])
        pblocks.append(c.plain_jac_blocks[rows])
    lam2 = 2.0 * template.lam
    alive = np.array([b is not None for b in beliefs])
    H = float(gmasses[alive].sum()) / lam2
    total = template.total_mass if total is None else total
    return dataclasses.replace(
        template, positions=_ro(pos), cells=cells, edge_labels=labels, neighbors=nbrs,
        masses=_ro(masses), centroids=_ro(cen), gen_masses=_ro(gmasses), gen_centroids=_ro(gcen),
        jac_pairs=_ro(np.concatenate(pairs)), jac_blocks=_ro(np.concatenate(blocks)),
        plain_jac_blocks=_ro(np.concatenate(pblocks)), dcdt=_ro(dcdt), dmdt=_ro(dmdt),
        plain_dcdt=_ro(pdcdt), plain_dmdt=_ro(pdmdt), H=H, H_norm=H / (template.mu * total),
        total_mass=float(total), areas=_ro(areas))
