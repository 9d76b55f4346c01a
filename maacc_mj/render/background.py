"""A run's figures drawn in forked processes, overlapping the simulation and each other.

``maacc-mj run`` spent most of its time on figures: importing matplotlib (≈ 0.5 s) and drawing
two figures one after the other, after the simulation. :class:`FigureWorker` forks when it is
created — before the simulation starts — so the child imports matplotlib and
:mod:`maacc_mj.render.plots` while the parent simulates; :meth:`FigureWorker.prepare` hands it
the scenario, and it lays out the figures' parts that need no data
(:class:`~maacc_mj.render.plots.PreparedFigures`: axes, labels, ticks, the workspace) while the
simulation still runs — when the machine has a core to spare for it (the child measures the
share of a core its import got), as it otherwise takes CPU from the simulation;
:meth:`FigureWorker.submit` hands it the finished results folder and returns at once (the
parent can render the video meanwhile), and the child draws every figure of
:data:`~maacc_mj.render.plots.RUN_FIGURES` in a process of its own, into its prepared part
where there is one; :meth:`FigureWorker.result` waits for them and returns the paths.

The child never touches MuJoCo (it forks before the world is built and only reads the results
folder). Without ``os.fork`` (not POSIX), or with ``parallel=False``, the figures are drawn in
the calling process by :meth:`~FigureWorker.result`. A figure that fails raises
:class:`RuntimeError` with the child's traceback.
"""
from __future__ import annotations

import json
import os
import select
import struct
import sys
import threading
import time
import traceback
from collections.abc import Callable
from pathlib import Path
from typing import Any

__all__ = ["FigureWorker", "scenario_source"]


def scenario_source(scenario: Any) -> dict[str, Any]:
    """What a run's summary says of its ``scenario``: the keys
    :func:`~maacc_mj.scenario.scenario_from_summary` re-parses it from (JSON data)."""
    from ..outputs import jsonable

    return jsonable({"scenario_file": scenario.source, "scenario_definition": scenario.to_dict()})


def _read_all(fd: int) -> bytes:
    chunks = []
    while True:
        b = os.read(fd, 65536)
        if not b:
            break
        chunks.append(b)
    os.close(fd)
    return b"".join(chunks)


_LEN = struct.Struct("<Q")


def _read_exactly(fd: int, n: int) -> bytes | None:
    chunks, got = [], 0
    while got < n:
        b = os.read(fd, min(65536, n - got))
        if not b:
            return None
        chunks.append(b)
        got += len(b)
    return b"".join(chunks)


def _read_message(fd: int) -> Any:
    """The next message a :func:`_message` framed, or None at the end of the pipe."""
    head = _read_exactly(fd, _LEN.size)
    if head is None:
        return None
    body = _read_exactly(fd, _LEN.unpack(head)[0])
    return None if body is None else json.loads(body)


def _message(obj: Any) -> bytes:
    data = json.dumps(obj).encode()
    return _LEN.pack(len(data)) + data


def _write_all(fd: int, data: bytes) -> None:
    view = memoryview(data)
    while view:  # a pipe takes a large message in pieces
        view = view[os.write(fd, view):]


def _forked(fn: Callable[[], Any]) -> tuple[int, int]:
    """Run ``fn`` in a forked process; (pid, fd) to read its JSON answer from: ``{"value": …}``
    or ``{"error": traceback}``."""
    r, w = os.pipe()
    pid = os.fork()
    if pid == 0:  # pragma: no cover - runs in the child (its coverage is not collected)
        os.close(r)
        try:
            msg = {"value": fn()}
        except BaseException:
            msg = {"error": traceback.format_exc()}
        try:
            os.write(w, json.dumps(msg, default=str).encode())
        finally:
            os._exit(0)
    os.close(w)
    return pid, r


def _answer(pid: int, fd: int) -> Any:
    data = _read_all(fd)
    os.waitpid(pid, 0)
    if not data:
        raise RuntimeError("figure process ended without an answer")
    msg = json.loads(data)
    if "error" in msg:
        raise RuntimeError(f"drawing the figures failed:\n{msg['error']}")
    return msg["value"]


