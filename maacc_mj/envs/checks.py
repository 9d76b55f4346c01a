"""The environments' argument checks: every constructor argument,
reset option and action that is wrong raises a ``ValueError`` (``TypeError`` for a wrong kind)
naming the argument, before anything is built or stepped."""
from __future__ import annotations

import math
from typing import Any

import numpy as np

__all__ = ["positive_number", "nonneg_number", "choice", "render_size", "positions", "action",
           "optional_int", "RENDER_SIZE_RANGE"]

#: (smallest, largest) frame side in pixels: the largest is what OpenGL back-ends render
#: (Mesa's GL_MAX_RENDERBUFFER_SIZE) and a raster frame of 16384² RGB is 0.8 GB
RENDER_SIZE_RANGE = (16, 16384)


def _real(name: str, v: Any) -> float:
    if isinstance(v, (bool, np.bool_)) or not isinstance(v, (int, float, np.integer, np.floating)):
        raise TypeError(f"{name} must be a number, got {type(v).__name__} {v!r}")
    f = float(v)
    if not math.isfinite(f):
        raise ValueError(f"{name} must be finite, got {v!r}")
    return f


#: the largest speed / noise accepted (the spaces are float32; beyond, a Box cannot hold it)
MAX_VALUE = 1e6


def positive_number(name: str, v: Any, none_ok: bool = False) -> float | None:
    if v is None and none_ok:
        return None
    f = _real(name, v)
    if f <= 0:
        raise ValueError(f"{name} must be positive, got {v!r}")
    if f > MAX_VALUE:
        raise ValueError(f"{name} must be at most {MAX_VALUE:g}, got {v!r}")
    return f


def nonneg_number(name: str, v: Any) -> float:
    f = _real(name, v)
    if f < 0:
        raise ValueError(f"{name} must be non-negative, got {v!r}")
    if f > MAX_VALUE:
        raise ValueError(f"{name} must be at most {MAX_VALUE:g}, got {v!r}")
    return f


def optional_int(name: str, v: Any, minimum: int) -> int | None:
    if v is None:
        return None
    if isinstance(v, (bool, np.bool_)) or not isinstance(v, (int, np.integer)):
        raise TypeError(f"{name} must be an integer, got {type(v).__name__} {v!r}")
    if int(v) < minimum:
        raise ValueError(f"{name} must be ≥ {minimum}, got {v!r}")
    return int(v)


def choice(name: str, v: Any, options: tuple[str, ...]) -> str:
    if not isinstance(v, str) or v not in options:
        raise ValueError(f"{name} must be one of {', '.join(map(repr, options))}, got {v!r}")
    return v


def render_size(v: Any) -> tuple[int, int]:
    lo, hi = RENDER_SIZE_RANGE
    ok = isinstance(v, (tuple, list)) and len(v) == 2 and all(
        isinstance(x, (int, np.integer)) and not isinstance(x, (bool, np.bool_)) for x in v)
    if not ok:
        raise ValueError(f"render_size must be (width, height), two integers of pixels, got {v!r}")
    w, h = int(v[0]), int(v[1])
    if not (lo <= w <= hi and lo <= h <= hi):
        raise ValueError(f"render_size must be between {lo} and {hi} pixels per side, got ({w}, {h})")
    return w, h


def positions(loop: Any, p: Any) -> np.ndarray:
    """``reset(options={"positions": ...})``: (n, 2) finite, inside Ω."""
    n = loop.n
    try:
        a = np.asarray(p, dtype=float)
    except (TypeError, ValueError):
        raise ValueError(f"options['positions'] must be an ({n}, 2) array of numbers, got {p!r}") from None
    if a.shape != (n, 2):
        raise ValueError(f"options['positions'] must have shape ({n}, 2), got {a.shape}")
    if not np.isfinite(a).all():
        raise ValueError("options['positions'] must be finite")
    out = ~loop.scenario.workspace.inside(a)
    if out.any():
        i = int(np.argmax(out))
        raise ValueError(f"options['positions'][{i}] = {a[i].tolist()} is outside the workspace")
    return a


def action(name: str, v: Any, shape: tuple[int, ...]) -> np.ndarray:
    """An action of ``shape`` (or as many numbers), of real numbers."""
    try:
        a = np.asarray(v)
    except (TypeError, ValueError):
        raise ValueError(f"{name} must be an array of numbers of shape {shape}, got {v!r}") from None
    if a.dtype.kind not in "iuf":
        raise ValueError(f"{name} must be real numbers of shape {shape}, got dtype {a.dtype}")
    if a.size != int(np.prod(shape)):
        raise ValueError(f"{name} must have shape {shape}, got {a.shape}")
    return a.astype(float).reshape(shape)   # non-finite values: the loop names the agent and the time
