"""Declarative scenario keys: every spec dataclass declares its keys, defaults and checks once.

A field made with :func:`key` carries a :class:`Key` in its metadata; :func:`read_spec` reads a
TOML table into that dataclass through a :class:`TableReader`, which names the file, the key
and the reason in every :class:`ScenarioError`. Adding a section (``[comms]``), a vehicle's
keys or a target path kind is one dataclass: its fields are its keys, its field defaults are
the defaults (there is no second copy in a parser).
"""
from __future__ import annotations

import dataclasses
import difflib
import math
from collections.abc import Iterable, Mapping
from dataclasses import MISSING, dataclass
from typing import Any

KINDS = ("number", "integer", "string", "boolean", "point", "points", "number_or_none")


class ScenarioError(ValueError):
    """A scenario file (or an override) is invalid. ``str(err)`` names file, key and reason.

    Validation reports every problem it finds in one pass: :meth:`combine` makes one error
    of several, whose :attr:`errors` lists them all (each with its own ``source``, ``key``,
    ``reason``) and whose message has one line per problem; its own ``source``/``key``/
    ``reason`` are the first problem's. A single problem's :attr:`errors` is ``[self]``.
    """

    def __init__(self, source: str, key: str, reason: str,
                 errors: "Iterable[ScenarioError] | None" = None):
        self.source, self.key, self.reason = source, key, reason
        subs = tuple(errors or ())
        self._errors = subs if len(subs) > 1 else ()
        super().__init__(self._message())

    def _message(self) -> str:
        if not self._errors:
            return f"{self.source}: {self.key}: {self.reason}"
        lines = [f"{self.source}: {len(self._errors)} problems:"]
        for e in self._errors:
            where = e.key if e.source == self.source else f"{e.source}: {e.key}"
            lines.append(f"  {where}: {e.reason}")
        return "\n".join(lines)

    @property
    def errors(self) -> "list[ScenarioError]":
        """Every problem this error carries (``[self]`` for a single one)."""
        return list(self._errors) if self._errors else [self]

    @classmethod
    def combine(cls, errors: "Iterable[ScenarioError]") -> "ScenarioError":
        """One error for several (flattened, duplicates dropped); the only one if just one."""
        flat: list[ScenarioError] = []
        seen: set[tuple[str, str, str]] = set()
        for e in errors:
            for sub in e.errors:
                ident = (sub.source, sub.key, sub.reason)
                if ident not in seen:
                    seen.add(ident)
                    flat.append(sub)
        if not flat:
            raise ValueError("combine() needs at least one error")
        if len(flat) == 1:
            return flat[0]
        first = flat[0]
        return ScenarioError(first.source, first.key, first.reason, errors=flat)

    def __reduce__(self):  # crosses process boundaries intact (sweeps), with every problem
        return (type(self), (self.source, self.key, self.reason, self._errors or None))


class Problems:
    """Collects :class:`ScenarioError` s so that one validation pass reports them all.

    ``problems.call(fn, ...)`` runs ``fn`` and returns its result, or records its error(s)
    and returns None; :meth:`raise_if_any` raises one :meth:`ScenarioError.combine` d error.
    """

    def __init__(self) -> None:
        self.errors: list[ScenarioError] = []

    def add(self, exc: ScenarioError) -> None:
        self.errors.extend(exc.errors)

    def call(self, fn: Any, *args: Any, **kwargs: Any) -> Any:
        try:
            return fn(*args, **kwargs)
        except ScenarioError as exc:
            self.add(exc)
            return None

    def __bool__(self) -> bool:
        return bool(self.errors)

    def raise_if_any(self) -> None:
        if self.errors:
            raise ScenarioError.combine(self.errors)


class MaaccWarning(UserWarning):
    """Base of this package's warnings (the command line prints them as one line each)."""


class ScenarioWarning(MaaccWarning):
    """A valid scenario that probably does not do what was meant (e.g. a target far outside Ω)."""


@dataclass(frozen=True)
class Key:
    """How one TOML key is read and checked."""

    kind: str
    toml: str | None = None        # the TOML name when it differs from the field's
    positive: bool = False         # numbers (and each component of a point) > 0
    nonneg: bool = False           # numbers ≥ 0
    choices: tuple[str, ...] = ()  # strings
    nonempty: bool = False         # points: at least one
    doc: str = ""
    maximum: float | None = None   # numbers: |v| ≤ maximum (a validated range)
    smallest: float | None = None  # numbers: v = 0 or |v| ≥ smallest

    def __post_init__(self) -> None:
        if self.kind not in KINDS:
            raise ValueError(f"unknown key kind {self.kind!r}")


def key(kind: str, default: Any = MISSING, **checks: Any) -> Any:
    """A dataclass field that is a scenario key (no default: required)."""
    meta = {"key": Key(kind, **checks)}
    if isinstance(default, (list, dict)):
        raise TypeError("defaults must be immutable (tuples)")
    return dataclasses.field(default=default, metadata=meta)


