"""Result files of a run: ``summary.json``, ``metrics.npz``, ``agents.md``/``agents.csv``,
and whatever the caller's extra writers add (the runner adds ``learner_table.md``/``.csv``
through :func:`maacc_mj.reports.write_learner_tables` when the controller learns a gain;
``maacc-mj run`` adds figures and video).

A results folder is written **whole or not at all** (docs/errors.md): :func:`staged_folder`
builds it in a fresh hidden sibling (``.NAME.partial-XXXX``) and swaps it in at the end — an
atomic exchange of the two folders where the system offers one (Linux ``renameat2``), else two
renames microseconds apart — so reusing a folder replaces the earlier run's files (no stale
video, figures or learner tables beside a new summary) and an interrupted run leaves the earlier
run untouched. Inside, every file goes through a temporary name and ``os.replace``, and
``summary.json`` — the marker of a complete run — is the last file written, after figures and
video. Files and folders are created with the user's umask. :func:`check_out_dir` refuses,
before anything runs, an output path that cannot work.
"""
from __future__ import annotations

import csv
import io
import json
import os
import secrets
import shutil
import unicodedata
import zipfile
from collections.abc import Callable, Iterable, Iterator, Mapping
from contextlib import contextmanager
from pathlib import Path
from typing import Any

import numpy as np

#: An extra result file writer for :func:`write_run`: ``(out_dir, summary, metrics)``; its
#: return value is ignored. It runs before ``summary.json`` is written.
RunWriter = Callable[[Path, dict[str, Any], dict[str, np.ndarray]], Any]

#: files whose presence marks a folder as one of ours (a run, a comparison, a reproduction):
#: only such a folder, or an empty one, is replaced by a new results folder
RESULT_FILES = ("summary.json", "metrics.npz", "energy_table.md", "REPORT.md")
#: longest file-name component made from a scenario or controller name (bytes)
COMPONENT_MAX_BYTES = 200


class OutputError(ValueError):
    """A results path cannot be written, or a results file cannot be read; names the path."""

    def __init__(self, path: str | os.PathLike, reason: str):
        self.path, self.reason = str(path), reason
        super().__init__(f"{self.path}: {reason}")

    def __reduce__(self):
        return (type(self), (self.path, self.reason))


def safe_component(text: str, fallback: str = "run") -> str:
    """``text`` as one file-name component that stays where it is put: path separators,
    ``:`` and control characters become ``_``, leading dots and spaces are dropped, at most
    :data:`COMPONENT_MAX_BYTES` bytes; never empty, ``.`` or ``..``."""
    out = "".join("_" if c in "/\\:" or unicodedata.category(c)[0] == "C" else c for c in str(text))
    out = out.lstrip(". ").rstrip(" ")
    while len(out.encode("utf-8")) > COMPONENT_MAX_BYTES:
        out = out[:-1]
    return out if out.strip(".") else fallback


# --------------------------------------------------------------------------- files

def _create(directory: Path, prefix: str, suffix: str, make: Callable[[str], Any]) -> tuple[Any, Path]:
    """A new file system entry ``directory/prefix<random>suffix`` made by ``make(path)``
    (which must fail with FileExistsError on a clash); the user's umask applies."""
    for _ in range(100):
        path = directory / f"{prefix}{secrets.token_hex(4)}{suffix}"
        try:
            return make(str(path)), path
        except FileExistsError:
            continue
    raise FileExistsError(f"no free temporary name in {directory}")  # pragma: no cover


def atomic_write(path: Path, write: Callable[[Any], None], mode: str = "w") -> None:
    """Write ``path`` through a temporary file in the same folder, then rename it into place.
    The file gets the permissions any new file gets (0666 less the umask)."""
    path = Path(path)
    path.parent.mkdir(parents=True, exist_ok=True)
    flags = os.O_WRONLY | os.O_CREAT | os.O_EXCL | getattr(os, "O_BINARY", 0)
    fd, tmp = _create(path.parent, f".{path.name}.", ".tmp", lambda p: os.open(p, flags, 0o666))
    try:
        with os.fdopen(fd, mode) as fh:
            write(fh)
        os.replace(tmp, path)
    except BaseException:
        if os.path.exists(tmp):
            os.unlink(tmp)
        raise


# --------------------------------------------------------------------------- folders

def _nearest_existing(p: Path) -> Path:
    for q in (p, *p.parents):
        if os.path.lexists(q):
            return q
    return Path(p.anchor or ".")  # pragma: no cover


