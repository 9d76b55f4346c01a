"""Shared by the benchmarks: a one-line description of the machine, and best-of timing."""
from __future__ import annotations

import os
import platform
import time
from collections.abc import Callable
from typing import Any


def machine() -> str:
    cpu = "unknown CPU"
    try:
        with open("/proc/cpuinfo") as fh:
            for line in fh:
                if line.startswith("model name"):
                    cpu = line.split(":", 1)[1].strip()
                    break
    except OSError:
        pass
    import mujoco
    import numpy as np

    return (f"{cpu}, {os.cpu_count()} cores, Python {platform.python_version()}, "
            f"NumPy {np.__version__}, MuJoCo {mujoco.__version__}")


def load_average() -> str:
    """The 1, 5 and 15 min load averages (or "unknown")."""
    try:
        return " ".join(f"{x:.2f}" for x in os.getloadavg())
    except OSError:
        return "unknown"


def best_of(fn: Callable[[], Any], repeat: int, *, warmup: bool = False) -> tuple[float, Any]:
    """(the fastest of ``repeat`` wall times of ``fn()``, s; the last call's result)."""
    if warmup:
        fn()
    out, tmin = None, float("inf")
    for _ in range(repeat):
        t0 = time.perf_counter()
        out = fn()
        tmin = min(tmin, time.perf_counter() - t0)
    return tmin, out
