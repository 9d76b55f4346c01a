"""The controller plug-in protocol, the observation it sees, and the registry.

A controller is blind to MuJoCo. Once per run the runner calls ``reset(context)``; every
control period it calls ``act(obs)`` and expects an ``(n, 2)`` array of commanded velocities
(m/s) held for one period; after ``act`` it calls ``info()`` (optional) for a dict of per-step
diagnostics (arrays of fixed shape across steps, e.g. learned P, K) that the recorder stores.

Controllers are found by name through the ``maacc_mj.controllers`` entry-point group (the
built-ins register there too) or as ``module:Class``. Scenario ``[controller]`` keys other
than ``name`` are passed to the constructor as keyword arguments. What is loaded must be a
class with ``reset`` and ``act`` (checked before it is called); a scenario file may name only
registered controllers unless the user trusts it (:func:`maacc_mj.runner.run`'s
``trust_code``, ``--allow-code``; docs/errors.md).

Everything an :class:`Observation` or :class:`LocalView` hands out is read-only: a controller
cannot change what the loop records.
"""
from __future__ import annotations

import importlib
import inspect
import re
import sys
from collections.abc import Mapping
from dataclasses import dataclass, field
from importlib.metadata import entry_points
from typing import Any, Protocol, runtime_checkable

import numpy as np

ENTRY_POINT_GROUP = "maacc_mj.controllers"
CENTROID_KINDS = ("generalized", "plain")


class ControllerError(RuntimeError):
    """A controller raised, or returned a wrong shape, NaN or infinity."""

    def __init__(self, controller: str, t: float, message: str, agent: int | None = None):
        self.controller, self.t, self.agent = controller, t, agent
        self.message = message
        who = f"agent {agent}" if agent is not None else "all agents"
        super().__init__(f"controller {controller!r} at t = {t:.3f} s ({who}): {message}")

    def __reduce__(self):  # crosses process boundaries intact (sweeps on a pool or Ray)
        return (type(self), (self.controller, self.t, self.message, self.agent))


class ControllerNotFound(LookupError):
    pass


@dataclass(frozen=True)
class ControllerContext:
    """What a controller may know before the first step."""

    n_agents: int
    workspace: Any  # maacc_mj.geometry.Workspace
    control_period: float
    duration: float
    sensing_mu: float
    sensing_lam: float
    seed: int
    rng: np.random.Generator = field(repr=False, compare=False)
    #: optional plant probe (:class:`maacc_mj.plant.PlantProbe`): digital-twin excitation rollouts
    plant: Any = field(default=None, repr=False, compare=False)


@dataclass(frozen=True)
class LocalView:
    """Agent i's distributed view: its own cell and its Voronoi neighbours' data only.

    ``neighbors`` are global indices; ``J_ij`` blocks are indexed like ``neighbors``.
    """

    agent: int
    position: np.ndarray  # (2,)
    cell: np.ndarray  # (k, 2)
    mass: float
    centroid: np.ndarray  # (2,)
    dcdt: np.ndarray  # (2,)
    dmdt: float
    J_ii: np.ndarray  # (2, 2)
    neighbors: np.ndarray  # (d,)
    neighbor_positions: np.ndarray  # (d, 2)
    neighbor_centroids: np.ndarray  # (d, 2)
    neighbor_dcdt: np.ndarray  # (d, 2)
    J_ij: np.ndarray  # (d, 2, 2)  ∂c_i/∂p_j for j in neighbors

    @property
    def error(self) -> np.ndarray:
        return self.centroid - self.position

    @property
    def neighbor_errors(self) -> np.ndarray:
        """(d, 2) c_j − p_j of the neighbours."""
        return self.neighbor_centroids - self.neighbor_positions