def spec_keys(cls: type) -> dict[str, tuple[dataclasses.Field, Key]]:
    """TOML name → (field, Key) for every key field of a spec dataclass."""
    out = {}
    for f in dataclasses.fields(cls):
        k = f.metadata.get("key")
        if k is not None:
            out[k.toml or f.name] = (f, k)
    return out


def close_match(word: str, options: Iterable[str]) -> str | None:
    m = difflib.get_close_matches(word, sorted(options), n=1, cutoff=0.6)
    return m[0] if m else None


class TableReader:
    """Typed access to one TOML table of one source file; errors name file and dotted key."""

    def __init__(self, source: str, prefix: str, table: Any):
        self.source, self.prefix = source, prefix
        if not isinstance(table, Mapping):
            raise ScenarioError(source, prefix or "<top>", f"must be a table, got {type(table).__name__}")
        self.table = table

    def key(self, k: str) -> str:
        return f"{self.prefix}.{k}" if self.prefix else k

    def err(self, k: str, reason: str) -> ScenarioError:
        return ScenarioError(self.source, self.key(k), reason)

    def check_keys(self, allowed: Iterable[str]) -> None:
        """Every unknown key is an error (all of them reported at once)."""
        allowed = set(allowed)
        problems = Problems()
        for k in self.table:
            if k not in allowed:
                hint = close_match(k, allowed)
                problems.add(self.err(k, "unknown key" + (f" (did you mean '{hint}'?)" if hint else "")
                                      + f"; allowed: {', '.join(sorted(allowed))}"))
        problems.raise_if_any()

    def has(self, k: str) -> bool:
        return k in self.table

    # -------------------------------------------------------------- typed reads
    def number(self, k: str, default: float | None = None, *, positive: bool = False,
               nonneg: bool = False, required: bool = False) -> float | None:
        if k not in self.table:
            if required:
                raise self.err(k, "is required")
            return default
        v = self.table[k]
        if isinstance(v, bool) or not isinstance(v, (int, float)):
            raise self.err(k, f"must be a number, got {type(v).__name__} {v!r}")
        v = float(v)
        if not math.isfinite(v):
            raise self.err(k, f"must be finite, got {v}")
        if positive and v <= 0:
            raise self.err(k, f"must be positive, got {v}")
        if nonneg and v < 0:
            raise self.err(k, f"must be non-negative, got {v}")
        return v

    def integer(self, k: str, default: int | None = None, *, positive: bool = False,
                nonneg: bool = False) -> int:
        if k not in self.table:
            if default is None:
                raise self.err(k, "is required")
            return default
        v = self.table[k]
        if isinstance(v, bool) or not isinstance(v, int):
            raise self.err(k, f"must be an integer, got {type(v).__name__} {v!r}")
        if positive and v <= 0:
            raise self.err(k, f"must be a positive integer, got {v}")
        if nonneg and v < 0:
            raise self.err(k, f"must be a non-negative integer, got {v}")
        return int(v)

    def string(self, k: str, default: str | None = None, choices: tuple[str, ...] = ()) -> str:
        if k not in self.table:
            if default is None:
                raise self.err(k, "is required")
            return default
        v = self.table[k]
        if not isinstance(v, str):
            raise self.err(k, f"must be a string, got {type(v).__name__} {v!r}")
        if choices and v not in choices:
            raise self.err(k, f"must be one of {', '.join(choices)}; got {v!r}")
        return v

    def boolean(self, k: str, default: bool | None = None) -> bool:
        if k not in self.table:
            if default is None:
                raise self.err(k, "is required")
            return default
        v = self.table[k]
        if not isinstance(v, bool):
            raise self.err(k, f"must be true or false, got {v!r}")
        return v

    def point(self, k: str, value: Any = None, label: str | None = None) -> tuple[float, float]:
        v = self.table.get(k) if value is None else value
        where = label or k
        if (not isinstance(v, (list, tuple)) or len(v) != 2
                or any(isinstance(x, bool) or not isinstance(x, (int, float)) for x in v)):
            raise self.err(where, f"must be a pair of numbers [x, y], got {v!r}")
        x, y = float(v[0]), float(v[1])
        if not (math.isfinite(x) and math.isfinite(y)):
            raise self.err(where, f"must be finite, got {v!r}")
        return x, y

    def points(self, k: str, required: bool = True) -> tuple[tuple[float, float], ...]:
        if k not in self.table:
            if required:
                raise self.err(k, "is required")
            return ()
        v = self.table[k]
        if not isinstance(v, list):
            raise self.err(k, f"must be a list of [x, y] pairs, got {type(v).__name__}")
        return tuple(self.point(k, p, label=f"{k}[{i}]") for i, p in enumerate(v))

    def check_range(self, name: str, v: float, k: Key) -> None:
        """A number's validated range (:attr:`Key.maximum`, :attr:`Key.smallest`)."""
        if k.maximum is not None and abs(v) > k.maximum:
            sign = "" if (k.positive or k.nonneg) else "in absolute value "
            raise self.err(name, f"must be at most {k.maximum:g} {sign}(its validated range), got {v:g}"
                           + (f" ({k.doc})" if k.doc else ""))
        if k.smallest is not None and v != 0 and abs(v) < k.smallest:
            raise self.err(name, f"must be {'0 or ' if not k.positive else ''}at least {k.smallest:g} "
                           f"(its validated range), got {v:g}" + (f" ({k.doc})" if k.doc else ""))

    # -------------------------------------------------------------- declared keys
    def read_key(self, name: str, f: dataclasses.Field, k: Key) -> Any:
        """One declared key's value (the field's default when absent)."""
        required = f.default is MISSING
        default: Any = None if required else f.default
        if k.kind in ("number", "number_or_none"):
            v = self.number(name, default if k.kind == "number" else None, positive=k.positive,
                            nonneg=k.nonneg, required=required and k.kind == "number")
            if v is not None and self.has(name):
                self.check_range(name, v, k)
            return v
        if k.kind == "integer":
            return self.integer(name, default, positive=k.positive, nonneg=k.nonneg)
        if k.kind == "string":
            return self.string(name, default, k.choices)
        if k.kind == "boolean":
            return self.boolean(name, default)
        if k.kind == "point":
            if not self.has(name):
                if required:
                    raise self.err(name, "is required")
                return default
            p = self.point(name)
            if k.positive and (p[0] <= 0 or p[1] <= 0):
                raise self.err(name, f"both components must be positive, got {list(p)}")
            return p
        pts = self.points(name, required=required or k.nonempty)
        if k.nonempty and not pts:
            raise self.err(name, "needs at least one point")
        return pts if self.has(name) else default


