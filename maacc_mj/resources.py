"""Where the bundled MJCF pieces and scenario files live.

They are kept at the top of the source tree (``models/xml/``, ``scenarios/``), where users
read and copy them; the package is installed editable from that tree (``make install``).
"""
from __future__ import annotations

from pathlib import Path

_ROOT = Path(__file__).resolve().parent.parent


def models_dir() -> Path:
    """``models/xml/`` of the source tree (the package is installed editable from it)."""
    return _ROOT / "models" / "xml"


def scenarios_dir() -> Path:
    return _ROOT / "scenarios"