def check_out_dir(path: str | os.PathLike) -> Path:
    """The absolute results folder for ``path``, or :class:`OutputError` — before anything
    runs — when it cannot work: an existing file, a path through a file, a place where no
    folder can be created, or an existing folder that holds something other than our results
    (it would be replaced)."""
    p = Path(os.path.abspath(path))
    if p.is_symlink() and p.is_dir():
        p = Path(os.path.realpath(p))  # write where the link points, keep the link
    if p.parent == p:
        raise OutputError(p, "cannot be a results folder (the root of the file system)")
    if os.path.lexists(p) and not p.is_dir():
        raise OutputError(p, "exists and is not a folder")
    anc = _nearest_existing(p.parent)
    if not anc.is_dir():
        raise OutputError(p, f"{anc} is a file, so no folder can be made inside it")
    if p.is_dir():
        try:
            entries = [e for e in os.listdir(p) if not e.startswith(".")]
        except OSError as exc:
            raise OutputError(p, f"cannot be read: {exc.strerror or exc}") from None
        if entries and not any((p / f).exists() for f in RESULT_FILES):
            raise OutputError(p, "is a folder that does not hold maacc-mj results (no "
                              f"{', '.join(RESULT_FILES)}); a results folder is replaced as a whole, "
                              f"so give a new or empty folder")
    try:  # the staged folder is made next to p (or in its nearest existing ancestor)
        _, probe = _create(anc, ".maacc-probe-", "", lambda q: os.mkdir(q, 0o700))
        os.rmdir(probe)
    except OSError as exc:
        raise OutputError(p, f"cannot create folders in {anc}: {exc.strerror or exc}") from None
    return p


def check_out_file(path: str | os.PathLike) -> Path:
    """The absolute path of a file to write (a video), or :class:`OutputError` before any
    work: an existing folder, a path through a file, or a folder where no file can be made."""
    p = Path(os.path.abspath(path))
    if p.is_dir():
        raise OutputError(p, "is a folder; give the file to write (e.g. " + str(p / "video.mp4") + ")")
    anc = _nearest_existing(p.parent)
    if not anc.is_dir():
        raise OutputError(p, f"{anc} is a file, so nothing can be written inside it")
    try:
        flags = os.O_WRONLY | os.O_CREAT | os.O_EXCL
        fd, probe = _create(anc, ".maacc-probe-", "", lambda q: os.open(q, flags, 0o600))
        os.close(fd)
        os.unlink(probe)
    except OSError as exc:
        raise OutputError(p, f"cannot create files in {anc}: {exc.strerror or exc}") from None
    return p


def _exchange(a: Path, b: Path) -> bool:
    """Atomically swap two existing paths (Linux ``renameat2(RENAME_EXCHANGE)``); False when
    the system or file system cannot."""
    try:
        import ctypes

        libc = ctypes.CDLL(None, use_errno=True)
        fn = libc.renameat2
    except (OSError, AttributeError):
        return False
    AT_FDCWD, RENAME_EXCHANGE = -100, 2
    fn.argtypes = [ctypes.c_int, ctypes.c_char_p, ctypes.c_int, ctypes.c_char_p, ctypes.c_uint]
    return fn(AT_FDCWD, os.fsencode(a), AT_FDCWD, os.fsencode(b), RENAME_EXCHANGE) == 0


def _swap_in(stage: Path, out: Path) -> None:
    """Put the finished ``stage`` folder at ``out``, replacing what was there."""
    if not os.path.lexists(out):
        os.rename(stage, out)
        return
    if _exchange(stage, out):
        shutil.rmtree(stage)  # now the earlier folder
        return
    old = out.parent / f".{out.name}.old-{secrets.token_hex(6)}"
    os.rename(out, old)  # `out` is missing from here to the next line only
    os.rename(stage, out)
    shutil.rmtree(old, ignore_errors=True)


@contextmanager
def staged_folder(out_dir: str | os.PathLike) -> Iterator[Path]:
    """Build a results folder whole: yields a fresh empty folder next to ``out_dir`` to write
    into; on success it replaces ``out_dir`` (see the module docstring), on any error it is
    removed and ``out_dir`` is left as it was."""
    out = check_out_dir(out_dir)
    out.parent.mkdir(parents=True, exist_ok=True)
    _, stage = _create(out.parent, f".{out.name}.partial-", "", lambda q: os.mkdir(q, 0o777))
    try:
        yield stage
        _swap_in(stage, out)
    except BaseException:
        shutil.rmtree(stage, ignore_errors=True)
        raise