@dataclass(frozen=True)
class Observation:
    """The team's state at one control instant, with its coverage quantities (SPEC §2–3)."""

    t: float
    positions: np.ndarray  # (n, 2) measured, m
    velocities: np.ndarray  # (n, 2) measured, m/s
    target_positions: np.ndarray  # (L, 2)
    target_velocities: np.ndarray  # (L, 2)
    coverage: Any  # maacc_mj.partition.CoverageState
    control_period: float
    #: distributed execution (``[execution] mode = "distributed"``): agent i's own partition
    #: (:class:`maacc_mj.distributed.Belief`) per agent, None for a lost one; None otherwise
    beliefs: Any = None
    #: (n,) headings, rad counter-clockwise from +x, and (n,) yaw rates, rad/s (for
    #: controllers of vehicles that have a heading, e.g. ``command_kind = "thrust"`` ones)
    headings: np.ndarray | None = None
    yaw_rates: np.ndarray | None = None

    @property
    def n_agents(self) -> int:
        return len(self.positions)

    def centroids(self, kind: str = "generalized") -> np.ndarray:
        return self.coverage.centroid_set(kind).centroids

    def errors(self, kind: str = "generalized") -> np.ndarray:
        """e_i = c_i − p_i (3.3)."""
        return self.centroids(kind) - self.positions

    def local_view(self, i: int, kind: str = "generalized") -> LocalView:
        """Agent ``i``'s own cell and its Voronoi neighbours' data (see :class:`LocalView`).

        Reads the Jacobian blocks of row i directly (O(deg i)), so a distributed controller can
        call it for every agent each step without building the 2n × 2n sparse Jacobian.
        In distributed execution it is built from agent i's own belief (its neighbours'
        positions are the ones i believes; :mod:`maacc_mj.distributed`)."""
        if self.beliefs is not None and self.beliefs[i] is not None:
            return self.beliefs[i].local_view(kind)
        cov = self.coverage
        cs = cov.centroid_set(kind)
        nb = np.asarray(cov.neighbors[i], dtype=int)
        pairs = np.asarray(cs.jac_pairs)
        rows = np.flatnonzero(pairs[:, 0] == i)
        blocks = {int(pairs[r, 1]): r for r in rows}
        B = np.asarray(cs.jacobian_blocks)
        zero = np.zeros((2, 2))
        Jii = B[blocks[i]].copy() if i in blocks else zero
        Jij = np.array([B[blocks[j]] if j in blocks else zero for j in nb.tolist()]).reshape(-1, 2, 2)
        arrays = dict(position=self.positions[i], cell=cov.cells[i], centroid=cs.centroids[i],
                      dcdt=cs.dcdt[i], J_ii=Jii, neighbors=nb, neighbor_positions=self.positions[nb],
                      neighbor_centroids=cs.centroids[nb], neighbor_dcdt=cs.dcdt[nb], J_ij=Jij)
        for k, a in arrays.items():  # read-only views, like the observation's arrays (no copy)
            arrays[k] = a = np.asarray(a).view()
            a.flags.writeable = False
        return LocalView(agent=i, mass=float(cs.masses[i]), dmdt=float(cs.dmdt[i]), **arrays)


@runtime_checkable
class Controller(Protocol):
    """The plug-in protocol (see the module docstring): the two required methods.

    Optional members, read with defaults when absent (:class:`ControllerOptional`):
    ``name`` (str, shown in results; default the registered name), ``centroid``
    (``"generalized"`` or ``"plain"``: which centroid its errors are measured to; default
    generalized) and ``info()`` (per-step diagnostics, recorded as ``info_<key>``).
    """

    def reset(self, context: ControllerContext) -> None:
        """Called once before the first step, with what the controller may know."""

    def act(self, obs: Observation) -> np.ndarray:
        """Commanded velocities (n, 2), m/s, held for one control period."""


class ControllerOptional(Protocol):
    """The optional members of a controller (see :class:`Controller`)."""

    name: str
    centroid: str

    def info(self) -> Mapping[str, Any]:
        """Diagnostics of the last ``act`` (arrays of fixed shape across steps)."""


#: the largest gain or speed a built-in controller accepts: beyond it products of errors and
#: Jacobians overflow, and every command is clamped to the containment speed anyway
MAX_PARAM = 1e6


