"""``maacc-mj``: the command line. Each sub-command lives in :mod:`maacc_mj.commands` as a
module with ``NAME``, ``HELP``, ``add_arguments(parser)`` and ``main(args) -> int``; they are
discovered, so adding a command touches no other file."""
from __future__ import annotations

import argparse
import importlib
import os
import pkgutil
import sys
import warnings

from . import __version__, commands


def _command_modules():
    mods = []
    for info in sorted(pkgutil.iter_modules(commands.__path__), key=lambda m: m.name):
        mod = importlib.import_module(f"{commands.__name__}.{info.name}")
        if hasattr(mod, "NAME") and hasattr(mod, "main"):
            mods.append(mod)
    return sorted(mods, key=lambda m: getattr(m, "ORDER", 50))


def build_parser() -> argparse.ArgumentParser:
    parser = argparse.ArgumentParser(prog="maacc-mj", description=(
        "Multi-agent area coverage control of surface vehicles in a harbour, with MuJoCo physics."))
    parser.add_argument("--version", action="version", version=f"maacc-mj {__version__}")
    sub = parser.add_subparsers(dest="command", required=True, metavar="COMMAND")
    for mod in _command_modules():
        p = sub.add_parser(mod.NAME, help=mod.HELP, description=getattr(mod, "DESCRIPTION", mod.HELP))
        mod.add_arguments(p)
        p.set_defaults(_main=mod.main)
    return parser


def _show_warning(message, category, filename, lineno, file=None, line=None) -> None:
    """Our warnings (:class:`~maacc_mj.schema.MaaccWarning`) as one line on stderr."""
    from .schema import MaaccWarning

    if issubclass(category, MaaccWarning):
        print(f"maacc-mj: warning: {message}", file=sys.stderr if file is None else file)
    else:
        warnings._showwarnmsg_impl(warnings.WarningMessage(message, category, filename, lineno, file, line))  # type: ignore[attr-defined]


def main(argv: list[str] | None = None) -> int:
    with warnings.catch_warnings():  # restores the warning machinery when a caller embeds us
        from .schema import MaaccWarning

        warnings.simplefilter("default", MaaccWarning)
        warnings.showwarning = _show_warning
        return _main(argv)


def _import_from_here(args: argparse.Namespace) -> None:
    """A ``module:Class`` controller typed on the command line (``--controller``,
    ``--controllers``, ``--set controller.name=``) is looked for in the current folder first,
    as ``python -m`` would: the current folder goes at the front of ``sys.path`` (the
    ``maacc-mj`` script's own path does not hold it). Names read from files do not do this."""
    named = [getattr(args, "controller", None) or "", getattr(args, "controllers", None) or ""]
    named += [o.split("=", 1)[1] for o in getattr(args, "overrides", None) or []
              if o.split("=", 1)[0].strip() == "controller.name" and "=" in o]
    if any(":" in str(n) for n in named):
        here = os.getcwd()
        if here not in sys.path and "" not in sys.path:
            sys.path.insert(0, here)


def _main(argv: list[str] | None) -> int:
    from .controllers.base import ControllerError, ControllerNotFound
    from .errors import RunError
    from .scenario import ScenarioError

    args = build_parser().parse_args(argv)
    _import_from_here(args)
    from .render.backend import INSTALL_HINT, VALID, RenderUnavailable

    gl = os.environ.get("MUJOCO_GL", "").strip().lower()
    if gl and gl not in VALID:  # `import mujoco` itself would fail with an obscure message
        print(f"maacc-mj: error: MUJOCO_GL={gl!r} is not a back-end MuJoCo knows; use one of "
              f"{', '.join(VALID)} (egl or osmesa on a headless machine), or unset it; if none is "
              f"available, {INSTALL_HINT}", file=sys.stderr)
        return 3
    try:
        return int(args._main(args) or 0)
    except (ScenarioError, ControllerError, ControllerNotFound, RunError) as exc:
        print(f"maacc-mj: error: {exc}", file=sys.stderr)
        return 2
    except ValueError as exc:
        print(f"maacc-mj: error: {exc}", file=sys.stderr)
        return 2
    except RenderUnavailable as exc:
        print(f"maacc-mj: error: {exc}", file=sys.stderr)
        return 3
    except BrokenPipeError:  # e.g. `maacc-mj list | head`
        sys.stderr.close()
        return 0
    except KeyboardInterrupt:
        print("maacc-mj: interrupted", file=sys.stderr)
        return 130


if __name__ == "__main__":  # pragma: no cover
    sys.exit(main())
