"""Misbehaving controllers for the sweep tests (importable as ``tests.sweep_plugins:Name`` by
pool workers, and by Ray workers once the repository root is on their PYTHONPATH)."""
from __future__ import annotations

import os
import signal
import time
from pathlib import Path

from maacc_mj.controllers.lloyd import Lloyd

#: environment variable naming the marker file of :class:`KillOnce`
KILL_MARKER = "MAACC_TEST_KILL_MARKER"


class Boom(Lloyd):
    """Lloyd that raises at t ≥ 1 s: a failing run."""

    name = "boom"

    def act(self, obs):
        if obs.t >= 1.0:
            raise RuntimeError("boom at t >= 1")
        return super().act(obs)


class KillOnce(Lloyd):
    """Lloyd whose worker process is killed (SIGKILL) the first time any run of it reaches t = 1 s:
    the marker file named by $MAACC_TEST_KILL_MARKER records that it happened (and the pid)."""

    name = "kill_once"

    def act(self, obs):
        marker = os.environ.get(KILL_MARKER)
        if marker and obs.t >= 1.0:
            try:
                fd = os.open(marker, os.O_CREAT | os.O_EXCL | os.O_WRONLY)
            except FileExistsError:
                pass
            else:
                os.write(fd, str(os.getpid()).encode())
                os.close(fd)
                os.kill(os.getpid(), signal.SIGKILL)
        return super().act(obs)


class Slow(Lloyd):
    """Lloyd that sleeps each step ($MAACC_TEST_SLOW seconds, default 0.05): a run to interrupt.
    With $MAACC_TEST_WAIT_FOR naming a file, its first step also waits (≤ 120 s) for that file."""

    name = "slow"

    def act(self, obs):
        gate = os.environ.get("MAACC_TEST_WAIT_FOR")
        if gate and obs.t == 0.0:
            end = time.monotonic() + 120
            while not os.path.exists(gate) and time.monotonic() < end:
                time.sleep(0.1)
        time.sleep(float(os.environ.get("MAACC_TEST_SLOW", "0.05")))
        return super().act(obs)


def marker_path(tmp: Path) -> Path:
    return Path(tmp) / "killed.pid"


class KillAlways(Lloyd):
    """Lloyd whose worker process kills itself (SIGKILL) at t ≥ 1 s every time: a run that never finishes."""

    name = "kill_always"

    def act(self, obs):
        if obs.t >= 1.0:
            os.kill(os.getpid(), signal.SIGKILL)
        return super().act(obs)


class Hang(Lloyd):
    """Lloyd whose act() blocks for an hour at t ≥ 1 s: a hung plug-in."""

    name = "hang"

    def act(self, obs):
        if obs.t >= 1.0:
            time.sleep(3600)
        return super().act(obs)


class Warns(Lloyd):
    """Lloyd that warns once (a plug-in's warning, to be reported with its run's name)."""

    name = "warns"

    def act(self, obs):
        if obs.t == 0.0:
            import warnings

            warnings.warn("the gain looks large", UserWarning, stacklevel=2)
        return super().act(obs)


class Fast(Lloyd):
    """Lloyd commanding 100 × its speed: commands beyond the containment bound, clamped."""

    name = "fast"

    def act(self, obs):
        return 100.0 * super().act(obs)
