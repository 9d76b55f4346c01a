"""MAACC-RL PI and MAACC-RL NN: per-agent LQR gains learned from data (SPEC §4.1–4.3).

Each control step (every ``relearn_period`` steps), for every agent i:

1. build the local error model (A_i, B_i) from the observation's J_ii
   (``error_model="consistent"``: A = 0, B = J_ii − I; ``"thesis"``: B = (2I + J)(J − I),
   A = s_i B with s_i = k_p + ṁ_i/m_i), SPEC §4.1;
2. learn in ``model`` mode:
   * :class:`MaaccPI` — excite (A_i, B_i) with u = −K₀e + ε(t) (``collect_model_data``) and run
     off-policy PI (``policy_iteration``, Jiang & Jiang 2012); command ``u_i = −K_i e_i``;
   * :class:`MaaccNN` — discretize (A_i, B_i) over the control period (ZOH default) and run the
     LS actor–critic (``hdp``, Al-Tamimi et al. 2008); command ``u_i = L_i e_i``;
3. on any failure (model not stabilizable, rank-deficient data, no convergence) keep the last
   good gain and say why in :meth:`info` (``status`` / ``reason``).

:meth:`info` also records, per agent, the learned P and gain, iterations/sweeps, data rank, the
SciPy reference (CARE / DARE) and the relative Frobenius error of P against it.
"""
from __future__ import annotations

from typing import Any, Sequence

import numpy as np

from ..learning import (
    Excitation,
    LearningError,
    care_reference,
    collect_model_data,
    consistent_model,
    dare_reference,
    discretize,
    hdp,
    policy_iteration,
    thesis_model,
)
from .base import BaseController, ControllerContext, Observation

__all__ = ["MaaccPI", "MaaccNN"]

# status codes in info()["status"]
OK, KEPT_NOT_STABILIZABLE, KEPT_REFUSED, KEPT_NOT_CONVERGED, KEPT_NO_K0, NOT_RELEARNED = 0, 1, 2, 3, 4, 5


def _as_matrix(x: float | Sequence[Sequence[float]] | np.ndarray, name: str) -> np.ndarray:
    a = np.asarray(x, dtype=float)
    if a.ndim == 0:
        return float(a) * np.eye(2)
    if a.shape != (2, 2):
        raise ValueError(f"{name} must be a scalar (times I) or a 2×2 matrix, got shape {a.shape}")
    return a.copy()


class _Learned(BaseController):
    """Shared per-agent bookkeeping for the two learners."""

    name = "learned"

    def __init__(
        self,
        *,
        error_model: str = "consistent",
        relearn_period: int = 1,
        Q: float | np.ndarray = 1.0,
        R: float | np.ndarray = 1.0,
        tol: float = 1e-10,
        centroid: str = "generalized",
        kp: float = 1.0,
    ):
        super().__init__(centroid=centroid, kp=kp)
        if error_model not in ("consistent", "thesis"):
            raise ValueError(f"error_model must be 'consistent' or 'thesis', got {error_model!r}")
        if int(relearn_period) < 1:
            raise ValueError(f"relearn_period must be an integer ≥ 1 (control steps), got {relearn_period}")
        self.error_model = error_model
        self.relearn_period = int(relearn_period)
        self.Q = _as_matrix(Q, "Q")
        self.R = _as_matrix(R, "R")
        self.tol = float(tol)
        self._n = 0
        self._step = 0
        self.log: list[str] = []

    # ------------------------------------------------------------------ helpers
    def model(self, J_ii: np.ndarray, mass: float, dmdt: float) -> tuple[np.ndarray, np.ndarray]:
        """(A_i, B_i) of SPEC §4.1 for the configured ``error_model``."""
        if self.error_model == "consistent":
            return consistent_model(J_ii)
        s = self.kp + (dmdt / mass if mass > 0 else 0.0)
        return thesis_model(J_ii, s)

    def _init_arrays(self, n: int) -> None:
        self._n = n
        nan22 = np.full((n, 2, 2), np.nan)
        self._P = nan22.copy()
        self._P_ref = nan22.copy()
        self._G_ref = nan22.copy()
        self._rel_err = np.full(n, np.nan)
        self._iters = np.zeros(n, dtype=int)
        self._rank = np.zeros(n, dtype=int)
        self._status = np.full(n, NOT_RELEARNED, dtype=int)
        self._reason = ["not learned yet"] * n

    def reset(self, context: ControllerContext) -> None:
        super().reset(context)
        self._step = 0
        self.log = []
        self._init_arrays(context.n_agents)
        self._gain = np.array([self._initial_gain() for _ in range(context.n_agents)])

    def _initial_gain(self) -> np.ndarray:  # pragma: no cover - abstract
        raise NotImplementedError

    def _learn(self, i: int, A: np.ndarray, B: np.ndarray, e: np.ndarray, obs: Observation) -> None:
        raise NotImplementedError  # pragma: no cover

    def _keep(self, i: int, t: float, status: int, reason: str) -> None:
        self._status[i] = status
        self._reason[i] = reason
        self.log.append(f"t = {t:.3f} s, agent {i}: kept last gain — {reason}")

    def act(self, obs: Observation) -> np.ndarray:
        n = obs.n_agents
        if self._n != n or not hasattr(self, "_gain"):
            self._init_arrays(n)
            self._gain = np.array([self._initial_gain() for _ in range(n)])
        cs = obs.coverage.centroid_set(self.centroid)
        E = np.asarray(cs.centroids) - np.asarray(obs.positions)
        Jd = np.asarray(cs.jac_diag)
        if self._step % self.relearn_period == 0:
            for i in range(n):
                A, B = self.model(Jd[i], float(cs.masses[i]), float(cs.dmdt[i]))
                try:
                    with np.errstate(over="ignore", invalid="ignore"):
                        self._learn(i, A, B, E[i], obs)
                except (LearningError, np.linalg.LinAlgError, ValueError, FloatingPointError) as exc:
                    self._keep(i, obs.t, KEPT_NOT_STABILIZABLE if isinstance(exc, LearningError)
                               else KEPT_REFUSED, f"{type(exc).__name__}: {exc}")
        else:
            self._status[:] = NOT_RELEARNED
        self._step += 1
        return self._command(E)

    def _command(self, E: np.ndarray) -> np.ndarray:  # pragma: no cover - abstract
        raise NotImplementedError

    def info(self) -> dict[str, np.ndarray]:
        return {
            "P": self._P.copy(),
            "gain": self._gain.copy(),
            "iterations": self._iters.copy(),
            "rank": self._rank.copy(),
            "P_ref": self._P_ref.copy(),
            "gain_ref": self._G_ref.copy(),
            "rel_err": self._rel_err.copy(),
            "status": self._status.copy(),
            "reason": np.array(self._reason, dtype=str),
        }


