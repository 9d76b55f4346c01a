"""Headless figures of runs (matplotlib, Agg): the thesis's Figure 4.2, 4.8 and 4.13 kinds.

- :func:`plot_run` — every run: ``figures/coverage_panels.png`` (error norm and control norm
  per agent, H_norm, value V, cost J, cumulative energy) and ``figures/snapshots.png`` (start,
  middle, end: density, Voronoi cells, agents, centroids, targets with their risk ellipse).
- :func:`plot_compare` — several runs (controllers) overlaid: error norm, control norm, H_norm
  (Figure 4.8).
- :func:`plot_energy_bars` — energy per agent and controller as grouped bars (Figure 4.13).

The ``make_*_figure`` functions return the :class:`matplotlib.figure.Figure` (for tests and
notebooks); the ``plot_*`` ones write PNG (and optionally SVG) atomically and return paths.
"""
from __future__ import annotations

import contextlib
from collections.abc import Callable, Mapping, Sequence
from pathlib import Path
from typing import Any

import matplotlib

matplotlib.use("Agg", force=False)
import numpy as np  # noqa: E402
from matplotlib.figure import Figure  # noqa: E402

__all__ = ["plot_run", "PreparedFigures", "plot_compare", "plot_energy_bars", "make_coverage_figure",
           "make_boat_figure", "make_station_energy_figure",
           "make_snapshot_figure", "make_compare_figure", "make_energy_figure", "save_figure", "write_png"]

DPI = 110


def _colors(n: int) -> list:
    from ..palette import agent_color

    return [tuple(agent_color(i)[:3]) for i in range(n)]


#: zlib level of the PNGs :func:`save_figure` writes: RGB at level 3 takes ≈ ½ the time of
#: savefig's RGBA at PIL's default 6 on the run figures, and the files are ≈ 6 % smaller
PNG_COMPRESS_LEVEL = 3


def save_figure(fig: Figure, path: str | Path, *, dpi: int = DPI) -> Path:
    """Write ``fig`` to ``path`` (format from the suffix) through a temporary file."""
    from ..outputs import atomic_write

    path = Path(path)
    fmt = path.suffix.lstrip(".") or "png"
    if fmt == "png":
        atomic_write(path, lambda fh: write_png(fig, fh, dpi=dpi), mode="wb")
    else:
        atomic_write(path, lambda fh: fig.savefig(fh, format=fmt, dpi=dpi), mode="wb")
    return path


def write_png(fig: Figure, fh, *, dpi: float = DPI) -> None:
    """``fig`` as PNG into the binary file ``fh``: the pixels ``fig.savefig(fh, format="png",
    dpi=dpi)`` writes, RGB when every pixel is opaque (RGBA otherwise), zlib level
    :data:`PNG_COMPRESS_LEVEL`, matplotlib's metadata and the resolution."""
    from matplotlib.backend_bases import FigureCanvasBase
    from matplotlib.backends.backend_agg import FigureCanvasAgg
    from PIL import Image
    from PIL.PngImagePlugin import PngInfo

    if type(fig.canvas) is FigureCanvasBase:  # a bare Figure: drawn on Agg, as savefig would
        FigureCanvasAgg(fig)
    elif not isinstance(fig.canvas, FigureCanvasAgg):  # an interactive back-end's: its own way
        fig.savefig(fh, format="png", dpi=dpi, pil_kwargs={"compress_level": PNG_COMPRESS_LEVEL})
        return
    canvas = fig.canvas
    assert isinstance(canvas, FigureCanvasAgg)
    old = fig.dpi
    fig.dpi = dpi
    try:
        canvas.draw()
        rgba = np.asarray(canvas.buffer_rgba())
        img = Image.fromarray(rgba[..., :3] if rgba[..., 3].min() == 255 else rgba)
    finally:
        fig.dpi = old
    info = PngInfo()
    info.add_text("Software", f"Matplotlib version{matplotlib.__version__}, https://matplotlib.org/")
    img.save(fh, format="png", pnginfo=info, dpi=(dpi, dpi), compress_level=PNG_COMPRESS_LEVEL)


def _scenario_from(summary: Mapping[str, Any], scenario=None):
    if scenario is not None:
        return scenario
    from ..scenario import scenario_from_summary

    return scenario_from_summary(summary)


# ----------------------------------------------------------------------------- one run
#: per-agent legends only for teams up to this size
LEGEND_MAX_AGENTS = 12
#: above this many agents a per-agent panel shows the team's distribution (median, 10–90 %
#: band, min–max band) instead of one line per agent: a thousand lines are unreadable and slow
LINES_MAX_AGENTS = 30


