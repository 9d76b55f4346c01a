"""Running a sweep on any :class:`concurrent.futures.Executor`: streaming, resume, retries.

:func:`sweep` keeps a bounded number of runs in flight (twice the executor's capacity, re-read
every few seconds, and at least the executor's ``max_pending``: Ray keeps 1000), takes
results as they finish, writes each run's folder at once (:mod:`.worker`) and counts
done / failed / running for the progress bar. Runs whose folder already holds a complete
``summary.json`` with their identity are skipped with ``resume=True``.

Lost workers are retried by this driver on either back-end (Ray's own retries are off, so each
retry is traced: one line naming node, host and pid). A process pool that
loses a worker is broken as a whole (every pending future fails with ``BrokenProcessPool``);
when the sweep owns the pool it starts a new one and runs the runs that were in flight again,
each *alone*, so a run that kills its worker every time is identified and fails after
``max_retries`` attempts without taking innocent runs with it.
"""
from __future__ import annotations

import multiprocessing as mp
import os
import socket
import sys
import time
from collections import deque
from collections.abc import Callable, Sequence
from concurrent.futures import FIRST_COMPLETED, Executor, Future, ProcessPoolExecutor, wait
from concurrent.futures.process import BrokenProcessPool
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

from .spec import RunSpec, RunTask, resolve
from .worker import WorkerLost, check_complete, commit_failure, commit_files, run_task, seal_summary, where

BACKENDS = ("serial", "process", "ray")


class SerialExecutor(Executor):
    """Runs each submitted call at once, in this process (the reference back-end), with one
    BLAS thread while it runs (see :func:`one_blas_thread`)."""

    capacity = 1

    def submit(self, fn, /, *args, **kwargs) -> Future:
        from ..learning._blas import single_thread

        f: Future = Future()
        if not f.set_running_or_notify_cancel():  # pragma: no cover - never cancelled before running
            return f
        try:
            with single_thread():
                res = fn(*args, **kwargs)
            f.set_result(res)
        except BaseException as exc:
            if isinstance(exc, KeyboardInterrupt):
                raise
            f.set_exception(exc)
        return f


def process_pool(workers: int | None = None) -> ProcessPoolExecutor:
    """A pool of ``workers`` processes started with ``spawn`` (no MuJoCo or OpenGL state
    inherited from the parent), each using one BLAS thread (:func:`one_blas_thread`)."""
    return ProcessPoolExecutor(max_workers=workers or os.cpu_count() or 1, mp_context=mp.get_context("spawn"),
                               initializer=one_blas_thread)


def one_blas_thread() -> None:
    """Set the bundled OpenBLAS of NumPy and SciPy to one thread in this process.

    A pool's workers are its parallelism (as Ray's are: Ray sets ``OMP_NUM_THREADS=1`` in its
    workers); several processes each running multi-threaded OpenBLAS on few cores spend their
    time waking and spinning threads (measured: a 5-s run takes 20 ms with one thread, 32-42 ms
    with two, on the loaded 2-core VM of docs/benchmarks.md). Results do not depend on the
    thread count: a thread pool in the parent, multi-threaded, gives the same bits (tested)."""
    from ..learning._blas import _handles

    for _get, put in _handles():
        try:
            put(1)  # type: ignore[operator]
        except Exception:  # pragma: no cover - a library without the setter
            pass


def capacity_of(executor: Executor) -> int:
    """How many runs the executor runs at once (for the 'running' count and the in-flight window)."""
    cap = getattr(executor, "capacity", None) or getattr(executor, "_max_workers", None)
    return max(1, int(cap or os.cpu_count() or 1))


@dataclass
class Outcome:
    """What became of one run: ``status`` is "ok", "failed", "resumed" (complete from an earlier
    sweep, not rerun; "ok" in the tables) or "not run" (interrupted before it ran). Where and
    when it ran: ``host``, ``node`` (Ray node id), ``pid``, ``started``/``ended`` (Unix time),
    ``task_time`` (s in the worker) and ``attempts`` (times it was started)."""

    task: RunTask
    status: str
    summary: dict[str, Any] | None = None
    error: str | None = None
    error_type: str | None = None
    traceback: str | None = None
    attempts: int = 0
    task_time: float | None = None
    host: str | None = None
    node: str | None = None
    pid: int | None = None
    started: float | None = None
    ended: float | None = None
    warnings: list[str] = field(default_factory=list)

    @property
    def ok(self) -> bool:
        return self.status in ("ok", "resumed")

    @property
    def failed(self) -> bool:
        return self.status == "failed"


