"""The package's import graph has no cycles between modules (issue 8).

The graph is read statically with :mod:`ast` from every module of ``maacc_mj`` — every
``import`` / ``from … import`` statement anywhere in a file, including the function-local
("lazy") ones, because a lazy import only hides a cycle from the interpreter, not from the
design. An edge goes from the importing module to the module named: ``from .x import y`` points
at ``x.y`` when ``y`` is a submodule and at ``x`` otherwise. A package is not made to depend on
its own submodules' parents implicitly (``a/__init__`` importing ``a.b`` is the normal shape of
a package; ``a.b`` importing from ``a`` back is what closes a cycle, and that is an explicit
statement the graph sees). Dynamic imports (``importlib.import_module``) are not seen, nor
are imports under ``if TYPE_CHECKING:``, which exist only for the type checker.
"""
from __future__ import annotations

import ast
from pathlib import Path

import maacc_mj

PACKAGE = "maacc_mj"
ROOT = Path(maacc_mj.__file__).resolve().parent

# Import cycles allowed to exist (none). Each entry would be one strongly connected component
# of the graph: the test fails on any cycle not listed here, and on any entry that no longer exists.
KNOWN_CYCLES: set[frozenset[str]] = set()


def _runtime_nodes(tree: ast.AST):
    """Every node except those inside ``if TYPE_CHECKING:`` blocks."""
    stack = [tree]
    while stack:
        node = stack.pop()
        if isinstance(node, ast.If) and "TYPE_CHECKING" in ast.unparse(node.test):
            stack.extend(node.orelse)
            continue
        yield node
        stack.extend(ast.iter_child_nodes(node))


def _module_name(path: Path) -> str:
    parts = list(path.relative_to(ROOT.parent).with_suffix("").parts)
    if parts[-1] == "__init__":
        parts.pop()
    return ".".join(parts)


def _modules() -> dict[str, Path]:
    return {_module_name(p): p for p in sorted(ROOT.rglob("*.py"))}


def _resolve(importer: str, is_package: bool, node: ast.ImportFrom) -> str:
    """The absolute module ``from <node.module> import …`` names, seen from ``importer``."""
    if node.level == 0:
        return node.module or ""
    base = importer.split(".")
    if not is_package:
        base = base[:-1]
    base = base[: len(base) - (node.level - 1)]
    return ".".join(base + ([node.module] if node.module else []))


def import_graph() -> dict[str, set[str]]:
    """module → the modules of the package it imports (anywhere in its source)."""
    mods = _modules()
    graph: dict[str, set[str]] = {m: set() for m in mods}
    for mod, path in mods.items():
        is_pkg = path.name == "__init__.py"
        for node in _runtime_nodes(ast.parse(path.read_text(), filename=str(path))):
            targets: list[str] = []
            if isinstance(node, ast.Import):
                targets = [a.name for a in node.names]
            elif isinstance(node, ast.ImportFrom):
                src = _resolve(mod, is_pkg, node)
                for a in node.names:
                    sub = f"{src}.{a.name}"
                    targets.append(sub if sub in mods else src)
            for t in targets:
                # `import a.b.c` names a.b.c; keep the longest prefix that is a module of ours
                while t and t not in mods:
                    t = t.rpartition(".")[0]
                if t and t != mod and t.split(".")[0] == PACKAGE:
                    graph[mod].add(t)
    return graph


def cycles(graph: dict[str, set[str]]) -> set[frozenset[str]]:
    """Strongly connected components with more than one module (Tarjan, iterative)."""
    index: dict[str, int] = {}
    low: dict[str, int] = {}
    on_stack: set[str] = set()
    stack: list[str] = []
    out: set[frozenset[str]] = set()
    counter = 0
    for root in sorted(graph):
        if root in index:
            continue
        work = [(root, iter(sorted(graph[root])))]
        index[root] = low[root] = counter
        counter += 1
        stack.append(root)
        on_stack.add(root)
        while work:
            v, it = work[-1]
            for w in it:
                if w not in index:
                    index[w] = low[w] = counter
                    counter += 1
                    stack.append(w)
                    on_stack.add(w)
                    work.append((w, iter(sorted(graph[w]))))
                    break
                if w in on_stack:
                    low[v] = min(low[v], index[w])
            else:
                work.pop()
                if work:
                    low[work[-1][0]] = min(low[work[-1][0]], low[v])
                if low[v] == index[v]:
                    comp = set()
                    while True:
                        w = stack.pop()
                        on_stack.discard(w)
                        comp.add(w)
                        if w == v:
                            break
                    if len(comp) > 1:
                        out.add(frozenset(comp))
    return out


def _describe(comp: frozenset[str], graph: dict[str, set[str]]) -> str:
    edges = sorted(f"{a} -> {b}" for a in comp for b in graph[a] if b in comp)
    return "{" + ", ".join(sorted(comp)) + "} via " + "; ".join(edges)


def test_graph_sees_the_package():
    g = import_graph()
    assert "maacc_mj.runner" in g and "maacc_mj.outputs" in g and "maacc_mj.envs.gym_env" in g
    # module-level and function-local imports are both edges
    assert "maacc_mj.metrics" in g["maacc_mj.reports"]
    assert "maacc_mj.outputs" in g["maacc_mj.runner"]  # imported inside run()


def test_cycle_finder_on_a_toy_graph():
    g = {"a": {"b"}, "b": {"c"}, "c": {"a"}, "d": {"a", "e"}, "e": {"d"}, "f": set()}
    assert cycles(g) == {frozenset("abc"), frozenset("de")}


def test_no_new_import_cycles():
    g = import_graph()
    new = cycles(g) - KNOWN_CYCLES
    assert not new, "import cycles between modules of maacc_mj:\n" + "\n".join(
        _describe(c, g) for c in sorted(new, key=sorted))


def test_known_cycles_still_exist():
    """An entry of KNOWN_CYCLES that has been broken must leave the list."""
    stale = KNOWN_CYCLES - cycles(import_graph())
    assert not stale, ("no longer cycles — remove them from KNOWN_CYCLES: "
                       + "; ".join(str(sorted(c)) for c in stale))


def test_geometry_learners_and_cvt_controllers_never_import_mujoco() -> None:
    """The pure parts stay pure: importing them (and the scenario schema) in a fresh process
    leaves MuJoCo unimported."""
    import subprocess
    import sys

    mods = ["maacc_mj", "maacc_mj.partition", "maacc_mj.geometry", "maacc_mj.voronoi", "maacc_mj.density",
            "maacc_mj.learning", "maacc_mj.learning.pi", "maacc_mj.learning.hdp",
            "maacc_mj.controllers.lloyd", "maacc_mj.controllers.cortes", "maacc_mj.controllers.tvd",
            "maacc_mj.controllers.learned", "maacc_mj.scenario", "maacc_mj.palette"]
    code = ("import importlib, sys\n"
            f"for m in {mods!r}: importlib.import_module(m)\n"
            "bad = sorted(k for k in sys.modules if k == 'mujoco' or k.startswith('mujoco.'))\n"
            "print(','.join(bad))")
    out = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True, timeout=120)
    assert out.returncode == 0, out.stderr
    assert out.stdout.strip() == "", f"MuJoCo was imported by the pure modules: {out.stdout.strip()}"


def test_public_api_is_listed() -> None:
    import maacc_mj as mm

    names = set(dir(mm))
    for want in ("Controller", "BaseController", "Observation", "ControllerContext", "LocalView",
                 "ClosedLoop", "run", "load_scenario", "compute_coverage", "Scenario"):
        assert want in names
        assert getattr(mm, want) is not None
