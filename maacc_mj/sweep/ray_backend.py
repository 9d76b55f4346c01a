"""The Ray back-end: a :class:`concurrent.futures.Executor` over Ray tasks (``maacc-mj[ray]``).

Each run is one Ray task requesting ``cpus_per_run`` CPUs. Results come back through Ray's
object store as each task finishes (``ObjectRef.future()``), so the driver streams them.

* **Connecting** fails fast: ``address`` (or ``$RAY_ADDRESS``) ``HOST:PORT`` is probed with a
  bounded TCP connect first, so a wrong address is "cannot reach the Ray cluster at …" within
  seconds instead of Ray's minutes of reconnect attempts. Without an address a local Ray
  instance is started with the machine's cores (or ``workers`` CPUs) and stopped at shutdown.
* **Filling the cluster:** the runs the sweep keeps submitted are at least
  :attr:`RayExecutor.max_pending` (default 1000) and twice what the cluster holds *now*
  (``ray.cluster_resources()``, looked at again as the sweep goes), so nodes that join mid-sweep
  get work at once and an autoscaler sees the whole demand. The footprint stays small: a
  pending task is its resolved scenario (a few kB), and each result is fetched as it finishes.
* **Lost workers** are retried by the sweep driver, not silently by Ray (``max_retries=0`` on
  the task): a dead worker or node comes back as :class:`~maacc_mj.sweep.worker.WorkerLost`
  naming the node, host and pid the run was on (each task reports where it started to a small
  actor on the driver's node), and the driver prints one line per retry.
* **Pre-flight** (:meth:`RayExecutor.preflight`): no node fitting ``cpus_per_run`` is refused;
  one tiny task per node checks that every named controller imports there and reports the
  node's maacc-mj, MuJoCo, NumPy, SciPy and Python versions, which must match the driver's.

``runtime_env`` (``--runtime-env``) is the job's Ray runtime environment: ``working_dir``,
``py_modules``, ``pip``, ``env_vars``, ... (ship plug-in controllers to the workers). See
docs/sweeps.md for a multi-machine study.
"""
from __future__ import annotations

import itertools
import json
import logging
import os
import socket
import threading
from collections.abc import Callable, Iterable, Mapping, Sequence
from concurrent.futures import Executor, Future
from pathlib import Path
from typing import Any

from .worker import WorkerLost, worker_info

INSTALL_HINT = "the Ray back-end needs Ray: pip install 'maacc-mj[ray]' (or pip install ray)"
#: seconds the TCP probe of a cluster address may take
CONNECT_TIMEOUT = 10.0
#: the keys of the versions that must agree between the driver and every node
VERSION_KEYS = ("maacc_mj", "mujoco", "numpy", "scipy", "python")


class BackendUnavailable(RuntimeError):
    """Ray is not installed, or the cluster named by the address cannot be reached."""


class PreflightError(RuntimeError):
    """The cluster cannot run this sweep as asked (no node fits a run, a controller does not
    import on a worker, versions differ between nodes); the message says what to do."""


def _ray():
    try:
        import ray
    except ImportError as exc:
        raise BackendUnavailable(f"{INSTALL_HINT} ({exc})") from None
    return ray


def probe(address: str, timeout: float = CONNECT_TIMEOUT) -> None:
    """Raise :class:`BackendUnavailable` unless a TCP connection to ``HOST:PORT`` opens within
    ``timeout`` s (``auto`` and ``ray://`` addresses are left to Ray)."""
    if address == "auto" or "://" in address:
        return
    host, sep, port = address.rpartition(":")
    if not sep or not port.isdigit():
        raise BackendUnavailable(f"cannot reach the Ray cluster at {address!r}: not HOST:PORT (nor 'auto')")
    try:
        with socket.create_connection((host.strip("[]"), int(port)), timeout=timeout):
            pass
    except OSError as exc:
        raise BackendUnavailable(
            f"cannot reach the Ray cluster at {address!r}: {exc.strerror or exc} (within {timeout:g} s). Is the head "
            "node running (`ray start --head --port=PORT` there, `ray status`), is the address its IP and GCS "
            "port, and is the port open between the machines?") from None