@dataclass
class SweepResult:
    """The outcomes in the order of the specs, the results root, and whether it was interrupted."""

    outcomes: list[Outcome]
    out: Path | None = None
    interrupted: bool = False
    wall_time: float = 0.0
    counts: dict[str, int] = field(default_factory=dict)

    @property
    def failures(self) -> list[Outcome]:
        return [o for o in self.outcomes if o.failed]

    @property
    def summaries(self) -> list[dict[str, Any] | None]:
        return [o.summary for o in self.outcomes]

    @property
    def ok(self) -> bool:
        return not self.interrupted and all(o.ok for o in self.outcomes)


class _Progress:
    """The progress bar on a terminal; off a terminal (nohup, CI, ``ray job submit``) a line
    every ``every`` seconds. ``say`` prints a message without breaking the bar."""

    def __init__(self, total: int, enabled: bool, desc: str = "sweep", every: float | None = None,
                 stream: Any = None):
        self.done = self.failed = self.running = 0
        self.total, self.every, self.stream = total, every, stream
        self.bar = None
        self.t0 = self._last = time.monotonic()
        if enabled and total:
            from tqdm import tqdm

            self.bar = tqdm(total=total, desc=desc, unit="run", dynamic_ncols=True, file=stream)
            self._post()

    def say(self, msg: str) -> None:
        out = self.stream or sys.stderr
        if self.bar is not None:
            from tqdm import tqdm

            tqdm.write(msg, file=out)
        else:
            print(msg, file=out, flush=True)

    def _post(self, refresh: bool = True) -> None:
        if self.bar is not None:
            self.bar.set_postfix_str(f"done {self.done}, failed {self.failed}, running {self.running}",
                                     refresh=refresh)

    def line(self) -> str:
        return (f"maacc-mj sweep: {self.done + self.failed}/{self.total} runs finished ({self.done} ok, "
                f"{self.failed} failed), {self.running} running, {time.monotonic() - self.t0:.0f} s")

    def tick(self) -> None:
        """Off a terminal: the progress line, when ``every`` seconds have passed since the last."""
        if self.bar is None and self.every and time.monotonic() - self._last >= self.every:
            self._last = time.monotonic()
            self.say(self.line())

    def update(self, *, ok: bool | None, running: int) -> None:
        """A run finished (``ok`` True/False) or only the running count changed (``ok`` None)."""
        changed = running != self.running or ok is not None
        self.running = running
        if ok is not None:
            self.done += ok
            self.failed += not ok
        if changed:
            self._post(refresh=ok is None)
            if ok is not None and self.bar is not None:
                self.bar.update(1)
        self.tick()

    def close(self) -> None:
        if self.bar is not None:
            self.bar.close()


