"""The shared learner base of MAACC-RL PI and NN: per-agent bookkeeping (SPEC §4.1–4.3).

Each control step (every ``relearn_period`` steps) :class:`LearnedController`

1. builds every agent's local error model (A_i, B_i) from the observation's J_ii, stacked
   (``error_model="consistent"``: A = 0, B = J_ii − I; ``"thesis"``: B = (2I + J)(J − I),
   A = s_i B with s_i = k_p + ṁ_i/m_i), SPEC §4.1;
2. asks the subclass to learn all the gains from them at once
   (:meth:`LearnedController._learn_batch`, with :mod:`maacc_mj.learning.batch`: one set of
   NumPy calls for the team, not one per agent), or from plant data
   (:meth:`LearnedController._learn_team`);
3. for every agent whose learning failed (model not stabilizable, rank-deficient data, no
   convergence, a gain that would not ascend) keeps the last good gain and says why in
   :meth:`~LearnedController.info` (``status``, a
   :class:`~maacc_mj.learning.status.LearnerStatus`, and ``reason``).

:meth:`~LearnedController.info` also records, per agent, the learned P and gain,
iterations/sweeps, data rank, the Riccati reference (CARE / DARE, solved in batch and tested
against SciPy's) and the relative Frobenius error of P against it.

A subclass declares its gain's symbol and sign (:attr:`LearnedController.gain_symbol`,
:attr:`LearnedController.velocity_sign`) and implements the hooks
:meth:`~LearnedController._initial_gain`, :meth:`~LearnedController._learn_batch` and
:meth:`~LearnedController._command`; :meth:`~LearnedController._learn_team` and
:meth:`~LearnedController._on_reset` are optional.
"""
from __future__ import annotations

from abc import ABC, abstractmethod
from collections.abc import Sequence
from dataclasses import dataclass, field
from typing import Any, ClassVar

import numpy as np

from ...learning import LearningError, consistent_model, thesis_model
from ...learning._blas import single_thread
from ...learning.status import LearnerStatus
from ..base import BaseController, ControllerContext, Observation

__all__ = ["ERROR_MODELS", "LearnedController", "LearnerOptions", "MatrixLike", "as_matrix"]

#: ``consistent`` (SPEC §4.1, recommended), ``thesis`` (3.13–3.15), ``thesis_j0`` (the thesis
#: model with J_ii = 0: A = sB, B = −2I — a diagnostic of what the thesis's tables behave like)
ERROR_MODELS = ("consistent", "thesis", "thesis_j0")

#: a 2×2 matrix option: a scalar (times I), nested sequences or an array
MatrixLike = float | Sequence[Sequence[float]] | np.ndarray

#: the errors a learning step may raise; each one keeps the last gain (never ends the run)
LEARNING_ERRORS: tuple[type[Exception], ...] = (
    LearningError, np.linalg.LinAlgError, ValueError, FloatingPointError)


def as_matrix(x: MatrixLike, name: str) -> np.ndarray:
    """A 2×2 float array from a scalar (times I) or a 2×2 matrix (a copy)."""
    a = np.asarray(x, dtype=float)
    if a.ndim == 0:
        return float(a) * np.eye(2)
    if a.shape != (2, 2):
        raise ValueError(f"{name} must be a scalar (times I) or a 2×2 matrix, got shape {a.shape}")
    return a.copy()


@dataclass(frozen=True, eq=False)
class LearnerOptions:
    """What both learners are configured with (the constructor keywords of the same names).

    error_model: one of :data:`ERROR_MODELS` (SPEC §4.1); relearn_period: learn every that
    many control steps (≥ 1); Q, R: the LQR weights, 2×2 (a scalar, times I, is accepted and
    stored as 2×2); tol: the learner's convergence tolerance; require_ascent: accept a
    learned gain only if it moves the agent towards its centroid (:meth:`LearnedController.ascends`).
    """

    error_model: str = "consistent"
    relearn_period: int = 1
    Q: np.ndarray = field(default_factory=lambda: np.eye(2))
    R: np.ndarray = field(default_factory=lambda: np.eye(2))
    tol: float = 1e-10
    require_ascent: bool = True

    def __post_init__(self) -> None:
        if self.error_model not in ERROR_MODELS:
            raise ValueError(f"error_model must be one of {ERROR_MODELS}, got {self.error_model!r}")
        if int(self.relearn_period) < 1:
            raise ValueError("relearn_period must be an integer ≥ 1 (control steps), "
                             f"got {self.relearn_period}")
        object.__setattr__(self, "relearn_period", int(self.relearn_period))
        object.__setattr__(self, "Q", as_matrix(self.Q, "Q"))
        object.__setattr__(self, "R", as_matrix(self.R, "R"))
        object.__setattr__(self, "tol", float(self.tol))
        object.__setattr__(self, "require_ascent", bool(self.require_ascent))