def load_runtime_env(text: str | Mapping[str, Any], base: Path | None = None) -> dict[str, Any]:
    """A Ray runtime environment from ``--runtime-env``: inline JSON (``{"working_dir": "."}``),
    a ``.json``/``.yaml``/``.yml`` file, or a mapping (a sweep file's ``runtime_env`` table).
    Relative ``working_dir`` and ``py_modules`` paths are taken against the file's folder (or
    ``base``, else the current folder) and made absolute."""
    src = "--runtime-env"
    if isinstance(text, Mapping):
        env = dict(text)
    else:
        s = text.strip()
        if s.startswith("{"):
            try:
                env = json.loads(s)
            except ValueError as exc:
                raise ValueError(f"{src}: not valid JSON ({exc})") from None
        else:
            p = Path(s)
            if not p.is_file():
                raise ValueError(f"{src}: {s!r} is neither inline JSON nor a file")
            base = p.parent
            if p.suffix in (".yaml", ".yml"):
                try:
                    import yaml
                except ImportError:  # pragma: no cover - Ray depends on PyYAML
                    raise ValueError(f"{src}: reading {p} needs PyYAML") from None
                env = yaml.safe_load(p.read_text())
            else:
                try:
                    env = json.loads(p.read_text())
                except ValueError as exc:
                    raise ValueError(f"{src}: {p} is not valid JSON ({exc})") from None
    if not isinstance(env, dict):
        raise ValueError(f"{src}: must be a mapping (e.g. {{\"working_dir\": \".\"}}), got {type(env).__name__}")
    root = base or Path.cwd()

    def local(v: Any) -> Any:
        if isinstance(v, str) and "://" not in v and not Path(v).is_absolute():
            return str((root / v).resolve())
        return v

    if "working_dir" in env:
        env["working_dir"] = local(env["working_dir"])
    if isinstance(env.get("py_modules"), list):
        env["py_modules"] = [local(v) for v in env["py_modules"]]
    return env


class _Tracker:
    """Where each submitted task started (node, host, pid, time), so a lost worker can be named."""

    def __init__(self) -> None:
        self.seen: dict[int, dict[str, Any]] = {}

    def started(self, key: int, info: dict[str, Any]) -> None:
        self.seen[key] = info

    def where(self, key: int) -> dict[str, Any] | None:
        return self.seen.pop(key, None)

    def forget(self, keys: Iterable[int]) -> None:
        for k in keys:
            self.seen.pop(k, None)


def _tracked(fn: Callable, tracker: Any, key: int, *args: Any, **kwargs: Any) -> Any:
    """The Ray task: tell the tracker where it runs (fire and forget), then run ``fn``."""
    import time

    if tracker is not None:
        try:
            tracker.started.remote(key, {**worker_info(), "started": time.time()})
        except Exception:  # pragma: no cover - the tracker is a convenience, never a failure
            pass
    return fn(*args, **kwargs)


def node_report(controllers: Sequence[str]) -> dict[str, Any]:
    """Run on a node by :meth:`RayExecutor.preflight`: its versions, and for each controller the
    error importing it there (None when it imports)."""
    from ..controllers.base import resolve_controller
    from ..metrics import _versions

    errors: dict[str, str | None] = {}
    for name in controllers:
        try:
            resolve_controller(name)
            errors[name] = None
        except Exception as exc:  # what the runs would fail with
            errors[name] = f"{type(exc).__name__}: {exc}"
    return {**worker_info(), "versions": _versions(), "errors": errors}


def compare_versions(driver: Mapping[str, str], nodes: Sequence[Mapping[str, Any]]) -> list[str]:
    """One line per node whose versions differ from the driver's (:data:`VERSION_KEYS`)."""
    out = []
    for n in nodes:
        v = n.get("versions") or {}
        diff = [f"{k} {v.get(k)} (driver: {driver.get(k)})" for k in VERSION_KEYS if v.get(k) != driver.get(k)]
        if diff:
            out.append(f"node {str(n.get('node'))[:12]} on host {n.get('host')}: " + ", ".join(diff))
    return out


PLUGIN_HINT = ("the Ray workers cannot import it: ship it to them with --runtime-env, e.g. "
               "--runtime-env '{\"py_modules\": [\"path/to/my_pkg\"]}' or, from the folder that holds it, "
               "--runtime-env '{\"working_dir\": \".\"}' (a sweep file: a [runtime_env] table), or install it "
               "on every node (pip install ...)")


