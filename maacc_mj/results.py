"""Runs in a notebook: :func:`load_run` gives a :class:`RunFolder` whose HTML representation
(Jupyter calls ``_repr_html_``) shows the summary table, the figure panels and the video;
:class:`~maacc_mj.runner.RunResult` and :class:`Comparison` use the same HTML.

    import maacc_mj
    r = maacc_mj.load_run("runs/static-density-lloyd-s0")
    r                      # in Jupyter: headline table, per-agent table, figures, video
    r.summary["team_energy"], r.metrics["H_norm"]

Images and the video are embedded as base64 ``data:`` URIs, not linked by relative path: a
path is resolved by the browser relative to the *notebook* (and only inside the Jupyter
server's root), so it breaks as soon as the run folder is elsewhere, the notebook is moved,
exported to HTML or viewed on GitHub/nbviewer; an embedded run is self-contained. The cost
is size (a figure is ≈ 100 kB, a 150 s video ≈ 1–3 MB), so a video larger than
``max_video_mb`` (25 MB by default) is linked by path instead, with a note.

:func:`maacc_mj.outputs.load_run` (the ``(summary, metrics)`` tuple the library uses
internally) is unchanged.
"""
from __future__ import annotations

import base64
import html
import io
from collections.abc import Mapping, Sequence
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

import numpy as np

__all__ = ["RunFolder", "load_run", "Comparison", "run_html", "summary_rows", "rendered_figures", "HEADLINE"]

#: The headline rows of a run's table: (summary key, label, format).
HEADLINE: tuple[tuple[str, str, str], ...] = (
    ("scenario", "scenario", "{}"),
    ("controller", "controller", "{}"),
    ("seed", "seed", "{}"),
    ("n_agents", "agents", "{}"),
    ("duration", "duration (s)", "{:g}"),
    ("team_energy", "team energy Σ∫‖u‖²dt (m²/s)", "{:.4f}"),
    ("team_physical_work", "team physical work (J)", "{:.4g}"),
    ("final_max_error", "final max ‖c − p‖ (m)", "{:.3g}"),
    ("H_norm_final", "H_norm(T)", "{:.4f}"),
    ("H_norm_mean", "mean H_norm", "{:.4f}"),
    ("settling_time", "settling time (s)", "{:.0f}"),
    ("wall_time_s", "wall time (s)", "{:.2f}"),
)

MAX_VIDEO_MB = 25.0


def _fmt(value: Any, fmt: str) -> str:
    if value is None:
        return "—"
    try:
        return fmt.format(value)
    except (ValueError, TypeError):
        return str(value)


def summary_rows(summary: Mapping[str, Any]) -> list[tuple[str, str]]:
    """(label, formatted value) of every :data:`HEADLINE` key the summary has."""
    return [(label, _fmt(summary.get(key), fmt)) for key, label, fmt in HEADLINE if key in summary]


def _table(head: Sequence[str], rows: Sequence[Sequence[str]]) -> str:
    th = "".join(f"<th>{html.escape(h)}</th>" for h in head)
    body = "".join("<tr>" + "".join(f"<td>{html.escape(str(c))}</td>" for c in r) + "</tr>" for r in rows)
    return f"<table><thead><tr>{th}</tr></thead><tbody>{body}</tbody></table>"


def _img_tag(png: bytes | Path, alt: str) -> str:
    data = png.read_bytes() if isinstance(png, Path) else png
    kind = "svg+xml" if data.lstrip()[:5] in (b"<?xml", b"<svg ") else "png"
    b64 = base64.b64encode(data).decode("ascii")
    return (f'<img src="data:image/{kind};base64,{b64}" alt="{html.escape(alt)}" '
            f'style="max-width:100%;height:auto">')


