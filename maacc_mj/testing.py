"""``maacc_mj.testing``: a pytest plugin for physics-in-the-loop tests of coverage controllers.

It is registered through the ``pytest11`` entry point, so once ``maacc-mj`` is installed every
pytest session has it: no ``conftest.py`` needed. It gives

* the fixture :func:`maacc_run` — a factory ``maacc_run(scenario, controller=None, *,
  overrides=None, params=None, seed=None, write=False)`` that runs one closed-loop simulation
  (MuJoCo in the loop) and returns its :class:`maacc_mj.runner.RunResult`; identical calls
  within one test are run once (cached per test);
* the fixture :func:`maacc_scenario` — ``maacc_scenario(name_or_path, **overrides)`` loads a
  scenario (bundled name or TOML path) with dotted-key overrides;
* assertion helpers (importable from ``maacc_mj.testing``) whose failure messages say what was
  expected, what happened, and when (time, agent):

  - :func:`assert_reaches_cvt` — ends at (and, with ``by``, stays at from ``by`` on) a CVT;
  - :func:`assert_stays_inside` — no agent ever leaves Ω (or a margin inside it);
  - :func:`assert_energy_below` — commanded (or physical) energy under a bound;
  - :func:`assert_tracks_target` — an agent (or the nearest agent) stays near a target;
  - :func:`assert_same_metrics` — two runs / result folders hold bit-identical metrics.

Agents are reported 0-based (as in the arrays); times in seconds; distances in metres.
See ``docs/testing.md``.
"""
from __future__ import annotations

from collections.abc import Mapping
from pathlib import Path
from typing import Any

import numpy as np

try:  # pytest is only needed for the fixtures; the helpers work anywhere
    import pytest
except ImportError:  # pragma: no cover
    pytest = None  # type: ignore[assignment]

__all__ = [
    "assert_reaches_cvt",
    "assert_stays_inside",
    "assert_energy_below",
    "assert_tracks_target",
    "assert_same_metrics",
    "agent_positions_trace",
    "run_cached",
]

_CENTROID_KEYS = {"generalized": "gen_centroids", "plain": "plain_centroids", "controller": "centroids"}


# --------------------------------------------------------------------------- helpers

def _metrics(result: Any) -> Mapping[str, np.ndarray]:
    m = getattr(result, "metrics", result)
    if not isinstance(m, Mapping) or "t" not in m:
        raise TypeError(f"expected a RunResult or its metrics dict, got {type(result).__name__}")
    return m


def _label(result: Any) -> str:
    sc = getattr(result, "scenario", None)
    ctrl = getattr(result, "controller", None)
    if sc is None and ctrl is None:
        return "run"
    seed = getattr(result, "seed", None)
    return f"run {getattr(sc, 'name', sc)!s} / {ctrl}" + (f" (seed {seed})" if seed is not None else "")


def _fmt_t(t: float | None) -> str:
    return "never" if t is None else f"t = {t:.3f} s"


def _errors(m: Mapping[str, np.ndarray], kind: str) -> np.ndarray:
    if kind not in _CENTROID_KEYS:
        raise ValueError(f"kind must be one of {sorted(_CENTROID_KEYS)}, got {kind!r}")
    return np.linalg.norm(m[_CENTROID_KEYS[kind]] - m["positions"], axis=-1)  # (K, n)


def assert_reaches_cvt(result: Any, tol: float, by: float | None = None, *,
                       kind: str = "generalized") -> None:
    """The team ends at a CVT: max_i ‖c_i − p_i‖ ≤ ``tol`` (m) at the last control instant,
    and, if ``by`` (s) is given, at every control instant from ``by`` on.

    ``kind``: ``"generalized"`` (c̃_i, the thesis's controllers), ``"plain"`` (mass centroid)
    or ``"controller"`` (whatever the run's controller used).
    """
    __tracebackhide__ = True
    m = _metrics(result)
    t = np.asarray(m["t"])
    err = _errors(m, kind)
    worst = err.max(axis=1)
    below = np.nonzero(worst <= tol)[0]
    first = float(t[below[0]]) if len(below) else None
    above = np.nonzero(worst > tol)[0]
    settled = None if len(above) and above[-1] == len(t) - 1 else float(t[above[-1] + 1]) if len(above) else float(t[0])
    if by is None:
        k = len(t) - 1
    else:
        if by > t[-1] + 1e-9:
            raise AssertionError(f"{_label(result)}: asked for a CVT by t = {by:.3f} s but the run "
                                 f"ends at t = {t[-1]:.3f} s")
        window = np.nonzero(t >= by - 1e-9)[0]
        bad = window[worst[window] > tol]
        if not len(bad):
            return
        k = int(bad[np.argmax(worst[bad])])
    if worst[k] <= tol:
        return
    i = int(np.argmax(err[k]))
    when = "at the end" if by is None else f"from t = {by:.3f} s on"
    raise AssertionError(
        f"{_label(result)}: expected a {kind} CVT {when}, max_i ‖c_i − p_i‖ ≤ {tol:g} m; "
        f"at t = {t[k]:.3f} s agent {i} was {err[k, i]:.3g} m from its centroid "
        f"(final max error {worst[-1]:.3g} m at t = {t[-1]:.3f} s; first ≤ tol: {_fmt_t(first)}; "
        f"settled: {_fmt_t(settled)})")


