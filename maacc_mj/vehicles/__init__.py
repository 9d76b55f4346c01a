"""Vehicle models: how an agent is built in MuJoCo, commanded and accounted for.

A vehicle model is one module here (see :mod:`.holonomic`): a class registered with
:func:`register_vehicle` that declares its scenario keys (``[agents]`` keys beyond the common
ones, as a spec dataclass), its MJCF piece (``maacc_mj/assets/xml/``), the scenario values it
sets on agent ``i``'s copy of the piece (:meth:`~.base.VehicleModel.configure_agent`; the copies
are made in linear time by :class:`~.piece.PieceCopier`), its default physics step, a bound on
how far an agent can move (which lets the world drop wall contacts that cannot happen), how a
commanded velocity becomes actuator controls, and its energy accounting. The world, the
renderer and the test helpers find agents through one
:class:`~maacc_mj.vehicles.index.AgentIndex`. Scenario key: ``[agents] vehicle = "<name>"``.
"""
from __future__ import annotations

from typing import TYPE_CHECKING

from .base import VEHICLES, VehicleModel, get_vehicle, register_vehicle, vehicle_names
from .holonomic import Holonomic, HolonomicParams
from .index import AgentIndex

if TYPE_CHECKING:
    from .otter import OTTER, Otter, OtterHull, OtterParams

#: the Otter's names, imported when first used (maacc_mj.vehicles.base.LAZY_VEHICLES)
_OTTER_NAMES = ("OTTER", "Otter", "OtterHull", "OtterParams")

__all__ = ["VEHICLES", "VehicleModel", "get_vehicle", "register_vehicle", "vehicle_names",
           "Holonomic", "HolonomicParams", "AgentIndex", "Otter", "OtterHull", "OtterParams", "OTTER",
           "open_loop"]


def __getattr__(name: str):
    if name in _OTTER_NAMES:
        from . import otter

        return getattr(otter, name)
    raise AttributeError(f"module {__name__!r} has no attribute {name!r}")


def open_loop(*args, **kwargs):
    """Open-loop manoeuvre of one vehicle (see :func:`maacc_mj.vehicles.maneuver.open_loop`)."""
    from .maneuver import open_loop as _open_loop

    return _open_loop(*args, **kwargs)