def per_agent_lines(ax, t: np.ndarray, y: np.ndarray, cols: Sequence, *, lw: float = 1.4) -> None:
    """One line per agent (``y`` is (T, n)) up to :data:`LINES_MAX_AGENTS`, else the team's
    distribution over agents at every instant: median, 10–90 % band and min–max band."""
    n = y.shape[1]
    if n <= LINES_MAX_AGENTS:
        for i in range(n):
            ax.plot(t, y[:, i], color=cols[i], lw=lw, label=f"agent {i + 1}")
        return
    finite = np.where(np.isfinite(y), y, np.nan)
    lo, p10, med, p90, hi = np.nanpercentile(finite, [0, 10, 50, 90, 100], axis=1)
    ax.fill_between(t, lo, hi, color="C0", alpha=0.15, lw=0, label="min–max")
    ax.fill_between(t, p10, p90, color="C0", alpha=0.35, lw=0, label="10–90 %")
    ax.plot(t, med, color="C0", lw=1.6, label=f"median of {n} agents")
    if np.nanmin(lo) > 0 and np.nanmax(hi) > 20 * np.nanmax(med):  # a long tail: log scale shows both
        ax.set_yscale("log")


def _clip_spike(ax, t: np.ndarray, y: np.ndarray, *, skip: int = 2, factor: float = 1.15) -> None:
    """Keep a panel's scale for what follows its first ``skip`` rows (the t = 0 jump of a
    control norm dwarfs the rest): a log scale when every value is positive, else the y range
    ends at ``factor`` × the later maximum when the early peak is more than twice that, and the
    title says how high the peak went."""
    if y.shape[0] <= skip + 1:
        return
    pos = y[np.isfinite(y)]
    if pos.size and pos.min() > 0 and pos.max() / pos.min() > 30:  # all positive: a log scale shows both
        ax.set_yscale("log")
        return
    early, late = np.nanmax(y[:skip]), np.nanmax(y[skip:])
    if np.isfinite(early) and np.isfinite(late) and late > 0 and early > 2 * late:
        ax.set_ylim(0.0, factor * late)
        ax.set_title(f"{ax.get_title()} (t < {t[skip]:g} s: up to {early:.3g}, off scale)", y=1.0, fontsize=9)


#: the coverage panels: (row, column), metrics key, y label, title; the last one (H_norm) is one line
COVERAGE_PANELS = (
    ((0, 0), "error_norm", r"$\|c_i - p_i\|$ (m)", "error norm"),
    ((0, 1), "command_norm", r"$\|u_i\|$ (m/s)", "control norm"),
    # V and J add ‖e‖² (m²) and ‖u‖² per control step: Q = I, R = I s², so both are in m²
    ((1, 0), "value_V", r"$V_i$ (m²; Q = I, R = I s²)", "value function V"),
    ((1, 1), "cost_J", r"$J_i$ (m²; Q = I, R = I s²)", "cost J"),
    ((1, 2), "energy_cumulative", r"$\int\|u_i\|^2 dt$ (m²/s)", "cumulative energy"),
    ((0, 2), "H_norm", r"$H / H_{max}$", r"normalized coverage $H_{norm}$"),
)


def _coverage_frame(*, dpi: float | None = None) -> tuple[Figure, np.ndarray]:
    """The coverage figure's part that needs no data: axes, labels, titles, grid."""
    fig = Figure(figsize=(12, 6.4), dpi=dpi)  # fixed margins: a layout engine costs 2× the drawing
    fig.subplots_adjust(left=0.06, right=0.985, bottom=0.08, top=0.9, wspace=0.25, hspace=0.42)
    axs = fig.subplots(2, 3)
    for (r, c), _, ylabel, title in COVERAGE_PANELS:
        axs[r, c].set_ylabel(ylabel)
        axs[r, c].set_title(title, y=1.0)  # a fixed title height skips a tick-label layout pass
    for a in axs.flat:
        a.set_xlabel("t (s)")
        a.grid(alpha=0.3)
    return fig, axs


def _coverage_data(fig: Figure, axs: np.ndarray, summary: Mapping[str, Any],
                   metrics: Mapping[str, np.ndarray]) -> Figure:
    """Draw a run's time series into :func:`_coverage_frame`'s axes."""
    t = metrics["t"]
    n = metrics["error_norm"].shape[1]
    cols = _colors(n)
    N = len(t) - 1
    for (r, c), key, _, _ in COVERAGE_PANELS[:-1]:
        sl = slice(0, N) if key == "command_norm" else slice(None)  # u_k of the N control steps
        per_agent_lines(axs[r, c], t[sl], metrics[key][sl], cols)
    axs[0, 0].set_yscale("log") if np.all(metrics["error_norm"] > 0) else None
    _clip_spike(axs[0, 1], t[:N], metrics["command_norm"][:N])
    if n <= LEGEND_MAX_AGENTS or n > LINES_MAX_AGENTS:  # a thousand legend entries cover the panels
        axs[0, 0].legend(fontsize=8, ncol=2 if n <= LEGEND_MAX_AGENTS else 1)
    axs[0, 2].plot(t, metrics["H_norm"], color="k", lw=1.6)
    fig.suptitle(f"{summary.get('scenario', '?')} — {summary.get('controller', '?')} "
                 f"(team energy {summary.get('team_energy', float('nan')):.4g} m²/s)")
    return fig