def sweep(specs: Sequence[RunSpec] | Sequence[RunTask], executor: Executor | str | None = None, *,
          workers: int | None = None, out: str | Path | None = None, resume: bool = False,
          max_retries: int = 3, progress: bool = False, trust_code: bool = False,
          on_outcome: Callable[[Outcome], None] | None = None, act_timeout: float | None = None,
          run_timeout: float | None = None, progress_every: float | None = None,
          say: Callable[[str], None] | None = None, **backend_options: Any) -> SweepResult:
    """Run every spec and return a :class:`SweepResult` (never raises for a failing run).

    ``executor`` is any :class:`~concurrent.futures.Executor`, or a back-end name: "serial" (in
    this process), "process" (a spawn pool of ``workers``; the default) or "ray" (see
    :class:`maacc_mj.sweep.ray_backend.RayExecutor`; ``backend_options`` go to it, e.g.
    ``address="auto"``, ``cpus_per_run=1``). An executor passed in is left running; one made
    here is shut down. With ``out`` each run's folder is ``out/<label>``; ``resume`` skips runs
    whose folder is complete with the same identity (every file it lists verified by size and
    SHA-256). ``trust_code`` lets a scenario file's ``[controller]`` name ``module:Class`` code
    (see :func:`maacc_mj.sweep.spec.resolve`). ``act_timeout``/``run_timeout`` (s) bound each
    ``act()`` and each run: a run past them is a failed row. A lost worker is retried up to
    ``max_retries`` times, with one line per retry. ``progress`` shows a bar; ``progress_every``
    (s) prints a progress line that often when there is no bar; messages (retries, a run's
    warnings, damaged runs rerun) go to ``say`` (default: stderr, through the bar).
    """
    import dataclasses

    t0 = time.perf_counter()
    tasks = _as_tasks(specs, out, trust_code)
    if act_timeout is not None or run_timeout is not None:
        tasks = [dataclasses.replace(t, act_timeout=act_timeout, run_timeout=run_timeout) for t in tasks]
    outcomes: list[Outcome | None] = [None] * len(tasks)
    todo: deque[int] = deque()
    damaged: list[str] = []
    for i, t in enumerate(tasks):
        done, problem = check_complete(t.folder, verify=True) if (resume and t.folder) else (None, None)
        if done is not None and done.get("run_id") == t.run_id:
            sw = done.get("sweep") or {}
            w = sw.get("worker") or {}
            outcomes[i] = Outcome(t, "resumed", summary=done, attempts=int(sw.get("attempts") or 1),
                                  started=sw.get("started"), ended=sw.get("ended"),
                                  host=w.get("host"), node=w.get("node"), pid=w.get("pid"),
                                  task_time=sw.get("task_time_s"))
        else:
            if problem is not None:
                damaged.append(f"maacc-mj sweep: run {t.label} is not complete ({problem}); running it again")
            todo.append(i)

    factory = None if isinstance(executor, Executor) else _factory(executor, workers, max_retries, backend_options)
    owned = factory is not None
    bar = _Progress(len(todo), progress, every=progress_every)
    tell = say or bar.say
    for msg in damaged:
        tell(msg)
    ex = factory() if factory is not None else executor
    assert isinstance(ex, Executor)
    driver = _Driver(tasks, outcomes, ex, factory, max_retries, bar, on_outcome, tell)
    interrupted = False
    try:
        driver.run(todo)
    except KeyboardInterrupt:
        interrupted = True
        _abandon(driver.ex, owned)
        owned = False
    finally:
        bar.close()
        if owned:
            driver.ex.shutdown(wait=True)
    res = [o if o is not None else Outcome(t, "not run") for o, t in zip(outcomes, tasks)]
    counts: dict[str, int] = {}
    for o in res:
        counts[o.status] = counts.get(o.status, 0) + 1
    return SweepResult(res, None if out is None else Path(out), interrupted, time.perf_counter() - t0, counts)


def _as_tasks(specs: Sequence[RunSpec] | Sequence[RunTask], out: str | Path | None,
              trust_code: bool = False) -> list[RunTask]:
    """Resolved tasks (RunTasks are taken as they are, with their folders)."""
    items = list(specs)
    if all(isinstance(s, RunTask) for s in items):
        return [s for s in items if isinstance(s, RunTask)]
    if any(isinstance(s, RunTask) for s in items):
        raise TypeError("give either RunSpecs or RunTasks, not both")
    return resolve([s for s in items if isinstance(s, RunSpec)], out, trust_code=trust_code)


def _factory(backend: str | None, workers: int | None, max_retries: int,
             options: dict[str, Any]) -> Callable[[], Executor]:
    name = backend or "process"
    if name not in BACKENDS:
        raise ValueError(f"unknown sweep back-end {name!r}; use one of {', '.join(BACKENDS)}")
    if workers is not None and int(workers) < 1:
        raise ValueError(f"workers must be a positive integer, got {workers}")
    if name == "serial":
        return SerialExecutor
    if name == "process":
        return lambda: process_pool(workers)
    from .ray_backend import RayExecutor

    return lambda: RayExecutor(max_retries=max_retries, workers=workers, **options)