class MaaccPI(_Learned):
    """MAACC-RL PI: off-policy PI for the CARE on each agent's local model (SPEC §4.2).

    Command ``u_i = −K_i e_i`` (K = R⁻¹BᵀP).  Options (constructor keywords):

    error_model ``"consistent"`` | ``"thesis"``; relearn_period (control steps, ≥ 1);
    K0 (scalar times I or 2×2; default −I, i.e. u = e — it stabilizes the consistent model at a
    CVT and the thesis model whenever B ≺ 0); the initial gain is tried first, then the last
    learned one, then K0 = B⁻¹(A + I) (which places A − BK0 = −I) when B is invertible;
    excitation_amplitude, excitation_frequencies (rad/s), excitation_seed (agent i uses
    seed + i); n_intervals (≥ 7, default 21), interval_length (s), dt (s, ≤ 0.01); tol, max_iter;
    Q, R (scalar or 2×2); centroid, kp.
    """

    name = "maacc_pi"

    def __init__(
        self,
        *,
        error_model: str = "consistent",
        relearn_period: int = 1,
        K0: float | np.ndarray = -1.0,
        excitation_amplitude: float = 1.0,
        excitation_frequencies: Sequence[float] | None = None,
        excitation_seed: int = 0,
        n_intervals: int = 21,
        interval_length: float = 0.05,
        dt: float = 0.002,
        tol: float = 1e-10,
        max_iter: int = 20,
        Q: float | np.ndarray = 1.0,
        R: float | np.ndarray = 1.0,
        centroid: str = "generalized",
        kp: float = 1.0,
    ):
        super().__init__(error_model=error_model, relearn_period=relearn_period, Q=Q, R=R,
                         tol=tol, centroid=centroid, kp=kp)
        if not 0 < dt <= 0.01:
            raise ValueError(f"dt must be in (0, 0.01] s (SPEC §4.2), got {dt}")
        if int(n_intervals) < 1 or not interval_length > 0:
            raise ValueError("n_intervals ≥ 1 and interval_length > 0 are required")
        self.K0 = _as_matrix(K0, "K0")
        self.excitation_amplitude = float(excitation_amplitude)
        self.excitation_frequencies = tuple(excitation_frequencies) if excitation_frequencies \
            else Excitation.__dataclass_fields__["frequencies"].default
        self.excitation_seed = int(excitation_seed)
        self.n_intervals = int(n_intervals)
        self.interval_length = float(interval_length)
        self.dt = float(dt)
        self.max_iter = int(max_iter)

    def _initial_gain(self) -> np.ndarray:
        return self.K0.copy()

    def _excitation(self, i: int) -> Excitation:
        return Excitation(self.excitation_amplitude, self.excitation_frequencies, m=2,
                          seed=self.excitation_seed + i)

    def _learn(self, i: int, A: np.ndarray, B: np.ndarray, e: np.ndarray, obs: Observation) -> None:
        try:
            P_ref, K_ref = care_reference(A, B, self.Q, self.R)
        except LearningError as exc:
            self._P_ref[i] = self._G_ref[i] = np.nan
            self._rel_err[i] = np.nan
            return self._keep(i, obs.t, KEPT_NOT_STABILIZABLE, str(exc))
        self._P_ref[i], self._G_ref[i] = P_ref, K_ref
        K0 = None
        candidates = [self.K0, self._gain[i]]
        if abs(np.linalg.det(B)) > 1e-12:
            candidates.append(np.linalg.solve(B, A + np.eye(2)))
        for cand in candidates:
            if np.all(np.isfinite(cand)) and np.max(np.linalg.eigvals(A - B @ cand).real) < 0:
                K0 = cand
                break
        if K0 is None:
            return self._keep(i, obs.t, KEPT_NO_K0, "no stabilizing initial gain K0 for (A_i, B_i)")
        e0 = np.asarray(e, dtype=float)
        data = collect_model_data(A, B, K0, e0=e0, n_intervals=self.n_intervals,
                                  interval_length=self.interval_length, dt=self.dt,
                                  excitation=self._excitation(i))
        res = policy_iteration(data, K0, self.Q, self.R, tol=self.tol, max_iter=self.max_iter)
        self._rank[i] = res.rank if res.rank is not None else 0
        self._iters[i] = res.iterations
        if res.P is None or res.K is None or not res.converged:
            status = KEPT_REFUSED if res.P is None else KEPT_NOT_CONVERGED
            return self._keep(i, obs.t, status, res.reason)
        self._P[i], self._gain[i] = res.P, res.K
        self._rel_err[i] = np.linalg.norm(res.P - P_ref) / max(np.linalg.norm(P_ref), 1e-300)
        self._status[i] = OK
        self._reason[i] = res.reason

    def _command(self, E: np.ndarray) -> np.ndarray:
        return -np.einsum("nij,nj->ni", self._gain, E)


