"""``maacc-mj run SCENARIO``: one closed-loop run into its own results folder."""
from __future__ import annotations

import argparse
import sys
from pathlib import Path
from typing import Any

from . import add_act_timeout_argument, add_scenario_arguments, parse_overrides

NAME = "run"
HELP = "run a scenario closed loop and write summary.json, metrics.npz, tables (and figures, video)"
ORDER = 10


def add_arguments(p: argparse.ArgumentParser) -> None:
    p.add_argument("scenario", help="a scenario file, or the name of a bundled one (see `maacc-mj list`)")
    p.add_argument("--controller", default=None, help="registered name or module:Class (default: the scenario's)")
    p.add_argument("--allow-code", action="store_true",
                   help="trust the scenario file: let its [controller] name be module:Class code "
                        "(by default a file may name only registered controllers)")
    p.add_argument("--out", default=None,
                   help="results folder (default: runs/<scenario>-<controller>-s<seed>, then the --set "
                        "overrides, e.g. -controller.kp=0.5, or a hash of them when long)")
    p.add_argument("--force", action="store_true",
                   help="replace a results folder that holds a run of another scenario, override set or "
                        "controller (by default refused; rerunning the same run replaces it)")
    p.add_argument("--video", action="store_true", help="render video.mp4 off-screen (MUJOCO_GL=egl or osmesa)")
    p.add_argument("--no-figures", action="store_true", help="skip the matplotlib figures")
    add_scenario_arguments(p)
    add_act_timeout_argument(p)


#: the longest overrides suffix written out in a default folder name; longer ones are hashed
MAX_OVERRIDE_NAME = 48


def override_suffix(overrides: dict | None) -> str:
    """What ``--set`` changed, for a folder name: ``-controller.kp=0.5-sim.duration=30`` (sorted
    keys), or ``-set-<8 hex digits of its SHA-256>`` when that would be long; ``""`` without."""
    import hashlib
    import json

    if not overrides:
        return ""
    items = sorted(overrides.items())
    text = "-".join(f"{k}={json.dumps(v, separators=(',', ':')).strip(chr(34))}" for k, v in items)
    if len(text) <= MAX_OVERRIDE_NAME:
        return "-" + text
    digest = hashlib.sha256(json.dumps(items, sort_keys=True, default=str).encode()).hexdigest()[:8]
    return f"-set-{digest}"


def default_out(scenario, controller: str, seed: int, overrides: dict | None = None) -> Path:
    """``runs/<scenario>-<controller>-s<seed>[<overrides>]``: runs that differ by ``--set`` get
    folders of their own (:func:`override_suffix`), one folder name whatever the names hold."""
    from ..outputs import safe_component

    return Path("runs") / safe_component(f"{scenario.name}-{controller}-s{seed}{override_suffix(overrides)}")


def _differing_keys(a: Any, b: Any, prefix: str = "") -> list[str]:
    """The dotted keys (``sim.duration``, ``targets.0.start``) where two scenario dicts differ."""
    if isinstance(a, dict) and isinstance(b, dict):
        return [k for key in sorted(set(a) | set(b), key=str)
                for k in _differing_keys(a.get(key), b.get(key), f"{prefix}{key}.")]
    if isinstance(a, list) and isinstance(b, list) and len(a) == len(b) and any(isinstance(x, dict) for x in a):
        return [k for i, (x, y) in enumerate(zip(a, b)) for k in _differing_keys(x, y, f"{prefix}{i}.")]
    return [] if a == b else [prefix.rstrip(".")]


def _recorded_name(scenario, controller: str) -> str | None:
    """The name a run of ``controller`` records (a ``module:Class`` plug-in records its class's
    ``name``), or None when it cannot be resolved here (the run itself will say why)."""
    if ":" not in controller:
        return controller
    from ..runner import resolve_controller

    try:
        return resolve_controller(scenario, controller, None, trust_code=True)[1]
    except Exception:
        return None


def check_same_run(out: Path, scenario, controller: str) -> None:
    """Refuse (:class:`~maacc_mj.errors.OutputError`) to replace a results folder whose run was
    of another scenario definition (after overrides) or controller: that is a different
    study's result, and replacing it loses it. The same run again replaces it."""
    import json

    from ..outputs import OutputError

    f = Path(out) / "summary.json"
    try:
        old = json.loads(f.read_text(encoding="utf-8"))
    except (OSError, ValueError):
        return  # no finished run there (check_out_dir has judged the folder)
    new_def = json.loads(json.dumps(scenario.to_dict(), default=str))
    what = []
    if old.get("controller") not in (controller, _recorded_name(scenario, controller)):
        what.append(f"controller {old.get('controller')!r}, not {controller!r}")
    old_def = dict(old.get("scenario_definition") or {})
    if old_def and old_def != new_def:  # (a summary without one, from an old version: not judged)
        keys = _differing_keys(old_def, new_def)
        what.append(f"scenario {old.get('scenario')!r} with another {', '.join(keys[:4])}"
                    + (f" (and {len(keys) - 4} more)" if len(keys) > 4 else ""))
    if what:
        raise OutputError(Path(out), f"holds a run of {'; '.join(what)}; give another --out, or --force "
                                     f"to replace it")