def real_param(name: str, v: Any, *, positive: bool = False, nonneg: bool = False,
               none_ok: bool = False, maximum: float = MAX_PARAM) -> float | None:
    """A controller's numeric parameter, checked, never converted from another kind (a string
    ``"0.5"`` or ``true`` is refused): TypeError/ValueError naming ``name``."""
    if v is None and none_ok:
        return None
    if isinstance(v, (bool, np.bool_)) or not isinstance(v, (int, float, np.integer, np.floating)):
        raise TypeError(f"{name} must be a number, got {type(v).__name__} {v!r}")
    f = float(v)
    if not np.isfinite(f):
        raise ValueError(f"{name} must be finite, got {v!r}")
    if positive and f <= 0:
        raise ValueError(f"{name} must be positive, got {v!r}")
    if nonneg and f < 0:
        raise ValueError(f"{name} must be ≥ 0, got {v!r}")
    if abs(f) > maximum:
        raise ValueError(f"{name} must be at most {maximum:g}, got {v!r}")
    return f


class BaseController:
    """Convenience base: stores the centroid kind and gain, gives ``name`` and empty ``info``."""

    name = "base"

    def __init__(self, *, centroid: str = "generalized", kp: float = 1.0):
        if centroid not in CENTROID_KINDS:
            raise ValueError(f"centroid must be one of {CENTROID_KINDS}, got {centroid!r}")
        self.centroid = centroid
        self.kp = float(real_param("kp", kp, positive=True))  # type: ignore[arg-type]
        self.context: ControllerContext | None = None

    def reset(self, context: ControllerContext) -> None:
        self.context = context

    def act(self, obs: Observation) -> np.ndarray:  # pragma: no cover - abstract
        raise NotImplementedError

    def info(self) -> dict[str, np.ndarray]:
        return {}


# --------------------------------------------------------------------------- registry

def available_controllers() -> dict[str, str]:
    """Registered name → ``module:attr`` of every controller in the entry-point group."""
    return {ep.name: ep.value for ep in entry_points(group=ENTRY_POINT_GROUP)}


class ControllerLoadError(ControllerNotFound):
    """A controller was found but could not be loaded or built: its module raised on import
    (ImportError, SyntaxError, SystemExit, ...), it is not a controller class, or its
    constructor raised."""


_IDENT = re.compile(r"^[A-Za-z_][A-Za-z0-9_]*(\.[A-Za-z_][A-Za-z0-9_]*)*$")


def _check_class(name: str, obj: Any) -> type:
    """``obj`` if it is a class implementing the protocol (``reset`` and ``act``), checked
    before anything calls it (a ``module:function`` such as ``subprocess:run`` is refused)."""
    if not inspect.isclass(obj):
        raise ControllerLoadError(
            f"controller {name!r} is not a class but {type(obj).__name__} {obj!r:.60}; a controller is a class "
            f"with reset() and act() methods (docs/controllers.md)")
    for meth in ("reset", "act"):
        if not callable(getattr(obj, meth, None)):
            raise ControllerLoadError(f"controller {name!r} has no {meth}() method; see docs/controllers.md")
    return obj


def _import_attr(name: str, *, import_code: bool = True) -> Any:
    """The object ``module:attr`` names (``attr`` may be dotted), with a one-line
    :class:`ControllerNotFound`/:class:`ControllerLoadError` for every way it can fail.
    With ``import_code=False`` only modules already imported are looked in."""
    mod, _, attr = name.partition(":")
    mod, attr = mod.strip(), attr.strip()
    if not mod or not attr or not _IDENT.match(mod) or not _IDENT.match(attr):
        raise ControllerNotFound(f"controller {name!r} is not a module:Class reference (module "
                                 f"{mod!r}, class {attr!r}); e.g. my_pkg.ctrl:MyController")
    if import_code:
        try:
            obj: Any = importlib.import_module(mod)
        except ModuleNotFoundError as exc:
            if exc.name is not None and (mod == exc.name or mod.startswith(exc.name + ".")):
                raise ControllerNotFound(f"controller {name!r} not found: {exc}") from None
            raise ControllerLoadError(f"controller {name!r} failed to load: importing {mod} raised "
                                      f"ModuleNotFoundError: {exc}") from exc
        except (Exception, SystemExit) as exc:  # SyntaxError, a raising module body, sys.exit()
            raise ControllerLoadError(f"controller {name!r} failed to load: importing {mod} raised "
                                      f"{type(exc).__name__}: {exc}") from exc
    else:
        obj = sys.modules.get(mod)
        if obj is None:
            raise ControllerNotFound(f"controller {name!r}: module {mod} is not imported (not importing it)")
    for part in attr.split("."):
        try:
            obj = getattr(obj, part)
        except AttributeError:
            raise ControllerNotFound(f"controller {name!r} not found: {mod} has no attribute {attr!r}") from None
        except Exception as exc:  # a module __getattr__ that raises
            raise ControllerLoadError(f"controller {name!r} failed to load: {type(exc).__name__}: {exc}") from exc
    return obj


