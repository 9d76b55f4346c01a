"""``maacc-mj maneuver VEHICLE --thrust P,S``: an open-loop manoeuvre, the way hulls are characterised."""
from __future__ import annotations

import argparse
import math
import os
from pathlib import Path

NAME = "maneuver"
HELP = "open-loop manoeuvre of one vehicle (constant thrusts): steady surge, sway, yaw rate, turning radius"
ORDER = 60


#: the strongest current accepted (m/s): tidal races reach about 5 m/s
MAX_CURRENT = 10.0
#: beyond these a manoeuvre's result is an unstable integration, not a vehicle (m/s through
#: the water; rad/s)
PLAUSIBLE_SPEED = 20.0
PLAUSIBLE_YAW_RATE = 10.0
#: lower bounds of a physics step's cost (s) and upper bound of its memory (bytes: the log of
#: qpos, qvel, forces, thrusts and the derived series, with copies)
SECONDS_PER_STEP = 5e-6
BYTES_PER_STEP = 8 * 96


def _pair(text: str) -> tuple[float, float]:
    try:
        a, b = (float(x) for x in text.split(","))
    except ValueError:
        raise argparse.ArgumentTypeError(f"expected two numbers 'A,B', got {text!r}") from None
    if not (math.isfinite(a) and math.isfinite(b)):
        raise argparse.ArgumentTypeError(f"expected finite numbers, got {text!r}")
    return a, b


def add_arguments(p: argparse.ArgumentParser) -> None:
    p.add_argument("vehicle", help="vehicle model with thrusters (otter)")
    p.add_argument("--thrust", type=_pair, required=True, metavar="PORT,STARBOARD",
                   help="propeller thrusts in N, held from rest (e.g. 60,30)")
    p.add_argument("--duration", type=float, default=60.0, help="seconds (default 60)")
    p.add_argument("--current", type=_pair, default=(0.0, 0.0), metavar="VX,VY", help="water current, m/s")
    p.add_argument("--heading", type=float, default=0.0, help="initial heading, deg (counter-clockwise from +x)")
    p.add_argument("--physics-step", type=float, default=0.05, help="s (default 0.05, as the harbour scenarios)")
    p.add_argument("--out", default=None, help="folder for maneuver.csv, maneuver.npz and track.png")


def main(args: argparse.Namespace) -> int:
    from ..vehicles import get_vehicle, open_loop

    try:
        vcls = get_vehicle(args.vehicle)
    except KeyError as exc:
        raise ValueError(str(exc.args[0])) from None
    if "thrust" not in vcls.command_kinds:
        raise ValueError(f"vehicle {args.vehicle!r} has no thrusters (commands: {', '.join(vcls.command_kinds)})")
    import numpy as np

    check_options(args)
    out = check_out(Path(args.out)) if args.out else None   # before simulating
    from ..guards import PhysicsError

    try:
        mv = open_loop(args.vehicle, args.thrust, args.duration, args.current, heading=math.radians(args.heading),
                       physics_step=args.physics_step)
    except PhysicsError as exc:
        raise ValueError(f"maneuver: the simulation became unstable ({exc.warning}: {exc.detail.split(' (the ')[0]}); "
                         f"check --physics-step (now {args.physics_step:g} s), --current, --heading and "
                         f"--thrust") from None
    arrays = mv.as_arrays()
    bad = [k for k, a in arrays.items() if not np.isfinite(a).all()]
    if bad:
        raise ValueError(f"maneuver: the simulation produced non-finite {', '.join(bad)}; check --physics-step, "
                         f"--current, --heading and --thrust")
    speed = float(np.max(np.hypot(mv.surge, mv.sway))) - math.hypot(*args.current)
    yaw = float(np.max(np.abs(mv.yaw_rate)))
    if speed > PLAUSIBLE_SPEED or yaw > PLAUSIBLE_YAW_RATE:
        raise ValueError(f"maneuver: the simulation is unstable: it reached {speed:.3g} m/s through the water and "
                         f"{math.degrees(yaw):.3g} deg/s of yaw (a surface vehicle stays below {PLAUSIBLE_SPEED:g} m/s "
                         f"and {math.degrees(PLAUSIBLE_YAW_RATE):.0f} deg/s); lower --physics-step (now "
                         f"{args.physics_step:g} s), or check --current, --heading and --thrust")
    st = mv.steady()
    print(f"{args.vehicle}: thrust port {args.thrust[0]:g} N, starboard {args.thrust[1]:g} N, current "
          f"({args.current[0]:g}, {args.current[1]:g}) m/s, {args.duration:g} s")
    print(f"  steady (mean of the last 5 s): surge {st['surge']:.3f} m/s, sway {st['sway']:.3f} m/s, "
          f"yaw rate {st['yaw_rate_deg']:.2f} deg/s, turning radius "
          + ("inf (straight)" if math.isinf(st["turning_radius"]) else f"{st['turning_radius']:.2f} m"))
    print(f"  end: x {mv.x[-1]:.2f} m, y {mv.y[-1]:.2f} m, heading {math.degrees(mv.heading[-1]):.1f} deg")
    if out is not None:
        for path in write_maneuver(mv, out):
            print(f"  wrote {path}")
    return 0


