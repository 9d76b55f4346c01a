"""Choosing the off-screen OpenGL back-end for ``mujoco.Renderer``.

:func:`ensure_backend` is called before any ``mujoco.Renderer`` is made. It

1. honours ``MUJOCO_GL`` if it is set (``egl``, ``osmesa``, ``glx``/``glfw``): the value is
   validated and probed;
2. otherwise probes ``egl``, then ``osmesa``;

each probe renders a 16×16 image in a *subprocess* (with a timeout), so a broken driver can
never hang or crash this process. The winner is written to ``MUJOCO_GL`` and
``PYOPENGL_PLATFORM`` (so child processes inherit it) and — because ``import mujoco`` reads
``MUJOCO_GL`` once, at import time — installed as ``mujoco``'s ``GLContext`` class.
If nothing works, :class:`RenderUnavailable` says what to install.

This module does not import ``mujoco`` at import time: an invalid ``MUJOCO_GL`` makes
``import mujoco`` itself raise, and we want our clear error first.
"""
from __future__ import annotations

import os
import subprocess
import sys

__all__ = ["RenderUnavailable", "ensure_backend", "probe", "CANDIDATES", "INSTALL_HINT",
           "max_image_size", "check_image_size"]

#: Back-ends tried, in order, when ``MUJOCO_GL`` is not set.
CANDIDATES = ("egl", "osmesa")
#: Values ``mujoco`` accepts on Linux (see mujoco/rendering/classic/gl_context.py).
VALID = ("egl", "osmesa", "glx", "glfw")
#: ``PYOPENGL_PLATFORM`` that goes with each ``MUJOCO_GL``.
PYOPENGL = {"egl": "egl", "osmesa": "osmesa", "glx": "glx", "glfw": "glx"}
INSTALL_HINT = ("install an off-screen OpenGL back-end, e.g. on Debian/Ubuntu "
                "`apt-get install libegl1 libgl1-mesa-dri` (EGL, MUJOCO_GL=egl) or "
                "`apt-get install libosmesa6` (OSMesa, MUJOCO_GL=osmesa)")
PROBE_TIMEOUT = 60.0

_PROBE_CODE = r"""
import mujoco
m = mujoco.MjModel.from_xml_string('<mujoco><worldbody><geom type="sphere" size="1"/></worldbody></mujoco>')
r = mujoco.Renderer(m, 16, 16)
d = mujoco.MjData(m)
mujoco.mj_forward(m, d)
r.update_scene(d)
px = r.render()
r.close()
assert px.shape == (16, 16, 3)
size = 0
try:  # the largest off-screen image side this back-end renders (an FBO renderbuffer's)
    r2 = mujoco.Renderer(m, 16, 16)
    r2._gl_context.make_current()
    from OpenGL import GL
    size = int(GL.glGetIntegerv(GL.GL_MAX_RENDERBUFFER_SIZE))
    r2.close()
except Exception:
    pass
print("MAACC_RENDER_OK", size)
"""

_chosen: str | None = None
_max_size: dict[str, int] = {}


class RenderUnavailable(RuntimeError):
    """No off-screen OpenGL back-end works; the message names what to install."""


def _env_for(backend: str) -> dict[str, str]:
    env = dict(os.environ)
    env["MUJOCO_GL"] = backend
    env["PYOPENGL_PLATFORM"] = PYOPENGL.get(backend, backend)
    return env


def probe(backend: str, timeout: float = PROBE_TIMEOUT) -> tuple[bool, str]:
    """Render a tiny image with ``MUJOCO_GL=backend`` in a subprocess: (works, diagnostic)."""
    try:
        cp = subprocess.run([sys.executable, "-c", _PROBE_CODE], env=_env_for(backend),
                            capture_output=True, text=True, timeout=timeout)
    except subprocess.TimeoutExpired:
        return False, f"timed out after {timeout:.0f} s"
    except OSError as exc:  # pragma: no cover - no interpreter?
        return False, str(exc)
    if cp.returncode == 0 and "MAACC_RENDER_OK" in cp.stdout:
        tail = cp.stdout.split("MAACC_RENDER_OK", 1)[1].split()
        if tail and tail[0].isdigit() and int(tail[0]) > 0:
            _max_size[backend] = int(tail[0])
        return True, ""
    lines = [ln for ln in (cp.stderr or cp.stdout).strip().splitlines() if ln.strip()]
    return False, (lines[-1] if lines else f"exit status {cp.returncode}")


def _install(backend: str) -> None:
    """Make ``backend`` the one ``mujoco.Renderer`` uses in this process."""
    os.environ["MUJOCO_GL"] = backend
    os.environ["PYOPENGL_PLATFORM"] = PYOPENGL.get(backend, backend)
    if "mujoco" not in sys.modules:
        return  # mujoco will read the environment when it is imported
    from mujoco.rendering.classic import gl_context

    if backend == "egl":
        from mujoco.egl import GLContext
    elif backend == "osmesa":
        from mujoco.osmesa import GLContext
    else:
        from mujoco.glfw import GLContext
    gl_context.GLContext = GLContext


def ensure_backend(*, candidates: tuple[str, ...] = CANDIDATES) -> str:
    """Select (once per process) and install a working back-end; return its name.

    Raises :class:`RenderUnavailable` with the packages to install if none works.
    """
    global _chosen
    if _chosen is not None:
        return _chosen
    requested = os.environ.get("MUJOCO_GL", "").strip().lower()
    if requested:
        if requested not in VALID:
            raise RenderUnavailable(
                f"MUJOCO_GL={requested!r} is not an off-screen OpenGL back-end MuJoCo knows "
                f"(use one of: {', '.join(VALID)}; egl or osmesa for headless machines); "
                f"if none is available, {INSTALL_HINT}")
        ok, why = probe(requested)
        if not ok:
            raise RenderUnavailable(
                f"MUJOCO_GL={requested} was requested but cannot render off-screen ({why}); "
                f"unset MUJOCO_GL to try egl then osmesa, or {INSTALL_HINT}")
        _install(requested)
        _chosen = requested
        return requested
    failures = []
    for backend in candidates:
        ok, why = probe(backend)
        if ok:
            _install(backend)
            _chosen = backend
            return backend
        failures.append(f"{backend}: {why}")
    raise RenderUnavailable(
        "no off-screen OpenGL back-end works (" + "; ".join(failures) + f"); {INSTALL_HINT}")


def max_image_size() -> int | None:
    """The largest image side (px) the chosen back-end renders off-screen, or None if unknown
    (no back-end chosen yet, or it could not say)."""
    return _max_size.get(_chosen) if _chosen else None


def check_image_size(width: int, height: int) -> None:
    """ValueError (one line) for an image the chosen back-end cannot render."""
    limit = max_image_size()
    if limit is not None and max(width, height) > limit:
        raise ValueError(f"an image of {width}×{height} px is beyond what the {_chosen} OpenGL back-end "
                         f"renders off-screen ({limit} px per side at most); lower the width/height "
                         f"(--width/--height, or [render] width/height)")


def _reset_for_tests() -> None:
    global _chosen
    _chosen = None
