"""The vehicle-model seam: what a hull type provides to the world (see the package docstring)."""
from __future__ import annotations

from typing import TYPE_CHECKING, Any, ClassVar, TypeVar

import numpy as np

if TYPE_CHECKING:  # the registry and the keys are MuJoCo-free (scenario files import them)
    import mujoco

    from ..world import StepArrays, World
    from .piece import PieceCopy

#: contact bits (MuJoCo ``contype`` / ``conaffinity``): walls carry WALL_BIT, hulls HULL_BIT
WALL_BIT, HULL_BIT = 1, 2


def hull_contacts(collide: bool) -> tuple[int, int]:
    """(contype, conaffinity) of a hull: it touches the walls, and other hulls if ``collide``."""
    return HULL_BIT, (WALL_BIT | HULL_BIT) if collide else WALL_BIT


#: name → vehicle model class, filled by :func:`register_vehicle` (look models up with
#: :func:`get_vehicle`: the built-in models of :data:`LAZY_VEHICLES` register when first asked for)
VEHICLES: dict[str, type["VehicleModel"]] = {}

#: built-in models whose module is imported the first time :func:`get_vehicle` is asked for them
#: (name → module): the Otter's hydrodynamics, autopilot and environment are ≈ 12 ms of import
#: that a run of any other model does not need
LAZY_VEHICLES: dict[str, str] = {"otter": "maacc_mj.vehicles.otter"}
#: the built-in names first, in this order, in :func:`vehicle_names`
_BUILTIN_ORDER = ("holonomic", "otter")