class _Driver:
    """Keeps the executor fed, collects results as they come, retries runs whose worker was lost,
    recovers from a broken process pool."""

    #: seconds between looks at the executor's capacity (a Ray cluster grows and shrinks)
    REFRESH = 2.0

    def __init__(self, tasks: list[RunTask], outcomes: list[Outcome | None], ex: Executor,
                 factory: Callable[[], Executor] | None, max_retries: int, bar: _Progress,
                 on_outcome: Callable[[Outcome], None] | None, say: Callable[[str], None]):
        self.tasks, self.outcomes, self.ex, self.factory = tasks, outcomes, ex, factory
        self.max_retries, self.bar, self.on_outcome, self.say = max_retries, bar, on_outcome, say
        self.cap = capacity_of(ex)
        self._seen = time.monotonic()
        self.inflight: dict[Future, int] = {}
        self.suspects: deque[int] = deque()  # in flight when a pool broke: run again, one at a time
        self.lost: dict[int, int] = {}       # times a run lost its worker (alone in a pool that broke, or on Ray)
        self.attempts: dict[int, int] = {}
        self.last_where: dict[int, WorkerLost] = {}
        self.suspects_mode = False  # while recovering a broken pool: retries wait for the new pool

    def window(self) -> int:
        """How many runs to keep submitted: twice the executor's capacity as last read (every
        :data:`REFRESH` s), and at least its ``max_pending`` (Ray: enough to show an autoscaler
        the demand)."""
        now = time.monotonic()
        if now - self._seen >= self.REFRESH:
            self._seen = now
            try:
                self.cap = capacity_of(self.ex)
            except Exception:  # pragma: no cover - a cluster briefly unreachable: keep the last figure
                pass
        return max(int(getattr(self.ex, "max_pending", 0) or 0), 2 * self.cap)

    def submit(self, i: int) -> None:
        self.attempts[i] = self.attempts.get(i, 0) + 1
        t = self.tasks[i]
        try:
            self.inflight[self.ex.submit(run_task, t, t.folder is not None)] = i
        except KeyboardInterrupt:
            raise
        except Exception as exc:  # e.g. a broken pool passed in refuses new work
            self.record(i, {"status": "failed", "error_type": type(exc).__name__,
                            "error": f"{type(exc).__name__}: {exc}", "traceback": None})

    def record(self, i: int, rec: dict[str, Any]) -> None:
        o = _finish(self.tasks[i], rec, self.attempts.get(i, 1))
        self.outcomes[i] = o
        for w in o.warnings:
            self.say(f"maacc-mj sweep: run {o.task.label}: warning: {w}")
        self.bar.update(ok=o.ok, running=min(len(self.inflight), self.cap))
        if self.on_outcome is not None:
            self.on_outcome(o)

    def lost_worker(self, i: int, exc: WorkerLost) -> None:
        """A run's worker died under it (charged to the run): retry it or give up on it."""
        self.lost[i] = self.lost.get(i, 0) + 1
        self.last_where[i] = exc
        label = self.tasks[i].label
        n = self.lost[i]
        if n <= self.max_retries:
            self.say(f"maacc-mj sweep: run {label} lost its worker{where(exc.node, exc.host, exc.pid)}, "
                     f"retrying ({n + 1}/{self.max_retries + 1})")
            self.submit(i) if not self.suspects_mode else self.suspects.append(i)
        else:
            self.record(i, lost_record(exc, n))

    def collect(self, futures) -> list[int]:
        """Record finished futures; return the runs lost to a broken pool."""
        broken = []
        for fut in futures:
            i = self.inflight.pop(fut)
            try:
                rec = fut.result()
            except BrokenProcessPool:
                broken.append(i)
                continue
            except WorkerLost as exc:
                self.lost_worker(i, exc)
                continue
            except KeyboardInterrupt:
                raise
            except BaseException as exc:  # the executor could not run it (Ray gave up, pickling, ...)
                rec = {"status": "failed", "error_type": type(exc).__name__,
                       "error": f"{type(exc).__name__}: {exc}", "traceback": None}
            self.record(i, rec)
        return broken

    def run(self, todo: deque[int]) -> None:
        tick = min(1.0, self.bar.every) if self.bar.every else 1.0
        while todo or self.suspects or self.inflight:
            if self.suspects:
                if not self.inflight:
                    self.submit(self.suspects.popleft())
            else:
                window = self.window()
                while todo and len(self.inflight) < window:
                    self.submit(todo.popleft())
            self.bar.update(ok=None, running=min(len(self.inflight), self.cap))
            if not self.inflight:
                continue
            procs = dict(getattr(self.ex, "_processes", None) or {})  # a broken pool forgets its workers
            done, _ = wait(list(self.inflight), timeout=tick, return_when=FIRST_COMPLETED)
            broken = self.collect(done)
            if broken:
                # a broken pool fails all its pending futures: wait for them, keep what finished
                dead = _dead_workers(procs)
                rest, _ = wait(list(self.inflight), timeout=120)
                broken += self.collect(rest)
                broken += [self.inflight.pop(f) for f in list(self.inflight)]
                self.recover(broken, dead)

    def recover(self, broken: list[int], dead: list[tuple[int, int | None]]) -> None:
        """Charge a lost worker to a run only when it was alone in the pool; run the others again."""
        alone = len(broken) == 1
        pid = dead[0][0] if len(dead) == 1 else None
        host = socket.gethostname()
        self.suspects_mode = True
        try:
            for i in sorted(broken):
                if alone and self.factory is not None:
                    self.lost_worker(i, WorkerLost("the worker process died while running it", host=host, pid=pid))
                elif self.factory is None:
                    self.record(i, {"status": "failed", "error_type": "WorkerLost",
                                    "error": "WorkerLost: a worker process died and broke the pool (a pool "
                                    "passed in is not restarted)", "traceback": None, "host": host})
                else:
                    self.suspects.append(i)
        finally:
            self.suspects_mode = False
        if self.factory is not None:
            self.ex.shutdown(wait=False, cancel_futures=True)
            self.ex = self.factory()
            if not alone and self.suspects:
                codes = ", ".join(f"pid {p}" + (f" exit {c}" if c is not None else "") for p, c in dead)
                self.say(f"maacc-mj sweep: a worker process died ({codes or 'pid unknown'}) while {len(broken)} "
                         f"runs were in flight; started a new pool and running them again, one at a time")


