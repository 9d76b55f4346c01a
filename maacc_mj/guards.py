"""Run-time guards of the closed loop (docs/errors.md).

What a run guarantees, and the errors it raises when a guarantee cannot be kept:

* **Containment.** Every agent's position stays in Ω at every physics step. The walls are
  half-spaces (:func:`maacc_mj.world.add_containment_walls`) that nothing tunnels through;
  commanded speeds above :func:`containment_speed` are clamped to it (direction kept,
  recorded in ``applied_commands``, reported once by :class:`SpeedLimitWarning`); and
  :meth:`maacc_mj.loop.ClosedLoop.advance` checks the positions of every physics step,
  raising :class:`ContainmentError` (agent, time, controller) if one is outside anyway.
* **No silent physics failures.** A MuJoCo warning during a step (NaN/huge accelerations,
  bad controls, full contact buffers) raises :class:`PhysicsError` instead of MuJoCo
  resetting the state and writing ``MUJOCO_LOG.TXT`` (:func:`mujoco_warnings`).
* **A hung plug-in stops.** :class:`ActTimeLimit` bounds the wall-clock time of each
  ``act()`` when asked to (``run(..., act_timeout=s)``, ``--act-timeout``).

Every error here pickles with its fields (a sweep's worker sends it back intact).
"""
from __future__ import annotations

import ctypes
import signal
import threading
import warnings
from collections.abc import Iterator
from contextlib import contextmanager
from typing import Any

import numpy as np

from .errors import RunError
from .schema import MaaccWarning

__all__ = ["CONTAINMENT_FRACTION", "containment_speed", "limit_speed", "ContainmentError",
           "PhysicsError", "SpeedLimitWarning", "ActTimeout", "ActTimeLimit", "RunTimeout", "mujoco_warnings",
           "check_containment"]

#: commanded speeds are bounded so that one physics step moves a hull at most this fraction of
#: its radius: the half-space walls (contact time constant 2 steps) then stop it with its centre
#: inside Ω. Measured (docs/errors.md): a hull's deepest penetration ≈ 0.9 × one step's travel.
CONTAINMENT_FRACTION = 0.5


def containment_speed(radius: float, physics_step: float) -> float:
    """The largest commanded speed (m/s) the walls are guaranteed to hold a hull of ``radius``
    at: ``CONTAINMENT_FRACTION · radius / physics_step`` (4 m/s for the thesis's 4 cm hulls and
    5 ms steps; the thesis's controllers command at most 1.2 m/s)."""
    return CONTAINMENT_FRACTION * float(radius) / float(physics_step)


def limit_speed(u: np.ndarray, vmax: float) -> tuple[np.ndarray, np.ndarray]:
    """``u`` (n, 2, finite) with every row's norm at most ``vmax``, direction kept, and the
    boolean mask of the rows that were scaled. Rows within the bound are returned bit for bit
    (``u`` itself when none exceeds it); rows too large to square (1e200) are scaled without
    overflow."""
    u = np.asarray(u, dtype=float)
    norm = np.hypot(u[:, 0], u[:, 1])
    over = ~(norm <= vmax)
    if not over.any():
        return u, over
    out = u.copy()
    w = u[over]
    w = w / np.max(np.abs(w), axis=1, keepdims=True)  # > 0: the norm exceeds vmax > 0
    out[over] = vmax * w / np.hypot(w[:, 0], w[:, 1])[:, None]
    return out, over


class SpeedLimitWarning(MaaccWarning):
    """A command was faster than the containment speed bound and was clamped to it."""


