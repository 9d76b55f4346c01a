"""The figure panel of a run with faults, communication or estimation (``figures/effects.png``).

Six panels from ``metrics.npz`` (keys written by :mod:`maacc_mj.effects`):

1. normalized coverage: achieved (H of the true partition of the live agents), believed (what
   the agents' own cells add up to), the reference run and the survivors' optimum; faults marked;
2. the largest true centroid error ‖c̃_i − p_i‖ of the live agents next to the believed one;
3. messages per control instant (delivered, dropped, out of range) and the mean age of the
   agents' information — or, without a radio, the number of live agents;
4. the target estimate's error with its 2σ radius (largest eigenvalue of the position covariance);
5. the filter's NEES along the run and, with ``consistency_runs``, the Monte Carlo average per
   instant with its 95 % χ² interval;
6. a snapshot: the true cells (black), each agent's *believed* cell (dashed, its colour;
   ``believed=False`` hides them), lost agents greyed out, the true target (*) beside its
   estimate (+) with the 2σ covariance ellipse.
"""
from __future__ import annotations

from collections.abc import Mapping
from pathlib import Path
from typing import Any

import numpy as np

__all__ = ["make_effects_figure", "plot_effects", "has_effects", "add_video_overlays", "LOST_RGBA"]

GREY = (0.6, 0.6, 0.6)
#: a lost agent's hull in the video
LOST_RGBA = np.array([0.45, 0.45, 0.45, 1.0], dtype=np.float32)
DPI = 110


def _colors(n: int) -> list:
    from ..palette import agent_color

    return [tuple(agent_color(i)[:3]) for i in range(n)]


def _scenario_from(summary: Mapping[str, Any], scenario=None):
    if scenario is not None:
        return scenario
    from ..scenario import parse_scenario

    return parse_scenario(summary["scenario_definition"], summary.get("scenario_file", "<run>"))


def has_effects(metrics: Mapping[str, np.ndarray]) -> bool:
    return "H_norm_true" in metrics


def _fault_lines(ax, summary: Mapping[str, Any]) -> None:
    for f in (summary.get("effects") or {}).get("faults", []):
        ax.axvline(f["took_effect"], color="crimson", lw=0.9, ls=":", alpha=0.8)


def _cov_ellipse(ax, center, P2, color, nsig: float = 2.0) -> None:
    from matplotlib.patches import Ellipse

    w, V = np.linalg.eigh(np.asarray(P2, float))
    w = np.maximum(w, 0.0)
    ang = np.degrees(np.arctan2(V[1, 1], V[0, 1]))
    ax.add_patch(Ellipse(center, 2 * nsig * np.sqrt(w[1]), 2 * nsig * np.sqrt(w[0]), angle=ang, fill=False,
                         ec=color, lw=1.3))


def _believed_cells(metrics, k: int, scenario) -> list:
    """Agent i's own cell at row k from the generators it used (belief_positions), or from
    the measured positions of the live agents in centralized execution."""
    from ..voronoi import voronoi_cells

    alive = np.asarray(metrics["alive"][k], bool)
    n = len(alive)
    out: list = [None] * n
    bp = metrics.get("belief_positions")
    for i in range(n):
        if not alive[i]:
            continue
        if bp is not None:
            g = np.asarray(bp[k, i])
            members = np.flatnonzero(np.isfinite(g[:, 0]))
        else:
            g = np.asarray(metrics["positions"][k])
            members = np.flatnonzero(alive)
        try:
            cells = voronoi_cells(g[members], scenario.workspace)
        except ValueError:
            continue
        out[i] = cells[int(np.searchsorted(members, i))].vertices
    return out


