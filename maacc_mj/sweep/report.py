"""A sweep's results root: its plan (``sweep.json``), and the tables and figures made from its
run folders — by ``maacc-mj sweep`` as it ends and by ``maacc-mj sweep-report DIR`` at any time.

Everything here is read back from the folders (``summary.json`` of finished runs,
``failed.json`` of failed ones), so the report of an interrupted, resumed or partly failed
sweep is always the report of what is on disk.
"""
from __future__ import annotations

import json
import time
from collections.abc import Callable, Iterable, Mapping, Sequence
from pathlib import Path
from typing import Any

from ..outputs import atomic_write, table_csv, table_markdown, write_json
from . import stats
from .spec import RunTask
from .worker import FAILED, MARKER, read_complete

MANIFEST = "sweep.json"


def write_manifest(root: str | Path, tasks: Sequence[RunTask], command: Sequence[str] | None = None,
                   fixed: Mapping[str, Any] | None = None) -> Path:
    """``sweep.json``: every planned run (folder, identity, cell, seed), before anything runs,
    and the fixed overrides (``--set``, ``set``) the plan was made with."""
    root = Path(root)
    runs = []
    for t in tasks:
        folder = Path(t.folder) if t.folder else None
        rel = None
        if folder is not None:
            try:
                rel = folder.resolve().relative_to(root.resolve()).as_posix()
            except ValueError:
                rel = str(folder)
        runs.append({"label": t.label, "folder": rel, "run_id": t.run_id, "scenario": t.scenario,
                     "scenario_file": t.source, "controller": t.controller, "seed": t.seed, "params": t.params})
    path = root / MANIFEST
    write_json(path, {"version": 1, "created": time.strftime("%Y-%m-%dT%H:%M:%S%z"),
                      "command": list(command) if command else None, "set": dict(fixed or {}),
                      "params": stats.param_keys([{"params": t.params} for t in tasks]), "runs": runs})
    return path


def record(task: RunTask, status: str, summary: Mapping[str, Any] | None = None,
           error: str | None = None, **trace: Any) -> dict[str, Any]:
    """A table record; ``status`` "resumed" is "ok" (one vocabulary for ``sweep`` and
    ``sweep-report``); ``trace`` holds where and how it ran (attempts, host, node, pid, ...)."""
    return {"label": task.label, "scenario": task.scenario, "scenario_file": task.source,
            "controller": task.controller, "seed": task.seed, "params": dict(task.params),
            "status": "ok" if status == "resumed" else status, "error": error, "summary": summary,
            "run_id": task.run_id, **trace}


def records_of(outcomes: Iterable[Any]) -> list[dict[str, Any]]:
    """Table records of a :class:`~maacc_mj.sweep.execute.SweepResult`'s outcomes."""
    return [record(o.task, o.status, o.summary, o.error, attempts=o.attempts or None, host=o.host, node=o.node,
                   pid=o.pid, started=o.started, ended=o.ended, task_time_s=o.task_time) for o in outcomes]


def read_manifest(root: str | Path) -> dict[str, Any] | None:
    """The plan of the sweep in ``root`` (``sweep.json``), or None."""
    return _read_json(Path(root) / MANIFEST)


def plan_changes(old: Mapping[str, Any], tasks: Sequence[RunTask], fixed: Mapping[str, Any]) -> list[str]:
    """What differs between an earlier plan and this one for the runs both name: fixed overrides
    (``--set``) changed, added or dropped, and runs whose folder is the same but whose identity
    changed (the scenario file or a swept value changed). Empty when resuming is safe."""
    out = []
    before = old.get("set")
    if isinstance(before, Mapping):
        for k in sorted(set(before) | set(fixed)):
            a, b = before.get(k, "<unset>"), fixed.get(k, "<unset>")
            if repr(a) != repr(b):
                out.append(f"--set {k}: was {a!r}, now {b!r}")
    runs = {r.get("folder"): r for r in old.get("runs") or () if isinstance(r, Mapping)}
    changed = []
    for t in tasks:
        r = runs.get(Path(t.folder).name if t.folder else None)
        if r is not None and r.get("run_id") != t.run_id:
            changed.append(t.label)
    if changed:
        out.append(f"{len(changed)} run(s) keep their folder but not their inputs (e.g. {changed[0]}): the scenario "
                   "file, a default or an override changed")
    return out