class ContainmentError(RunError):
    """An agent's position left the workspace Ω during a physics step."""

    def __init__(self, source: str, controller: str, t: float, agent: int, position: Any, outside: float,
                 speed_bound: float | None = None, land: str | None = None):
        self.agent = int(agent)
        self.position = [float(x) for x in position]
        self.outside, self.speed_bound = float(outside), speed_bound
        #: non-convex water: which land the agent is on (``obstacle 'pier'``, ...)
        self.land = land
        hint = "" if speed_bound is None else (
            f"; the walls hold hulls commanded up to {speed_bound:.3g} m/s (commands are clamped to it), "
            f"so something pushed harder: a stiff vehicle (kv, max_force), a collision with another "
            f"agent, or a hook moving agents")
        what = "left the workspace" if land is None else f"is on land ({land})"
        super().__init__(source, controller, t,
                         f"agent {self.agent} {what}: at ({self.position[0]:.4f}, "
                         f"{self.position[1]:.4f}) m, {self.outside:.3g} m outside Ω{hint}", (self.agent,))

    def __reduce__(self):
        return (type(self), (self.source, self.controller, self.t, self.agent, self.position, self.outside,
                             self.speed_bound, self.land))


class PhysicsError(RunError):
    """MuJoCo warned during a physics step (the state it left is not a simulation result)."""

    def __init__(self, source: str, controller: str, t: float, warning: str, detail: str,
                 agent: int | None = None):
        self.warning, self.detail, self.agent = warning, detail, agent
        super().__init__(source, controller, t, f"MuJoCo {warning}: {detail}", () if agent is None else (agent,))

    def __reduce__(self):
        return (type(self), (self.source, self.controller, self.t, self.warning, self.detail, self.agent))


class RunTimeout(RunError):
    """A run went past its wall-clock budget (``run(..., run_timeout=s)``, ``sweep --run-timeout``)."""

    def __init__(self, source: str, controller: str, t: float, seconds: float, agents: Any = ()):
        self.seconds = float(seconds)
        super().__init__(source, controller, t, f"the run exceeded its wall-time limit of {self.seconds:g} s "
                         "(run_timeout / --run-timeout)")

    def __reduce__(self):
        return (type(self), (self.source, self.controller, self.t, self.seconds))


class ActTimeout(BaseException):
    """Raised inside a controller's ``act()`` at its time limit. A ``BaseException`` (like
    ``KeyboardInterrupt``), so a plug-in's ``except Exception`` cannot swallow it; the runner
    turns it into a :class:`~maacc_mj.controllers.base.ControllerError`."""

    def __init__(self, seconds: float | None = None):
        self.seconds = seconds
        super().__init__("act() exceeded its time limit" + ("" if seconds is None else f" of {seconds:g} s"))

    def __reduce__(self):
        return (type(self), (self.seconds,))


# --------------------------------------------------------------------------- containment

#: :func:`check_containment` first tests each agent's bounding box from this many agents on
#: (for a few agents the per-point pass over steps·n points is cheaper than the boxes' reductions)
BOX_MIN_AGENTS = 32


def check_containment(workspace: Any, positions: np.ndarray, times: np.ndarray, controller: str,
                      speed_bound: float | None = None, source: str = "<scenario>") -> None:
    """Raise :class:`ContainmentError` for the first (time, agent) of ``positions``
    (steps, n, 2) outside ``workspace``: beyond an edge's line by more than the workspace's
    boundary tolerance (``Workspace.boundary_tol``, the one rule of ``Workspace.inside``)."""
    q = np.asarray(positions, dtype=float)
    if hasattr(workspace, "land_at"):  # non-convex water (maacc_mj.harbour.Harbour): land, obstacles
        _check_land(workspace, q, times, controller, speed_bound, source)
        return
    A, b = workspace.halfplanes()
    tol = float(getattr(workspace, "boundary_tol", 0.0))
    if q.ndim == 3 and len(q) > 1 and q.shape[1] >= BOX_MIN_AGENTS and _boxes_inside(q, A, b + tol):
        return
    qx, qy = q[..., 0], q[..., 1]
    s = np.empty(qx.shape)
    for (ax, ay), be in zip(A.tolist(), (b + tol).tolist()):  # the common case: every point inside
        np.multiply(qx, ax, out=s)
        s += qy * ay
        if not s.max() <= be:  # (NaN positions are not inside either)
            break
    else:
        return
    beyond = q.reshape(-1, 2) @ A.T  # (steps·n, edges): > 0 beyond an edge's line
    beyond -= b
    worst = beyond.max(axis=1)
    first = int(np.argmax(~(worst <= tol)))  # the first point beyond the tolerance
    s, i = divmod(first, q.shape[1])
    p = q[s, i]
    outside = float(worst[first])
    raise ContainmentError(source, controller, float(times[s]), int(i), p,
                           outside if np.isfinite(outside) else np.inf, speed_bound)


