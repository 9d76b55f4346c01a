"""Render tests: off-screen MuJoCo videos and matplotlib figures."""
from __future__ import annotations

import pytest


def require_backend() -> str:
    """The working GL back-end, or skip (with the reason) if none at all is available."""
    from maacc_mj.render.backend import RenderUnavailable, ensure_backend

    try:
        return ensure_backend()
    except RenderUnavailable as exc:  # pragma: no cover - machines without EGL/OSMesa
        pytest.skip(f"no off-screen OpenGL back-end: {exc}")