def lost_record(exc: WorkerLost, times: int) -> dict[str, Any]:
    """The failed row of a run that lost its worker every time it was tried (the same on every back-end)."""
    msg = (f"WorkerLost: the worker process died while running it, {times} time(s) (the last"
           f"{where(exc.node, exc.host, exc.pid) or ' on an unknown worker'}); a run that kills its worker "
           "(out of memory, a segfaulting plug-in, SIGKILL) or a node that keeps dying")
    return {"status": "failed", "error_type": "WorkerLost", "error": msg, "traceback": None,
            "host": exc.host, "node": exc.node, "pid": exc.pid}


def _dead_workers(procs: dict[Any, Any]) -> list[tuple[int, int | None]]:
    """(pid, exit code) of a process pool's workers that died by themselves (not the SIGTERM
    with which a broken pool stops the others)."""
    import signal

    out = []
    for p in list(procs.values()):
        try:
            p.join(timeout=2)
            if p.exitcode is not None and p.exitcode not in (0, -signal.SIGTERM):
                out.append((int(p.pid), p.exitcode))
        except Exception:  # pragma: no cover - a process object without the attributes
            pass
    return out


def _finish(task: RunTask, rec: dict[str, Any], attempts: int) -> Outcome:
    """Write the run's folder (if it has one) and make its outcome."""
    where_ = {k: rec.get(k) for k in ("host", "node", "pid", "started", "ended")}
    common = dict(attempts=attempts, task_time=rec.get("task_time"), warnings=list(rec.get("warnings") or ()),
                  **where_)
    if rec.get("status") == "ok":
        if task.folder is not None:
            commit_files(task.folder, seal_summary(rec["files"], {"attempts": attempts, "started": rec.get("started"),
                                                                  "ended": rec.get("ended"),
                                                                  "task_time_s": rec.get("task_time")}))
        return Outcome(task, "ok", summary=rec["summary"], **common)  # type: ignore[arg-type]
    o = Outcome(task, "failed", error=rec.get("error"), error_type=rec.get("error_type"),
                traceback=rec.get("traceback"), **common)  # type: ignore[arg-type]
    if task.folder is not None:
        commit_failure(task.folder, failure_record(o))
    return o


def failure_record(o: Outcome) -> dict[str, Any]:
    """``failed.json``: enough for ``sweep-report`` to count the failure in its cell."""
    t = o.task
    return {"run_id": t.run_id, "label": t.label, "scenario": t.scenario, "scenario_file": t.source,
            "controller": t.controller, "seed": t.seed, "params": t.params, "error": o.error,
            "error_type": o.error_type, "traceback": o.traceback, "attempts": o.attempts, "host": o.host,
            "node": o.node, "pid": o.pid, "started": o.started, "ended": o.ended, "wall_time_s": o.task_time,
            "warnings": o.warnings}


def _abandon(ex: Executor, owned: bool) -> None:
    """After Ctrl-C: drop what has not started; stop an owned pool's workers (their runs are
    lost, never half-written: only this process writes run folders)."""
    try:
        if owned and isinstance(ex, ProcessPoolExecutor):
            procs = list(getattr(ex, "_processes", {}).values())
            ex.shutdown(wait=False, cancel_futures=True)
            for p in procs:
                if p.is_alive():
                    p.terminate()
        elif owned:
            ex.shutdown(wait=False, cancel_futures=True)
    except Exception:  # pragma: no cover - best effort on the way out
        pass