def collect(root: str | Path) -> list[dict[str, Any]]:
    """The records of a results root: its plan's runs (``sweep.json``) as found on disk, or —
    without a plan — every sub-folder holding a finished or failed run."""
    root = Path(root)
    if not root.is_dir():
        raise FileNotFoundError(f"{root}: no such folder")
    man = root / MANIFEST
    if man.is_file():
        try:
            plan = json.loads(man.read_text())
            runs = plan["runs"]
        except (ValueError, KeyError, TypeError) as exc:
            raise ValueError(f"{man}: not a sweep plan ({exc})") from None
        return [_from_folder(root / r["folder"] if r.get("folder") else None, r) for r in runs]
    out = []
    for d in sorted(p for p in root.iterdir() if p.is_dir()):
        if (d / MARKER).exists() or (d / FAILED).exists():
            out.append(_from_folder(d, None))
    if not out:
        raise FileNotFoundError(f"{root}: neither a sweep plan ({MANIFEST}) nor any run folders")
    return out


def _from_folder(d: Path | None, plan: Mapping[str, Any] | None) -> dict[str, Any]:
    summary = read_complete(d, verify=True) if d is not None else None
    failed = _read_json(d / FAILED) if d is not None else None
    want = plan.get("run_id") if plan else None
    base: dict[str, Any] = dict(plan or {})
    if summary is not None and (want is None or summary.get("run_id") == want):
        sw = summary.get("sweep") or {}
        base.setdefault("label", sw.get("label") or d.name)  # type: ignore[union-attr]
        base.setdefault("scenario", sw.get("scenario") or summary.get("scenario"))
        base.setdefault("controller", summary.get("controller"))
        base.setdefault("seed", summary.get("seed"))
        base.setdefault("params", sw.get("params") or {})
        base.setdefault("run_id", summary.get("run_id"))
        w = sw.get("worker") or {}
        trace = {"attempts": sw.get("attempts"), "host": w.get("host"), "node": w.get("node"), "pid": w.get("pid"),
                 "started": sw.get("started"), "ended": sw.get("ended"), "task_time_s": sw.get("task_time_s")}
        return {**base, "status": "ok", "summary": summary, "error": None, **trace}
    if failed is not None and (want is None or failed.get("run_id") == want):
        for k in ("label", "scenario", "controller", "seed", "params", "run_id"):
            base.setdefault(k, failed.get(k))
        trace = {k: failed.get(k) for k in ("attempts", "host", "node", "pid", "started", "ended")}
        trace["task_time_s"] = failed.get("wall_time_s")
        return {**base, "status": "failed", "summary": None, "error": failed.get("error"), **trace}
    return {**base, "status": "missing", "summary": None, "error": None}


def _read_json(p: Path) -> dict[str, Any] | None:
    try:
        obj = json.loads(p.read_text())
    except (OSError, ValueError):
        return None
    return obj if isinstance(obj, dict) else None


def write_outputs(root: str | Path, records: Sequence[Mapping[str, Any]], *, figures: bool = True) -> list[Path]:
    """sweep.csv/.md, summary.csv/.md and (optionally) figures/ into ``root``."""
    root = Path(root)
    runs = stats.run_rows(records)
    cells = stats.cell_rows(records)
    keys = stats.param_keys(records)
    written = []
    for name, text in (("sweep.csv", table_csv(runs)), ("sweep.md", table_markdown(_md_rows(runs))),
                       ("summary.csv", table_csv(cells)), ("summary.md", stats.summary_markdown(cells, keys))):
        atomic_write(root / name, _text_writer(text))
        written.append(root / name)
    if figures and any(c["n"] for c in cells):
        from .figures import plot_sweep

        written += plot_sweep(root / "figures", records, cells, keys)
    return written


def _text_writer(text: str) -> Callable[[Any], None]:
    return lambda fh: fh.write(text)


def _md_rows(runs: Sequence[Mapping[str, Any]]) -> list[dict[str, Any]]:
    """The run table without the long identity column, errors cut to one line."""
    out = []
    for r in runs:
        row = {k: v for k, v in r.items() if k != "run_id"}
        row["error"] = (str(row.get("error") or "").splitlines() or [""])[0][:160]
        out.append(row)
    return out