def make_coverage_figure(summary: Mapping[str, Any], metrics: Mapping[str, np.ndarray]) -> Figure:
    """Figure 4.2's time series: 2×3 panels, one line per agent where per-agent (the team's
    distribution above :data:`LINES_MAX_AGENTS` agents)."""
    fig, axs = _coverage_frame()
    return _coverage_data(fig, axs, summary, metrics)


def _density_grid(scenario, res: int = 160) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """The snapshots' density grid over the workspace's bounding box: X, Y (res × res) and
    which of its points are in the workspace."""
    v = np.asarray(scenario.workspace.vertices, float)
    lo, hi = v.min(0), v.max(0)
    X, Y = np.meshgrid(np.linspace(lo[0], hi[0], res), np.linspace(lo[1], hi[1], res))
    inside = scenario.workspace.contains(np.stack([X, Y], -1).reshape(-1, 2), tol=1e-9).reshape(X.shape)
    return X, Y, inside


def _density_on(scenario, grid: tuple[np.ndarray, np.ndarray, np.ndarray], targets: np.ndarray):
    """φ on :func:`_density_grid`'s points, masked outside the workspace."""
    from ..density import RiskDensity

    X, Y, inside = grid
    phi = RiskDensity(scenario.density.phi0, scenario.density.beta, targets).phi(np.stack([X, Y], -1))
    return np.ma.masked_where(~inside, phi)


class _SnapshotFrame:
    """The snapshot figure's part that needs no data, for one scenario: one axes per
    snapshot with the workspace (a harbour's land filled), its limits, aspect and axis labels,
    and the density grid."""

    def __init__(self, sc, count: int, *, dpi: float | None = None):
        from matplotlib.patches import Polygon

        from ..harbour import is_harbour

        self.scenario = sc
        self.fig = fig = Figure(figsize=(4.2 * count, 4.4), dpi=dpi)
        fig.subplots_adjust(left=0.05, right=0.99, bottom=0.11, top=0.86, wspace=0.22)
        self.axs = np.atleast_1d(fig.subplots(1, count))
        self.harbour = harbour = is_harbour(sc.workspace)
        ws = sc.workspace
        verts = np.asarray(ws.vertices, float)
        for ax in self.axs:
            if harbour:  # non-convex water: land filled, rings
                from .land import fill_land, rings

                fill_land(ax, ws, 0.05 * ws.diameter_scale)
                for ring in rings(ws):
                    ax.plot(ring[:, 0], ring[:, 1], color="k", lw=1.2, zorder=3)
            else:
                ax.add_patch(Polygon(verts, closed=True, fill=False, ec="k", lw=1.6))
            pad = 0.05 if not harbour else 0.02 * ws.diameter_scale
            ax.set_xlim(verts[:, 0].min() - pad, verts[:, 0].max() + pad)
            ax.set_ylim(verts[:, 1].min() - pad, verts[:, 1].max() + pad)
            ax.set_aspect("equal")
            ax.set_xlabel("x (m)")
            ax.set_ylabel("y (m)")
        self.grid = _density_grid(sc)

    def draw_data(self, summary: Mapping[str, Any], metrics: Mapping[str, np.ndarray],
                  idx: Sequence[int]) -> Figure:
        """Draw the snapshots ``idx`` of a run of this scenario into the axes."""
        from matplotlib.collections import LineCollection, PolyCollection
        from matplotlib.patches import Ellipse, Polygon

        from ..voronoi import voronoi_cells

        sc, grid = self.scenario, self.grid
        t, P, C, T = metrics["t"], metrics["positions"], metrics["centroids"], metrics["targets"]
        n = P.shape[1]
        cols = _colors(n)
        beta = sc.density.beta
        vmax = sc.density.phi0 + 1.0
        X, Y, _ = grid
        for ax, k in zip(self.axs, idx):
            found = T[k][np.isfinite(T[k]).all(axis=1)]  # targets detected by then ([tracking])
            ax.imshow(_density_on(sc, grid, found), cmap="Reds", vmin=0.0, vmax=vmax, origin="lower",
                      interpolation="nearest", extent=(X[0, 0], X[0, -1], Y[0, 0], Y[-1, 0]),
                      aspect="auto")  # one image, not 160² quads
            ax.set_aspect("equal")
            big = n > LINES_MAX_AGENTS  # one collection per kind, thin and small, not n artists
            cells: list = []
            if self.harbour:  # geodesic (curved) cells, goal paths
                _draw_harbour(ax, sc, P[k], C[k], found, float(t[k]), cols)
            else:
                try:
                    cells = voronoi_cells(P[k], sc.workspace)
                except ValueError:
                    cells = []
            if big:
                ax.add_collection(PolyCollection([c.vertices for c in cells if len(c.vertices) >= 3],
                                                 facecolors="none", edgecolors="0.25", linewidths=0.3))
                ax.add_collection(LineCollection(list(np.transpose(P[: k + 1], (1, 0, 2))), colors=cols,
                                                 linewidths=0.3, alpha=0.5))
                ax.scatter(P[k, :, 0], P[k, :, 1], s=4, c=cols, lw=0)
                ax.scatter(C[k, :, 0], C[k, :, 1], s=3, c="k", marker="x", lw=0.4)
            else:
                for cell in cells:
                    if len(cell.vertices) >= 3:
                        ax.add_patch(Polygon(cell.vertices, closed=True, fill=False, ec="0.25", lw=0.9))
                for i in range(n):
                    ax.plot(P[: k + 1, i, 0], P[: k + 1, i, 1], color=cols[i], lw=1.0, alpha=0.7)
                    ax.plot(*P[k, i], "o", color=cols[i], ms=7, mec="k", mew=0.6)
                    ax.plot(*C[k, i], "x", color=cols[i], ms=7, mew=2.0)
            for h in range(T.shape[1]):
                if not np.isfinite(T[k, h]).all():  # a target not detected yet ([tracking])
                    continue
                ax.plot(*T[k, h], "*", color="crimson", ms=12, mec="k", mew=0.5)
                ax.add_patch(Ellipse(T[k, h], 2 * beta[0], 2 * beta[1], fill=False, ec="crimson",
                                     lw=1.2, ls="--"))
            ax.set_title(f"t = {t[k]:.0f} s, $H_{{norm}}$ = {metrics['H_norm'][k]:.3f}", y=1.0)
        self.fig.suptitle(f"{summary.get('scenario', '?')} — {summary.get('controller', '?')}: "
                          "agents (o), centroids (x), targets (*) and risk ellipses")
        return self.fig


