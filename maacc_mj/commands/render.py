"""``maacc-mj render RUN_DIR``: re-render a finished run's video from its recorded states.

No simulation: the frames come from ``metrics.npz``'s ``trace_qpos``/``trace_targets``
through the same frame function ``maacc-mj run --video`` uses (:mod:`maacc_mj.render.video`),
so at the same options the frames are identical; change the resolution, speed or view freely.
"""
from __future__ import annotations

import argparse
import sys
from pathlib import Path

NAME = "render"
HELP = "re-render a finished run's video (MP4, optionally GIF) from its recorded states"
ORDER = 30


def add_arguments(p: argparse.ArgumentParser) -> None:
    p.add_argument("run_dir", metavar="RUN_DIR", help="a finished run folder (with summary.json)")
    p.add_argument("--width", type=int, default=None, help="image width in pixels (default: scenario's [render])")
    p.add_argument("--height", type=int, default=None, help="image height in pixels")
    p.add_argument("--fps", type=int, default=None, help="output frames per second")
    p.add_argument("--frames-per-sim-second", type=float, default=None,
                   help="frames per simulated second (time-lapse: video speed = fps / this)")
    p.add_argument("--camera", choices=("top", "oblique"), default=None, help="view")
    p.add_argument("--gif", action="store_true", default=None, help="also write a GIF next to the MP4")
    p.add_argument("--trail-seconds", type=float, default=None, help="length of the agents' trails")
    p.add_argument("--believed-cells", action="store_true", default=None,
                   help="runs with faults/comms: draw each agent's own (believed) cell too")
    p.add_argument("--no-safety-radii", dest="safety_radii", action="store_false", default=None,
                   help="runs with the safety layer: do not draw the vehicles' safety radii")
    p.add_argument("--out", default=None, metavar="FILE",
                   help="the MP4 to write (default: RUN_DIR/video.mp4 if the run has none, else beside it: "
                        "RUN_DIR/video-<options>.mp4, e.g. video-1280x960-oblique.mp4)")
    p.add_argument("--overwrite", action="store_true", help="write RUN_DIR/video.mp4 even if the run has one")
    p.add_argument("--quiet", action="store_true", help="no progress bar")


def default_video(run_dir: str | Path, args: argparse.Namespace) -> Path:
    """Where ``render`` writes without ``--out``: the run's ``video.mp4`` when it has none (or
    with ``--overwrite``), else a file beside it named by the options that differ
    (``video-1280x960-oblique.mp4``; ``video-render.mp4`` without any), so the run's own video
    is never replaced by accident."""
    d = Path(run_dir)
    if args.overwrite or not (d / "video.mp4").exists():
        return d / "video.mp4"
    parts = []
    if args.width is not None or args.height is not None:
        parts.append(f"{args.width or 'w'}x{args.height or 'h'}")
    for name, value in (("camera", args.camera), ("fps", args.fps), ("fpss", args.frames_per_sim_second),
                        ("trail", args.trail_seconds)):
        if value is not None:
            parts.append(str(value) if name == "camera" else f"{name}{value:g}")
    if args.believed_cells:
        parts.append("believed")
    return d / f"video-{'-'.join(parts) or 'render'}.mp4"


def main(args: argparse.Namespace) -> int:
    from ..outputs import check_out_file, load_run
    from ..render.backend import RenderUnavailable, ensure_backend

    run = load_run(args.run_dir)  # a missing, incomplete or damaged folder: one line, before GL
    out = Path(args.out) if args.out is not None else default_video(args.run_dir, args)
    check_out_file(out)
    try:
        ensure_backend()  # before anything imports mujoco's GL context
    except RenderUnavailable as exc:
        print(f"maacc-mj render: error: {exc}", file=sys.stderr)
        return 3
    from ..render.video import render_run

    paths = render_run(args.run_dir, out=out, width=args.width, height=args.height, fps=args.fps,
                       frames_per_sim_second=args.frames_per_sim_second, camera=args.camera,
                       gif=args.gif, trail_seconds=args.trail_seconds, believed_cells=args.believed_cells,
                       safety_radii=args.safety_radii, progress=not args.quiet and sys.stderr.isatty(), run=run)
    for p in paths:
        print(f"  wrote {p}")
    return 0