class LearnedController(BaseController, ABC):
    """Shared per-agent bookkeeping for the two learners (see the module docstring)."""

    name = "learned"
    requires = ("centroids", "dmdt", "jacobian")
    #: the learned gain's symbol in tables and reports: ``"K"`` (continuous time, u = −K e) or
    #: ``"L"`` (discrete time, u = L e)
    gain_symbol: ClassVar[str]
    #: the velocity gain is G = velocity_sign · gain (u = G e): −1 for K, +1 for L
    velocity_sign: ClassVar[float]

    def __init__(self, *, options: LearnerOptions, centroid: str = "generalized", kp: float = 1.0):
        super().__init__(centroid=centroid, kp=kp)
        self.options = options
        self._step = 0
        self.log: list[str] = []
        self._init_arrays(0)
        self._gain = np.zeros((0, 2, 2))

    # ------------------------------------------------------------------ subclass hooks
    @abstractmethod
    def _initial_gain(self) -> np.ndarray:
        """The gain of every agent before anything was learned (2×2)."""

    @abstractmethod
    def _learn_batch(self, A: np.ndarray, B: np.ndarray, E: np.ndarray, obs: Observation) -> None:
        """Learn every agent's gain from the stacked models (A, B) (n, 2, 2) at the errors ``E``
        (n, 2), with one set of NumPy calls for the team (:mod:`maacc_mj.learning.batch`):
        store the gains and diagnostics through :meth:`_accept_many` and the refusals through
        :meth:`_keep` (an agent's failure is a status, never an exception); a raised
        :data:`LEARNING_ERRORS` keeps every agent's last gain."""

    @abstractmethod
    def _command(self, E: np.ndarray) -> np.ndarray:
        """The (n, 2) commands for the (n, 2) errors ``E`` with the current gains."""

    def _learn_team(self, obs: Observation, E: np.ndarray, Jd: np.ndarray, cs: Any) -> bool:
        """Learn from something else than the local models (plant data); False: use
        :meth:`_learn_batch`."""
        return False

    def _on_reset(self) -> None:
        """Forget whatever depends on the previous run (called at the end of :meth:`reset`)."""

    # ------------------------------------------------------------------ helpers
    def model(self, J_ii: np.ndarray, mass: float, dmdt: float) -> tuple[np.ndarray, np.ndarray]:
        """(A_i, B_i) of SPEC §4.1 for the configured ``error_model``."""
        error_model = self.options.error_model
        if error_model == "consistent":
            return consistent_model(J_ii)
        s = self.kp + (dmdt / mass if mass > 0 else 0.0)
        if error_model == "thesis_j0":  # diagnostic: the thesis model with J_ii = 0
            return thesis_model(np.zeros((2, 2)), s)
        return thesis_model(J_ii, s)

    def models(self, Jd: np.ndarray, masses: np.ndarray, dmdt: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        """Stacked :meth:`model`: (A, B) of shape (n, 2, 2) for every agent at once."""
        Jd = np.asarray(Jd, dtype=float)
        n = len(Jd)
        error_model = self.options.error_model
        if error_model == "consistent":
            return np.zeros((n, 2, 2)), Jd - np.eye(2)
        m = np.asarray(masses, dtype=float)
        with np.errstate(divide="ignore", invalid="ignore"):
            s = self.kp + np.where(m > 0, np.asarray(dmdt, dtype=float) / np.where(m > 0, m, 1.0), 0.0)
        J = np.zeros((n, 2, 2)) if error_model == "thesis_j0" else Jd
        B = (2.0 * np.eye(2) + J) @ (J - np.eye(2))
        return s[:, None, None] * B, B

    def _init_arrays(self, n: int) -> None:
        self._n = n
        nan22 = np.full((n, 2, 2), np.nan)
        self._P = nan22.copy()
        self._P_ref = nan22.copy()
        self._G_ref = nan22.copy()
        self._rel_err = np.full(n, np.nan)
        self._gain_err = np.full(n, np.nan)
        self._cl = np.full(n, np.nan)
        self._iters = np.zeros(n, dtype=int)
        self._rank = np.zeros(n, dtype=int)
        self._status = np.full(n, LearnerStatus.NOT_RELEARNED, dtype=int)
        self._reason = ["not learned yet"] * n

    def _start(self, n: int) -> None:
        """Fresh diagnostics and the initial gain for ``n`` agents."""
        self._init_arrays(n)
        self._gain = np.array([self._initial_gain() for _ in range(n)])

    def reset(self, context: ControllerContext) -> None:
        super().reset(context)
        self._step = 0
        self.log = []
        self._start(context.n_agents)
        self._on_reset()

    def _seed_base(self, explicit: int | None) -> int:
        """The seed of agent 0's exploration: ``explicit`` (the option) if given, else the run's
        seed (so a run stays a pure function of its scenario and seed, and seeds vary the
        exploration)."""
        if explicit is not None:
            return explicit
        return self.context.seed if self.context is not None else 0

    def ascends(self, gain: np.ndarray) -> bool:
        """Whether u = G e (G = :attr:`velocity_sign` · gain) never moves away from the centroid:
        eᵀGe > 0 for every e ≠ 0, i.e. the symmetric part of G is positive definite.

        Then the agent's share of Ḣ (SPEC §2: ∂H/∂p_i = m̃_i e_i), m̃_i e_iᵀu_i, is positive, as
        for Lloyd. The local error model's LQR gain need not be: where J_ii has an eigenvalue
        λ > 1 (cells straddling a steep density, close neighbours), B_i = J_ii − I is indefinite,
        the CARE gain K = Bᵀ(BBᵀ)^{-1/2} is a reflection, and u = −Ke moves the agent *away*
        from its centroid along that eigenvector — the frozen-cell model predicts the centroid
        outruns it (ė = (λ − 1)u), but H falls and agents run into each other."""
        return bool(self._ascending(np.asarray(gain, dtype=float).reshape(1, 2, 2))[0])

    def _ascending(self, gains: np.ndarray) -> np.ndarray:
        """(n,) :meth:`ascends` for stacked gains (n, 2, 2)."""
        G = self.velocity_sign * np.asarray(gains, dtype=float)
        S = 0.5 * (G + np.swapaxes(G, -1, -2))
        ok = np.asarray(np.isfinite(S).all(axis=(1, 2)))
        lo = np.linalg.eigvalsh(np.where(ok[:, None, None], S, 0.0))[:, 0]
        return ok & (lo > 0)

    def _accept_many(self, idx: np.ndarray, P: np.ndarray, gains: np.ndarray, cl: np.ndarray,
                     reason: str, t: float) -> None:
        """Apply freshly learned (P, gain) of the agents ``idx`` (stacked like idx; the references
        ``_P_ref``/``_G_ref`` already stored) and record their diagnostics. With
        ``require_ascent`` a gain that does not :meth:`ascend <ascends>` is refused instead
        (status ``KEPT_NOT_ASCENT``): the last gain is kept if it ascends, else (e.g. MAACC-RL
        NN's default L₀ = 0, which would leave the agent where J_ii > 1 for ever) Lloyd's
        u = k_p e is used. One set of NumPy calls, then a Python pass over the refused agents."""
        idx = np.asarray(idx, dtype=int)
        if idx.size == 0:
            return
        if self.options.require_ascent:
            asc = self._ascending(gains)
            if not asc.all():
                bad = np.flatnonzero(~asc)
                G = self.velocity_sign * gains[bad]
                G = 0.5 * (G + np.swapaxes(G, -1, -2))
                fin = np.asarray(np.isfinite(G).all(axis=(1, 2)))
                lo = np.where(fin, np.linalg.eigvalsh(np.where(fin[:, None, None], G, 0.0))[:, 0], np.nan)
                old_ok = self._ascending(self._gain[idx[bad]])
                for j, b in enumerate(bad.tolist()):
                    i = int(idx[b])
                    kept = "last gain kept"
                    if not old_ok[j]:
                        self._gain[i] = self.velocity_sign * self.kp * np.eye(2)
                        kept = "Lloyd's gain used (the last one does not ascend either)"
                    self._keep(i, t, LearnerStatus.KEPT_NOT_ASCENT,
                               f"learned gain moves the agent away from its centroid (smallest "
                               f"eigenvalue of sym(G) = {lo[j]:.3g}, u = G e): {kept}; {reason}")
                idx, P, gains, cl = idx[asc], P[asc], gains[asc], cl[asc]
                if idx.size == 0:
                    return
        self._P[idx], self._gain[idx] = P, gains
        Pr, Gr = self._P_ref[idx], self._G_ref[idx]
        pr_ok = np.isfinite(Pr).all(axis=(1, 2))
        nPr = np.maximum(np.linalg.norm(np.where(pr_ok[:, None, None], Pr, 0.0), axis=(1, 2)), 1e-300)
        self._rel_err[idx] = np.where(pr_ok, np.linalg.norm(P - Pr, axis=(1, 2)) / nPr, np.nan)
        gr_ok = np.isfinite(Gr).all(axis=(1, 2)) & np.isfinite(gains).all(axis=(1, 2))
        nGr = np.maximum(np.linalg.norm(np.where(gr_ok[:, None, None], Gr, 0.0), axis=(1, 2)), 1e-300)
        self._gain_err[idx] = np.where(gr_ok, np.linalg.norm(gains - Gr, axis=(1, 2)) / nGr, np.nan)
        self._cl[idx] = cl
        self._status[idx] = LearnerStatus.LEARNED
        for i in idx.tolist():
            self._reason[i] = reason

    def _keep(self, i: int, t: float, status: LearnerStatus, reason: str) -> None:
        """Keep agent ``i``'s last good gain, saying why."""
        self._gain_err[i] = np.nan
        self._status[i] = status
        self._reason[i] = reason
        self.log.append(f"t = {t:.3f} s, agent {i}: kept last gain — {reason}")

    def act(self, obs: Observation) -> np.ndarray:
        n = obs.n_agents
        if self._n != n:
            self._start(n)
        cs = obs.coverage.centroid_set(self.centroid)
        E = np.asarray(cs.centroids) - np.asarray(obs.positions)
        Jd = np.asarray(cs.jac_diag)
        if self._step % self.options.relearn_period == 0:
            with single_thread():
                self._learn_all(obs, E, Jd, cs)
        else:
            self._status[:] = LearnerStatus.NOT_RELEARNED
        self._step += 1
        return self._command(E)

    def _learn_all(self, obs: Observation, E: np.ndarray, Jd: np.ndarray, cs: Any) -> None:
        try:
            with np.errstate(over="ignore", invalid="ignore", divide="ignore"):
                if self._learn_team(obs, E, Jd, cs):
                    return
                A, B = self.models(Jd, np.asarray(cs.masses), np.asarray(cs.dmdt))
                self._learn_batch(A, B, E, obs)
        except LEARNING_ERRORS as exc:
            status = (LearnerStatus.KEPT_NOT_STABILIZABLE if isinstance(exc, LearningError)
                      else LearnerStatus.KEPT_REFUSED)
            for i in range(obs.n_agents):
                self._keep(i, obs.t, status, f"{type(exc).__name__}: {exc}")

    def info(self) -> dict[str, np.ndarray]:
        return {
            "P": self._P.copy(),
            "gain": self._gain.copy(),
            "iterations": self._iters.copy(),
            "rank": self._rank.copy(),
            "P_ref": self._P_ref.copy(),
            "gain_ref": self._G_ref.copy(),
            "rel_err": self._rel_err.copy(),
            "gain_rel_err": self._gain_err.copy(),
            "cl_eig": self._cl.copy(),
            "status": self._status.copy(),
            "reason": np.array(self._reason, dtype=str),
        }