def write_json(path: Path, obj: Any) -> None:
    """Strict JSON (RFC 8259): non-finite numbers are written as ``null``, never as the
    ``NaN``/``Infinity`` tokens other readers reject."""
    atomic_write(path, lambda fh: json.dump(jsonable(obj), fh, indent=2, allow_nan=False))


def jsonable(o: Any) -> Any:
    """``o`` as plain JSON data: arrays and NumPy scalars as lists and numbers, NaN and ±inf
    as None, other objects as their ``str``."""
    if isinstance(o, Mapping):
        return {str(k): jsonable(v) for k, v in o.items()}
    if isinstance(o, (list, tuple)):
        return [jsonable(v) for v in o]
    if isinstance(o, np.ndarray):
        return jsonable(o.tolist())
    if isinstance(o, (np.floating, np.integer, np.bool_)):
        o = o.item()
    if isinstance(o, float):
        return o if np.isfinite(o) else None
    if o is None or isinstance(o, (str, int, bool)):
        return o
    return _json_default(o)


def _json_default(o: Any) -> Any:
    if isinstance(o, np.ndarray):
        return o.tolist()
    if isinstance(o, (np.floating, np.integer, np.bool_)):
        return o.item()
    return str(o)


def write_npz(path: Path, arrays: dict[str, np.ndarray], *, compress: bool = False) -> None:
    """Write ``arrays`` as an ``.npz`` atomically. Uncompressed by default: the recorded floats
    are nearly incompressible (the thesis run: 406 kB plain in 0.8 ms, 356 kB deflated in 26 ms)."""
    save = np.savez_compressed if compress else np.savez
    atomic_write(path, lambda fh: save(fh, **arrays), mode="wb")  # type: ignore[arg-type]


def agent_table(summary: dict[str, Any], metrics: dict[str, np.ndarray]) -> list[dict[str, Any]]:
    """One row per agent: final position and error, energies, settling time."""
    N = len(metrics["t"]) - 1
    rows = []
    for i, pos in enumerate(summary["final_positions"]):
        rows.append({
            "agent": i + 1,
            "final_x": pos[0], "final_y": pos[1],
            "final_error": float(metrics["error_norm"][N, i]),
            "energy": summary["agent_energy"][i],
            "physical_work": summary["physical_work"][i],
            "force_sq": summary["physical_force_sq"][i],
            "settling_time": summary["agent_settling_time"][i],
        })
    return rows


def table_markdown(rows: list[dict[str, Any]], floatfmt: str = "{:.4g}") -> str:
    if not rows:
        return ""
    keys = list(rows[0])
    fmt = lambda v: "—" if v is None else (floatfmt.format(v) if isinstance(v, float) else str(v))
    lines = ["| " + " | ".join(keys) + " |", "|" + "---|" * len(keys)]
    lines += ["| " + " | ".join(fmt(r[k]) for k in keys) + " |" for r in rows]
    return "\n".join(lines) + "\n"


def table_csv(rows: list[dict[str, Any]]) -> str:
    buf = io.StringIO()
    if rows:
        w = csv.DictWriter(buf, fieldnames=list(rows[0]))
        w.writeheader()
        w.writerows(rows)
    return buf.getvalue()


def write_run(result, out_dir: str | Path, extra_writers: Iterable[RunWriter] = ()) -> Path:
    """Write a :class:`~maacc_mj.runner.RunResult` as the folder ``out_dir``, whole (see the
    module docstring): ``metrics.npz``, the agent tables, then each of ``extra_writers`` in
    order as ``writer(folder, summary, metrics)`` (``folder`` is the folder being built; the
    summary is not on disk yet, so writers take it from their arguments; return values are
    ignored), and ``summary.json`` last. If anything raises, ``out_dir`` keeps what it held
    before. This module knows no report format; callers bring their own (the runner passes
    :func:`maacc_mj.reports.write_learner_tables`)."""
    out = Path(out_dir)
    with staged_folder(out) as stage:
        write_npz(stage / "metrics.npz", result.metrics)
        rows = agent_table(result.summary, result.metrics)
        s = result.summary
        settle = "—" if s["settling_time"] is None else f"{s['settling_time']:.0f} s"
        head = (f"# {s['scenario']} — {s['controller']} (seed {s['seed']})\n\n"
                f"Team energy Σ∫‖u‖²dt = {s['team_energy']:.4f}; final max ‖c − p‖ = {s['final_max_error']:.3g} m; "
                f"H_norm(T) = {s['H_norm_final']:.4f}; settling time (max error < {s['error_threshold']} m): "
                f"{settle}\n\n")
        atomic_write(stage / "agents.md", lambda fh: fh.write(head + table_markdown(rows)))
        atomic_write(stage / "agents.csv", lambda fh: fh.write(table_csv(rows)))
        for writer in extra_writers:
            writer(stage, result.summary, result.metrics)
        write_json(stage / "summary.json", result.summary)
    return out


