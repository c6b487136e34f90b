"""What the kinds' report figures and tables are drawn with: matplotlib set up for inline SVG.

Each kind draws its own figures (the paper's Fig. 3-9 for our runs) in its module under
`kinds/`, from a FigureContext, with these helpers. Every figure is a `matplotlib.figure.Figure` (no pyplot state), saved as SVG with text kept
as text (small, searchable), a fixed hash salt and no date, then given ids unique to the
figure: several SVGs live in one HTML document, which has one id namespace. Long series are
thinned to at most MAX_LINE_POINTS per line keeping each bucket's extremes, so force peaks
and contact spikes survive; scatter clouds keep at most MAX_SCATTER_POINTS, picked evenly.
"""

from __future__ import annotations

import io
import itertools
import math
import re
from dataclasses import dataclass
from typing import Any

import matplotlib

matplotlib.use("Agg")  # before anything imports pyplot; the report never opens a window

import numpy as np
from matplotlib.backends.backend_svg import FigureCanvasSVG
from matplotlib.figure import Figure

from ..storage import RunData

MAX_LINE_POINTS = 4000
MAX_SCATTER_POINTS = 2500
# Figures are drawn 7 in (504 pt) wide with no text under MIN_TEXT_PT. The page shows an SVG
# at most 1.5x its natural size and at least 480 px wide (scrolling in its own box below
# that), so the smallest text is 9-13.5 px at 1280 px and never under 8.6 px on a phone.
WIDTH_IN = 7.0
MIN_TEXT_PT = 9.0

# matplotlib types rc keys as a Literal of every rc name, which a dict of some of them is not
RC: dict[Any, Any] = {
    "svg.hashsalt": "coactbench",
    "svg.fonttype": "none",
    "font.size": 10.0,
    "font.family": "sans-serif",
    "axes.titlesize": 10.0,
    "axes.labelsize": 10.0,
    "legend.fontsize": MIN_TEXT_PT,
    "xtick.labelsize": MIN_TEXT_PT,
    "ytick.labelsize": MIN_TEXT_PT,
    "legend.handlelength": 1.8,
    "legend.columnspacing": 1.2,
    "axes.grid": True,
    "grid.alpha": 0.35,
    "grid.linewidth": 0.6,
    "lines.linewidth": 1.1,
    "path.simplify": True,
    "path.simplify_threshold": 0.2,
    "figure.dpi": 100,
}

# colours: the paper's Fig. 4 uses green for estimation and red for validation
C_CMD, C_OUT, C_MODEL, C_FORCE = "#7f7f7f", "#1f5fa8", "#d4572a", "#1f5fa8"
C_EST, C_VAL, C_PAPER, C_LIMIT = "#2a9d3c", "#c8302c", "#9a9a9a", "#c8302c"


@dataclass(frozen=True)
class FigureSvg:
    """A rendered figure: an id for the page, a caption, the SVG markup (trusted: made here)."""

    figure_id: str
    caption: str
    svg: str


@dataclass(frozen=True)
class FigureContext:
    """What a kind's figures are drawn from."""

    run: RunData
    results: dict[str, Any]  # name -> {"value", "unit", "ci95"?}, as in the analysis file
    rig: dict[str, Any]  # the run's /rig yaml, parsed
    protocol: dict[str, Any]  # the run's /protocol yaml, parsed

    def value(self, name: str, default: Any = None) -> Any:
        entry = self.results.get(name)
        if not isinstance(entry, dict):
            return default
        value = entry.get("value")
        return default if value is None else value

    def number(self, name: str) -> float | None:
        value = self.value(name)
        if isinstance(value, bool) or not isinstance(value, (int, float)) or not math.isfinite(value):
            return None
        return float(value)

    @property
    def sample_period_s(self) -> float:
        hz = self.run.attrs.get("sample_hz") or self.protocol.get("sample_hz") or 1000.0
        return 1.0 / float(hz)

    @property
    def link_radius_m(self) -> float:
        return float((self.rig.get("geometry") or {}).get("link_radius_m", 0.16))

    @property
    def max_clearance_deg(self) -> float:
        return float((self.rig.get("geometry") or {}).get("max_clearance_deg", 1.62))

    @property
    def resolution_deg(self) -> float:
        return float((self.rig.get("link_encoder") or {}).get("resolution_deg", 0.022))

    @property
    def force_axis(self) -> int:
        axis = str((self.rig.get("force_sensor") or {}).get("axis", "z")).lower()
        return {"x": 0, "y": 1, "z": 2}.get(axis, 2)


# ----------------------------------------------------------------------------- helpers


# rows the thinning reads at a time from a run's file-backed channels (storage.reader.Column)
READ_ROWS = 1 << 16


