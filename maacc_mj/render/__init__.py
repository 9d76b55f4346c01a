"""Headless rendering: off-screen MuJoCo videos (:mod:`.video`) and matplotlib figures
(:mod:`.plots`). The OpenGL back-end is chosen by :mod:`.backend` (``MUJOCO_GL`` if set,
else EGL, then OSMesa); nothing here imports MuJoCo's GL context at import time."""
from __future__ import annotations

from .backend import RenderUnavailable, ensure_backend

__all__ = ["RenderUnavailable", "ensure_backend", "render_run", "plot_run", "plot_compare",
           "plot_energy_bars"]


def __getattr__(name: str):
    if name == "render_run":
        from .video import render_run

        return render_run
    if name in ("plot_run", "plot_compare", "plot_energy_bars"):
        from . import plots

        return getattr(plots, name)
    raise AttributeError(name)
