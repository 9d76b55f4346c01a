"""Many copies of an MJCF piece in a spec, fast (docs/benchmarks.md, "World at scale").

``MjsFrame.attach_body`` costs time proportional to the spec it attaches into, so one attach
per agent is O(n²) (0.5 / 2.3 / 15 s at n = 512 / 1000 / 2000 here). MuJoCo's own
``add_body`` / ``add_geom`` / ``add_joint`` are not O(1) either: each one resets the spec's
tree lists (``mjCModel::ResetTreeLists``, measured with ``perf``), so every element added to
a spec of N bodies costs ≈ 20 ns · N.

:class:`PieceCopier` keeps both costs small. It reads the piece once — every attribute of its
bodies, joints, geoms, sites and actuators that differs from what a new element gets by
default — and writes those values into new elements of a small *staging* spec; every
``batch`` copies the staging spec is attached to the target in one ``MjSpec.attach``. Per
copy that is a constant amount of Python plus ``O(batch)`` inside MuJoCo, plus one attach
(``O(size of the target)``) per batch; :func:`default_batch` balances the two.

The MJCF file stays the one place an element is defined; nothing here knows what is in it.
The compiled model is the one ``attach_body`` gives: the same element order and values, and
names ``<name><i>/<element>`` (``tests/vehicles/test_piece.py`` compares every array and
name of the two models). The staging spec takes the piece's ``<compiler>`` settings, so a
piece's angles mean what they meant when it was attached directly.

What a piece may hold: nested bodies with joints, geoms and sites (any attribute values; no
mesh/material/height-field assets, ``<frame>``, camera, light or plugin) and actuators whose
targets are inside the piece; anything else is refused with a ``ValueError``.
"""
from __future__ import annotations

import math
from collections.abc import Iterable
from dataclasses import dataclass, field
from typing import Any

import mujoco
import numpy as np

#: attributes that are identity, bookkeeping or handled separately (never copied verbatim)
_SKIP = frozenset({"id", "name", "parent", "frame", "signature", "info", "classname", "compiler",
                   "childclass", "plugin", "userdata", "alt", "ialt", "target", "refsite",
                   "slidersite"})
#: actuator attributes naming elements of the piece (prefixed like ``attach_body`` does)
_NAMED_REFS = ("target", "refsite", "slidersite")
#: asset references a piece may not use (the copy would point at an asset the target lacks)
_ASSETS = ("material", "meshname", "hfieldname")
#: compiler settings that change what an element compiles to (copied to the staging spec)
_COMPILER_KEYS = ("degree", "eulerseq", "autolimits", "inertiafromgeom", "inertiagrouprange",
                  "boundmass", "boundinertia", "balanceinertia", "alignfree", "fitaabb")
#: body element lists copied, in the compiled order within a body
_KINDS = ("joints", "geoms", "sites")
_ADD = {"joints": "add_joint", "geoms": "add_geom", "sites": "add_site"}
#: what the piece may not hold (spec-level lists)
_UNSUPPORTED = ("sensors", "tendons", "equalities", "excludes", "pairs", "materials", "meshes",
                "textures", "hfields", "keys")

Values = tuple[tuple[str, Any], ...]


def default_batch(n: int) -> int:
    """Copies per staging spec: ≈ √(64 n) balances MuJoCo's per-add cost (∝ batch) against
    one attach per batch (∝ the target's size), measured in ``benchmarks/bench_world.py``."""
    return int(min(512, max(64, math.isqrt(64 * max(n, 1)))))


def _value(x: Any) -> Any:
    """A comparable, re-assignable copy of an attribute value."""
    if isinstance(x, np.ndarray):
        return x.copy()
    if isinstance(x, (bool, int, float, str)) or type(x).__module__ == "mujoco._enums":
        return x
    if hasattr(x, "__len__") and not isinstance(x, (bytes, dict)):  # MjCharVec, MjDoubleVec
        return list(x)
    return x


