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

:class:`MaaccPI` also learns from the simulated vehicles (``data_source="plant"``): through
``context.plant`` (:class:`maacc_mj.plant.PlantProbe`) it excites the MuJoCo agents in a
digital-twin rollout from the current state — one agent at a time (``learning="turns"``) or
all together (``"simultaneous"``) — and measures e(t) = c̃(p(t)) − p(t); the model (A_i, B_i)
is then used only for the SciPy reference it is compared with (see docs/learning.md).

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
    data_from_displacement,
    dare_reference,
    discretize,
    hdp,
    policy_iteration,
    thesis_model,
)
from ..learning._blas import single_thread
from .base import BaseController, ControllerContext, Observation

__all__ = ["MaaccPI", "MaaccNN"]

# status codes in info()["status"]
OK, KEPT_NOT_STABILIZABLE, KEPT_REFUSED, KEPT_NOT_CONVERGED, KEPT_NO_K0, NOT_RELEARNED = 0, 1, 2, 3, 4, 5


#: ``consistent`` (SPEC §4.1, recommended), ``thesis`` (3.13–3.15), ``thesis_j0`` (the thesis
#: model with J_ii = 0: A = sB, B = −2I — a diagnostic of what the thesis's tables behave like)
ERROR_MODELS = ("consistent", "thesis", "thesis_j0")

#: default plant excitation frequencies, rad/s (SPEC §4.2: 1–20 rad/s)
PLANT_FREQUENCIES = (1.1, 1.9, 3.1, 4.3, 6.7, 9.1, 12.7, 16.3, 19.7)