def agent_positions_trace(result: Any) -> tuple[np.ndarray, np.ndarray]:
    """All recorded agent positions: ``(t (S,), positions (S, n, 2))``, the control instants
    merged with the physics trace (``trace_qpos``, the trace rate of the scenario) when the run
    kept its world (``RunResult.world``) to map qpos columns to agents."""
    m = _metrics(result)
    ts, ps = [np.asarray(m["t"])], [np.asarray(m["positions"])]
    world = getattr(result, "world", None)
    if world is not None and "trace_qpos" in m:
        q = np.asarray(m["trace_qpos"])
        ts.append(np.asarray(m["trace_t"]))
        ps.append(world.index.positions(q))
    t = np.concatenate(ts)
    p = np.concatenate(ps)
    order = np.argsort(t, kind="stable")
    return t[order], p[order]


def assert_stays_inside(result: Any, margin: float = 0.0, workspace: Any = None) -> None:
    """No agent ever leaves Ω: every recorded position (control instants and the physics
    trace) is at least ``margin`` m inside the polygon (``margin`` < 0 allows an overshoot).
    ``workspace`` defaults to the run's scenario's."""
    __tracebackhide__ = True
    ws = workspace if workspace is not None else result.scenario.workspace
    if hasattr(ws, "land_at"):  # non-convex water (maacc_mj.harbour): the signed distance to the land
        _stays_in_water(result, ws, margin)
        return
    A, b = (np.asarray(x, float) for x in ws.halfplanes())
    scale = np.linalg.norm(A, axis=1)
    A, b = A / scale[:, None], b / scale
    t, p = agent_positions_trace(result)
    depth = (b - p @ A.T).min(axis=-1)  # (S, n): distance inside the nearest edge's line
    bad = depth < margin
    if not bad.any():
        return
    s, i = np.unravel_index(np.argmin(np.where(bad, depth, np.inf)), depth.shape)
    s_first = int(np.nonzero(bad.any(axis=1))[0][0])
    i_first = int(np.nonzero(bad[s_first])[0][0])
    edge = int(np.argmin(b - p[s, i] @ A.T))
    where = "outside Ω" if depth[s, i] < 0 else "inside Ω"
    raise AssertionError(
        f"{_label(result)}: expected every agent at least {margin:g} m inside the workspace; "
        f"agent {i} was at {p[s, i].round(4).tolist()} at t = {t[s]:.3f} s, {abs(depth[s, i]):.3g} m "
        f"{where} (edge {edge}); first violation: agent {i_first} at t = {t[s_first]:.3f} s; "
        f"{int(bad.any(axis=1).sum())} of {len(t)} samples violate")


def _stays_in_water(result: Any, ws: Any, margin: float) -> None:
    __tracebackhide__ = True
    t, p = agent_positions_trace(result)
    depth = ws.clearance(p.reshape(-1, 2)).reshape(p.shape[:-1])  # (S, n): > 0 in the water
    bad = depth < margin
    if not bad.any():
        return
    s, i = np.unravel_index(np.argmin(np.where(bad, depth, np.inf)), depth.shape)
    where = f"on land ({ws.land_at(p[s, i])})" if depth[s, i] < 0 else "in the water"
    raise AssertionError(
        f"{_label(result)}: expected every agent at least {margin:g} m from the land; agent {i} was at "
        f"{p[s, i].round(4).tolist()} at t = {t[s]:.3f} s, {abs(depth[s, i]):.3g} m {where}; "
        f"{int(bad.any(axis=1).sum())} of {len(t)} samples violate")