#: the least share of a core (CPU time over wall time) the worker got while importing matplotlib
#: for it to prepare the figures: below it the machine has no core to spare, and preparing
#: would take CPU from the simulation
PREPARE_MIN_CPU_SHARE = 0.8


def _pending(fd: int) -> bool:
    """Whether the pipe ``fd`` has something to read (the job, or its end). ``poll``, not
    ``select``: a process with many files open (a sweep's driver) gets descriptors above
    select's limit of 1024."""
    p = select.poll()
    p.register(fd, select.POLLIN | select.POLLHUP)
    return bool(p.poll(0))


def _prepare(source: dict, kw: dict, stop: Callable[[], bool]) -> Any:
    """In the worker, while the simulation runs: the figures' parts that need no data for the
    scenario of ``source`` (``scenario_file``, ``scenario_definition``), the coverage panels
    first; it stops at its next step (an axes' layout at most) once ``stop()`` (the job has
    arrived: the rest is drawn from scratch, each figure in its own process). None if it
    fails: the figures are then drawn from scratch, and fail there if they must."""
    from . import plots

    try:
        if stop():  # the run was over before this process had imported matplotlib
            return None
        prepared = plots.PreparedFigures(dpi=kw.get("dpi", plots.DPI))
        sim = (source.get("scenario_definition") or {}).get("sim") or {}
        prepared.prepare_coverage(float(sim.get("duration", 150.0)), stop=stop)
        if not stop():
            from ..scenario import scenario_from_summary

            prepared.prepare_snapshots(scenario_from_summary(source), source, stop=stop)
        return prepared
    except Exception:
        return None


def _draw_all(run_dir: str, summary: dict | None, scenario: Any, kw: dict, prepared: Any = None) -> list[str]:
    """In the worker: every figure of the run in its own forked process (into its ``prepared``
    part where there is one); their paths. With ``summary`` (a folder still being written, no
    summary.json yet) the metrics are read from its ``metrics.npz``, else the finished folder
    is loaded."""
    import numpy as np

    from ..outputs import load_run
    from . import plots

    if summary is None:
        summary, metrics = load_run(run_dir)
    else:
        with np.load(Path(run_dir) / "metrics.npz") as z:
            metrics = {k: z[k] for k in z.files}
    run = (summary, metrics)

    def draw(name: str) -> Callable[[], list[str]]:
        return lambda: [str(p) for p in plots.plot_run(run_dir, scenario=scenario, run=run, names=[name],
                                                        prepared=prepared, **kw)]

    jobs = [_forked(draw(name)) for name in plots.run_figures(metrics)]
    paths: list[str] = []
    errors = []
    for pid, fd in jobs:
        try:
            paths += _answer(pid, fd)
        except RuntimeError as exc:
            errors.append(str(exc))
    if errors:
        raise RuntimeError("\n".join(errors))
    return paths


