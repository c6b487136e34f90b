"""The report's figures (the paper's Fig. 3-9 for our runs), drawn with matplotlib, returned as inline SVG.

Every figure is a `matplotlib.figure.Figure` (no pyplot state), saved as SVG with text kept
as text (small, searchable), a fixed hash salt and no date, then given ids unique to the
figure: several SVGs live in one HTML document, which has one id namespace. Long series are
thinned to at most MAX_LINE_POINTS per line keeping each bucket's extremes, so force peaks
and contact spikes survive; scatter clouds keep at most MAX_SCATTER_POINTS, picked evenly.
"""

from __future__ import annotations

import io
import math
import re
from dataclasses import dataclass
from typing import Any, Callable

import matplotlib

matplotlib.use("Agg")  # before anything imports pyplot; the report never opens a window

import numpy as np  # noqa: E402
from matplotlib.backends.backend_svg import FigureCanvasSVG  # noqa: E402
from matplotlib.figure import Figure  # noqa: E402

from ..storage import MODE_EXCITATION, RunData  # noqa: E402
from .paper import PAPER_TF, PAPER_VALUES  # noqa: E402

MAX_LINE_POINTS = 4000
MAX_SCATTER_POINTS = 2500
WIDTH_IN = 9.0

RC = {
    "svg.hashsalt": "coactbench",
    "svg.fonttype": "none",
    "font.size": 9.0,
    "font.family": "sans-serif",
    "axes.titlesize": 9.5,
    "axes.labelsize": 9.0,
    "legend.fontsize": 8.0,
    "xtick.labelsize": 8.0,
    "ytick.labelsize": 8.0,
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


def thin(t: np.ndarray, *ys: np.ndarray, max_points: int = MAX_LINE_POINTS) -> tuple[np.ndarray, ...]:
    """At most max_points of (t, y...) for a line plot: per bucket the first sample and each series' min and max.

    With several series the extremes of each are kept (at their own times), so every line
    still reaches its true peaks.
    """
    t = np.asarray(t, dtype=float)
    ys = tuple(np.asarray(y, dtype=float) for y in ys)
    n = t.size
    if n <= max_points:
        return (t, *ys)
    per_bucket = 1 + 2 * len(ys)
    buckets = max(1, max_points // per_bucket)
    edges = np.linspace(0, n, buckets + 1).astype(int)
    keep = [edges[:-1]]
    for y in ys:
        for pick in (np.argmin, np.argmax):
            keep.append(np.array([a + int(pick(y[a:b])) for a, b in zip(edges[:-1], edges[1:]) if b > a]))
    idx = np.unique(np.concatenate(keep + [np.array([n - 1])]))
    return (t[idx], *(y[idx] for y in ys))


def even_pick(n: int, max_points: int = MAX_SCATTER_POINTS) -> np.ndarray:
    """Indices of at most max_points items spread evenly over n."""
    if n <= max_points:
        return np.arange(n)
    return np.unique(np.linspace(0, n - 1, max_points).round().astype(int))


def _new_figure(height_in: float) -> Figure:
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
        ax.set_position([round(x, 4), round(y, 4), round(w, 4), round(h, 4)])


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


def _finish(fig: Figure, figure_id: str, caption: str) -> FigureSvg:
    return FigureSvg(figure_id, caption, to_svg(fig, figure_id))


def _vline(ax, x: float | None, label: str | None = None, **kw) -> None:
    if x is not None and math.isfinite(x):
        ax.axvline(x, label=label, **kw)


def _fmt(value: float | None, digits: int = 4) -> str:
    return "—" if value is None else f"{value:.{digits}g}"


# ----------------------------------------------------------------------------- step (Fig. 3)


def step_figures(ctx: FigureContext, prefix: str) -> list[FigureSvg]:
    s = ctx.run.samples
    t, command, constraint = s["t"], s["command"], s["constraint"]
    out = []
    with matplotlib.rc_context(RC):
        fig = _new_figure(2.8)
        ax = fig.add_subplot()
        tt, cc, yy = thin(t, command, constraint)
        ax.step(tt, cc, where="post", color=C_CMD, lw=0.9, label="command")
        ax.plot(tt, yy, color=C_OUT, label="constraint (USM encoder)")
        ax.set_xlabel("time (s)")
        ax.set_ylabel("angle (deg)")
        ax.set_title("Steps of growing amplitude: command and response")
        ax.legend(loc="upper left")
        out.append(_finish(fig, f"{prefix}-steps", "Fig. 3: the commanded steps and the constraint's response."))

        rows = [r for r in (ctx.value("steps") or []) if isinstance(r, dict) and r.get("t_s") is not None]
        if rows:
            out.append(_step_overlay(ctx, rows, prefix))
    return out


def _step_overlay(ctx: FigureContext, rows: list[dict], prefix: str) -> FigureSvg:
    s = ctx.run.samples
    t, command, constraint = s["t"], s["command"], s["constraint"]
    ts = ctx.sample_period_s
    settle = [r.get("settling_time_s") for r in rows if isinstance(r.get("settling_time_s"), (int, float))]
    horizon = max(0.06, 1.6 * max(settle)) if settle else 0.08
    starts = sorted(float(r["t_s"]) for r in rows)
    fig = _new_figure(3.4)
    ax = fig.add_subplot()
    cmap = matplotlib.colormaps["viridis"]
    ax.axhspan(0.98, 1.02, color=C_EST, alpha=0.12, lw=0, label="±2 % band")
    for level in (0.1, 0.9):
        ax.axhline(level, color="#555555", lw=0.6, ls=":")
    for k, row in enumerate(rows):
        t0 = float(row["t_s"])
        later = [x for x in starts if x > t0 + ts / 2]
        end = min(t0 + horizon, later[0] if later else t0 + horizon)
        i0 = int(np.searchsorted(t, t0 - ts / 2))
        i1 = int(np.searchsorted(t, end))
        if i0 <= 0 or i1 - i0 < 3:
            continue
        before = float(command[i0 - 1])
        after = float(command[min(i0 + 1, t.size - 1)])
        change = after - before
        if change == 0:
            continue
        base = float(constraint[i0 - 1])
        x_ms = (t[i0 - 1:i1] - t0) * 1000.0
        y = (constraint[i0 - 1:i1] - base) / change
        colour = cmap(k / max(len(rows) - 1, 1) * 0.9)
        amp = row.get("amplitude_deg", change)
        ax.plot(x_ms, y, color=colour, lw=1.0, label=f"{amp:+g}°")
        for key, marker in (("delay_s", "o"), ("settling_time_s", "s")):
            value = row.get(key)
            if isinstance(value, (int, float)) and math.isfinite(value):
                yv = float(np.interp(value * 1000.0, x_ms, y))
                ax.plot([value * 1000.0], [yv], marker=marker, ms=4.5, mfc="none", color=colour, lw=0)
    delay = ctx.number("delay_s")
    rise = ctx.number("rise_time_s")
    settling = ctx.number("settling_time_s")
    _vline(ax, None if delay is None else delay * 1000, f"median delay {_fmt(delay * 1000 if delay else None, 3)} ms",
           color=C_OUT, ls="--", lw=0.9)
    reached = ctx.number("time_to_final_s")
    _vline(ax, None if reached is None else reached * 1000,
           f"median target reached {_fmt(reached * 1000 if reached else None, 3)} ms", color=C_EST, ls="--", lw=0.9)
    _vline(ax, None if settling is None else settling * 1000,
           f"median settling {_fmt(settling * 1000 if settling else None, 3)} ms", color=C_MODEL, ls="--", lw=0.9)
    for key, label in (("delay_s", "paper: delay 7 ms"), ("settling_time_s", "paper: target ≈ 18 ms")):
        pv = PAPER_VALUES.get(("step", key))
        if pv:
            ax.axvline(pv.value * 1000, color=C_PAPER, ls=":", lw=1.1, label=label)
    ax.set_xlim(-0.1 * horizon * 1000, horizon * 1000)
    ax.set_xlabel("time from the command change (ms)")
    ax.set_ylabel("constraint change / command change")
    title = "Step responses overlaid (○ delay, □ settled)"
    if rise is not None:
        title += f"; median rise time (10–90 %) {rise * 1000:.3g} ms"
    ax.set_title(title)
    ax.legend(loc="upper left", bbox_to_anchor=(1.01, 1.0), borderaxespad=0)
    return _finish(fig, f"{prefix}-overlay",
                   "Fig. 3, overlaid: each step normalised by its command change, with its delay (first move of one "
                   "count) and settling time (into ±2 % or ±1 count) marked; dotted grey lines are the paper's values.")


# ----------------------------------------------------------------------------- mls (Fig. 4, 5)


def _mls_span(ctx: FigureContext) -> slice:
    s = ctx.run.samples
    idx = np.nonzero(s["mode"] == MODE_EXCITATION)[0]
    if idx.size:
        return slice(int(idx[0]), int(idx[-1]) + 1)
    start = ctx.number("excitation_start_s")
    i0 = int(np.searchsorted(s["t"], start - ctx.sample_period_s / 2)) if start is not None else 0
    return slice(i0, s["t"].size)


def mls_model_output(ctx: FigureContext) -> tuple[slice, np.ndarray] | None:
    """The identified model's simulated output over the excitation span (absolute degrees), as estimate_tf scores it."""
    from ..analysis.sysid import simulate_tf

    model = ctx.value("model")
    if not isinstance(model, dict) or not model.get("num") or not model.get("den"):
        return None
    span = _mls_span(ctx)
    u = ctx.run.samples["command"][span]
    y = ctx.run.samples["constraint"][span]
    if u.size < 2:
        return None
    offset = float(y[0])  # the record starts at rest: the reference is where the motor stood
    y_model = simulate_tf(model["num"], model["den"], float(model.get("delay_s") or 0.0), u - offset,
                          ctx.sample_period_s) + offset
    return span, y_model


def mls_figures(ctx: FigureContext, prefix: str) -> list[FigureSvg]:
    from ..analysis.sysid import fit_percent

    s = ctx.run.samples
    span = _mls_span(ctx)
    t, u, y = s["t"][span], s["command"][span], s["constraint"][span]
    n_est = ctx.value("estimation_samples")
    n_est = int(n_est) if isinstance(n_est, (int, float)) and 0 < n_est < t.size else t.size // 2
    out = []
    with matplotlib.rc_context(RC):
        fig = _new_figure(4.0)
        ax_y, ax_u = fig.subplots(2, 1, sharex=True)
        for ax, series, name in ((ax_y, y, "output (deg)"), (ax_u, u, "MLS input (deg)")):
            for part, colour, label in ((slice(0, n_est + 1), C_EST, "estimation"),
                                        (slice(n_est, t.size), C_VAL, "validation")):
                tt, ss = thin(t[part], series[part], max_points=MAX_LINE_POINTS // 2)
                if ax is ax_u:
                    ax.step(tt, ss, where="post", color=colour, lw=0.9, label=label)
                else:
                    ax.plot(tt, ss, color=colour, lw=0.9, label=label)
            ax.set_ylabel(name)
        ax_y.axvline(t[n_est], color="#333333", lw=0.8, ls="--")
        ax_u.axvline(t[n_est], color="#333333", lw=0.8, ls="--")
        ax_y.legend(loc="upper right", ncols=2)
        ax_y.set_title(f"MLS identification record: {n_est} samples for estimation, {t.size - n_est} for validation")
        ax_u.set_xlabel("time (s)")
        out.append(_finish(fig, f"{prefix}-record",
                           "Fig. 4: the measured output (top) and the MLS input (bottom); green is used for "
                           "estimation, red for validation."))

        simulated = mls_model_output(ctx)
        if simulated is not None:
            _, y_model = simulated
            val = slice(n_est, t.size)
            recomputed = fit_percent(y[val] - y[0], y_model[val] - y[0]) if t.size - n_est > 1 else None
            reported = ctx.number("fit_percent")
            fig = _new_figure(5.0)
            grid = fig.add_gridspec(3, 1, height_ratios=[3, 2.4, 1.3])
            ax = fig.add_subplot(grid[0])
            ax_z = fig.add_subplot(grid[1])
            ax_r = fig.add_subplot(grid[2], sharex=ax)
            tt, ym, yy = thin(t[val], y_model[val], y[val])
            ax.plot(tt, yy, color=C_OUT, lw=1.0, label="measured")
            ax.plot(tt, ym, color=C_MODEL, lw=1.0, ls="--", label="model (simulated from the command)")
            ax.set_ylabel("constraint (deg)")
            ax.legend(loc="upper right", ncols=2)
            title = f"Validation: fit {_fmt(reported, 4)} %"
            if recomputed is not None:
                title += f" (recomputed here: {recomputed:.4g} %)"
            ax.set_title(title)
            # a close look at the first half second, where the two curves can be told apart
            z_end = int(np.searchsorted(t, t[n_est] + 0.5))
            zoom = slice(n_est, max(z_end, n_est + 2))
            ax_z.step(t[zoom], u[zoom], where="post", color=C_CMD, lw=0.8, label="command")
            ax_z.plot(t[zoom], y[zoom], color=C_OUT, lw=1.1, marker=".", ms=2, label="measured")
            ax_z.plot(t[zoom], y_model[zoom], color=C_MODEL, lw=1.1, ls="--", label="model")
            ax_z.set_ylabel("zoom (deg)")
            ax_z.legend(loc="upper right", ncols=3)
            ax.axvspan(t[zoom.start], t[zoom.stop - 1], color="#9a9a9a", alpha=0.2, lw=0)
            tr, rr = thin(t[val], y[val] - y_model[val])
            ax_r.plot(tr, rr, color="#444444", lw=0.7)
            ax_r.set_ylabel("residual (deg)")
            ax_r.set_xlabel("time (s)")
            out.append(_finish(fig, f"{prefix}-validation",
                               "The measured output against the identified model's simulated output on the "
                               "validation part (not used for fitting); fit = 100·(1 − ‖y − ŷ‖/‖y − ȳ‖)."))
        bode = _mls_bode(ctx, prefix)
        if bode is not None:
            out.append(bode)
    return out


def tf_response(num: list[float], den: list[float], delay_s: float, freq_hz: np.ndarray) -> np.ndarray:
    s = 2j * np.pi * np.asarray(freq_hz, dtype=float)
    return np.polyval(num, s) / np.polyval(den, s) * np.exp(-s * delay_s)


def _mls_bode(ctx: FigureContext, prefix: str) -> FigureSvg | None:
    model = ctx.value("model")
    fr = ctx.value("frequency_response")
    if not isinstance(model, dict) and not isinstance(fr, dict):
        return None
    fr = fr if isinstance(fr, dict) else {}
    f_np = np.asarray(fr.get("freq_hz") or [], dtype=float)
    lo = 0.5 if f_np.size == 0 else max(0.1, float(f_np[f_np > 0].min()) / 2) if np.any(f_np > 0) else 0.5
    hi = 200.0 if f_np.size == 0 else max(100.0, float(f_np.max()) * 1.2)
    grid = np.geomspace(lo, hi, 600)
    fig = _new_figure(5.2)
    ax_m, ax_p, ax_c = fig.subplots(3, 1, sharex=True, height_ratios=[3, 2.2, 1.3])
    paper = tf_response(PAPER_TF["num"], PAPER_TF["den"], PAPER_TF["delay_s"], grid)
    ax_m.semilogx(grid, 20 * np.log10(np.abs(paper)), color=C_PAPER, ls=":", lw=1.3, label="paper, Eq. 3")
    ax_p.semilogx(grid, np.degrees(np.unwrap(np.angle(paper))), color=C_PAPER, ls=":", lw=1.3)
    if f_np.size:
        mag = np.asarray(fr.get("magnitude_db") or [], dtype=float)
        phase = np.asarray(fr.get("phase_deg") or [], dtype=float)
        coh = np.asarray(fr.get("coherence") or [], dtype=float)
        if mag.size == f_np.size:
            ax_m.semilogx(f_np, mag, ls="none", marker="o", ms=3, color=C_OUT, label="measured (Welch H1)")
        if phase.size == f_np.size:
            ax_p.semilogx(f_np, phase, ls="none", marker="o", ms=3, color=C_OUT)
        if coh.size == f_np.size:
            ax_c.semilogx(f_np, coh, marker="o", ms=2.5, lw=0.8, color=C_OUT)
    if isinstance(model, dict) and model.get("num") and model.get("den"):
        h = tf_response(model["num"], model["den"], float(model.get("delay_s") or 0.0), grid)
        ax_m.semilogx(grid, 20 * np.log10(np.abs(h)), color=C_MODEL, label="identified model")
        ax_p.semilogx(grid, np.degrees(np.unwrap(np.angle(h))), color=C_MODEL)
        dc = abs(float(np.polyval(model["num"], 0.0) / np.polyval(model["den"], 0.0)))
        if dc > 0:
            ax_m.axhline(20 * np.log10(dc) - 3.0103, color=C_LIMIT, lw=0.6, ls="--")
    cutoff = ctx.number("cutoff_hz")
    for ax in (ax_m, ax_p, ax_c):
        _vline(ax, cutoff, None, color=C_LIMIT, lw=1.0)
    if cutoff is not None:
        ax_m.annotate(f"cut-off {cutoff:.3g} Hz", xy=(cutoff, 0.04), xycoords=("data", "axes fraction"),
                      xytext=(4, 0), textcoords="offset points", color=C_LIMIT, fontsize=8)
    ax_m.set_ylabel("magnitude (dB)")
    ax_p.set_ylabel("phase (deg)")
    ax_c.set_ylabel("coherence")
    ax_c.set_ylim(0, 1.05)
    ax_c.set_xlabel("frequency (Hz)")
    ax_m.set_xlim(lo, hi)
    ax_m.legend(loc="lower left")
    ax_m.set_title("Bode diagram of the identified model over the non-parametric estimate")
    return _finish(fig, f"{prefix}-bode",
                   "Fig. 5: the identified T(s) (with its delay) over the measured frequency response; trust the "
                   "measurement where the coherence is near 1. The red line marks the −3 dB cut-off.")


# ----------------------------------------------------------------------------- free space (Fig. 7)


def free_space_figures(ctx: FigureContext, prefix: str) -> list[FigureSvg]:
    s = ctx.run.samples
    t = s["t"]
    force = s["force"][:, ctx.force_axis]
    f_max = ctx.number("back_driving_force_max_n")
    f_rms = ctx.number("back_driving_force_rms_n")
    out = []
    with matplotlib.rc_context(RC):
        fig = _new_figure(3.6)
        ax_l, ax_f = fig.subplots(2, 1, sharex=True, height_ratios=[1.2, 2])
        tt, ll, cc = thin(t, s["link"], s["constraint"])
        ax_l.plot(tt, ll, color=C_OUT, lw=0.9, label="link")
        ax_l.plot(tt, cc, color=C_MODEL, lw=0.8, ls="--", label="constraint")
        ax_l.set_ylabel("angle (deg)")
        ax_l.legend(loc="upper right", ncols=2)
        tt, ff = thin(t, force)
        ax_f.plot(tt, ff, color=C_FORCE, lw=0.7, label="back-driving force")
        if f_max is not None:
            ax_f.axhline(f_max, color=C_MODEL, lw=0.9, ls="--", label=f"max |F| {f_max:.3g} N")
            ax_f.axhline(-f_max, color=C_MODEL, lw=0.9, ls="--")
        paper = PAPER_VALUES[("free_space", "back_driving_force_max_n")]
        ax_f.axhline(paper.value, color=C_PAPER, lw=1.1, ls=":", label="paper: < 0.4 N")
        ax_f.axhline(-paper.value, color=C_PAPER, lw=1.1, ls=":")
        ax_f.set_ylabel("force at the tip (N)")
        ax_f.set_xlabel("time (s)")
        title = "Back-driving force in free space"
        if f_rms is not None:
            title += f" (rms {f_rms:.3g} N)"
        ax_f.set_title(title)
        ax_f.legend(loc="upper right", ncols=3)
        out.append(_finish(fig, f"{prefix}-force", "Fig. 7: the link's motion (top) and the force the hand needs "
                                                    "to move it while the constraint follows (bottom)."))

        from scipy.signal import savgol_filter

        from ..analysis.backdrive import tip_kinematics

        # the regression's own view: Savitzky-Golay velocity, acceleration and force on one kernel
        window_s = ctx.number("friction_fit_window_s") or 0.05
        v, acc, window = tip_kinematics(t, s["link"], ctx.link_radius_m, smoothing_window_s=window_s)
        smooth = savgol_filter(force, window, 3, mode="interp") if force.size > window else force
        mass = ctx.number("apparent_mass_kg")
        friction = smooth - (mass or 0.0) * acc
        idx = np.nonzero(s["mode"] == 0)[0]
        idx = idx[even_pick(idx.size)]
        fig = _new_figure(3.4)
        ax = fig.add_subplot()
        ax.plot(v[idx], friction[idx], ls="none", marker=".", ms=2.0, alpha=0.45, color=C_FORCE,
                label=f"samples (smoothed over the regression's {window_s * 1e3:.0f} ms)")
        fc = ctx.number("coulomb_friction_n")
        b = ctx.number("viscous_damping_n_s_per_m")
        if fc is not None or b is not None:
            vmax = float(np.max(np.abs(v[idx]))) if idx.size else 0.1
            grid = np.linspace(-vmax, vmax, 401)
            fit = (fc or 0.0) * np.sign(grid) + (b or 0.0) * grid
            ax.plot(grid, fit, color=C_MODEL, lw=1.5,
                    label=f"F = {_fmt(fc, 3)} N·sign(v) + {_fmt(b, 3)} N·s/m·v")
        ax.set_xlabel("tip velocity v (m/s)")
        ax.set_ylabel("force − m·a (N)" if mass is not None else "force (N)")
        title = "Force against velocity: Coulomb and viscous friction"
        if mass is not None:
            title += f" (inertia m·a removed, m = {mass:.3g} kg)"
        r2 = ctx.number("friction_fit_r_squared")
        if r2 is not None:
            title += f"; R² {r2:.3f}"
        ax.set_title(title)
        ax.legend(loc="upper left")
        out.append(_finish(fig, f"{prefix}-friction",
                           "Force against tip velocity (Savitzky-Golay derivatives of the link encoder) with the "
                           "friction fit F = f_c·sign(v) + b·v; samples near a reversal are in stick and were "
                           "left out of the fit."))
    return out


# ----------------------------------------------------------------------------- clearance sweep (Fig. 6)


def clearance_sweep_figures(ctx: FigureContext, prefix: str) -> list[FigureSvg]:
    s = ctx.run.samples
    t, link, constraint = s["t"], s["link"], s["constraint"]
    max_c = ctx.max_clearance_deg
    contacts = [e.t for e in ctx.run.events if e.message.startswith("contact")]
    out = []
    with matplotlib.rc_context(RC):
        fig = _new_figure(4.4)
        ax_a, ax_b = fig.subplots(2, 1, sharex=True)
        tt, ll, cc = thin(t, link, constraint)
        ax_a.plot(tt, ll, color=C_OUT, lw=0.9, label="link")
        ax_a.plot(tt, cc, color=C_MODEL, lw=0.8, ls="--", label="constraint")
        ax_a.set_ylabel("angle (deg)")
        ax_a.set_title("(a) link motion")
        ax_a.legend(loc="upper left", ncols=2)
        tt, gap = thin(t, link - constraint)
        ax_b.plot(tt, gap, color=C_OUT, lw=0.8, label="link − constraint")
        for sign in (1, -1):
            ax_b.axhline(sign * max_c, color=C_LIMIT, lw=0.9, ls="--",
                         label=f"max clearance ±{max_c:g}°" if sign > 0 else None)
        for k, tc in enumerate(contacts):
            for ax in (ax_a, ax_b):
                ax.axvline(tc, color=C_LIMIT, lw=0.8, ls=":", label="contact" if (k == 0 and ax is ax_b) else None)
        ax_b.set_ylabel("clearance (deg)")
        ax_b.set_xlabel("time (s)")
        ax_b.set_title("(b) clearance over time")
        ax_b.legend(loc="upper left", ncols=3)
        out.append(_finish(fig, f"{prefix}-motion", "Fig. 6 (a, b): the link's motion with the constraint "
                                                     "following it, and the clearance between them."))

        rows = [r for r in (ctx.value("half_cycles") or []) if isinstance(r, dict)]
        fig = _new_figure(3.6)
        ax = fig.add_subplot()
        amps = np.array([abs(float(r["amplitude_deg"])) for r in rows if r.get("amplitude_deg") is not None
                         and r.get("clearance_deg") is not None])
        gaps = np.array([abs(float(r["clearance_deg"])) for r in rows if r.get("amplitude_deg") is not None
                         and r.get("clearance_deg") is not None])
        if amps.size:
            ax.plot(amps, gaps, ls="none", marker="o", ms=4, color=C_OUT, label="half-cycles")
        collision = ctx.number("collision_amplitude_deg")
        predicted = ctx.number("predicted_collision_amplitude_deg")
        a_hi = max([float(amps.max()) if amps.size else 0.0, collision or 0.0, predicted or 0.0, 10.0]) * 1.08
        grid = np.linspace(0, a_hi, 50)
        slope, intercept = ctx.number("clearance_slope"), ctx.number("clearance_intercept_deg")
        r2 = ctx.number("r_squared")
        if slope is not None:
            ax.plot(grid, slope * grid + (intercept or 0.0), color=C_OUT, lw=1.2,
                    label=f"fit {slope:.4f}·A {(intercept or 0.0):+.4f}°" + (f" (R² {r2:.4f})" if r2 is not None else ""))
        model = ctx.number("model_slope")
        if model is not None:
            ax.plot(grid, model * grid, color=C_MODEL, lw=1.2, ls="--", label=f"model {model:.4f}·A (Eq. 5–9)")
        ax.plot(grid, 0.0464 * grid - 0.0379, color=C_PAPER, lw=1.1, ls=":", label="paper 0.0464·A − 0.0379° (Eq. 10)")
        ax.axhline(max_c, color=C_LIMIT, lw=0.9, ls="--", label=f"max clearance {max_c:g}°")
        _vline(ax, collision, f"collision at {_fmt(collision, 4)}°", color=C_LIMIT, lw=0.8, ls=":")
        _vline(ax, predicted, f"predicted {_fmt(predicted, 4)}°", color=C_MODEL, lw=0.8, ls=":")
        ax.set_xlim(0, a_hi)
        ax.set_ylim(bottom=0)
        ax.set_xlabel("link amplitude A (deg)")
        ax.set_ylabel("clearance (deg)")
        ax.set_title("(c) clearance against amplitude")
        ax.legend(loc="upper left")
        out.append(_finish(fig, f"{prefix}-fit", "Fig. 6 (c): per half-cycle the peak clearance against the peak "
                                                  "link amplitude, the fitted line, our model and the paper's fit."))
    return out


# ----------------------------------------------------------------------------- virtual wall (Fig. 8, 9)


def wall_penetration_mm(ctx: FigureContext, contact_link_deg: float) -> np.ndarray:
    sign = -1.0 if str(ctx.protocol.get("side", "positive")) == "negative" else 1.0
    return sign * np.radians(ctx.run.samples["link"] - contact_link_deg) * ctx.link_radius_m * 1000.0


def virtual_wall_figures(ctx: FigureContext, prefix: str) -> list[FigureSvg]:
    s = ctx.run.samples
    t = s["t"]
    sign = -1.0 if str(ctx.protocol.get("side", "positive")) == "negative" else 1.0
    force = sign * s["force"][:, ctx.force_axis]
    contact_link = ctx.number("contact_link_deg")
    t_contact = ctx.number("contact_t_s")
    t_slip = ctx.number("slip_t_s")
    if contact_link is None:
        constrained = np.nonzero(s["mode"] == 1)[0]
        contact_link = float(s["link"][constrained[0]]) if constrained.size else float(s["link"][0])
    pen = wall_penetration_mm(ctx, contact_link)
    one_count_mm = math.radians(ctx.resolution_deg) * ctx.link_radius_m * 1000.0
    out = []
    with matplotlib.rc_context(RC):
        t_from = max(float(t[0]), (t_contact if t_contact is not None else float(t[0])) - 1.5)
        i0 = int(np.searchsorted(t, t_from))
        fig = _new_figure(4.2)
        ax_p, ax_f = fig.subplots(2, 1, sharex=True)
        tt, pp, ff = thin(t[i0:], pen[i0:], force[i0:])
        ax_p.plot(tt, pp, color=C_OUT, lw=1.0, label="penetration")
        top = max(float(np.max(pen[i0:])) if pen[i0:].size else 0.0, 2 * one_count_mm) * 1.15
        ax_p.axhspan(0, top, color="#9a9a9a", alpha=0.25, lw=0, label="inside the wall")
        ax_p.axhline(one_count_mm, color="#555555", lw=0.6, ls=":", label=f"one count ({one_count_mm:.4f} mm)")
        # the approach comes from far outside: show its last part, keep the scale for what happens inside
        ax_p.set_ylim(-max(0.5, 0.6 * top), top)
        ax_p.set_ylabel("penetration (mm)")
        ax_p.set_title("Virtual wall: penetration and force")
        ax_f.plot(tt, ff, color=C_FORCE, lw=0.9, label="force into the wall")
        bt = ctx.number("breakthrough_force_n")
        if bt is not None:
            ax_f.axhline(bt, color=C_MODEL, lw=0.9, ls="--", label=f"breakthrough {bt:.3g} N")
        ax_f.axhline(4.0, color=C_PAPER, lw=1.1, ls=":", label="paper ≈ 4 N")
        for ax in (ax_p, ax_f):
            _vline(ax, t_contact, "contact" if ax is ax_f else None, color="#333333", lw=0.8, ls="--")
            _vline(ax, t_slip, "slip" if ax is ax_f else None, color=C_LIMIT, lw=0.9, ls="-.")
        if t_contact is not None:
            end = t_slip if t_slip is not None else float(t[-1])
            ax_f.axvspan(t_contact, end, color="#9a9a9a", alpha=0.18, lw=0)
        ax_f.set_ylabel("force (N)")
        ax_f.set_xlabel("time (s)")
        ax_p.legend(loc="upper left", bbox_to_anchor=(1.01, 1.0), borderaxespad=0)
        ax_f.legend(loc="upper left", bbox_to_anchor=(1.01, 1.0), borderaxespad=0)
        out.append(_finish(fig, f"{prefix}-time", "Fig. 8: penetration beyond the point of contact (top; grey: "
                                                   "inside the wall) and the force pushing into it (bottom)."))

        fig = _new_figure(3.6)
        ax = fig.add_subplot()
        j0 = int(np.searchsorted(t, t_contact)) if t_contact is not None else 0
        j1 = int(np.searchsorted(t, t_slip)) + 1 if t_slip is not None else t.size
        j1 = min(max(j1, j0 + 1), t.size)
        sel = np.arange(j0, j1)
        sel = sel[even_pick(sel.size)]
        ax.plot(pen[sel], force[sel], ls="none", marker=".", ms=3, alpha=0.6, color=C_FORCE,
                label="loading, contact to slip")
        f_zero = ctx.number("zero_penetration_force_n")
        k_bound = ctx.number("stiffness_resolution_bound_n_per_mm")
        k_reg = ctx.number("stiffness_regression_n_per_mm")
        x_hi = max(float(np.max(pen[sel])) if sel.size else 0.0, 3 * one_count_mm) * 1.1
        if k_bound is not None:
            ax.plot([0, one_count_mm], [0, k_bound * one_count_mm], color=C_MODEL, lw=1.4,
                    label=f"Eq. 11 bound: F over one count = {k_bound:.4g} N/mm")
        if k_reg is not None and sel.size:
            # a least-squares line passes through the centroid of its data: draw it there
            x0, f0 = float(np.mean(pen[sel])), float(np.mean(force[sel]))
            xs = np.linspace(max(0.0, x0 - 0.6 * x_hi), x_hi, 20)
            ax.plot(xs, f0 + k_reg * (xs - x0), color=C_EST, lw=1.2, ls="--",
                    label=f"regression over the loading {k_reg:.4g} N/mm")
        ax.plot([0, one_count_mm], [0, 61.5 * one_count_mm], color=C_PAPER, lw=1.1, ls=":",
                label="paper 61.5 N/mm (Eq. 11)")
        if f_zero is not None:
            ax.axhline(f_zero, color="#333333", lw=0.7, ls="--", label=f"largest force at zero penetration {f_zero:.3g} N")
        ax.axvline(one_count_mm, color="#555555", lw=0.6, ls=":")
        ax.set_xlim(-one_count_mm, x_hi)
        ax.set_xlabel("penetration (mm)")
        ax.set_ylabel("force (N)")
        ax.set_title("Force against penetration: the wall's stiffness")
        ax.legend(loc="lower right")
        out.append(_finish(fig, f"{prefix}-stiffness",
                           "Fig. 9: force against penetration from contact to slip; with the encoder's "
                           f"{one_count_mm:.4f} mm count, a wall that does not move by one count under F is at "
                           "least F/count stiff (Eq. 11)."))
    return out


FIGURES: dict[str, Callable[[FigureContext, str], list[FigureSvg]]] = {
    "step": step_figures,
    "mls": mls_figures,
    "free_space": free_space_figures,
    "clearance_sweep": clearance_sweep_figures,
    "virtual_wall": virtual_wall_figures,
}


def figures_for(kind: str, ctx: FigureContext, prefix: str) -> list[FigureSvg]:
    draw = FIGURES.get(kind)
    return [] if draw is None else draw(ctx, prefix)