def _writer(module: str, func: str, what: str, scenario, wrote: list[Path]):
    """An extra writer for :func:`maacc_mj.outputs.write_run` that draws ``what`` into the folder
    being written (before its summary.json), or None with a note if this version lacks it."""
    import importlib

    try:
        fn = getattr(importlib.import_module(module), func)
    except (ImportError, AttributeError):
        print(f"  ({what}: not available in this version)", file=sys.stderr)
        return None

    def write(folder: Path, summary: dict, metrics: dict) -> None:
        for path in fn(folder, scenario=scenario, run=(summary, metrics)) or []:
            wrote.append(Path(path).relative_to(folder))

    return write


def _figures(worker) -> tuple:
    """Two extra writers around the others: the first hands the folder being written to the
    :class:`~maacc_mj.render.background.FigureWorker` (which draws while the video renders), the
    second waits for the figures (so they are in the folder before its summary.json)."""
    wrote: list[Path] = []

    def submit(folder: Path, summary: dict, metrics: dict) -> None:
        worker.submit(folder, summary, metrics)

    def collect(folder: Path, summary: dict, metrics: dict) -> None:
        for path in worker.result():
            wrote.append(Path(path).relative_to(folder))

    return submit, collect, wrote


def main(args: argparse.Namespace) -> int:
    figures = None
    if not args.no_figures:  # fork first: the child imports matplotlib while this process
        from ..render.background import FigureWorker  # imports MuJoCo and simulates

        figures = FigureWorker()
    try:
        return _main(args, figures)
    finally:
        if figures is not None:
            figures.cancel()  # a no-op once the figures were collected


def _main(args: argparse.Namespace, figures) -> int:
    from ..outputs import check_out_dir
    from ..runner import run
    from ..scenario import load_scenario

    if args.video:  # fail before simulating, not after
        from ..render.backend import ensure_backend

        ensure_backend()
    overrides = parse_overrides(args.overrides)
    scenario = load_scenario(args.scenario, overrides)
    if figures is not None:  # the figures' axes, labels and ticks laid out while this process simulates
        figures.prepare(scenario)
    seed = scenario.sim.seed if args.seed is None else args.seed
    # a controller typed on this command line (--controller, --set controller.name=) is the
    # user's own choice and may be module:Class; one read from the file must be registered
    chosen = args.controller or (str(overrides["controller.name"]) if "controller.name" in overrides else None)
    cname = chosen or scenario.controller.name
    out = Path(args.out) if args.out else default_out(scenario, cname.replace(":", "."), seed, overrides)
    check_out_dir(out)
    if not args.force:
        check_same_run(out, scenario, cname)
    if args.video:
        from ..render.backend import check_image_size
        from ..render.video import RenderOptions

        opts = RenderOptions.from_scenario(scenario)
        check_image_size(opts.width, opts.height)
    wrote: list[Path] = []
    writers = []
    collect = None
    wrote_figures: list[Path] = []
    if figures is not None:
        submit, collect, wrote_figures = _figures(figures)
        writers.append(submit)
    if args.video:
        writers.append(_writer("maacc_mj.render.video", "render_run", "video", scenario, wrote))
    if collect is not None:
        writers.append(collect)
    explicit = {k.split(".", 1)[1]: v for k, v in overrides.items()
                if k.startswith("controller.") and k != "controller.name"}
    result = run(scenario, chosen, params=explicit if args.controller else None, seed=seed,
                 out_dir=out, progress=False if args.quiet else None,
                 extra_writers=[w for w in writers if w is not None], trust_code=args.allow_code,
                 act_timeout=args.act_timeout)
    s = result.summary
    boat = s.get("boat") or {}
    thrust = (f" (thrust energy {boat['team_thrust_energy']:.4g} J)" if "team_thrust_energy" in boat else "")
    print(f"{s['scenario']} / {s['controller']} (seed {seed}): team energy {s['team_energy']:.4f} m²/s{thrust}, "
          f"final max error {s['final_max_error']:.2e} m, H_norm(T) {s['H_norm_final']:.4f}, "
          f"{result.wall_time:.2f} s wall")
    eff = s.get("effects")
    if eff:  # faults, comms, estimation: the truth next to what the agents believed
        loss = eff.get("coverage_loss")
        print(f"  [{eff['mode']}] true H_norm(T) {eff['H_norm_true_final']:.4f}, true max error "
              f"{eff['true_final_max_error']:.2e} m, alive {sum(s['alive'])}/{len(s['alive'])}"
              + (f", coverage loss {loss:.4g} s vs {eff['reference']}" if loss is not None else ""))
    for path in wrote_figures + wrote:
        print(f"  wrote {out / path}")
    print(f"  results in {out}/")
    return 0