class FigureWorker:
    """Figures of one run, drawn in the background (see the module docstring).

    ``scenario`` and ``plot_kw`` are passed to :func:`~maacc_mj.render.plots.plot_run`.
    """

    def __init__(self, scenario: Any = None, *, parallel: bool = True, **plot_kw: Any):
        self.scenario, self.plot_kw = scenario, plot_kw
        self._run_dir: str | None = None
        self._run: tuple[Any, Any] | None = None
        self._pid: int | None = None
        self._cmd: int | None = None
        self._res: int | None = None
        self._sending: threading.Thread | None = None
        if not parallel or not hasattr(os, "fork"):
            return
        r_cmd, w_cmd = os.pipe()
        sys.stdout.flush()
        sys.stderr.flush()
        try:
            pid, r_res = _forked(lambda: self._child(r_cmd, w_cmd))
        except OSError:  # cannot fork: draw in-process later
            os.close(r_cmd)
            os.close(w_cmd)
            return
        os.close(r_cmd)
        self._pid, self._cmd, self._res = pid, w_cmd, r_res

    def _child(self, r_cmd: int, w_cmd: int) -> list[str] | None:  # pragma: no cover - child
        os.close(w_cmd)
        wall, cpu = time.perf_counter(), time.process_time()
        from . import plots  # noqa: F401  (the import is what overlaps the simulation)

        share = (time.process_time() - cpu) / max(time.perf_counter() - wall, 1e-9)
        prepared = None
        while True:
            msg = _read_message(r_cmd)
            if msg is None:  # cancelled
                return None
            if "prepare" in msg:
                if share >= PREPARE_MIN_CPU_SHARE:  # a core to spare: prepare while the simulation runs
                    prepared = _prepare(msg["prepare"], self.plot_kw, lambda: _pending(r_cmd))
                continue
            return _draw_all(msg["dir"], msg["summary"], self.scenario, self.plot_kw, prepared)

    def _send(self, obj: Any, *, wait: bool) -> None:
        """One message to the child; ``wait=False``: from a thread (a message larger than
        the pipe's buffer would block this process until the child reads it)."""
        if self._sending is not None:
            self._sending.join()
            self._sending = None
        assert self._cmd is not None
        data, fd = _message(obj), self._cmd

        def send() -> None:
            try:
                _write_all(fd, data)
            except OSError:  # the child is gone: result() reports it
                pass

        if wait:
            send()
        else:
            self._sending = threading.Thread(target=send, name="figure-worker-prepare", daemon=True)
            self._sending.start()

    def prepare(self, scenario: Any) -> None:
        """Let the worker build and lay out the figures' parts that need no data for
        ``scenario`` (the run's, :class:`~maacc_mj.render.plots.PreparedFigures`) while this
        process simulates, if it has a core to spare (:data:`PREPARE_MIN_CPU_SHARE`); returns
        at once. Optional: without it the figures are drawn from scratch."""
        if self._cmd is None or self._run_dir is not None:
            return
        try:
            source = scenario_source(scenario)
        except (AttributeError, TypeError, ValueError):
            return  # not a Scenario: nothing to prepare
        self._send({"prepare": source}, wait=False)

    def submit(self, run_dir: str | Path, summary: dict | None = None, metrics: dict | None = None) -> None:
        """Start drawing the figures of the run in ``run_dir`` (returns at once): a finished
        folder, or one being written (then its ``summary``, which is not on disk yet; the worker
        reads the metrics from the folder's ``metrics.npz``, the in-process fallback takes
        ``metrics``)."""
        self._run_dir = str(run_dir)
        if summary is not None:
            self._run = (summary, metrics)
        if self._cmd is not None:
            from ..outputs import jsonable

            self._send({"dir": self._run_dir, "summary": None if summary is None else jsonable(summary)}, wait=True)
            os.close(self._cmd)
            self._cmd = None

    def result(self) -> list[Path]:
        """Wait for the figures of :meth:`submit` and return their paths."""
        if self._run_dir is None:
            raise RuntimeError("submit(run_dir) first")
        if self._pid is None:
            from .plots import plot_run

            run = None
            if self._run is not None and self._run[1] is not None:
                run = self._run
            elif self._run is not None:  # summary only: the metrics from the folder
                import numpy as np

                with np.load(Path(self._run_dir) / "metrics.npz") as z:
                    run = (self._run[0], {k: z[k] for k in z.files})
            return plot_run(self._run_dir, scenario=self.scenario, run=run, **self.plot_kw)
        assert self._res is not None
        pid, fd = self._pid, self._res
        self._pid = self._res = None
        return [Path(p) for p in _answer(pid, fd)]

    def cancel(self) -> None:
        """Stop the worker without drawing (the run failed)."""
        if self._sending is not None:
            self._sending.join()
            self._sending = None
        if self._cmd is not None:
            os.close(self._cmd)
            self._cmd = None
        if self._pid is not None and self._res is not None:
            _read_all(self._res)
            os.waitpid(self._pid, 0)
            self._pid = self._res = None