def assert_energy_below(result: Any, bound: float, agent: int | None = None, *,
                        which: str = "commanded") -> None:
    """Energy under ``bound``: the team's (``agent=None``) or one agent's.

    ``which="commanded"``: E = Σ_k ‖u(k)‖² Δ (m²/s, metrics ``energy_cumulative``);
    ``which="physical"``: actuator work ∫|F·v| dt (J, summary ``physical_work``).
    """
    __tracebackhide__ = True
    m = _metrics(result)
    if which == "commanded":
        cum = np.asarray(m["energy_cumulative"])  # (K, n)
        series = cum.sum(axis=1) if agent is None else cum[:, agent]
        total = float(series[-1])
        unit = "m²/s"
    elif which == "physical":
        work = np.asarray(result.summary["physical_work"], float)
        total = float(work.sum() if agent is None else work[agent])
        series, unit = None, "J"
    else:
        raise ValueError(f"which must be 'commanded' or 'physical', got {which!r}")
    if total <= bound:
        return
    who = "team" if agent is None else f"agent {agent}"
    when = ""
    if series is not None:
        t = np.asarray(m["t"])
        k = int(np.argmax(series > bound))
        when = f"; it passed the bound at t = {t[k]:.3f} s"
        if agent is None:
            per = np.asarray(m["energy_cumulative"])[-1]
            when += f"; largest share: agent {int(np.argmax(per))} with {per.max():.4g} {unit}"
    raise AssertionError(f"{_label(result)}: expected {which} {who} energy ≤ {bound:g} {unit}, "
                         f"got {total:.4g} {unit}{when}")


def assert_tracks_target(result: Any, agent: int | None = None, target: int = 0, *,
                         distance: float, after: float = 0.0) -> None:
    """From ``after`` (s) on, at every control instant, ``agent`` — or, with ``agent=None``,
    the agent nearest to it at that instant — is within ``distance`` (m) of target ``target``."""
    __tracebackhide__ = True
    m = _metrics(result)
    t = np.asarray(m["t"])
    tg = np.asarray(m["targets"])
    if tg.ndim != 3 or target >= tg.shape[1]:
        raise AssertionError(f"{_label(result)}: no target {target} (the run has "
                             f"{0 if tg.ndim != 3 else tg.shape[1]} targets)")
    d = np.linalg.norm(np.asarray(m["positions"]) - tg[:, target][:, None, :], axis=-1)  # (K, n)
    who = d.argmin(axis=1) if agent is None else np.full(len(t), agent)
    dd = d[np.arange(len(t)), who]
    window = t >= after - 1e-9
    if not window.any():
        raise AssertionError(f"{_label(result)}: the run ends at t = {t[-1]:.3f} s, before after = {after:.3f} s")
    bad = window & (dd > distance)
    if not bad.any():
        return
    k_first = int(np.argmax(bad))
    k_worst = int(np.argmax(np.where(bad, dd, -np.inf)))
    label = "nearest agent" if agent is None else "agent"
    raise AssertionError(
        f"{_label(result)}: expected {'some agent' if agent is None else f'agent {agent}'} within "
        f"{distance:g} m of target {target} from t = {after:.3f} s on; at t = {t[k_first]:.3f} s the "
        f"{label} ({int(who[k_first])}) was {dd[k_first]:.3g} m away (target at "
        f"{tg[k_first, target].round(3).tolist()}); worst: {dd[k_worst]:.3g} m at t = {t[k_worst]:.3f} s "
        f"(agent {int(who[k_worst])}); {int(bad.sum())} of {int(window.sum())} instants too far")


def _load_arrays(x: Any) -> dict[str, np.ndarray]:
    if isinstance(x, (str, Path)):
        p = Path(x)
        if p.is_dir():
            p = p / "metrics.npz"
        with np.load(p, allow_pickle=False) as z:
            return {k: z[k] for k in z.files}
    out_dir = getattr(x, "out_dir", None)
    if out_dir is not None and (Path(out_dir) / "metrics.npz").exists():
        return _load_arrays(out_dir)
    return {k: np.asarray(v) for k, v in _metrics(x).items()}