def make_effects_figure(summary: Mapping[str, Any], metrics: Mapping[str, np.ndarray], scenario=None,
                        snapshot: int | None = None, believed: bool = True):
    """The six panels described in the module docstring (a matplotlib Figure); ``snapshot``
    is the row of panel 6 (default: the last)."""
    from matplotlib.figure import Figure
    from matplotlib.patches import Polygon

    from ..voronoi import voronoi_cells

    sc = _scenario_from(summary, scenario)
    m = metrics
    t = m["t"]
    K = len(t)
    n = m["positions"].shape[1]
    cols = _colors(n)
    eff = summary.get("effects") or {}
    fig = Figure(figsize=(14, 8.4), layout="constrained")
    axs = fig.subplots(2, 3)

    ax = axs[0, 0]
    ax.plot(t, m["H_norm_true"], color="k", lw=1.6, label="achieved (true partition)")
    ax.plot(t, m["H_norm_believed"], color="tab:blue", lw=1.2, ls="--", label="believed")
    if "reference_H_norm" in m:
        ax.plot(t, m["reference_H_norm"], color="0.55", lw=1.2, label=f"reference ({eff.get('reference')})")
    if "H_norm_optimum" in m and np.isfinite(m["H_norm_optimum"]).any():
        ax.plot(t, m["H_norm_optimum"], color="tab:green", lw=1.2, ls=":", label="survivors' optimum")
    _fault_lines(ax, summary)
    loss = eff.get("coverage_loss")
    ax.set_title("normalized coverage" + (f" (loss {loss:.3g} s)" if loss is not None else ""))
    ax.set_ylabel(r"$H / H_{max}$")
    ax.legend(fontsize=8)

    ax = axs[0, 1]
    tme = np.asarray(m.get("true_max_error", np.nanmax(np.linalg.norm(m["true_errors"], axis=-1), axis=1)))
    ax.semilogy(t, np.maximum(tme, 1e-12), color="k", lw=1.5, label="true, live agents")
    ax.semilogy(t, np.maximum(m["error_norm"].max(axis=1), 1e-12), color="tab:blue", lw=1.1, ls="--",
                label="believed")
    ax.axhline(sc.sim.error_threshold, color="0.5", lw=0.8, ls="-.")
    _fault_lines(ax, summary)
    ax.set_title(r"$\max_i\|\tilde c_i - p_i\|$ (m)")
    ax.set_ylabel("m")
    ax.legend(fontsize=8)

    ax = axs[0, 2]
    if "msgs_sent" in m:
        ax.plot(t, m["msgs_delivered"], color="tab:green", lw=1.1, label="delivered")
        ax.plot(t, m["msgs_dropped"], color="tab:red", lw=1.1, label="dropped")
        ax.plot(t, m["msgs_out_of_range"], color="tab:orange", lw=1.1, label="out of range")
        ax.set_ylabel("messages per instant")
        ax2 = ax.twinx()
        with np.errstate(all="ignore"):
            ax2.plot(t, np.nanmean(m["comms_age_mean"], axis=1), color="k", lw=1.0, ls="--", label="mean age")
        ax2.set_ylabel("age of information (s)")
        ax.legend(fontsize=8, loc="upper left")
        ax.set_title("communication")
    else:
        ax.step(t, np.asarray(m["alive"]).sum(axis=1), where="post", color="k")
        ax.set_ylabel("live agents")
        ax.set_title("team")
    _fault_lines(ax, summary)

    ax, axn = axs[1, 0], axs[1, 1]
    if "target_estimates" in m:
        err = np.linalg.norm(m["target_estimates"] - m["true_targets"], axis=-1)
        P = np.asarray(m["target_covariances"])[..., :2, :2]
        rad = np.full(err.shape, np.nan)
        ok = np.isfinite(P).all(axis=(-1, -2))
        rad[ok] = 2.0 * np.sqrt(np.linalg.eigvalsh(P[ok])[..., -1])
        for h in range(err.shape[1]):
            ax.plot(t, err[:, h], lw=1.3, label=f"target {h + 1} error")
            ax.plot(t, rad[:, h], lw=1.0, ls="--", color="0.4", label="2σ radius" if h == 0 else None)
        sig = (sc.tracking.sigma if sc.tracking is not None else None)
        if sig:
            ax.axhline(sig, color="tab:red", lw=0.8, ls=":", label="raw σ")
        ax.set_yscale("log")
        ax.set_ylabel("m")
        tr = eff.get("tracking", {})
        ax.set_title(f"target estimate (RMSE {tr.get('rmse_position', float('nan')):.3g} m)")
        ax.legend(fontsize=8)
        for h in range(m["target_nees"].shape[1]):
            axn.plot(t, m["target_nees"][:, h], lw=0.8, alpha=0.6, label="NEES, this run")
        if "target_anees_monte_carlo" in m:
            mc = tr.get("monte_carlo", {})
            axn.plot(t, m["target_anees_monte_carlo"][:, 0], color="k", lw=1.3,
                     label=f"ANEES over {mc.get('runs')} replays")
            lo, hi = mc.get("bounds_95", (np.nan, np.nan))
            axn.axhspan(lo, hi, color="tab:green", alpha=0.15, label="95 % χ² interval")
        axn.axhline(4.0, color="0.4", lw=0.8, ls="--")
        axn.set_yscale("log")
        axn.set_title("filter consistency (4 dof)")
        axn.legend(fontsize=8)
    else:
        for a in (ax, axn):
            a.text(0.5, 0.5, "targets known exactly\n(no [tracking])", ha="center", va="center",
                   transform=a.transAxes, color="0.4")
            a.set_xticks([])
            a.set_yticks([])
    for a in (*axs[0], axs[1, 0], axs[1, 1]):
        a.set_xlabel("t (s)")
        a.grid(alpha=0.3)

    ax = axs[1, 2]
    k = K - 1 if snapshot is None else int(snapshot)
    verts = np.asarray(sc.workspace.vertices, float)
    ax.add_patch(Polygon(verts, closed=True, fill=False, ec="k", lw=1.6))
    alive = np.asarray(m["alive"][k], bool)
    tp = np.asarray(m["true_positions"][k])
    try:
        for cell in voronoi_cells(tp[alive], sc.workspace):
            if len(cell.vertices) >= 3:
                ax.add_patch(Polygon(cell.vertices, closed=True, fill=False, ec="k", lw=1.1))
    except ValueError:
        pass
    if believed:
        for i, cell in enumerate(_believed_cells(m, k, sc)):
            if cell is not None and len(cell) >= 3:
                ax.add_patch(Polygon(cell, closed=True, fill=False, ec=cols[i], lw=1.3, ls="--"))
    for i in range(n):
        c = cols[i] if alive[i] else GREY
        ax.plot(m["true_positions"][: k + 1, i, 0], m["true_positions"][: k + 1, i, 1], color=c, lw=0.8,
                alpha=0.6)
        ax.plot(*tp[i], "o" if alive[i] else "X", color=c, ms=8, mec="k", mew=0.6)
    for h in range(m["true_targets"].shape[1]):
        ax.plot(*m["true_targets"][k, h], "*", color="crimson", ms=13, mec="k", mew=0.5)
        if "target_estimates" in m and np.isfinite(m["target_estimates"][k, h]).all():
            ax.plot(*m["target_estimates"][k, h], "+", color="navy", ms=12, mew=2)
            _cov_ellipse(ax, m["target_estimates"][k, h], m["target_covariances"][k, h][:2, :2], "navy")
    ax.set_aspect("equal")
    pad = 0.05
    ax.set_xlim(verts[:, 0].min() - pad, verts[:, 0].max() + pad)
    ax.set_ylim(verts[:, 1].min() - pad, verts[:, 1].max() + pad)
    ax.set_title(f"t = {t[k]:.0f} s: true cells (black), believed (dashed), lost (grey X)", fontsize=9)
    alive_txt = ", ".join("alive" if a else "lost" for a in summary.get("alive", alive.tolist()))
    fig.suptitle(f"{summary.get('scenario', '?')} — {summary.get('controller', '?')} "
                 f"[{eff.get('mode', 'centralized')}]: {alive_txt}")
    return fig