def _boxes_inside(q: np.ndarray, A: np.ndarray, bound: np.ndarray) -> bool:
    """True when every agent's bounding box over the steps of ``q`` (steps, n, 2) lies inside
    every half-plane ``a·p ≤ bound``, computed as :func:`check_containment` computes a·p (x·aₓ,
    plus y·a_y): then so does every point, exactly, since rounded products and sums are
    monotone, and the per-point test can be skipped (n boxes instead of steps·n points)."""
    qx, qy = q[..., 0], q[..., 1]  # per column: a reduction over (steps, n, 2) views is ≈ 30× slower
    x0, x1, y0, y1 = qx.min(axis=0), qx.max(axis=0), qy.min(axis=0), qy.max(axis=0)  # NaN fails below
    for (ax, ay), be in zip(A.tolist(), bound.tolist()):
        cx = x1 if ax >= 0 else x0  # the corner where a·p is largest
        cy = y1 if ay >= 0 else y0
        s = cx * ax
        s += cy * ay
        if not s.max() <= be:
            return False
    return True


def _check_land(water: Any, q: np.ndarray, times: np.ndarray, controller: str, speed_bound: float | None,
                source: str) -> None:
    """:func:`check_containment` in non-convex water: every point in the water (closed, to
    its boundary tolerance), else the error names the land the first one is on."""
    flat = q.reshape(-1, 2)
    ok = water.inside(flat)
    if ok.all():
        return
    first = int(np.argmax(~ok))
    s, i = divmod(first, q.shape[1])
    p = q[s, i]
    outside = float(water.distance_outside(p[None])[0]) if np.isfinite(p).all() else np.inf
    land = water.land_at(p) if np.isfinite(p).all() else "not a finite position"
    raise ContainmentError(source, controller, float(times[s]), int(i), p, outside, speed_bound, land)


# --------------------------------------------------------------------------- MuJoCo warnings

def _warning_names() -> dict[int, str]:
    import mujoco  # here, not at import: the errors above are MuJoCo-free (the CLI imports them)

    return {i: mujoco.mjtWarning(i).name.removeprefix("mjWARN_") for i in range(int(mujoco.mjtWarning.mjNWARNING))}


_MJ_LOCK = threading.Lock()
_MJ_STATE: dict[str, Any] = {"depth": 0, "prev": None}
_MJ_LOCAL = threading.local()


def _mj_dispatch(msg: str) -> None:
    """The one MuJoCo warning handler while any :func:`mujoco_warnings` block runs: the message
    goes to the innermost block of the thread that warned (MuJoCo calls it in that thread)."""
    stack = getattr(_MJ_LOCAL, "stack", None)
    if stack:
        stack[-1].append(msg)
    elif _MJ_STATE["prev"] is not None:
        _MJ_STATE["prev"](msg)


@contextmanager
def mujoco_warnings() -> Iterator[list[str]]:
    """Collect MuJoCo's warning messages while the block runs (instead of MuJoCo printing them
    and appending to ``MUJOCO_LOG.TXT`` in the current folder); the previous handler is put
    back afterwards. Thread-safe: MuJoCo's handler is process-wide, so blocks running at once
    in several threads (a sweep on a thread pool) share one dispatching handler, each thread
    collecting its own warnings, and the last block to end puts the previous handler back."""
    import mujoco

    caught: list[str] = []
    stack = _MJ_LOCAL.__dict__.setdefault("stack", [])
    with _MJ_LOCK:
        if _MJ_STATE["depth"] == 0:
            _MJ_STATE["prev"] = mujoco.get_mju_user_warning()
            mujoco.set_mju_user_warning(_mj_dispatch)
        _MJ_STATE["depth"] += 1
    stack.append(caught)
    try:
        yield caught
    finally:
        stack.pop()
        with _MJ_LOCK:
            _MJ_STATE["depth"] -= 1
            if _MJ_STATE["depth"] == 0:
                mujoco.set_mju_user_warning(_MJ_STATE["prev"])
                _MJ_STATE["prev"] = None