def _snapshot_indices(metrics: Mapping[str, np.ndarray], indices: Sequence[int] | None) -> list[int]:
    K = len(metrics["t"])
    return list(indices) if indices is not None else [0, (K - 1) // 2, K - 1]


def make_snapshot_figure(summary: Mapping[str, Any], metrics: Mapping[str, np.ndarray],
                         scenario=None, indices: Sequence[int] | None = None) -> Figure:
    """Configuration snapshots (start, middle, end by default): φ, cells, agents, centroids,
    targets with their (β_x, β_y) ellipse, and each agent's path so far."""
    idx = _snapshot_indices(metrics, indices)
    frame = _SnapshotFrame(_scenario_from(summary, scenario), len(idx))
    return frame.draw_data(summary, metrics, idx)


def _draw_harbour(ax, sc, p, c, targets, t: float, cols) -> None:
    """One snapshot's geodesic cells' boundary curves and (``[render] paths``) each agent's
    shortest water path to its goal (the land and rings are :class:`_SnapshotFrame`'s)."""
    from matplotlib.collections import LineCollection

    from .land import cell_segments, geodesic_state, goal_paths

    ws = sc.workspace
    try:
        seg = cell_segments(geodesic_state(sc, p, targets, t))
    except ValueError:
        seg = np.zeros((0, 2, 2))
    ax.add_collection(LineCollection(list(seg), colors="0.25", linewidths=0.9, zorder=3))
    if sc.render.paths:
        for i, path in enumerate(goal_paths(ws, p, c)):
            ax.plot(path[:, 0], path[:, 1], color=cols[i], lw=1.0, ls=":", zorder=4)


def _effects_figure(s, m, sc):
    from .effects import make_effects_figure

    return make_effects_figure(s, m, sc)


#: every figure a run may get: file stem → maker(summary, metrics, scenario)
RUN_FIGURES = {
    "coverage_panels": lambda s, m, sc: make_coverage_figure(s, m),
    "snapshots": lambda s, m, sc: make_snapshot_figure(s, m, sc),
    "effects": _effects_figure,  # faults, comms, estimation (maacc_mj.render.effects)
    "boat_panels": lambda s, m, sc: make_boat_figure(s, m),  # a boat model's run (docs/vehicles.md)
    "safety": lambda s, m, sc: make_safety_figure(s, m),  # the safety layer's run (docs/safety.md)
    "station_energy": lambda s, m, sc: make_station_energy_figure(s, m, sc),  # the cost of holding station
}


def run_figures(metrics: Mapping[str, np.ndarray]) -> list[str]:
    """The :data:`RUN_FIGURES` a run's ``metrics`` call for."""
    names = ["coverage_panels", "snapshots"]
    if "H_norm_true" in metrics:
        names.append("effects")
    if "boat_thrust" in metrics:
        names.append("boat_panels")
    if "safety_min_separation" in metrics:
        names.append("safety")
    if "boat_hold_energy" in metrics:
        names.append("station_energy")
    return names


#: the log-scale candidates among the coverage panels (error and control norm), and how many
#: tick objects :class:`PreparedFigures` makes for an axis beforehand (each costs ≈ 1 ms: three
#: lines and two texts): up to 10 major ticks, and on a log axis 8 minor ones a decade for the
#: ≈ 4–5 decades a thesis run's norms span (32–48 in the bundled scenarios' runs)
_LOG_CANDIDATES = ((0, 0), (0, 1))
_PREPARED_TICKS = {"major": 10, "minor": 48}


def _lay_out(fig: Figure, stop: Callable[[], bool] | None = None) -> bool:
    """Everything a drawing of ``fig``'s axes on its Agg canvas computes — tick objects and
    their labels, text layout (kept in the canvas renderer's cache), mathtext — without the
    pixels (matplotlib's own way for ``Figure.draw_without_rendering``, on the canvas
    renderer), one axes after the other while ``stop()`` is False; whether all were."""
    renderer = fig.canvas.get_renderer()  # type: ignore[attr-defined]
    disabled = getattr(renderer, "_draw_disabled", None)
    for ax in fig.axes:
        if stop is not None and stop():
            return False
        with disabled() if disabled is not None else contextlib.nullcontext():
            ax.draw(renderer)
    return True


class PreparedFigures:
    """The run figures' parts that need no data, built and drawn once before the data exist.

    :class:`~maacc_mj.render.background.FigureWorker` makes one while the simulation runs;
    :func:`plot_run` then only draws the data into them. :meth:`prepare_coverage` builds the
    coverage panels' axes, labels and titles, :meth:`prepare_snapshots` the snapshots' axes
    with the workspace (a harbour's land), limits, labels and density grid; each is drawn once
    on its Agg canvas at the figures' ``dpi``, so what a first drawing pays for is paid
    beforehand: the fonts found, mathtext's parser built, every label's text laid out (the
    renderer keeps its text layout cache), the axes' tick objects made (the ones a log axis of
    several decades needs, too). The figures are the same as the ones drawn from scratch,
    pixel for pixel (tests/render/test_prepared.py). Each prepared figure is used once.
    """

    def __init__(self, *, dpi: float = DPI):
        self.dpi = dpi
        self._coverage: tuple[Figure, np.ndarray] | None = None
        self._snapshots: _SnapshotFrame | None = None
        self.source: Any = None

    def prepare_coverage(self, duration: float = 150.0, *, stop: Callable[[], bool] | None = None) -> None:
        """The coverage panels of a run of ``duration`` seconds (the time axis laid out for it;
        any other duration still fits). ``stop()`` is asked between the steps (the axes, each
        one's layout, the tick objects); once it says True the rest is left to the drawing."""
        from matplotlib.backends.backend_agg import FigureCanvasAgg

        fig, axs = _coverage_frame(dpi=self.dpi)
        FigureCanvasAgg(fig)
        self._coverage = (fig, axs)
        if stop is not None and stop():
            return
        for a in axs.flat:  # the time axis and the decades a log panel shows, laid out once
            a.set_xlim(-0.05 * duration, 1.05 * duration)
        for r, c in _LOG_CANDIDATES:
            axs[r, c].set_yscale("log")
            axs[r, c].set_ylim(1e-4, 1e1)
        done = _lay_out(fig, stop)
        for r, c in _LOG_CANDIDATES:
            axs[r, c].set_yscale("linear")
        for a in axs.flat:
            a.autoscale(True)  # the limits back to the data's, as from scratch
        if not done or (stop is not None and stop()):
            return
        for r, c in _LOG_CANDIDATES:
            axs[r, c].yaxis.get_minor_ticks(_PREPARED_TICKS["minor"])
        for a in axs.flat:
            a.yaxis.get_major_ticks(_PREPARED_TICKS["major"])

    def prepare_snapshots(self, scenario: Any, source: Mapping[str, Any], *,
                          stop: Callable[[], bool] | None = None) -> None:
        """The snapshots of a run of ``scenario``; ``source``: what the run's summary will say
        of it (:func:`~maacc_mj.render.background.scenario_source`, the keys it is re-parsed
        from) — a run whose summary says otherwise gets its snapshots drawn from scratch.
        ``stop()``: as for :meth:`prepare_coverage` (asked between the axes' layouts)."""
        from matplotlib.backends.backend_agg import FigureCanvasAgg

        from .. import voronoi  # noqa: F401  (imported for the drawing, as the density is)
        from ..outputs import jsonable

        frame = _SnapshotFrame(scenario, 3, dpi=self.dpi)
        FigureCanvasAgg(frame.fig)
        _lay_out(frame.fig, stop)
        self._snapshots, self.source = frame, jsonable(dict(source))

    def take(self, name: str, summary: Mapping[str, Any], metrics: Mapping[str, np.ndarray],
             scenario: Any = None) -> Figure | None:
        """The figure ``name`` of this run drawn into its prepared part, or None when there is
        none (not prepared, used already, or prepared for another scenario)."""
        if name == "coverage_panels" and self._coverage is not None:
            (fig, axs), self._coverage = self._coverage, None
            return _coverage_data(fig, axs, summary, metrics)
        if name == "snapshots" and self._snapshots is not None:
            from ..outputs import jsonable

            frame = self._snapshots
            if scenario is not None:
                same = scenario is frame.scenario
            else:
                same = self.source is not None and jsonable({k: summary.get(k) for k in self.source}) == self.source
            idx = _snapshot_indices(metrics, None)
            if not same or len(idx) != len(frame.axs):
                return None
            self._snapshots = None
            return frame.draw_data(summary, metrics, idx)
        return None


def plot_run(run_dir, *, scenario=None, svg: bool = False, dpi: int = DPI,
             run: tuple[Mapping[str, Any], Mapping[str, np.ndarray]] | None = None,
             names: Sequence[str] | None = None, prepared: PreparedFigures | None = None) -> list[Path]:
    """Write a finished run's figures (:func:`run_figures`, or the ``names`` among them) into
    ``run_dir/figures/``; return their paths.
    ``run`` = (summary, metrics) when they are not on disk yet (a folder being written);
    ``prepared``: the figures' parts built beforehand (:class:`PreparedFigures`), used where
    they fit this run."""
    from ..outputs import load_run

    run_dir = Path(run_dir)
    summary, metrics = load_run(run_dir) if run is None else run
    out = []
    for name in run_figures(metrics) if names is None else names:
        fig = prepared.take(name, summary, metrics, scenario) if prepared is not None else None
        if fig is None:
            fig = RUN_FIGURES[name](summary, metrics, scenario)
        for ext in ("png", "svg") if svg else ("png",):
            out.append(save_figure(fig, run_dir / "figures" / f"{name}.{ext}", dpi=dpi))
    return out


def make_boat_figure(summary: Mapping[str, Any], metrics: Mapping[str, np.ndarray]) -> Figure:
    """A boat run's own panels: propeller thrusts, cumulative thrust energy, tracking error
    ‖u_cmd − v‖, heading, distance travelled (one colour per boat; port solid, starboard dashed)."""
    m = metrics
    t = m["t"]
    n = m["boat_thrust"].shape[1]
    cols = _colors(n)
    fig = Figure(figsize=(13, 6.6), layout="constrained")
    axs = fig.subplots(2, 3).ravel()
    for i, c in enumerate(cols):
        axs[0].plot(t, m["boat_thrust"][:, i, 0], color=c, lw=1.0)
        axs[0].plot(t, m["boat_thrust"][:, i, 1], color=c, lw=1.0, ls="--")
        axs[1].plot(t, m["boat_thrust_energy"][:, i].sum(axis=1) / 1e3, color=c, lw=1.5, label=f"boat {i + 1}")
        axs[2].plot(t[1:], m["boat_tracking_error"][1:, i], color=c, lw=1.0)
        axs[3].plot(t, np.degrees(np.unwrap(m["boat_heading"][:, i])), color=c, lw=1.0)  # no ±180° jumps
        axs[4].plot(t, m["boat_distance"][:, i], color=c, lw=1.5)
    if "boat_local_current" in m:  # each boat's own current, the wind dashed
        for i, c in enumerate(cols):
            lc = m["boat_local_current"][:, i]
            axs[5].plot(t, np.hypot(lc[:, 0], lc[:, 1]), color=c, lw=1.2)
        wnd = m["boat_wind"][:, 0]
        if np.any(wnd != 0):
            ax_w = axs[5].twinx()
            ax_w.plot(t, np.hypot(wnd[:, 0], wnd[:, 1]), color="k", lw=1.0, ls="--")
            ax_w.set_ylabel("wind (m/s, --)", fontsize=9)
    else:
        cur = m["boat_current"]
        axs[5].plot(t, np.hypot(cur[:, 0], cur[:, 1]), color="k", lw=1.5)
    titles = ["propeller thrust (N; port —, starboard --)", "thrust energy ∫|T u_rel| dt (kJ)",
              "tracking error ‖u_cmd − v‖ (m/s, period mean)", "heading, unwrapped (deg)",
              "distance travelled (m)", "current speed at each boat (m/s)"]
    for a, title in zip(axs, titles):
        a.set_title(title, fontsize=10)
        a.set_xlabel("t (s)")
        a.grid(alpha=0.3)
    axs[1].legend(fontsize=8)
    return fig


def make_safety_figure(summary: Mapping[str, Any], metrics: Mapping[str, np.ndarray]) -> Figure:
    """The safety layer's panels (maacc_mj.safety): the smallest hull-to-hull separation and
    wall clearance of each period against what the layer keeps, how much it changed the
    commands, and the coverage with and without it (when the reference was run)."""
    m, s = metrics, summary.get("safety", {})
    t = m["t"]
    fig = Figure(figsize=(13, 3.6), layout="constrained")
    axs = fig.subplots(1, 3)
    req = s.get("min_separation_required")
    axs[0].plot(t, m["safety_min_separation"], color="C0", lw=1.5, label="min separation (hull to hull)")
    axs[0].plot(t, m["safety_min_clearance"], color="C2", lw=1.2, label="min clearance to walls")
    if req is not None:
        axs[0].axhline(req, color="C3", ls="--", lw=1.0, label=f"min_separation = {req:.3g} m")
    axs[0].axhline(0.0, color="k", lw=0.8)
    axs[0].set_yscale("symlog", linthresh=max(float(req or 0.01), 1e-3))
    axs[0].set_title("separation (m)", fontsize=10)
    axs[0].legend(fontsize=8)
    dev = m["safety_deviation"]
    axs[1].plot(t, dev.max(axis=1), color="C1", lw=1.2, label="max_i ‖u_i − u_cmd,i‖")
    ax2 = axs[1].twinx()
    ax2.step(t, m["safety_modified"].sum(axis=1), color="0.4", lw=0.8, where="post", label="vehicles modified")
    ax2.set_ylabel("vehicles modified", fontsize=9)
    axs[1].set_title("what the layer changed (m/s)", fontsize=10)
    axs[1].legend(fontsize=8, loc="upper left")
    hn = m.get("H_norm_true", m["H_norm"])
    axs[2].plot(t, hn, color="C0", lw=1.5, label="with the layer")
    if "safety_reference_H_norm" in m:
        axs[2].plot(t, m["safety_reference_H_norm"], color="C7", lw=1.2, ls="--", label="without")
    axs[2].set_title("coverage H_norm", fontsize=10)
    axs[2].legend(fontsize=8)
    for a in axs:
        a.set_xlabel("t (s)")
        a.grid(alpha=0.3)
    return fig


def make_station_energy_figure(summary: Mapping[str, Any], metrics: Mapping[str, np.ndarray],
                               scenario=None) -> Figure:
    """Thrust energy holding station vs moving, per boat; the station-keeping power over the
    harbour from the current and wind fields, weighted by the risk density φ(·, 0) (W per unit
    of mean density: where holding station both matters and costs), and the thrust it takes."""
    from matplotlib.patches import Polygon

    from ..vehicles.station import station_map

    sc = _scenario_from(summary, scenario)
    m = metrics
    N = len(m["t"]) - 1
    hold, move = np.asarray(m["boat_hold_energy"][N]) / 1e3, np.asarray(m["boat_move_energy"][N]) / 1e3
    n = len(hold)
    fig = Figure(figsize=(15, 4.6), layout="constrained")
    axs = fig.subplots(1, 3)
    x = np.arange(n)
    axs[0].bar(x, hold, color="tab:blue", label="holding station")
    axs[0].bar(x, move, bottom=hold, color="tab:orange", label="moving")
    axs[0].set_xticks(x, [f"{i + 1}" for i in x])
    axs[0].set_xlabel("boat")
    axs[0].set_title("thrust energy ∫|T u_rel| dt (kJ)", fontsize=10)
    axs[0].legend(fontsize=8)
    sm = station_map(sc)
    X, Y = sm["X"], sm["Y"]
    phi = sm["phi"]
    weighted = sm["power"] * phi / np.nanmean(phi)
    verts = np.asarray(sc.workspace.vertices, float)
    ext = (X[0, 0], X[0, -1], Y[0, 0], Y[-1, 0])
    for ax, img, title, cmap in ((axs[1], weighted, "station-keeping power × φ/φ̄ (W)", "magma"),
                                 (axs[2], sm["thrust"], "station-keeping thrust |T_p| + |T_s| (N)", "viridis")):
        im = ax.imshow(np.ma.masked_invalid(img), origin="lower", extent=ext, cmap=cmap, aspect="equal",
                       interpolation="nearest")
        fig.colorbar(im, ax=ax, shrink=0.85)
        ax.add_patch(Polygon(verts, closed=True, fill=False, ec="k", lw=1.2))
        ax.set_title(title, fontsize=10)
    env = sc.environment
    k = max(1, X.shape[0] // 15)
    q = np.stack([X[::k, ::k].ravel(), Y[::k, ::k].ravel()], -1)
    V = env.field().at(q, 0.0)
    inside = sc.workspace.contains(q, tol=1e-9)
    axs[2].quiver(q[inside, 0], q[inside, 1], V[inside, 0], V[inside, 1], color="w", width=0.004)
    wind = " ".join(f"{w:g}" for w in env.wind)
    axs[1].set_xlabel(f"density-weighted mean {sm['density_weighted_power']:.2f} W, mean {sm['mean_power']:.2f} W; "
                      f"wind ({wind}) m/s", fontsize=8)
    axs[2].set_xlabel("arrows: the current at t = 0; blank: cannot hold station", fontsize=8)
    return fig


# ----------------------------------------------------------------------------- comparisons
def make_compare_figure(runs: Sequence[tuple[str, Mapping[str, Any], Mapping[str, np.ndarray]]]) -> Figure:
    """Figure 4.8: one colour per run (label), max-over-agents error norm, team control norm
    (mean over agents), H_norm."""
    import matplotlib as mpl

    fig = Figure(figsize=(13, 3.9), layout="constrained")
    axs = fig.subplots(1, 3)
    cyc = mpl.rcParams["axes.prop_cycle"].by_key()["color"]
    for r, (label, _s, m) in enumerate(runs):
        c = cyc[r % len(cyc)]
        t = m["t"]
        N = len(t) - 1
        axs[0].plot(t, m["error_norm"].max(axis=1), color=c, lw=1.5, label=label)
        axs[1].plot(t[:N], m["command_norm"][:N].mean(axis=1), color=c, lw=1.5, label=label)
        axs[2].plot(t, m["H_norm"], color=c, lw=1.5, label=label)
    axs[0].set_title(r"max error norm $\max_i\|c_i - p_i\|$ (m)")
    axs[1].set_title(r"mean control norm $\|u_i\|$ (m/s)")
    axs[2].set_title(r"normalized coverage $H_{norm}$")
    if all(np.all(m["error_norm"] > 0) for _, _, m in runs):
        axs[0].set_yscale("log")
    for a in axs:
        a.set_xlabel("t (s)")
        a.grid(alpha=0.3)
    axs[2].legend(fontsize=8)
    return fig


def plot_compare(run_dirs: Sequence[str | Path], out_path: str | Path, *,
                 labels: Sequence[str] | None = None, dpi: int = DPI) -> Path:
    """Overlay several finished runs (typically one per controller) like the thesis's Fig. 4.8.

    Parameters
    ----------
    run_dirs: run folders (each with ``summary.json`` and ``metrics.npz``).
    out_path: the image to write (``.png`` or ``.svg``; parent folders are created).
    labels: legend entries (default: each run's ``summary["controller"]``).

    Returns ``Path(out_path)``. Panels: max-over-agents error norm (log scale), mean control
    norm, H_norm, all against time.
    """
    from ..outputs import load_run

    runs = []
    for k, d in enumerate(run_dirs):
        s, m = load_run(d)
        runs.append((labels[k] if labels else str(s.get("controller", Path(d).name)), s, m))
    return save_figure(make_compare_figure(runs), out_path, dpi=dpi)


def _energy_table(table) -> tuple[list[str], np.ndarray]:
    """(controller names, energies (C, n)) from a mapping or a list of rows (see plot_energy_bars)."""
    if isinstance(table, Mapping):
        names = [str(k) for k in table]
        rows = [np.atleast_1d(np.asarray(v, float)) for v in table.values()]
    else:
        grouped: dict[str, dict[int, float]] = {}
        for row in table:
            ctrl = str(row["controller"])
            if "agent_energy" in row:
                for i, e in enumerate(row["agent_energy"]):
                    grouped.setdefault(ctrl, {})[i] = float(e)
            else:
                agent = int(row.get("agent", 1)) - 1
                val = row["energy"] if "energy" in row else row["team_energy"]
                grouped.setdefault(ctrl, {})[agent] = float(val)
        names = list(grouped)
        rows = [np.array([g[i] for i in sorted(g)]) for g in grouped.values()]
    n = max(len(r) for r in rows)
    E = np.full((len(rows), n), np.nan)
    for c, r in enumerate(rows):
        E[c, : len(r)] = r
    return names, E


def make_energy_figure(table) -> Figure:
    """Figure 4.13: grouped bars, agents on the x axis, one bar per controller; a second
    panel with the team total per controller."""
    import matplotlib as mpl

    names, E = _energy_table(table)
    C, n = E.shape
    fig = Figure(figsize=(11, 4.2), layout="constrained")
    ax, axt = fig.subplots(1, 2, width_ratios=[2.2, 1])
    cyc = mpl.rcParams["axes.prop_cycle"].by_key()["color"]
    w = 0.8 / C
    x = np.arange(n)
    for c in range(C):
        ax.bar(x + (c - (C - 1) / 2) * w, E[c], w, color=cyc[c % len(cyc)], label=names[c])
    ax.set_xticks(x, [f"agent {i + 1}" for i in range(n)])
    ax.set_ylabel(r"energy $\int\|u_i\|^2 dt$ (m²/s)")
    ax.set_title("energy per agent")
    ax.legend(fontsize=8)
    tot = np.nansum(E, axis=1)
    axt.bar(np.arange(C), tot, color=[cyc[c % len(cyc)] for c in range(C)])
    axt.set_xticks(np.arange(C), names, rotation=30, ha="right")
    axt.set_title("team energy")
    for a in (ax, axt):
        a.grid(axis="y", alpha=0.3)
    return fig


def plot_energy_bars(table, out_path: str | Path, *, dpi: int = DPI) -> Path:
    """Energy bars like the thesis's Figure 4.13; returns ``Path(out_path)``.

    ``table`` is either

    * a mapping ``{controller: per-agent energies (sequence of n floats)}`` (a single float
      = team energy only), or
    * a list of row dicts, each with ``"controller"`` and either ``"agent_energy"`` (list of n
      floats, e.g. straight from ``summary.json``), or ``"agent"`` (1-based) and ``"energy"``
      (one row per agent), or ``"team_energy"`` (one row per controller).

    Left panel: grouped bars per agent (one colour per controller); right: team totals.
    """
    return save_figure(make_energy_figure(table), out_path, dpi=dpi)