class MaaccNN(_Learned):
    """MAACC-RL NN: LS actor–critic (HDP) for the DARE on each agent's local model (SPEC §4.3).

    Command ``u_i = L_i e_i`` (L = −(R + BᵀPB)⁻¹BᵀPA at convergence).  The model is discretized
    over the control period (``discretization="zoh"`` default, or ``"euler"``).  Options:
    error_model, relearn_period, discretization, n_samples (N_t, default 40), spread (m, the
    std of the sampled states around the agent's current e), seed, alpha (actor relaxation,
    1 = none), tol, max_sweeps, L0 (initial gain, scalar times I or 2×2; default +I·0 = 0),
    Q, R, centroid, kp, dt (the discretization step; default = the control period).
    """

    name = "maacc_nn"

    def __init__(
        self,
        *,
        error_model: str = "consistent",
        relearn_period: int = 1,
        discretization: str = "zoh",
        n_samples: int = 40,
        spread: float = 1.0,
        seed: int = 0,
        alpha: float = 1.0,
        tol: float = 1e-10,
        max_sweeps: int = 5000,
        L0: float | np.ndarray = 0.0,
        dt: float | None = None,
        Q: float | np.ndarray = 1.0,
        R: float | np.ndarray = 1.0,
        centroid: str = "generalized",
        kp: float = 1.0,
    ):
        super().__init__(error_model=error_model, relearn_period=relearn_period, Q=Q, R=R,
                         tol=tol, centroid=centroid, kp=kp)
        if discretization not in ("zoh", "euler"):
            raise ValueError(f"discretization must be 'zoh' or 'euler', got {discretization!r}")
        if dt is not None and not dt > 0:
            raise ValueError(f"dt must be positive, got {dt}")
        self.discretization = discretization
        self.n_samples = int(n_samples)
        self.spread = float(spread)
        self.seed = int(seed)
        self.alpha = float(alpha)
        self.max_sweeps = int(max_sweeps)
        self.L0 = _as_matrix(L0, "L0")
        self.dt = dt

    def _initial_gain(self) -> np.ndarray:
        return self.L0.copy()

    def _learn(self, i: int, A: np.ndarray, B: np.ndarray, e: np.ndarray, obs: Observation) -> None:
        h = self.dt if self.dt is not None else float(obs.control_period)
        Ad, Bd = discretize(A, B, h, self.discretization)
        try:
            P_ref, L_ref = dare_reference(Ad, Bd, self.Q, self.R)
        except LearningError as exc:
            self._P_ref[i] = self._G_ref[i] = np.nan
            self._rel_err[i] = np.nan
            return self._keep(i, obs.t, KEPT_NOT_STABILIZABLE, str(exc))
        self._P_ref[i], self._G_ref[i] = P_ref, L_ref
        res = hdp(Ad, Bd, self.Q, self.R, center=np.asarray(e, dtype=float),
                  n_samples=self.n_samples, spread=self.spread, seed=self.seed + i,
                  alpha=self.alpha, tol=self.tol, max_sweeps=self.max_sweeps, keep_history=False)
        self._iters[i] = res.sweeps
        self._rank[i] = 0 if res.L is None else 5
        if not res.converged or res.L is None:
            status = KEPT_REFUSED if res.L is None else KEPT_NOT_CONVERGED
            return self._keep(i, obs.t, status, res.reason)
        self._P[i], self._gain[i] = res.P, res.L
        self._rel_err[i] = np.linalg.norm(res.P - P_ref) / max(np.linalg.norm(P_ref), 1e-300)
        self._status[i] = OK
        self._reason[i] = res.reason

    def _command(self, E: np.ndarray) -> np.ndarray:
        return np.einsum("nij,nj->ni", self._gain, E)
