"""The work of one run, in whatever process or machine it lands on, and the folder it leaves.

:func:`run_task` never raises for a failing run: the failure (error type, message, traceback)
is its result, so one bad run cannot break a pool and becomes a row of the sweep table. A
finished run comes back as the bytes of its small result files (``summary.json``,
``metrics.npz``, tables — tens to hundreds of kB); the driver alone writes them into the
results root with :func:`commit_files` (``summary.json`` last). That is the object-store return
of docs/sweeps.md: the workers need no shared file system, and only one process ever writes a
run folder.
"""
from __future__ import annotations

import hashlib
import json
import os
import socket
import sys
import tempfile
import time
import traceback
import warnings
from collections.abc import Callable, Mapping
from pathlib import Path
from typing import Any

from .spec import RunTask

MARKER = "summary.json"
FAILED = "failed.json"
#: at most this many distinct warnings of a run are sent back to the driver
MAX_WARNINGS = 20


class WorkerLost(RuntimeError):
    """The process (or node) running a run died: SIGKILL, out of memory, a segfaulting plug-in, a
    lost node. ``node``/``host``/``pid`` say where, when known."""

    def __init__(self, reason: str, *, node: str | None = None, host: str | None = None, pid: int | None = None):
        self.reason, self.node, self.host, self.pid = reason, node, host, pid
        super().__init__(reason + where(node, host, pid))

    def __reduce__(self):
        return (_worker_lost, (self.reason, self.node, self.host, self.pid))


def _worker_lost(reason: str, node: str | None, host: str | None, pid: int | None) -> WorkerLost:
    return WorkerLost(reason, node=node, host=host, pid=pid)


def where(node: str | None, host: str | None, pid: int | None) -> str:
    """`` (on node 1a2b3c4d…, host h, pid 12)`` — what is known of a worker's whereabouts."""
    parts = ([f"node {node[:12]}"] if node else []) + ([f"host {host}"] if host else []) + \
        ([f"pid {pid}"] if pid is not None else [])
    return f" (on {', '.join(parts)})" if parts else ""


def worker_info() -> dict[str, Any]:
    """Where this process is: host, pid and (in a Ray worker) the Ray node id."""
    node = None
    ray = sys.modules.get("ray")
    if ray is not None:
        try:
            if ray.is_initialized():
                node = ray.get_runtime_context().get_node_id()
        except Exception:  # pragma: no cover - a Ray without a runtime context
            node = None
    return {"host": socket.gethostname(), "pid": os.getpid(), "node": node}


def run_task(task: RunTask, want_files: bool = True) -> dict[str, Any]:
    """Run one task; the outcome dict holds ``status`` ("ok" or "failed"), where it ran
    (``host``, ``pid``, ``node``), when (``started``/``ended``, Unix time), the warnings it gave
    and, when ok, the ``summary`` and the result ``files`` (name → bytes)."""
    t0 = time.perf_counter()
    base: dict[str, Any] = {"label": task.label, "run_id": task.run_id, **worker_info(), "started": time.time()}
    caught: list[warnings.WarningMessage] = []
    try:
        from ..runner import run
        from ..scenario import parse_scenario

        with warnings.catch_warnings(record=True) as caught:  # sent back, named, never printed raw here
            warnings.simplefilter("default")
            scenario = parse_scenario(task.raw, task.source)
            result = run(scenario, task.controller, seed=task.seed, progress=False,
                         act_timeout=task.act_timeout, run_timeout=task.run_timeout)
        base["warnings"] = _warning_lines(caught)
        summary = result.summary
        summary["run_id"] = task.run_id
        summary["sweep"] = {"label": task.label, "scenario": task.scenario, "params": dict(task.params),
                            "worker": {k: base[k] for k in ("host", "pid", "node")}}
        files: dict[str, bytes] = {}
        if want_files:
            from ..outputs import write_run
            from ..reports import write_learner_tables

            with tempfile.TemporaryDirectory(prefix="maacc-run-") as tmp:
                folder = write_run(result, Path(tmp) / "run", extra_writers=(write_learner_tables,))
                for p in sorted(folder.rglob("*")):
                    if p.is_file():
                        files[p.relative_to(folder).as_posix()] = p.read_bytes()
        return {**base, "status": "ok", "summary": summary, "files": files,
                "task_time": time.perf_counter() - t0, "ended": time.time()}
    except (Exception, SystemExit) as exc:  # a plug-in's sys.exit() is a failed run, not a dead worker
        return {**base, "status": "failed", "error_type": type(exc).__name__, "warnings": _warning_lines(caught),
                "error": f"{type(exc).__name__}: {exc}", "traceback": traceback.format_exc(),
                "task_time": time.perf_counter() - t0, "ended": time.time()}


def _warning_lines(caught: list[warnings.WarningMessage] | None) -> list[str]:
    out: dict[str, None] = {}
    for w in caught or ():
        out.setdefault(f"{w.category.__name__}: {w.message}", None)
    return list(out)[:MAX_WARNINGS]