class _CachedExcitation:
    """An :class:`Excitation` that remembers its last few time grids (the model-mode rollouts
    reuse identical grids every control step, and evaluating the sinusoids dominated them)."""

    def __init__(self, exc: Excitation):
        self.exc = exc
        self._cache: dict[tuple, np.ndarray] = {}

    def __call__(self, t):
        tt = np.asarray(t, dtype=float)
        if tt.ndim == 0 or tt.size < 16:
            return self.exc(tt)
        key = (tt.size, float(tt[0]), float(tt[-1]), float(tt[1] - tt[0]))
        out = self._cache.get(key)
        if out is None:
            if len(self._cache) > 8:
                self._cache.clear()
            out = self._cache[key] = self.exc(tt)
        return out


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
        if error_model not in ERROR_MODELS:
            raise ValueError(f"error_model must be one of {ERROR_MODELS}, got {error_model!r}")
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
        if self.error_model == "thesis_j0":  # diagnostic: the thesis model with J_ii = 0
            return thesis_model(np.zeros((2, 2)), s)
        return thesis_model(J_ii, s)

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
        self._status = np.full(n, NOT_RELEARNED, dtype=int)
        self._reason = ["not learned yet"] * n

    def reset(self, context: ControllerContext) -> None:
        super().reset(context)
        self._step = 0
        self.log = []
        self._init_arrays(context.n_agents)
        self._gain = np.array([self._initial_gain() for _ in range(context.n_agents)])
        if hasattr(self, "_exc_cache"):  # exploration signals depend on the run's seed
            self._exc_cache.clear()

    def _seed_base(self, explicit: int | None = None) -> int:
        """The seed of agent 0's exploration: the option if given, else the run's seed (so a
        run stays a pure function of its scenario and seed, and seeds vary the exploration)."""
        if explicit is None:
            explicit = getattr(self, "excitation_seed", None)
        if explicit is not None:
            return explicit
        return self.context.seed if self.context is not None else 0

    def _initial_gain(self) -> np.ndarray:  # pragma: no cover - abstract
        raise NotImplementedError

    def _learn(self, i: int, A: np.ndarray, B: np.ndarray, e: np.ndarray, obs: Observation) -> None:
        raise NotImplementedError  # pragma: no cover

    def _learn_team(self, obs: Observation, E: np.ndarray, Jd: np.ndarray, cs: Any) -> bool:
        """Learn for all agents at once (plant data); False: use the per-agent :meth:`_learn`."""
        return False

    def _diagnose(self, i: int) -> None:
        """Gain error against the reference and the closed-loop stability margin of the model."""
        G, Gr = self._gain[i], self._G_ref[i]
        if np.all(np.isfinite(Gr)) and np.all(np.isfinite(G)):
            self._gain_err[i] = np.linalg.norm(G - Gr) / max(np.linalg.norm(Gr), 1e-300)
        else:
            self._gain_err[i] = np.nan

    def _keep(self, i: int, t: float, status: int, reason: str) -> None:
        self._gain_err[i] = np.nan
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
            with single_thread():
                self._learn_all(obs, E, Jd, cs)
        else:
            self._status[:] = NOT_RELEARNED
        self._step += 1
        return self._command(E)

    def _learn_all(self, obs: Observation, E: np.ndarray, Jd: np.ndarray, cs: Any) -> None:
        if self._learn_team(obs, E, Jd, cs):
            return
        for i in range(obs.n_agents):
            A, B = self.model(Jd[i], float(cs.masses[i]), float(cs.dmdt[i]))
            try:
                with np.errstate(over="ignore", invalid="ignore"):
                    self._learn(i, A, B, E[i], obs)
            except (LearningError, np.linalg.LinAlgError, ValueError, FloatingPointError) as exc:
                self._keep(i, obs.t, KEPT_NOT_STABILIZABLE if isinstance(exc, LearningError)
                           else KEPT_REFUSED, f"{type(exc).__name__}: {exc}")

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
            "gain_rel_err": self._gain_err.copy(),
            "cl_eig": self._cl.copy(),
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
    seed + i; default: the run's seed); n_intervals (≥ 7, default 21), interval_length (s), dt (s, ≤ 0.01); tol, max_iter;
    Q, R (scalar or 2×2); centroid, kp.

    ``data_source="plant"`` (default ``"model"``) learns from the simulated vehicles through
    ``context.plant`` (docs/learning.md): ``learning`` ``"turns"`` | ``"simultaneous"``,
    plant_window (s, 2.0), plant_intervals (20), plant_sample_dt (s, ≤ 0.01), plant_amplitude
    (peak |ε| per axis, m/s, 0.05), plant_frequencies (rad/s, 1–20), plant_input
    ``"displacement"`` (∫ e⊗Δp, default) | ``"command"``. The behaviour policy and the starting
    gain is the current gain (K0 the first time); no model is used to pick it. A result that did
    not converge or whose P is not ≻ 0 is refused and the last gain kept.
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
        excitation_seed: int | None = None,
        n_intervals: int = 21,
        interval_length: float = 0.05,
        dt: float = 0.002,
        tol: float = 1e-10,
        max_iter: int = 20,
        Q: float | np.ndarray = 1.0,
        R: float | np.ndarray = 1.0,
        centroid: str = "generalized",
        kp: float = 1.0,
        data_source: str = "model",
        learning: str = "turns",
        plant_window: float = 2.0,
        plant_intervals: int = 20,
        plant_sample_dt: float = 0.01,
        plant_amplitude: float = 0.05,
        plant_frequencies: Sequence[float] | None = None,
        plant_input: str = "displacement",
    ):
        super().__init__(error_model=error_model, relearn_period=relearn_period, Q=Q, R=R,
                         tol=tol, centroid=centroid, kp=kp)
        if data_source not in ("model", "plant"):
            raise ValueError(f"data_source must be 'model' or 'plant', got {data_source!r}")
        if learning not in ("turns", "simultaneous"):
            raise ValueError(f"learning must be 'turns' or 'simultaneous', got {learning!r}")
        if plant_input not in ("displacement", "command"):
            raise ValueError(f"plant_input must be 'displacement' or 'command', got {plant_input!r}")
        if not plant_window > 0 or int(plant_intervals) < 1 or not 0 < plant_sample_dt <= 0.01:
            raise ValueError("plant_window > 0, plant_intervals ≥ 1 and plant_sample_dt in (0, 0.01] s "
                             "are required (SPEC §4.2)")
        if not plant_amplitude > 0:
            raise ValueError(f"plant_amplitude must be positive, got {plant_amplitude}")
        self.data_source = data_source
        self.learning = learning
        self.plant_window = float(plant_window)
        self.plant_intervals = int(plant_intervals)
        self.plant_sample_dt = float(plant_sample_dt)
        self.plant_amplitude = float(plant_amplitude)
        self.plant_frequencies = tuple(float(f) for f in plant_frequencies) if plant_frequencies \
            else PLANT_FREQUENCIES
        self.plant_input = plant_input
        self._exc_cache: dict[int, _CachedExcitation] = {}
        if not 0 < dt <= 0.01:
            raise ValueError(f"dt must be in (0, 0.01] s (SPEC §4.2), got {dt}")
        if int(n_intervals) < 1 or not interval_length > 0:
            raise ValueError("n_intervals ≥ 1 and interval_length > 0 are required")
        self.K0 = _as_matrix(K0, "K0")
        self.excitation_amplitude = float(excitation_amplitude)
        self.excitation_frequencies = tuple(excitation_frequencies) if excitation_frequencies \
            else Excitation.__dataclass_fields__["frequencies"].default
        self.excitation_seed = None if excitation_seed is None else int(excitation_seed)
        self.n_intervals = int(n_intervals)
        self.interval_length = float(interval_length)
        self.dt = float(dt)
        self.max_iter = int(max_iter)

    def _initial_gain(self) -> np.ndarray:
        return self.K0.copy()

    def _excitation(self, i: int) -> "_CachedExcitation":
        if i not in self._exc_cache:
            self._exc_cache[i] = _CachedExcitation(Excitation(
                self.excitation_amplitude, self.excitation_frequencies, m=2, seed=self._seed_base() + i))
        return self._exc_cache[i]

    def _plant_excitation(self, i: int) -> Excitation:
        # per-sinusoid amplitude so that |ε_c(t)| ≤ plant_amplitude on each axis
        return Excitation(self.plant_amplitude / len(self.plant_frequencies), self.plant_frequencies,
                          m=2, seed=self._seed_base() + i)

    # ------------------------------------------------------------ plant data (SPEC §4.2)
    def _learn_team(self, obs: Observation, E: np.ndarray, Jd: np.ndarray, cs: Any) -> bool:
        if self.data_source != "plant":
            return False
        probe = getattr(self.context, "plant", None) if self.context is not None else None
        n = obs.n_agents
        if probe is None:
            for i in range(n):
                self._keep(i, obs.t, KEPT_REFUSED, "data_source='plant' but the context has no plant "
                                                   "probe (run through maacc_mj.runner.run)")
            return True
        exc = [self._plant_excitation(i) for i in range(n)]
        gains = self._gain.copy()
        W, h = self.plant_window, self.plant_sample_dt

        def law(active: list[int]):
            def inputs(tau: float, p: np.ndarray, e: np.ndarray) -> np.ndarray:
                u = np.zeros((n, 2))
                for j in active:
                    u[j] = -gains[j] @ e[j] + exc[j](tau)
                return u
            return inputs

        trajs: dict[int, Any] = {}
        if self.learning == "turns":
            for i in range(n):
                trajs[i] = probe.excite(law([i]), W, h, kind=self.centroid)
        else:
            tr = probe.excite(law(list(range(n))), W, h, kind=self.centroid)
            trajs = {i: tr for i in range(n)}
        for i in range(n):
            A, B = self.model(Jd[i], float(cs.masses[i]), float(cs.dmdt[i]))
            try:
                with np.errstate(over="ignore", invalid="ignore"):
                    self._learn_from_plant(i, A, B, trajs[i], obs)
            except (LearningError, np.linalg.LinAlgError, ValueError, FloatingPointError) as exc_:
                self._keep(i, obs.t, KEPT_REFUSED, f"{type(exc_).__name__}: {exc_}")
        return True

    def _learn_from_plant(self, i: int, A: np.ndarray, B: np.ndarray, tr: Any, obs: Observation) -> None:
        try:
            self._P_ref[i], self._G_ref[i] = care_reference(A, B, self.Q, self.R)
        except LearningError:
            self._P_ref[i] = self._G_ref[i] = np.nan  # the data are model-free: learn anyway
        tau = tr.tau
        N = len(tau) - 1
        spi = max(1, N // self.plant_intervals)
        bounds = np.arange(0, spi * self.plant_intervals + 1, spi)
        if self.plant_input == "displacement":
            p = tr.positions[:, i]
        else:  # ∫ e⊗u with the commanded u (biased by actuator lag, SPEC §4.2)
            p = np.vstack([np.zeros((1, 2)), np.cumsum(tr.commands[:, i] * np.diff(tau)[:, None], axis=0)])
        data = data_from_displacement(tau, tr.errors[:, i], p, boundaries=bounds)
        K0 = self._gain[i]
        res = policy_iteration(data, K0, self.Q, self.R, tol=self.tol, max_iter=self.max_iter)
        self._rank[i] = res.rank if res.rank is not None else 0
        self._iters[i] = res.iterations
        if res.P is None or res.K is None:
            return self._keep(i, obs.t, KEPT_REFUSED, res.reason)
        if not res.converged:
            return self._keep(i, obs.t, KEPT_NOT_CONVERGED, res.reason)
        if not np.all(np.isfinite(res.P)) or np.min(np.linalg.eigvalsh(0.5 * (res.P + res.P.T))) <= 0:
            return self._keep(i, obs.t, KEPT_REFUSED, "learned P is not positive definite")
        self._P[i], self._gain[i] = res.P, res.K
        self._rel_err[i] = (np.linalg.norm(res.P - self._P_ref[i]) / max(np.linalg.norm(self._P_ref[i]), 1e-300)
                            if np.all(np.isfinite(self._P_ref[i])) else np.nan)
        self._cl[i] = float(np.max(np.linalg.eigvals(A - B @ res.K).real))
        self._diagnose(i)
        self._status[i] = OK
        self._reason[i] = f"plant ({self.learning}): {res.reason}"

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
        self._cl[i] = float(np.max(np.linalg.eigvals(A - B @ res.K).real))
        self._diagnose(i)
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
        seed: int | None = None,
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
        self.seed = None if seed is None else int(seed)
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
                  n_samples=self.n_samples, spread=self.spread, seed=self._seed_base(self.seed) + i,
                  alpha=self.alpha, tol=self.tol, max_sweeps=self.max_sweeps, keep_history=False)
        self._iters[i] = res.sweeps
        self._rank[i] = 0 if res.L is None else 5
        if not res.converged or res.L is None:
            status = KEPT_REFUSED if res.L is None else KEPT_NOT_CONVERGED
            return self._keep(i, obs.t, status, res.reason)
        self._P[i], self._gain[i] = res.P, res.L
        self._rel_err[i] = np.linalg.norm(res.P - P_ref) / max(np.linalg.norm(P_ref), 1e-300)
        self._cl[i] = float(np.max(np.abs(np.linalg.eigvals(Ad + Bd @ res.L))))
        self._diagnose(i)
        self._status[i] = OK
        self._reason[i] = res.reason

    def _command(self, E: np.ndarray) -> np.ndarray:
        return np.einsum("nij,nj->ni", self._gain, E)