def _video_tag(path: Path, max_mb: float) -> str:
    size = path.stat().st_size
    if size > max_mb * 1e6:
        return (f"<p>video: <a href=\"{html.escape(path.as_posix())}\">{html.escape(str(path))}</a> "
                f"({size / 1e6:.1f} MB, larger than the {max_mb:g} MB embedding limit)</p>")
    b64 = base64.b64encode(path.read_bytes()).decode("ascii")
    if path.suffix.lower() == ".gif":
        return f'<img src="data:image/gif;base64,{b64}" alt="video" style="max-width:100%">'
    return ('<video controls loop muted playsinline style="max-width:100%">'
            f'<source src="data:video/mp4;base64,{b64}" type="video/mp4">'
            "your browser cannot play H.264 video</video>")


def _agent_rows(summary: Mapping[str, Any], metrics: Mapping[str, np.ndarray] | None) -> list[list[str]]:
    if metrics is None or "error_norm" not in metrics or "final_positions" not in summary:
        return []
    from .outputs import agent_table

    try:
        rows = agent_table(dict(summary), dict(metrics))
    except (KeyError, IndexError, TypeError):
        return []
    return [[str(r["agent"]), f"({r['final_x']:.3f}, {r['final_y']:.3f})", f"{r['final_error']:.3g}",
             f"{r['energy']:.4f}", _fmt(r["settling_time"], "{:.0f}")] for r in rows]


def run_html(summary: Mapping[str, Any], metrics: Mapping[str, np.ndarray] | None = None, *,
             figures: Sequence[tuple[str, bytes | Path]] = (), video: Path | None = None,
             title: str | None = None, source: str | None = None, max_video_mb: float = MAX_VIDEO_MB) -> str:
    """The HTML of one run: title, headline table, per-agent table, figures, video."""
    g = summary.get
    title = title or f"{g('scenario', '?')} — {g('controller', '?')} (seed {g('seed', '?')})"
    parts = ['<div class="maacc-run">', f"<h3>{html.escape(title)}</h3>"]
    if source:
        parts.append(f"<p><code>{html.escape(source)}</code></p>")
    parts.append(_table(["metric", "value"], summary_rows(summary)))
    agents = _agent_rows(summary, metrics)
    if agents:
        parts.append("<details><summary>per agent</summary>")
        parts.append(_table(["agent", "final position (m)", "final ‖c − p‖ (m)", "energy (m²/s)",
                             "settling time (s)"], agents))
        parts.append("</details>")
    for name, img in figures:
        parts.append(f"<p><b>{html.escape(name)}</b></p>" + _img_tag(img, name))
    if video is not None:
        parts.append("<p><b>video</b></p>" + _video_tag(Path(video), max_video_mb))
    parts.append("</div>")
    return "\n".join(parts)


def _figure_png(fig) -> bytes:
    buf = io.BytesIO()
    fig.savefig(buf, format="png", dpi=90)
    return buf.getvalue()


def rendered_figures(summary: Mapping[str, Any], metrics: Mapping[str, np.ndarray],
                     scenario: Any = None) -> list[tuple[str, bytes]]:
    """The run's figure panels rendered in memory (for a run without a folder)."""
    from .render import plots

    out = [("coverage_panels", _figure_png(plots.make_coverage_figure(summary, metrics)))]
    try:
        out.append(("snapshots", _figure_png(plots.make_snapshot_figure(summary, metrics, scenario))))
    except (KeyError, ValueError):  # a summary without its scenario definition
        pass
    return out


def folder_figures(run_dir: Path) -> list[tuple[str, Path]]:
    """``figures/*.png`` of a run folder (coverage panels first), by name."""
    figs = sorted((run_dir / "figures").glob("*.png"), key=lambda p: (p.stem != "coverage_panels", p.name))
    return [(p.stem, p) for p in figs]


def folder_video(run_dir: Path) -> Path | None:
    for name in ("video.mp4", "video.gif"):
        if (run_dir / name).is_file():
            return run_dir / name
    return None