def file_manifest(files: Mapping[str, bytes]) -> dict[str, dict[str, Any]]:
    """Size and SHA-256 of every result file but ``summary.json`` (which lists them)."""
    return {name: {"size": len(data), "sha256": hashlib.sha256(data).hexdigest()}
            for name, data in sorted(files.items()) if name != MARKER}


def seal_summary(files: dict[str, bytes], extra: Mapping[str, Any] | None = None) -> dict[str, bytes]:
    """``files`` with ``summary.json`` listing the sizes and hashes of the others (``files``),
    which ``--resume`` verifies before it skips the run, and ``extra`` merged into its ``sweep``
    block (attempts, timing)."""
    from ..outputs import jsonable

    if MARKER not in files:
        return files
    summary = json.loads(files[MARKER])
    summary["files"] = file_manifest(files)
    if extra:
        summary.setdefault("sweep", {}).update(extra)
    return {**files, MARKER: json.dumps(jsonable(summary), indent=2, allow_nan=False).encode()}


def commit_files(folder: str | Path, files: dict[str, bytes]) -> Path:
    """Make ``folder`` the run folder holding exactly ``files``, whole or not at all: the files
    are written into a staged sibling (each through a temporary name, ``summary.json`` last)
    that then replaces the folder (:func:`maacc_mj.outputs.staged_folder`). Interrupted at any
    moment, the folder holds either the earlier run or this one, never a mixture, and nothing
    half-written looks finished."""
    from ..outputs import atomic_write, staged_folder

    out = Path(folder)
    _forget_failure(out)
    with staged_folder(out) as stage:
        for name, data in files.items():
            if name != MARKER:
                (stage / name).parent.mkdir(parents=True, exist_ok=True)
                atomic_write(stage / name, _writer(data), mode="wb")
        if MARKER in files:
            atomic_write(stage / MARKER, _writer(files[MARKER]), mode="wb")
    return out


def _writer(data: bytes) -> Callable[[Any], None]:
    return lambda fh: fh.write(data)


def commit_failure(folder: str | Path, record: dict[str, Any]) -> Path:
    """A failed run's folder: ``failed.json`` with the error and no ``summary.json`` (so
    ``--resume`` runs it again); it replaces whatever run the folder held."""
    from ..outputs import staged_folder, write_json

    out = Path(folder)
    _forget_failure(out)
    with staged_folder(out) as stage:
        write_json(stage / FAILED, record)
    return out


def _forget_failure(out: Path) -> None:
    """A folder holding only an earlier ``failed.json`` is ours to replace: empty it (the
    results-folder check accepts only empty folders and folders of finished results)."""
    if out.is_dir():
        names = [e for e in os.listdir(out) if not e.startswith(".")]
        if names == [FAILED]:
            (out / FAILED).unlink()


def read_complete(folder: str | Path, verify: bool = False) -> dict[str, Any] | None:
    """The folder's summary when it is a complete run (a readable ``summary.json`` beside a
    ``metrics.npz``; with ``verify`` also every file it lists with its size and SHA-256), else None."""
    return check_complete(folder, verify)[0]


def check_complete(folder: str | Path, verify: bool = True) -> tuple[dict[str, Any] | None, str | None]:
    """(summary, None) for a complete run, else (None, what is wrong — None when there is no run).

    With ``verify``, a ``summary.json`` that lists its files (``files``: size and SHA-256, written
    by sweeps) is complete only when every listed file is there with that size and hash: a
    truncated or altered ``metrics.npz`` beside an intact ``summary.json`` is not a finished run."""
    d = Path(folder)
    try:
        with open(d / MARKER) as fh:
            summary = json.load(fh)
    except FileNotFoundError:
        return None, None
    except (OSError, ValueError) as exc:
        return None, f"its {MARKER} is unreadable ({type(exc).__name__})"
    if not isinstance(summary, dict):
        return None, f"its {MARKER} is not a JSON object"
    if not (d / "metrics.npz").is_file():
        return None, "metrics.npz is missing"
    listed = summary.get("files")
    if verify and isinstance(listed, dict):
        for name, want in listed.items():
            p = d / name
            try:
                size = p.stat().st_size
            except OSError:
                return None, f"{name} is missing"
            if isinstance(want, dict) and want.get("size") is not None and size != want["size"]:
                return None, f"{name} has {size} bytes, not the {want['size']} it was written with"
            if isinstance(want, dict) and want.get("sha256"):
                h = hashlib.sha256()
                with open(p, "rb") as fh:
                    for chunk in iter(lambda: fh.read(1 << 20), b""):
                        h.update(chunk)
                if h.hexdigest() != want["sha256"]:
                    return None, f"{name} does not match the SHA-256 it was written with"
    return summary, None


def warm_up() -> None:
    """Import what a run needs (MuJoCo, SciPy, the controllers, the runner) — a Ray
    ``worker_process_setup_hook``: workers Ray starts ahead of the first task do it while the
    driver is still planning, so the first run on each worker does not pay for it."""
    from .. import runner  # noqa: F401
    from ..controllers import base  # noqa: F401
    from ..outputs import write_run  # noqa: F401