class VehicleModel:
    """Base class of a vehicle model; one instance per world.

    Subclasses set the class attributes and implement :meth:`configure_agent`,
    :meth:`command` and :meth:`account`. ``Params`` is a frozen spec dataclass whose
    :func:`~maacc_mj.schema.key` fields are the model's own ``[agents]`` keys.
    """

    name: ClassVar[str]
    Params: ClassVar[type]
    #: the MJCF piece (file name in ``maacc_mj/assets/xml``) holding body ``agent``
    mjcf: ClassVar[str]
    #: actuator names per agent, in the column order of ``AgentIndex.actuators``
    actuator_names: ClassVar[tuple[str, ...]]
    #: the model's physics step (s) when the scenario gives no ``sim.physics_step``
    physics_step: ClassVar[float] = 0.005
    #: what a controller's (n, 2) output may mean for this model: ``"velocity"`` (world-frame
    #: m/s, every model) or e.g. ``"thrust"`` (N per actuator); a controller declares its own
    #: with a class attribute ``command_kind`` (default ``"velocity"``)
    command_kinds: ClassVar[tuple[str, ...]] = ("velocity",)
    #: per-physics-step hook ``substep(world, s, steps)``, called by :meth:`World.advance`
    #: between ``mj_step1`` and ``mj_step2`` (forces of the current state known, actuation and
    #: integration to come); None (the default) runs plain ``mj_step`` at no extra cost
    substep: Any = None
    #: True if the model drifts with ``[environment] current`` (the world then sets MuJoCo's
    #: ``opt.wind``, the velocity of the medium, to it every step)
    feels_current: ClassVar[bool] = False
    #: the scenario keys that make this model's simulation unstable when too large (named by
    #: :class:`~maacc_mj.guards.PhysicsError`)
    instability_keys: ClassVar[tuple[str, ...]] = ("sim.physics_step",)

    def __init__(self, params: Any, agents: Any):
        self.params, self.agents = params, agents
        self.command_kind = "velocity"

    def finish_spec(self, spec: "mujoco.MjSpec", scenario: Any) -> None:
        """Last word on the assembled ``MjSpec`` (options, other bodies) before it is compiled."""

    def reset(self, world: "World") -> None:
        """Put the agents' model-specific state at its start (after ``mj_resetData`` and the
        start positions; before ``mj_forward``)."""

    def set_command_kind(self, kind: str) -> None:
        """Declare what the commands will mean (see :attr:`command_kinds`)."""
        if kind not in self.command_kinds:
            raise ValueError(f"vehicle {self.name!r} takes commands of kind {', '.join(self.command_kinds)}; "
                             f"the controller outputs {kind!r}")
        self.command_kind = kind

    def thrust_trace(self, world: "World", steps: int) -> np.ndarray:
        """(steps + 1, k) agent 0's actuator forces over the last advance (for open-loop
        manoeuvres; models with thrusters implement it)."""
        raise NotImplementedError(f"vehicle {self.name!r} records no actuator trace")

    def row_metrics(self, world: "World") -> dict[str, np.ndarray]:
        """Model-specific quantities recorded at every control instant (none by default)."""
        return {}

    def summarize(self, metrics: Any) -> dict[str, Any]:
        """Model-specific headline metrics for ``summary.json`` (none by default)."""
        return {}

    def add_agents(self, spec: "mujoco.MjSpec", piece: "mujoco.MjSpec", n: int) -> None:
        """Add agents ``0 … n−1`` (named ``agent{i}/…``) to ``spec`` from the MJCF ``piece``.

        Linear in n: copies of the piece's body ``agent`` and its actuators are made by a
        :class:`~maacc_mj.vehicles.piece.PieceCopier` and each is handed to
        :meth:`configure_agent` to set the scenario's values. A model that overrides
        :meth:`add_agent` instead (the per-agent ``attach_body`` hook, O(n²)) is served
        through it."""
        if type(self).add_agent is not VehicleModel.add_agent:
            for i in range(n):
                self.add_agent(spec, piece, i)
            return
        from .piece import PieceCopier, default_batch

        copier = PieceCopier(piece, spec, "agent", "agent", batch=default_batch(n))
        for i in range(n):
            self.configure_agent(copier.add(i), i)
        copier.flush()

    def configure_agent(self, agent: "PieceCopy", i: int) -> None:
        """Set agent ``i``'s scenario values (hull size, mass, gains, limits, colour) on its
        fresh copy of the piece: ``agent.geoms["hull"]``, ``agent.actuators["vx"]``, …
        (elements by their names in the piece)."""
        raise NotImplementedError

    def add_agent(self, spec: "mujoco.MjSpec", piece: "mujoco.MjSpec", i: int) -> None:
        """Legacy per-agent hook: add agent ``i`` (named ``agent{i}/…``) from ``piece`` to
        ``spec`` (``attach_body``; O(n) per call). Prefer :meth:`configure_agent`."""
        raise NotImplementedError

    def reach(self, world: "World", duration: float) -> np.ndarray | None:
        """(n,) upper bound (m) on how far each agent can move in the next ``duration``
        seconds from the current state and commands, or None if the model has none. The
        world uses it to drop wall contacts that cannot happen (:mod:`maacc_mj.contacts`)."""
        return None

    def bind(self, world: "World") -> None:
        """Called once the world is compiled and indexed (read actuator gains etc.)."""

    def command(self, world: "World", u: np.ndarray) -> np.ndarray:
        """Turn commanded world-frame velocities (n, 2) into actuator controls; return the
        command as applied (after the vehicle's limits)."""
        raise NotImplementedError

    def containment_speed(self, physics_step: float) -> float:
        """The fastest command (m/s) the walls hold this hull at (commands above it are clamped
        to it, :mod:`maacc_mj.guards`): one physics step may move the hull at most
        ``CONTAINMENT_FRACTION`` of its radius. A model whose actuators can push harder than the
        walls' contact within a step lowers it."""
        from ..guards import containment_speed

        return containment_speed(self.agents.radius, physics_step)

    def account(self, world: "World", log: "StepArrays") -> np.ndarray:
        """After a batch of physics steps: add this batch's physical energy to
        ``world.energy`` and return the (steps, n, 2) force each agent's actuators applied."""
        raise NotImplementedError


_V = TypeVar("_V", bound=type)


def register_vehicle(cls: _V) -> _V:
    """Class decorator: make ``cls`` selectable as ``[agents] vehicle = cls.name``."""
    name = getattr(cls, "name", None)
    if not isinstance(name, str) or not name:
        raise TypeError(f"{cls.__name__} needs a class attribute name = '...'")
    lazy = LAZY_VEHICLES.get(name)
    if lazy is not None and cls.__module__ == lazy and name in VEHICLES:
        return cls  # a built-in imported after a plug-in took its name: the plug-in keeps it
    VEHICLES[name] = cls  # type: ignore[assignment]
    return cls


def vehicle_names() -> tuple[str, ...]:
    """Every selectable model: the built-in ones (imported or not yet), then the registered."""
    builtin = [k for k in _BUILTIN_ORDER if k in VEHICLES or k in LAZY_VEHICLES]
    return (*builtin, *(k for k in VEHICLES if k not in builtin))


def get_vehicle(name: str) -> type[VehicleModel]:
    if name not in VEHICLES and name in LAZY_VEHICLES:
        import importlib

        importlib.import_module(LAZY_VEHICLES[name])  # registers it
    try:
        return VEHICLES[name]
    except KeyError:
        raise KeyError(f"unknown vehicle {name!r}; known: {', '.join(vehicle_names())}") from None