def plot_effects(run_dir, *, scenario=None, svg: bool = False, dpi: int = DPI) -> list[Path]:
    """``run_dir/figures/effects.png`` for a finished run with effects (else nothing)."""
    from ..outputs import atomic_write, load_run

    run_dir = Path(run_dir)
    summary, metrics = load_run(run_dir)
    if not has_effects(metrics):
        return []
    fig = make_effects_figure(summary, metrics, scenario)
    out = []
    for ext in ("png", "svg") if svg else ("png",):
        path = run_dir / "figures" / f"effects.{ext}"

        def write(fh, fmt: str = ext) -> None:
            fig.savefig(fh, format=fmt, dpi=dpi)

        atomic_write(path, write, mode="wb")
        out.append(path)
    return out


def add_video_overlays(batch, rec, t: float, colors, px: float, believed: bool = False) -> None:
    """Video overlays of a run with effects (:class:`~maacc_mj.render.video.FrameRenderer`):
    each agent's believed cell in its colour (``believed``), and the target estimates (navy)
    with their 2σ covariance ellipse. Lost agents are greyed out by the renderer itself."""
    from ..voronoi import voronoi_cells

    k = rec.row_at(t)
    ex = rec.extras
    z = 0.0045
    if believed and "alive" in ex:
        alive = np.asarray(ex["alive"][k], bool)
        bp = ex.get("belief_positions")
        for i in np.flatnonzero(alive):
            if bp is not None:
                g = np.asarray(bp[k, i])
                members = np.flatnonzero(np.isfinite(g[:, 0]))
            else:
                g, members = np.asarray(rec.positions[k]), np.flatnonzero(alive)
            try:
                cell = voronoi_cells(g[members], rec.scenario.workspace)[int(np.searchsorted(members, i))].vertices
            except (ValueError, IndexError):
                continue
            if len(cell) >= 3:
                c = colors[i]
                batch.lines(np.vstack([cell, cell[:1]]), (c[0], c[1], c[2], 1.0), 1.2 * px, z=z)
    est = ex.get("target_estimates")
    if est is not None:
        P = ex["target_covariances"][k]
        for h in range(est.shape[1]):
            e = np.asarray(est[k, h])
            if not np.isfinite(e).all():
                continue
            w, V = np.linalg.eigh(np.asarray(P[h][:2, :2], float))
            a = np.linspace(0.0, 2 * np.pi, 33)
            circle = np.stack([np.cos(a), np.sin(a)], axis=1) * (2.0 * np.sqrt(np.maximum(w, 0.0)))
            batch.lines(e + circle @ V.T, (0.1, 0.1, 0.55, 1.0), 1.5 * px, z=z)
            batch.disc(e, 0.025, (0.1, 0.1, 0.55, 1.0), z=z + 0.001)


#: the ring around a vehicle whose command the safety layer changed (amber)
MODIFIED_RGBA = (1.0, 0.7, 0.0, 1.0)
#: segments of each drawn ring
RING_SEGMENTS = 40


def add_safety_overlays(batch, rec, t: float, pos: np.ndarray, colors, px: float, radii: bool = True) -> None:
    """Safety-layer runs (:mod:`maacc_mj.safety`): each vehicle's safety radius (half the
    centre-to-centre distance the layer keeps) in its colour (``radii``), and an amber ring
    around each vehicle whose command the layer changed for the current period."""
    r = float(rec.safety["radius"])
    a = np.linspace(0.0, 2 * np.pi, RING_SEGMENTS + 1)
    circle = np.stack([np.cos(a), np.sin(a)], axis=1)
    mod = rec.modified_at(t)
    for i, c in enumerate(colors):
        if radii:
            batch.lines(pos[i] + r * circle, (c[0], c[1], c[2], 0.9), 1.0 * px, z=0.0055)
        if mod is not None and mod[i]:
            batch.lines(pos[i] + 1.2 * r * circle, MODIFIED_RGBA, 3.0 * px, z=0.0056)