def raise_mujoco_warnings(world: Any, before: np.ndarray, caught: list[str], controller: str,
                          t: float, source: str = "<scenario>") -> None:
    """Raise :class:`PhysicsError` if any MuJoCo warning counter of ``world.data`` grew since
    ``before`` (:func:`warning_counts`), naming the warning, its agent and ``t`` (when the
    physics that warned began; MuJoCo has reset its own clock by then)."""
    now = warning_counts(world.data)
    grew = np.flatnonzero(now > before)
    if grew.size == 0 and not caught:
        return
    kind = int(grew[0]) if grew.size else None
    name = _warning_names().get(kind, "warning") if kind is not None else "warning"
    detail = caught[0].strip() if caught else f"{name} (info {int(world.data.warning[kind].lastinfo)})"
    agent = _warning_agent(world, kind) if kind is not None else None
    keys = getattr(getattr(world, "vehicle", None), "instability_keys", ())
    if keys:  # the cause the user can change: the model's keys that make it unstable
        detail = (f"{detail} (the {getattr(world.vehicle, 'name', 'vehicle')} simulation became unstable; "
                  f"check {', '.join(keys)})")
    raise PhysicsError(source, controller, t, name, detail, agent)


def warning_counts(data: Any) -> np.ndarray:
    """How often each MuJoCo warning has occurred in ``data`` (by ``mjtWarning``)."""
    # the list's column, one array (≈ 1 µs); iterating the seven structs costs ≈ 70 µs
    return np.array(data.warning.number)


def _warning_agent(world: Any, kind: int) -> int | None:
    """The agent a warning's ``lastinfo`` (a DOF or an actuator) belongs to, if any."""
    import mujoco

    info = int(world.data.warning[kind].lastinfo)
    m, idx = world.model, world.index
    try:
        if kind == int(mujoco.mjtWarning.mjWARN_BADCTRL):
            hit = np.argwhere(np.asarray(idx.actuators) == info)
        elif kind in (int(mujoco.mjtWarning.mjWARN_BADQACC), int(mujoco.mjtWarning.mjWARN_BADQVEL)):
            hit = np.argwhere(np.asarray(idx.bodies).reshape(idx.n_agents, -1) == m.dof_bodyid[info])
        elif kind == int(mujoco.mjtWarning.mjWARN_BADQPOS):
            joint = int(np.searchsorted(m.jnt_qposadr, info, side="right")) - 1
            hit = np.argwhere(np.asarray(idx.bodies).reshape(idx.n_agents, -1) == m.jnt_bodyid[joint])
        else:
            return None
    except (IndexError, ValueError):
        return None
    return int(hit[0][0]) if len(hit) else None


# --------------------------------------------------------------------------- act() time limit

#: the longest act() time limit (s; a timer's range); 0 switches the limit off
MAX_ACT_TIMEOUT = 1e6