def _same(a: Any, b: Any) -> bool:
    if isinstance(a, np.ndarray) or isinstance(b, np.ndarray):
        a, b = np.asarray(a), np.asarray(b)
        nan_ok = a.dtype.kind == "f" and b.dtype.kind == "f"
        return a.shape == b.shape and bool(np.array_equal(a, b, equal_nan=nan_ok))
    return bool(a == b)


def _attributes(elem: Any) -> list[str]:
    """The attributes of a spec element that can be written (properties with a setter)."""
    cls = type(elem)
    out = []
    for name in dir(cls):
        prop = getattr(cls, name, None)
        if not name.startswith("_") and name not in _SKIP and isinstance(prop, property) \
                and prop.fset is not None:
            out.append(name)
    return out


def _diff(src: Any, probe: Any) -> Values:
    """(attribute, value) pairs where ``src`` differs from a fresh element ``probe``."""
    out = []
    for name in _attributes(src):
        v = _value(getattr(src, name))
        if not _same(v, _value(getattr(probe, name))):
            out.append((name, v))
    if len(src.userdata):
        out.append(("userdata", list(src.userdata)))
    return tuple(out)


def _orientation(src: Any) -> Values:
    """An ``alt`` orientation (euler, axis-angle, ...) in place of the plain quaternion."""
    alt = getattr(src, "alt", None)
    if alt is None or alt.type == mujoco.mjtOrientation.mjORIENTATION_QUAT:
        return ()
    return tuple((k, _value(getattr(alt, k))) for k in ("type", "axisangle", "xyaxes", "zaxis", "euler"))


def _check_elem(elem: Any, where: str) -> None:
    if getattr(elem, "frame", None) is not None:
        raise ValueError(f"{where}: elements inside a <frame> are not supported in a piece")
    plugin = getattr(elem, "plugin", None)
    if plugin is not None and getattr(plugin, "active", False):
        raise ValueError(f"{where}: plugins are not supported in a piece")
    for a in _ASSETS:
        if getattr(elem, a, ""):
            raise ValueError(f"{where}: {a} {getattr(elem, a)!r}: assets are not supported in a piece")


@dataclass
class _BodyPlan:
    """What to write into one copied body and, recursively, its child bodies."""

    name: str
    values: Values
    alt: Values
    children: dict[str, list[tuple[str, Values, Values]]]
    bodies: list["_BodyPlan"] = field(default_factory=list)


@dataclass
class PieceCopy:
    """One copy of the piece: its elements by the piece's own (unprefixed) names.

    The elements live in the staging spec until the copier's next :meth:`PieceCopier.flush`:
    change them right after :meth:`PieceCopier.add`, not later."""

    body: Any = None  # the copied root body
    bodies: dict[str, Any] = field(default_factory=dict)
    joints: dict[str, Any] = field(default_factory=dict)
    geoms: dict[str, Any] = field(default_factory=dict)
    sites: dict[str, Any] = field(default_factory=dict)
    actuators: dict[str, Any] = field(default_factory=dict)