@dataclass
class RunFolder:
    """A finished run folder, loaded (:func:`load_run`)."""

    path: Path
    summary: dict[str, Any]
    metrics: dict[str, np.ndarray] = field(repr=False)

    @property
    def controller(self) -> str:
        return str(self.summary.get("controller", "?"))

    @property
    def figures(self) -> list[Path]:
        """The PNG figures in ``figures/`` (``maacc-mj run`` writes them; ``plot()`` too)."""
        return [p for _, p in folder_figures(self.path)]

    @property
    def video(self) -> Path | None:
        """``video.mp4`` (else ``video.gif``) if the run has one (``maacc-mj render``)."""
        return folder_video(self.path)

    @property
    def scenario(self):
        """The scenario the run used (re-parsed from ``summary.json``)."""
        from .scenario import scenario_from_summary

        return scenario_from_summary(self.summary, str(self.path))

    @property
    def projection(self) -> Mapping[str, Any] | None:
        """The chart projection the run's metres are in (``summary.json``'s ``projection``:
        a GeoJSON scenario's), or None for a metric scenario."""
        return self.summary.get("projection")

    def to_lonlat(self, xy: Any) -> np.ndarray:
        """Positions (..., 2) in the run's metres (``metrics["positions"]``, ``final_positions``)
        → (lon, lat) degrees, WGS84, through the recorded projection (pyproj)."""
        proj = self.projection
        if proj is None:
            raise ValueError(f"{self.path}: the run's scenario has no chart projection (its positions are "
                             f"metres in its own frame; give [workspace] geojson or origin)")
        from pyproj import CRS, Transformer

        t = Transformer.from_crs(CRS.from_proj4(proj["local"]), CRS.from_epsg(4326), always_xy=True)
        q = np.asarray(xy, float)
        lon, lat = t.transform(q[..., 0], q[..., 1])
        return np.stack([np.asarray(lon, float), np.asarray(lat, float)], axis=-1)

    def plot(self) -> list[Path]:
        """Write the figures into the folder (:func:`maacc_mj.render.plots.plot_run`)."""
        from .render.plots import plot_run

        return plot_run(self.path)

    def html(self, *, max_video_mb: float = MAX_VIDEO_MB) -> str:
        figures: Sequence[tuple[str, bytes | Path]] = folder_figures(self.path)
        if not figures:  # a folder written with --no-figures: draw them in memory
            figures = rendered_figures(self.summary, self.metrics)
        return run_html(self.summary, self.metrics, figures=figures, video=self.video,
                        source=str(self.path), max_video_mb=max_video_mb)

    def _repr_html_(self) -> str:
        return self.html()


def load_run(run_dir: str | Path) -> RunFolder:
    """A finished run folder as a :class:`RunFolder` (refuses an incomplete one)."""
    from .outputs import load_run as load_tuple

    summary, metrics = load_tuple(run_dir)
    return RunFolder(Path(run_dir), summary, metrics)


@dataclass
class Comparison:
    """Several runs side by side: one column per run, and the thesis's Fig. 4.8 overlay."""

    runs: Sequence[Any]  # RunFolder, RunResult or (label, summary, metrics)
    labels: Sequence[str] | None = None

    def _triples(self) -> list[tuple[str, Mapping[str, Any], Mapping[str, np.ndarray]]]:
        out = []
        for k, r in enumerate(self.runs):
            if isinstance(r, tuple):
                label, s, m = r
            else:
                s, m = r.summary, r.metrics
                label = str(s.get("controller", f"run {k}"))
            out.append((self.labels[k] if self.labels else label, s, m))
        return out

    def table(self) -> list[list[str]]:
        """Rows (label, value per run) of the headline metrics."""
        tri = self._triples()
        return [[label] + [_fmt(s.get(key), fmt) for _, s, _ in tri]
                for key, label, fmt in HEADLINE if any(key in s for _, s, _ in tri)]

    def figure(self):
        from .render.plots import make_compare_figure

        return make_compare_figure(self._triples())

    def _repr_html_(self) -> str:
        tri = self._triples()
        parts = ['<div class="maacc-compare">', "<h3>" + html.escape(" vs ".join(t[0] for t in tri)) + "</h3>",
                 _table(["metric"] + [t[0] for t in tri], self.table()),
                 _img_tag(_figure_png(self.figure()), "comparison"), "</div>"]
        return "\n".join(parts)