def check_options(args: argparse.Namespace) -> None:
    """Every option in its range, and the run's cost within the budget — before simulating
    (ValueError naming the option)."""
    from ..budget import AVAILABLE_FRACTION, DEFAULT_MAX_TIME, available_memory

    for opt, v in (("--duration", args.duration), ("--physics-step", args.physics_step),
                   ("--heading", args.heading)):
        if not math.isfinite(v):
            raise ValueError(f"{opt} must be a finite number, got {v}")
    if args.duration <= 0:
        raise ValueError(f"--duration must be positive, got {args.duration:g}")
    if args.physics_step <= 0:
        raise ValueError(f"--physics-step must be positive, got {args.physics_step:g}")
    if abs(args.heading) > 360.0:
        raise ValueError(f"--heading must be in [-360, 360] deg, got {args.heading:g}")
    if math.hypot(*args.current) > MAX_CURRENT:
        raise ValueError(f"--current {args.current[0]:g},{args.current[1]:g} is {math.hypot(*args.current):.3g} m/s, "
                         f"faster than any real current (at most {MAX_CURRENT:g} m/s accepted)")
    if args.physics_step > args.duration:
        raise ValueError(f"--physics-step {args.physics_step:g} s is longer than --duration {args.duration:g} s")
    steps = args.duration / args.physics_step
    if abs(steps - round(steps)) > 1e-9 * max(1.0, steps):
        raise ValueError(f"--duration {args.duration:g} is not a whole number of physics steps of "
                         f"{args.physics_step:g} s (--physics-step)")
    avail = available_memory()
    need = steps * BYTES_PER_STEP
    if avail is not None and need > AVAILABLE_FRACTION * avail:
        raise ValueError(f"--duration {args.duration:g} s: {steps:.3g} physics steps would need about "
                         f"{need / 1e9:.3g} GB of memory, more than {AVAILABLE_FRACTION:.0%} of the "
                         f"{avail / 1e9:.3g} GB available; shorten --duration or raise --physics-step")
    if steps * SECONDS_PER_STEP > DEFAULT_MAX_TIME:
        raise ValueError(f"--duration {args.duration:g} s: {steps:.3g} physics steps would take at least "
                         f"{steps * SECONDS_PER_STEP / 3600:.3g} h (more than {DEFAULT_MAX_TIME / 3600:g} h); "
                         f"shorten --duration or raise --physics-step")


#: the files ``--out`` receives
OUT_FILES = ("maneuver.csv", "maneuver.npz", "track.png")


def check_out(out: Path) -> Path:
    """``--out`` can receive :data:`OUT_FILES` (an OutputError naming the path otherwise)."""
    from ..outputs import OutputError, check_out_file

    if os.path.lexists(out) and not out.is_dir():
        raise OutputError(out, "--out exists and is not a folder (maneuver writes "
                          f"{', '.join(OUT_FILES)} into a folder)")
    for name in OUT_FILES:
        check_out_file(out / name)
    return out


def write_maneuver(mv, out: Path) -> list[Path]:
    """maneuver.csv (every physics step), maneuver.npz and track.png (x–y track, heading marks)."""
    import io

    import numpy as np

    from ..outputs import atomic_write, write_npz

    out.mkdir(parents=True, exist_ok=True)
    arr = mv.as_arrays()
    cols = ["t", "x", "y", "heading", "surge", "sway", "yaw_rate"]
    buf = io.StringIO()
    buf.write(",".join(cols + ["thrust_port", "thrust_starboard"]) + "\n")
    np.savetxt(buf, np.column_stack([arr[c] for c in cols] + [arr["thrust"]]), delimiter=",", fmt="%.9g")
    csv = out / "maneuver.csv"
    atomic_write(csv, lambda fh: fh.write(buf.getvalue()))
    npz = out / "maneuver.npz"
    write_npz(npz, arr)
    return [csv, npz, _track_plot(mv, out / "track.png")]


def _track_plot(mv, path: Path) -> Path:
    import matplotlib

    matplotlib.use("Agg", force=False)
    import numpy as np
    from matplotlib.figure import Figure

    from ..render.plots import save_figure

    fig = Figure(figsize=(10, 4.2))
    ax, ax2 = fig.add_subplot(1, 2, 1), fig.add_subplot(1, 2, 2)
    ax.plot(mv.x, mv.y, color="tab:blue", lw=1.5)
    step = max(1, len(mv.t) // 20)
    ax.quiver(mv.x[::step], mv.y[::step], np.cos(mv.heading[::step]), np.sin(mv.heading[::step]),
              angles="xy", scale=25, width=0.004, color="k")
    ax.plot(mv.x[0], mv.y[0], "go", label="start")
    ax.set_aspect("equal", adjustable="datalim")
    ax.set_xlabel("x (m)")
    ax.set_ylabel("y (m)")
    ax.set_title(f"track: thrust {mv.thrust[0]:g} / {mv.thrust[1]:g} N (port / starboard)")
    ax.legend(loc="best")
    ax2.plot(mv.t, mv.surge, label="surge (m/s)")
    ax2.plot(mv.t, mv.sway, label="sway (m/s)")
    ax2.plot(mv.t, np.degrees(mv.yaw_rate) / 10, label="yaw rate (10 deg/s)")
    ax2.set_xlabel("t (s)")
    ax2.grid(alpha=0.3)
    ax2.legend(loc="best")
    fig.tight_layout()
    return save_figure(fig, path)