def thin(t: Any, *ys: Any, max_points: int = MAX_LINE_POINTS) -> tuple[np.ndarray, ...]:
    """At most max_points of (t, y...) for a line plot: per bucket the first sample and each series' min and max.

    With several series the extremes of each are kept (at their own times), so every line
    still reaches its true peaks: the min/max envelope draws as the whole trace does. The series
    are arrays or anything sliced by rows (a run's `column`), read READ_ROWS rows at a time, so a
    long run is thinned without being read whole; the points kept are the same either way.
    """
    n = len(t)
    if n <= max_points:
        return tuple(np.asarray(c[0:n], dtype=float) for c in (t, *ys))
    per_bucket = 1 + 2 * len(ys)
    buckets = max(1, max_points // per_bucket)
    edges = np.linspace(0, n, buckets + 1).astype(int)
    keep = [edges[:-1]]
    for y in ys:
        lows, highs = [], []
        for a0, b0, block in _bucket_groups(y, edges):
            for a, b in itertools.pairwise(edges[a0 : b0 + 1]):
                if b > a:
                    lows.append(a + int(np.argmin(block[a - edges[a0] : b - edges[a0]])))
                    highs.append(a + int(np.argmax(block[a - edges[a0] : b - edges[a0]])))
        keep += [np.array(lows, dtype=int), np.array(highs, dtype=int)]
    idx = np.unique(np.concatenate(keep + [np.array([n - 1])]))
    return tuple(_take(c, idx) for c in (t, *ys))


def _bucket_groups(y: Any, edges: np.ndarray):
    """(first bucket, one past the last, their rows) for runs of whole buckets of about READ_ROWS rows."""
    i, last = 0, edges.size - 1
    while i < last:
        j = i + 1
        while j < last and edges[j + 1] - edges[i] <= READ_ROWS:
            j += 1
        yield i, j, np.asarray(y[int(edges[i]) : int(edges[j])], dtype=float)
        i = j


def _take(column: Any, idx: np.ndarray) -> np.ndarray:
    """column[idx] for sorted indices, reading the rows READ_ROWS at a time."""
    if isinstance(column, np.ndarray):
        return np.asarray(column[idx], dtype=float)
    out = np.empty(idx.size)
    for start in range(0, len(column), READ_ROWS):
        lo, hi = np.searchsorted(idx, [start, start + READ_ROWS])
        if hi > lo:
            block = np.asarray(column[start : start + READ_ROWS], dtype=float)
            out[lo:hi] = block[idx[lo:hi] - start]
    return out


def even_pick(n: int, max_points: int = MAX_SCATTER_POINTS) -> np.ndarray:
    """Indices of at most max_points items spread evenly over n."""
    if n <= max_points:
        return np.arange(n)
    return np.unique(np.linspace(0, n - 1, max_points).round().astype(int))


def new_figure(height_in: float) -> Figure:
    fig = Figure(figsize=(WIDTH_IN, height_in), layout="constrained")
    FigureCanvasSVG(fig)
    return fig


_ID_ATTR = re.compile(r'\bid="([^"]+)"')
_ID_REF = re.compile(r'(\bid="|url\(#|href="#)([^")]+)')


def _freeze_layout(fig: Figure) -> None:
    """Run the constrained layout once, round every axes' position, then keep it fixed.

    The layout solver's result differs between processes in the last bits (1e-13), which
    would change clip-path ids and, now and then, a printed coordinate: rounding to 1e-4 of
    the figure (under 0.07 pt) makes the same data draw the same SVG in every process.
    """
    engine = fig.get_layout_engine()
    if engine is not None:
        engine.execute(fig)  # the layout alone: a full draw here would cost as much as the save
    positions = [(ax, ax.get_position().bounds) for ax in fig.axes]
    fig.set_layout_engine("none")
    for ax, (x, y, w, h) in positions:
        ax.set_position((round(x, 4), round(y, 4), round(w, 4), round(h, 4)))


def to_svg(fig: Figure, figure_id: str) -> str:
    """The figure as an <svg> element for inlining: no XML prolog, ids renamed figure_id-1, -2, ... in order."""
    buffer = io.StringIO()
    with matplotlib.rc_context(RC):
        _freeze_layout(fig)
        fig.savefig(buffer, format="svg", metadata={"Date": None})
    text = buffer.getvalue()
    start = text.find("<svg")
    text = text[start:] if start >= 0 else text
    defined = set(_ID_ATTR.findall(text))
    names: dict[str, str] = {}

    def rename(m: re.Match) -> str:
        old = m.group(2)
        if old not in defined:
            return m.group(0)
        if old not in names:
            names[old] = f"{figure_id}-{len(names) + 1}"
        return m.group(1) + names[old]

    return _ID_REF.sub(rename, text).strip()


def finish(fig: Figure, figure_id: str, caption: str) -> FigureSvg:
    return FigureSvg(figure_id, caption, to_svg(fig, figure_id))


def legend_below(fig: Figure, axes: Any = None, ncols: int | None = None, **kw: Any) -> None:
    """One legend for the figure, below its axes where it can hide no data; each label once.

    axes: the axes whose labelled artists go in (default all, in order); ncols: columns
    (default as many as fit in a 7 in figure with the labels' lengths).
    """
    labelled: dict[str, Any] = {}
    for ax in fig.axes if axes is None else axes:
        for handle, label in zip(*ax.get_legend_handles_labels(), strict=True):
            if label and not label.startswith("_"):
                labelled.setdefault(label, handle)
    if not labelled:
        return
    if ncols is None:
        longest = max(len(label) for label in labelled)
        ncols = max(1, min(len(labelled), 4, int(78 // (longest + 6))))
    fig.legend(list(labelled.values()), list(labelled), loc="outside lower center", ncols=ncols, **kw)


def vline(ax, x: float | None, label: str | None = None, **kw) -> None:
    if x is not None and math.isfinite(x):
        ax.axvline(x, label=label, **kw)


def fmt(value: float | None, digits: int = 4) -> str:
    return "—" if value is None else f"{value:.{digits}g}"


@dataclass(frozen=True)
class Table:
    """A structured result as rows of text, for the report."""

    title: str
    columns: tuple[str, ...]
    rows: tuple[tuple[str, ...], ...]
    collapsed: bool = False
