"""Rendering speed: frames per second of render + encode at 640×480, and the wall time of
``maacc-mj run thesis_one_target_linear --video``.

    python3 benchmarks/bench_render.py [--repeat 3] [--json out.json]

Prints a Markdown table (best of ``--repeat``) with the machine's CPU model. Stages:

- ``frame function``: :meth:`FrameRenderer.frame` alone (state, heat texture, overlays, render, text);
- ``render + MP4``: :func:`render_run` (frames rendered in the main thread, text + ffmpeg/x264
  encoding in a worker thread and the ffmpeg process), excluding model build and back-end probe;
- ``render + MP4 + GIF``: the same with ``gif=True``;
- ``maacc-mj run --video``: the whole command in a fresh process (simulate, tables, figures, video).
"""
from __future__ import annotations

import argparse
import json
import os
import platform
import subprocess
import sys
import tempfile
import time
from pathlib import Path


def cpu_model() -> str:
    try:
        for line in open("/proc/cpuinfo"):
            if line.startswith("model name"):
                return line.split(":", 1)[1].strip()
    except OSError:
        pass
    return platform.processor() or "?"


def main() -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--repeat", type=int, default=3)
    ap.add_argument("--json", default=None)
    args = ap.parse_args()

    from maacc_mj.render.backend import ensure_backend
    from maacc_mj.render.video import FrameRenderer, Recording, RenderOptions, frame_times, render_run
    from maacc_mj.runner import run
    from maacc_mj.scenario import load_scenario

    backend = ensure_backend()
    load0 = os.getloadavg()[0]
    tmp = Path(tempfile.mkdtemp(prefix="bench_render_"))
    sc = load_scenario("thesis_one_target_linear")
    run(sc, out_dir=tmp / "run", progress=False)
    rec = Recording.from_run_dir(tmp / "run")
    opts = RenderOptions.from_scenario(sc, width=640, height=480)
    times = frame_times(rec.duration, opts.frames_per_sim_second)
    nf = len(times)
    res: dict[str, float] = {}

    best = float("inf")
    with FrameRenderer(rec, opts) as fr:
        fr.frame(0.0)
        for _ in range(args.repeat):
            t0 = time.perf_counter()
            for t in times:
                fr.frame(float(t))
            best = min(best, time.perf_counter() - t0)
    res["frame function fps"] = nf / best

    for label, gif in (("render + MP4", False), ("render + MP4 + GIF", True)):
        best = float("inf")
        for _ in range(args.repeat):
            t0 = time.perf_counter()
            render_run(tmp / "run", out=tmp / "v.mp4", width=640, height=480, gif=gif)
            best = min(best, time.perf_counter() - t0)
        # setup (compile model, GL context, ffmpeg start) measured separately
        t0 = time.perf_counter()
        with FrameRenderer(rec, opts) as fr:
            pass
        setup = time.perf_counter() - t0
        res[f"{label} fps"] = nf / max(best - setup, 1e-9)
        res[f"{label} total s"] = best

    best = float("inf")
    for _ in range(args.repeat):
        out = tmp / "cli"
        t0 = time.perf_counter()
        subprocess.run([sys.executable, "-m", "maacc_mj.cli", "run", "thesis_one_target_linear", "--video",
                        "--quiet", "--out", str(out)], check=True, capture_output=True, env=dict(os.environ))
        best = min(best, time.perf_counter() - t0)
    res["maacc-mj run --video wall s"] = best

    print(f"CPU: {cpu_model()} ({os.cpu_count()} logical cores); back-end MUJOCO_GL={backend}; "
          f"{nf} frames of 640×480 (150 s at 2 frames per simulated second); best of {args.repeat}; "
          f"load average {load0:.2f} at start, {os.getloadavg()[0]:.2f} at end\n")
    print("| measurement | value |\n|---|---|")
    for k, v in res.items():
        print(f"| {k} | {v:.1f} |")
    if args.json:
        record = {"cpu": cpu_model(), "backend": backend, "frames": nf, "load": load0, **res}
        Path(args.json).write_text(json.dumps(record, indent=2))
    return 0


if __name__ == "__main__":
    sys.exit(main())