class RayExecutor(Executor):
    """Submit calls as Ray tasks; see the module docstring."""

    def __init__(self, address: str | None = None, *, workers: int | None = None, cpus_per_run: float = 1.0,
                 max_retries: int = 3, runtime_env: dict[str, Any] | None = None,
                 init_options: dict[str, Any] | None = None, max_pending: int = 1000,
                 connect_timeout: float = CONNECT_TIMEOUT):
        ray = _ray()
        if cpus_per_run <= 0:
            raise ValueError(f"cpus_per_run must be positive, got {cpus_per_run}")
        if max_retries < 0:
            raise ValueError(f"max_retries must be ≥ 0, got {max_retries}")
        self._ray = ray
        self._owns = False
        self.address = address or os.environ.get("RAY_ADDRESS") or None
        if not ray.is_initialized():
            # log_to_driver off: a run's warnings and errors come back with its result, named;
            # Ray's forwarded worker and raylet logs would only garble the progress bar
            opts: dict[str, Any] = {"include_dashboard": False, "logging_level": logging.WARNING,
                                    "log_to_driver": False, **(init_options or {})}
            if runtime_env:
                opts["runtime_env"] = runtime_env
            if self.address:
                probe(self.address, connect_timeout)
            try:
                if self.address:
                    ray.init(address=self.address, **opts)
                else:
                    ray.init(num_cpus=int(workers or os.cpu_count() or 1), **opts)
            except Exception as exc:
                where_ = f"the Ray cluster at {self.address!r}" if self.address else "a local Ray instance"
                hint = ("start one with `ray start --head` (docs/sweeps.md), or leave out --address for a local "
                        "instance" if self.address else "see `ray status` and Ray's logs in /tmp/ray")
                raise BackendUnavailable(f"cannot reach {where_}: {type(exc).__name__}: {exc}; {hint}") from None
            self._owns = True
        self.cpus_per_run = float(cpus_per_run)
        self.max_retries = int(max_retries)  # the sweep driver's retries of lost workers
        self.max_pending = int(max_pending)
        self._options = {"num_cpus": self.cpus_per_run, "max_retries": 0, "retry_exceptions": False}
        self._remote: Any = None
        self._pending: dict[Any, Future] = {}
        self._keys = itertools.count()
        self._tracker: Any = None
        try:
            from ray.util.scheduling_strategies import NodeAffinitySchedulingStrategy

            here = ray.get_runtime_context().get_node_id()
            self._tracker = ray.remote(num_cpus=0)(_Tracker).options(
                scheduling_strategy=NodeAffinitySchedulingStrategy(here, soft=True)).remote()
        except Exception:  # pragma: no cover - without it lost workers are reported without a place
            self._tracker = None

    # ------------------------------------------------------------------ capacity

    def nodes(self) -> list[dict[str, Any]]:
        """The alive nodes: id, host and CPUs."""
        out = []
        for n in self._ray.nodes():
            if n.get("Alive"):
                host = n.get("NodeManagerHostname") or n.get("NodeManagerAddress")
                out.append({"node": n.get("NodeID"), "host": host,
                            "cpus": float((n.get("Resources") or {}).get("CPU", 0.0))})
        return out

    @property
    def capacity(self) -> int:
        """Runs the cluster can hold at once now: its CPUs over the CPUs each run requests."""
        cpus = float(self._ray.cluster_resources().get("CPU", 0.0))
        return max(1, int(cpus // self.cpus_per_run))

    # ------------------------------------------------------------------ pre-flight

    def check_fit(self) -> None:
        """Refuse ``cpus_per_run`` when no node of the cluster has that many CPUs (runs would wait forever)."""
        nodes = self.nodes()
        best = max(nodes, key=lambda n: n["cpus"], default=None)
        if best is None or best["cpus"] < self.cpus_per_run:
            have = "no node with CPUs" if best is None or best["cpus"] == 0 else \
                f"the largest node has {best['cpus']:g} (host {best['host']})"
            raise PreflightError(
                f"--cpus-per-run {self.cpus_per_run:g}: no node of the Ray cluster can run a run ({have}), so the "
                f"sweep would wait forever. Use --cpus-per-run {max(best['cpus'], 1) if best else 1:g} or less, or add "
                "nodes with more CPUs (an autoscaling cluster whose worker nodes are not up yet: start them first, "
                "e.g. a minimum of one worker replica)")

    def preflight(self, controllers: Sequence[str], *, allow_mixed_versions: bool = False, timeout: float = 180.0,
                  warn: Callable[[str], None] | None = None) -> list[dict[str, Any]]:
        """Check every node that can take a run (one tiny task each): the named controllers import
        there, and its versions equal the driver's (else :class:`PreflightError`, or a warning
        with ``allow_mixed_versions``). Returns the nodes' reports."""
        from ray.util.scheduling_strategies import NodeAffinitySchedulingStrategy

        from ..metrics import _versions

        self.check_fit()
        ray = self._ray
        task = ray.remote(node_report)
        nodes = [n for n in self.nodes() if n["cpus"] >= self.cpus_per_run]
        refs = {task.options(num_cpus=0, max_retries=0, scheduling_strategy=NodeAffinitySchedulingStrategy(
            n["node"], soft=False)).remote(list(controllers)): n for n in nodes}
        ready, late = ray.wait(list(refs), num_returns=len(refs), timeout=timeout)
        if late:
            n = refs[late[0]]
            raise PreflightError(f"the pre-flight check on node {str(n['node'])[:12]} (host {n['host']}) did not "
                                 f"finish within {timeout:g} s: is the node overloaded, or is its runtime_env (pip, "
                                 "working_dir) still being set up? See `ray status` and its logs")
        reports = []
        for ref in ready:
            n = refs[ref]
            try:
                reports.append(ray.get(ref))
            except Exception as exc:
                raise PreflightError(f"the pre-flight check on node {str(n['node'])[:12]} (host {n['host']}) failed: "
                                     f"{type(exc).__name__}: {str(exc).splitlines()[0] if str(exc) else ''}") from None
        for r in reports:
            for name, err in r["errors"].items():
                if err is not None:
                    raise PreflightError(f"controller {name!r} does not import on the Ray worker on node "
                                         f"{str(r['node'])[:12]} (host {r['host']}): {err}. {PLUGIN_HINT}")
        mixed = compare_versions(_versions(), reports)
        if mixed:
            msg = ("the nodes do not run the versions this driver runs, so their results would not be comparable "
                   "bit for bit: " + "; ".join(mixed))
            if not allow_mixed_versions:
                raise PreflightError(msg + ". Install the same versions everywhere, or pass --allow-mixed-versions "
                                     "(every run's summary.json records the versions it ran with)")
            (warn or (lambda m: None))(msg + " (--allow-mixed-versions: going on)")
        return reports

    # ------------------------------------------------------------------ executor

    def submit(self, fn, /, *args, **kwargs) -> Future:
        if self._remote is None:
            self._remote = self._ray.remote(_tracked).options(**self._options)
        key = next(self._keys)
        ref = self._remote.remote(fn, self._tracker, key, *args, **kwargs)
        out: Future = Future()
        out.set_running_or_notify_cancel()
        self._pending[ref] = out
        ref.future().add_done_callback(lambda f, r=ref, k=key: self._done(r, k, f))
        return out

    def _done(self, ref: Any, key: int, fut: Future) -> None:
        out = self._pending.pop(ref, None)
        if out is None or out.done():
            return
        exc = fut.exception()
        if exc is None:
            out.set_result(fut.result())
            if self._tracker is not None:
                try:
                    self._tracker.forget.remote([key])
                except Exception:  # pragma: no cover - shutting down
                    pass
            return
        # asking the tracker where it ran is a Ray call: not from inside Ray's callback thread
        threading.Thread(target=lambda: out.set_exception(self._translate(exc, key)), daemon=True).start()

    def _translate(self, exc: BaseException, key: int) -> BaseException:
        ex = self._ray.exceptions
        lost = (ex.WorkerCrashedError, ex.NodeDiedError, ex.LocalRayletDiedError, ex.OwnerDiedError,
                ex.ObjectLostError, ex.OutOfMemoryError)
        if isinstance(exc, lost):
            info: dict[str, Any] = {}
            if self._tracker is not None:
                try:
                    info = self._ray.get(self._tracker.where.remote(key), timeout=10) or {}
                except Exception:
                    info = {}
            kind = "its node died" if isinstance(exc, (ex.NodeDiedError, ex.LocalRayletDiedError)) else \
                "out of memory" if isinstance(exc, ex.OutOfMemoryError) else "the worker process died"
            node = info.get("node")
            logs = f"; Ray's logs of it: {self._logs_hint(info)}" if node else ""
            return WorkerLost(f"{kind} ({type(exc).__name__}){logs}", node=node, host=info.get("host"),
                              pid=info.get("pid"))
        if isinstance(exc, ex.RayTaskError):
            try:
                return exc.as_instanceof_cause()
            except Exception:  # pragma: no cover
                return exc
        return exc

    @staticmethod
    def _logs_hint(info: Mapping[str, Any]) -> str:
        return (f"python-core-worker-*_{info.get('pid')}.log in the session's logs folder "
                f"(/tmp/ray/session_latest/logs by default) on host {info.get('host')}")

    def shutdown(self, wait: bool = True, *, cancel_futures: bool = False) -> None:
        if cancel_futures:
            for ref in list(self._pending):
                try:
                    self._ray.cancel(ref, force=True)
                except Exception:  # pragma: no cover - already finished or gone
                    pass
        self._pending.clear()
        if self._owns and self._ray.is_initialized():
            self._ray.shutdown()
            self._owns = False