def assert_same_metrics(a: Any, b: Any) -> None:
    """Two runs are bit-identical: same array names, dtypes, shapes and bytes.

    ``a``/``b``: RunResults (their written ``metrics.npz`` if they have an ``out_dir``, else
    their in-memory metrics), results folders, or ``metrics.npz`` paths."""
    __tracebackhide__ = True
    A, B = _load_arrays(a), _load_arrays(b)
    if set(A) != set(B):
        raise AssertionError(f"metrics differ in array names: only in the first {sorted(set(A) - set(B))}, "
                             f"only in the second {sorted(set(B) - set(A))}")
    diffs = []
    for k in sorted(A):
        x, y = A[k], B[k]
        if x.dtype != y.dtype or x.shape != y.shape:
            diffs.append(f"{k}: {x.dtype}{x.shape} vs {y.dtype}{y.shape}")
        elif x.tobytes() != y.tobytes():
            if x.dtype.kind in "fc" and x.ndim >= 1:
                neq = ~((x == y) | (np.isnan(x) & np.isnan(y)))
                idx = np.argwhere(neq)[0] if neq.any() else None
                diffs.append(f"{k}: first difference at index {None if idx is None else tuple(idx.tolist())}"
                             f" (row 0 is t = 0), max |Δ| = {np.nanmax(np.abs(x - y)):.3g}")
            else:
                diffs.append(f"{k}: bytes differ")
    if diffs:
        raise AssertionError(f"expected bit-identical metrics; {len(diffs)} of {len(A)} arrays differ: "
                             + "; ".join(diffs))


# --------------------------------------------------------------------------- running

def _freeze(x: Any) -> Any:
    if isinstance(x, Mapping):
        return tuple(sorted((k, _freeze(v)) for k, v in x.items()))
    if isinstance(x, (list, tuple)):
        return tuple(_freeze(v) for v in x)
    if isinstance(x, np.ndarray):
        return ("ndarray", x.shape, x.tobytes())
    return x


def run_cached(cache: dict, scenario: Any, controller: Any = None, *,
               overrides: Mapping[str, Any] | None = None, params: Mapping[str, Any] | None = None,
               seed: int | None = None, out_dir: str | Path | None = None):
    """Load (if a name/path) and run ``scenario`` with ``controller``, memoized in ``cache``."""
    from .runner import run
    from .scenario import load_scenario

    key = (scenario if isinstance(scenario, (str, Path)) else id(scenario),
           controller if isinstance(controller, (str, type(None))) else id(controller),
           _freeze(overrides or {}), _freeze(params or {}), seed, None if out_dir is None else str(out_dir))
    if key not in cache:
        if isinstance(scenario, (str, Path)):
            sc = load_scenario(scenario, dict(overrides or {}))
        else:
            sc = scenario.with_overrides(dict(overrides)) if overrides else scenario
        cache[key] = run(sc, controller, params=params, seed=seed, out_dir=out_dir, progress=False)
    return cache[key]


if pytest is not None:

    @pytest.fixture
    def maacc_run(tmp_path_factory):
        """Factory fixture: ``maacc_run(scenario, controller=None, *, overrides=None, params=None,
        seed=None, write=False) -> RunResult``.

        ``scenario``: bundled name, TOML path or a ``Scenario``; ``controller``: registered
        name, ``module:Class`` or an instance (None: the scenario's); ``overrides``: dotted
        scenario keys (``{"sim.duration": 20.0}``); ``params``: controller keyword arguments;
        ``write=True`` also writes the results folder (``result.out_dir``) under a temporary
        directory. Identical calls within one test return the same result (run once).
        """
        cache: dict = {}
        counter = [0]

        def factory(scenario, controller=None, *, overrides=None, params=None, seed=None, write=False):
            out_dir = None
            if write:
                key = (scenario if isinstance(scenario, (str, Path)) else id(scenario), controller,
                       _freeze(overrides or {}), _freeze(params or {}), seed)
                dirs = cache.setdefault("_dirs", {})
                if key not in dirs:
                    counter[0] += 1
                    dirs[key] = tmp_path_factory.mktemp(f"maacc_run{counter[0]}")
                out_dir = dirs[key]
            return run_cached(cache, scenario, controller, overrides=overrides, params=params,
                              seed=seed, out_dir=out_dir)

        return factory

    @pytest.fixture
    def maacc_scenario():
        """Factory fixture: ``maacc_scenario(name_or_path, **overrides)`` → ``Scenario``;
        overrides use ``__`` for the dots (``sim__duration=20.0``) or pass a dict as
        ``overrides=``."""
        from .scenario import load_scenario

        def factory(name_or_path, overrides: Mapping[str, Any] | None = None, **kw):
            ov = dict(overrides or {})
            ov.update({k.replace("__", "."): v for k, v in kw.items()})
            return load_scenario(name_or_path, ov)

        return factory

    def pytest_configure(config) -> None:
        config.addinivalue_line("markers", "physics: runs real MuJoCo closed-loop simulations")