class ActTimeLimit:
    """A wall-clock limit for each ``act()`` call; ``seconds=None`` switches it off (free).

    Use as ``with ActTimeLimit(s) as limit: ... with limit.call(): ctrl.act(obs)``.

    In the main thread on POSIX it arms ``signal.setitimer(ITIMER_REAL)`` around the call, whose
    ``SIGALRM`` handler raises :class:`ActTimeout` in the controller's frame: this stops pure-Python
    loops and blocking waits (``time.sleep``, locks, I/O) alike. Elsewhere (a worker thread, no
    ``SIGALRM``) a watchdog :class:`threading.Timer` raises it in the calling thread with
    ``PyThreadState_SetAsyncExc``, which stops Python code but not a blocking C call. Neither
    interrupts one long C call (a huge matrix product): the exception comes when it returns.
    """

    def __init__(self, seconds: float | None, *, armed: bool = False):
        if seconds is not None and not (float(seconds) >= 0 and np.isfinite(float(seconds))):
            raise ValueError(f"act time limit must be a non-negative number of seconds (0: off), got {seconds!r}")
        if seconds is not None and float(seconds) > MAX_ACT_TIMEOUT:
            raise ValueError(f"act time limit must be at most {MAX_ACT_TIMEOUT:g} s (0: off), got {seconds!r}")
        self.seconds = None if seconds is None or float(seconds) == 0 else float(seconds)
        self._armed = armed or self.seconds is not None  # armed: call(seconds) may set a limit per call
        self._mode: str | None = None
        self._prev: Any = None

    def __enter__(self) -> "ActTimeLimit":
        if not self._armed:
            return self
        if (hasattr(signal, "setitimer") and threading.current_thread() is threading.main_thread()
                and _sigalrm_free()):
            self._prev = signal.signal(signal.SIGALRM, self._on_alarm)
            self._mode = "signal"
        else:
            self._mode = "thread"
        return self

    def __exit__(self, *exc: Any) -> None:
        if self._mode == "signal":
            signal.setitimer(signal.ITIMER_REAL, 0.0)
            signal.signal(signal.SIGALRM, self._prev)
        self._mode = None

    def _on_alarm(self, signum: int, frame: Any) -> None:
        raise ActTimeout(self.seconds or 0.0)

    @contextmanager
    def call(self, seconds: float | None = None) -> Iterator[None]:
        """Bound the block's wall-clock time (the block is one ``act()``) to ``seconds``, by
        default the limit's own (a run's remaining wall-time budget may be shorter)."""
        seconds = self.seconds if seconds is None else max(float(seconds), 1e-6)
        if self._mode is None or seconds is None:
            yield
            return
        if self._mode == "signal":
            signal.setitimer(signal.ITIMER_REAL, seconds)
            try:
                yield
            finally:
                signal.setitimer(signal.ITIMER_REAL, 0.0)
            return
        tid = threading.get_ident()
        lock, state = threading.Lock(), {"armed": True, "fired": False}

        def fire() -> None:
            with lock:
                if state["armed"]:
                    state["fired"] = True
                    ctypes.pythonapi.PyThreadState_SetAsyncExc(ctypes.c_ulong(tid), ctypes.py_object(ActTimeout))

        timer = threading.Timer(seconds, fire)
        timer.daemon = True
        timer.start()
        try:
            yield
        finally:
            with lock:
                state["armed"] = False
                timer.cancel()
                pending = state["fired"] and ctypes.pythonapi.PyThreadState_SetAsyncExc(ctypes.c_ulong(tid), None)
            if pending:  # fired but not delivered yet: deliver it here, deterministically
                raise ActTimeout(seconds)


def _sigalrm_free() -> bool:
    """Nobody else uses ``SIGALRM`` now (no handler of theirs, no timer of theirs armed): the
    limit — on by default — may borrow it; otherwise it uses the watchdog thread, so it never
    cancels a caller's own alarm (a test runner's timeout, say)."""
    try:
        handler = signal.getsignal(signal.SIGALRM)
        armed = signal.getitimer(signal.ITIMER_REAL)[0] > 0
    except (AttributeError, ValueError, OSError):
        return False
    return handler in (signal.SIG_DFL, signal.SIG_IGN, None) and not armed


def warn_speed_limited(controller: str, t: float, agent: int, speed: float, bound: float) -> None:
    """The one warning a run gives when it first clamps a command to the containment bound."""
    warnings.warn(SpeedLimitWarning(
        f"controller {controller!r} at t = {t:.3f} s (agent {agent}) commanded {speed:.3g} m/s, faster than the "
        f"walls can hold a hull at this physics step; clamped to {bound:.3g} m/s (direction kept; recorded in "
        f"applied_commands; later clamps are not reported). Reduce sim.physics_step or set agents.max_speed."),
        stacklevel=2)