class PieceCopier:
    """Copies of body ``body`` of ``piece`` (and the piece's actuators) into ``target``.

    ``add(i)`` makes copy ``i``, its elements named ``f"{name}{i}/{element}"`` as
    ``attach_body(…, f"{name}{i}/", "")`` names them, under the world body; :meth:`flush`
    (also called every ``batch`` copies) moves the pending copies into ``target``. Copies
    keep the order of the ``add`` calls.
    """

    def __init__(self, piece: mujoco.MjSpec, target: mujoco.MjSpec, body: str, name: str,
                 batch: int = 256):
        self.piece, self.target, self.name, self.batch = piece, target, name, max(1, int(batch))
        used = [k for k in _UNSUPPORTED if len(getattr(piece, k))]
        if used:
            raise ValueError(f"the piece holds {', '.join(used)}: PieceCopier copies bodies, joints, "
                             f"geoms, sites and actuators only")
        root = piece.body(body)
        if root is None:
            raise ValueError(f"the piece has no body named {body!r}")
        probe_spec = self._new_staging()
        wb = probe_spec.worldbody
        probes = {"body": wb.add_body(), "actuator": probe_spec.add_actuator()}
        probes.update({k: getattr(probes["body"], _ADD[k])() for k in _KINDS})
        self._plan = self._plan_body(root, probes)
        self._actuators = [self._plan_actuator(a, probes["actuator"]) for a in piece.actuators]
        self._staging: mujoco.MjSpec | None = None
        self._pending, self._first = 0, 0

    # ------------------------------------------------------------------ plans
    def _new_staging(self) -> mujoco.MjSpec:
        s = mujoco.MjSpec()
        for k in _COMPILER_KEYS:
            setattr(s.compiler, k, _value(getattr(self.piece.compiler, k)))
        return s

    def _plan_body(self, body: Any, probes: dict[str, Any]) -> _BodyPlan:
        where = f"body {body.name!r}"
        _check_elem(body, where)
        if len(body.frames) or len(body.cameras) or len(body.lights):
            raise ValueError(f"{where}: frames, cameras and lights are not supported in a piece")
        children = {}
        for kind in _KINDS:
            items = []
            for e in getattr(body, kind):
                _check_elem(e, f"{kind[:-1]} {e.name!r}")
                items.append((e.name, _diff(e, probes[kind]), _orientation(e)))
            children[kind] = items
        plan = _BodyPlan(body.name, _diff(body, probes["body"]), _orientation(body), children)
        plan.bodies = [self._plan_body(b, probes) for b in body.bodies]
        return plan

    def _plan_actuator(self, act: Any, probe: Any) -> tuple[str, Values, dict[str, str]]:
        _check_elem(act, f"actuator {act.name!r}")
        refs = {k: getattr(act, k) for k in _NAMED_REFS if getattr(act, k, "")}
        return act.name, _diff(act, probe), refs

    # ------------------------------------------------------------------ copies
    @staticmethod
    def _write(elem: Any, name: str, values: Iterable[tuple[str, Any]], alt: Values) -> None:
        if name:
            elem.name = name
        for k, v in values:
            setattr(elem, k, v)
        for k, v in alt:
            setattr(elem.alt, k, v)

    def _add_body(self, parent: Any, plan: _BodyPlan, prefix: str, out: PieceCopy) -> Any:
        b = parent.add_body()
        self._write(b, prefix + plan.name if plan.name else "", plan.values, plan.alt)
        out.bodies[plan.name] = b
        for kind in _KINDS:
            add = getattr(b, _ADD[kind])
            store = getattr(out, kind)
            for name, values, alt in plan.children[kind]:
                e = add()
                self._write(e, prefix + name if name else "", values, alt)
                store[name] = e
        for child in plan.bodies:
            self._add_body(b, child, prefix, out)
        return b

    def add(self, i: int) -> PieceCopy:
        """Copy ``i`` (named ``f"{name}{i}/…"``); see :class:`PieceCopy` for the handles."""
        if self._pending >= self.batch:
            self.flush()
        if self._staging is None:
            self._staging, self._first = self._new_staging(), i
        s, prefix = self._staging, f"{i}/"  # the copier's name is the attach prefix
        out = PieceCopy()
        out.body = self._add_body(s.worldbody, self._plan, prefix, out)
        for name, values, refs in self._actuators:
            a = s.add_actuator()
            self._write(a, prefix + name if name else "", values, ())
            for k, v in refs.items():
                setattr(a, k, prefix + v)
            out.actuators[name] = a
        self._pending += 1
        return out

    def flush(self) -> None:
        """Attach the pending copies to the target (the handles of :meth:`add` go stale)."""
        if self._staging is None or self._pending == 0:
            return
        self.target.attach(self._staging, prefix=self.name, frame=self.target.worldbody.add_frame())
        # attach names the staging spec's default class <name>main, the same for every batch;
        # give it the name attach_body gave the batch's first copy's, so to_xml() round-trips
        default = self.target.find_default(f"{self.name}main")
        if default is not None:
            default.name = f"{self.name}{self._first}/main"
        self._staging, self._pending = None, 0