def read_spec(reader: TableReader, cls: type, *, skip: Iterable[str] = (), **fixed: Any) -> Any:
    """Build the spec dataclass ``cls`` from the reader's table: every declared key read and
    checked (defaults from the dataclass), ``fixed`` fields given by the caller, keys named in
    ``skip`` left to the caller. Does not reject unknown keys (see :meth:`check_keys`)."""
    skip = set(skip)
    values = dict(fixed)
    problems = Problems()  # every bad key of the table, not only the first
    for name, (f, k) in spec_keys(cls).items():
        if name in skip or f.name in values:
            continue
        values[f.name] = problems.call(reader.read_key, name, f, k)
    problems.raise_if_any()
    return cls(**values)


def defaults_of(cls: type) -> dict[str, Any]:
    """TOML name → default of every optional key of a spec dataclass (for docs and tests)."""
    return {name: f.default for name, (f, k) in spec_keys(cls).items() if f.default is not MISSING}


def read_section(source: str, raw: Mapping[str, Any], name: str, cls: type, *,
                 optional: bool = False, allowed: Any = None, **fixed: Any) -> Any:
    """The ``[name]`` table of ``raw`` as the spec dataclass ``cls``: unknown keys and bad
    values all reported together (one :class:`ScenarioError` listing them). A missing table
    gives the dataclass's defaults, or None when ``optional``."""
    if optional and name not in raw:
        return None
    r = TableReader(source, name, raw.get(name, {}))
    problems = Problems()
    problems.call(r.check_keys, spec_keys(cls) if allowed is None else allowed)
    spec = problems.call(read_spec, r, cls, **fixed)
    problems.raise_if_any()
    return spec


def read_toml_file(path: Any, source: str, kind: str = "scenario",
                   missing: str = "no such file") -> dict[str, Any]:
    """The TOML table of the file ``path`` (anything with ``open("rb")``: a path or a bundled
    resource), or a :class:`ScenarioError` naming ``source`` and what is wrong: ``missing``
    when there is no such file, a folder, bytes that are not UTF-8, unreadable, bad TOML."""
    import tomllib

    try:
        with path.open("rb") as fh:
            return tomllib.load(fh)
    except FileNotFoundError:
        raise ScenarioError(source, "<file>", missing) from None
    except IsADirectoryError:
        raise ScenarioError(source, "<file>", f"is a folder, not a {kind} file") from None
    except UnicodeDecodeError as exc:  # TOML is UTF-8 text
        raise ScenarioError(source, "<file>", f"not a text file: byte {exc.object[exc.start]:#04x} at offset "
                            f"{exc.start} is not UTF-8 (a {kind} is a UTF-8 TOML file)") from None
    except OSError as exc:
        raise ScenarioError(source, "<file>", f"cannot be read: {exc.strerror or exc}") from None
    except tomllib.TOMLDecodeError as exc:
        raise ScenarioError(source, "<syntax>", f"not valid TOML: {exc}") from None