def resolve_controller(name: str, *, import_code: bool = True) -> type:
    """The controller class for a registered ``name`` or a ``module:Class`` reference,
    checked to be a class with ``reset`` and ``act`` before anything calls it.

    Every failure is one :class:`ControllerNotFound` line ("not registered", "not found",
    "failed to load: ... raised SyntaxError: ..."). ``import_code=False`` resolves
    ``module:Class`` only in modules already imported (for names read from data files,
    e.g. a results folder's ``summary.json``); registered names load their entry point."""
    if not isinstance(name, str) or not name.strip():
        raise ControllerNotFound(f"controller name must be a non-empty string, got {name!r}")
    if ":" in name:
        return _check_class(name, _import_attr(name, import_code=import_code))
    eps = {ep.name: ep for ep in entry_points(group=ENTRY_POINT_GROUP)}
    if name not in eps:
        raise ControllerNotFound(
            f"controller {name!r} is not registered; known: {', '.join(sorted(eps)) or 'none'} "
            f"(or give module:Class)")
    try:
        obj = eps[name].load()
    except (Exception, SystemExit) as exc:  # a broken plug-in must name itself
        raise ControllerLoadError(f"controller {name!r} ({eps[name].value}) failed to load: "
                                  f"{type(exc).__name__}: {exc}") from exc
    return _check_class(name, obj)


def _keyword_names(cls: type) -> set[str] | None:
    """Constructor keyword names, or None when any keyword is accepted (``**kwargs``) or the
    signature cannot be read."""
    try:
        sig = inspect.signature(cls)
    except (TypeError, ValueError):
        return None
    if any(p.kind is p.VAR_KEYWORD for p in sig.parameters.values()):
        return None
    return {p for p in sig.parameters if p != "self"}


def make_controller(name: str, params: Mapping[str, Any] | None = None):
    """Instantiate a controller with scenario parameters, naming bad parameters clearly."""
    cls = resolve_controller(name)
    params = dict(params or {})
    accepted = _keyword_names(cls)
    if accepted is not None:
        unknown = [k for k in params if k not in accepted]
        if unknown:
            raise ValueError(f"controller {name!r}: unknown parameter(s) {', '.join(unknown)}; "
                             f"accepted: {', '.join(sorted(accepted))}")
    try:
        ctrl = cls(**params)
    except (TypeError, ValueError) as exc:  # a bad parameter value: the scenario's problem
        raise ValueError(f"controller {name!r}: {exc}") from None
    except (Exception, SystemExit) as exc:
        raise ControllerLoadError(f"controller {name!r} failed to load: its constructor raised "
                                  f"{type(exc).__name__}: {exc}") from exc
    for meth in ("reset", "act"):
        if not callable(getattr(ctrl, meth, None)):
            raise ControllerLoadError(f"controller {name!r} has no {meth}() method; see docs/controllers.md")
    return ctrl


def accepted_params(name: str, params: Mapping[str, Any]) -> dict[str, Any]:
    """The subset of ``params`` that controller ``name``'s constructor accepts."""
    accepted = _keyword_names(resolve_controller(name))
    return dict(params) if accepted is None else {k: v for k, v in params.items() if k in accepted}


def controller_name(ctrl: Any, fallback: str) -> str:
    return str(getattr(ctrl, "name", None) or fallback)