def load_run(run_dir: str | Path) -> tuple[dict[str, Any], dict[str, np.ndarray]]:
    """Read a finished run folder; :class:`OutputError` (naming the file) for an incomplete
    or damaged one."""
    d = Path(run_dir)
    if not d.is_dir():
        raise OutputError(d, "no such folder" if not d.exists() else "is not a folder")
    if not (d / "summary.json").exists():
        raise OutputError(d, "no summary.json — not a finished run folder")
    try:
        with open(d / "summary.json", encoding="utf-8") as fh:
            summary = json.load(fh)
    except (ValueError, UnicodeDecodeError) as exc:
        raise OutputError(d / "summary.json", f"is damaged (not valid JSON: {exc}); run the scenario again") from None
    except OSError as exc:
        raise OutputError(d / "summary.json", f"cannot be read: {exc.strerror or exc}") from None
    if not isinstance(summary, dict):
        raise OutputError(d / "summary.json", f"is damaged (a JSON {type(summary).__name__}, not an object)")
    if not (d / "metrics.npz").exists():
        raise OutputError(d, "no metrics.npz — the run folder is incomplete")
    try:
        with np.load(d / "metrics.npz", allow_pickle=False) as z:
            metrics = {k: z[k] for k in z.files}
    except (zipfile.BadZipFile, ValueError, EOFError, KeyError, OSError) as exc:
        raise OutputError(d / "metrics.npz", f"is damaged (not a readable NumPy archive: {exc}); "
                          f"run the scenario again") from None
    _validate_loaded(d, summary, metrics)
    return summary, metrics


#: what :func:`load_run` requires of a results folder's files (validated on load,
#: so a damaged or half-written folder is one message naming the file, not a later KeyError)
SUMMARY_KEYS: dict[str, type | tuple[type, ...]] = {"scenario": str, "controller": str, "seed": int,
                                                    "scenario_definition": dict}
METRIC_KEYS = ("t", "positions", "H_norm")


def _validate_loaded(d: Path, summary: dict[str, Any], metrics: dict[str, np.ndarray]) -> None:
    for k, kind in SUMMARY_KEYS.items():
        if k not in summary:
            raise OutputError(d / "summary.json", f"is incomplete: it has no {k!r} (a run's summary.json has "
                              f"{', '.join(SUMMARY_KEYS)}); run the scenario again")
        if not isinstance(summary[k], kind) or isinstance(summary[k], bool):
            raise OutputError(d / "summary.json", f"is damaged: {k!r} is a {type(summary[k]).__name__}, "
                              f"not a {getattr(kind, '__name__', kind)}")
    missing = [k for k in METRIC_KEYS if k not in metrics]
    if missing:
        raise OutputError(d / "metrics.npz", f"is incomplete: it has no {', '.join(missing)} (a run's "
                          f"metrics.npz has at least {', '.join(METRIC_KEYS)}); run the scenario again")
    t, p, h = (np.asarray(metrics[k]) for k in METRIC_KEYS)
    if t.ndim != 1 or not np.issubdtype(t.dtype, np.number) or not np.isfinite(t).all() or (np.diff(t) < 0).any():
        raise OutputError(d / "metrics.npz", f"is damaged: 't' is not a finite, increasing series of times "
                          f"(shape {t.shape}, dtype {t.dtype})")
    if p.ndim != 3 or p.shape[0] != len(t) or p.shape[2] != 2:
        raise OutputError(d / "metrics.npz", f"is damaged: 'positions' has shape {p.shape}, not "
                          f"({len(t)}, n, 2) like 't'")
    if h.shape != t.shape:
        raise OutputError(d / "metrics.npz", f"is damaged: 'H_norm' has shape {h.shape}, not {t.shape} like 't'")
