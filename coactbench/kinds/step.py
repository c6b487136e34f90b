"""Step responses (the paper's III.A, Fig. 3): steps of growing amplitude commanded to the USM
driver, each held (and returned to zero); delay, rise, settling, overshoot, steady-state error."""

from __future__ import annotations

import math
from typing import Any, Literal

import numpy as np
from pydantic import Field, field_validator

from . import register
from .base import (
    Analyzed,
    CommonProtocol,
    Kind,
    PaperValue,
    Result,
    ResultSpec,
    Schedule,
    Segment,
    jump_problem,
    settle_segment,
    whole_commands_problem,
)


class StepProtocol(CommonProtocol):
    kind: Literal["step"]
    amplitudes_deg: list[float] = Field(min_length=1)
    hold_s: float = Field(gt=0, le=60)
    return_to_zero: bool = True

    @field_validator("amplitudes_deg")
    @classmethod
    def _nonzero(cls, values: list[float]) -> list[float]:
        if any(v == 0 for v in values):
            raise ValueError("a step amplitude of 0 deg moves nothing")
        return values


_TARGET = PaperValue(0.018, "≈ 18 ms (target reached)", "III.A, Fig. 3")
_PER_STEP = (
    "t_s",
    "amplitude_deg",
    "delay_s",
    "rise_time_s",
    "time_to_final_s",
    "peak_time_s",
    "settling_time_s",
    "overshoot_percent",
    "steady_state_error_percent",
    "steady_state_error_deg",
)
_STEP_COLUMNS = {
    "t_s": "command at (s)",
    "amplitude_deg": "amplitude (deg)",
    "delay_s": "delay (ms)",
    "rise_time_s": "rise 10–90 % (ms)",
    "time_to_final_s": "target reached (ms)",
    "peak_time_s": "peak (ms)",
    "settling_time_s": "settling (ms)",
    "overshoot_percent": "overshoot (%)",
    "steady_state_error_percent": "steady-state error (%)",
    "steady_state_error_deg": "steady-state error (deg)",
}


class Step(Kind):
    name = "step"
    model = StepProtocol
    template = "step.yaml"
    summary = "steps of growing amplitude commanded to the USM (Fig. 3)"
    excitation = True
    import_needs = ("t", "command", "constraint")
    results = (
        ResultSpec(
            "delay_s",
            "s",
            "median time from the command change to the first move of one count",
            paper=PaperValue(0.007, "7 ms", "III.A, Fig. 3"),
        ),
        ResultSpec("rise_time_s", "s", "median 10-90 % rise time"),
        ResultSpec("time_to_final_s", "s", "median time to first reach the final value", paper=_TARGET),
        ResultSpec("peak_time_s", "s", "median time to the peak"),
        ResultSpec(
            "settling_time_s",
            "s",
            "median time into ±2 % (or ±1 count) for good",
            paper=PaperValue(
                0.018,
                "≈ 18 ms (target reached)",
                "III.A, Fig. 3",
                "the paper gives the time to reach the target, not a ±2 % settling time",
            ),
        ),
        ResultSpec("overshoot_percent", "%", "median overshoot over the step's change"),
        ResultSpec("steady_state_error_percent", "%", "median steady-state error over the step's change"),
        ResultSpec("steady_state_error_deg", "deg", "median steady-state error"),
        ResultSpec("steps", "", "the metrics of every step", limitable=False),
    )

    def physics(self, model: StepProtocol, rig, at):
        errors = []
        for i, a in enumerate(model.amplitudes_deg):
            if abs(a) > rig.geometry.link_range_deg:
                errors.append(
                    at(
                        ("amplitudes_deg", i),
                        f"{a:g} deg is outside the link range +/-{rig.geometry.link_range_deg:g} deg",
                    )
                )
        previous = 0.0  # the settle holds 0
        for i, a in enumerate(model.amplitudes_deg):
            jump = jump_problem(model, rig, abs(a - previous), f"the step from {previous:g} to {a:g} deg")
            if jump:
                errors.append(at(("amplitudes_deg", i), jump))
            previous = 0.0 if model.return_to_zero else a
        problem = whole_commands_problem(model, model.hold_s)
        if problem:
            errors.append(at(("hold_s",), problem))
        return errors, []

    def schedule(self, model: StepProtocol) -> Schedule:
        segments = settle_segment(model)
        hold = model.ticks(model.hold_s)
        k = model.settle_ticks
        levels: list[tuple[int, int, float]] = []
        for a in model.amplitudes_deg:
            segments.append(Segment(k, k + hold, f"step to {a:g} deg, hold"))
            levels.append((k, k + hold, a))
            k += hold
            if model.return_to_zero:
                segments.append(Segment(k, k + hold, "back to 0 deg, hold"))
                k += hold
        setpoints = np.zeros(k)
        for start, end, a in levels:
            setpoints[start:end] = a
        if not model.return_to_zero and levels:
            setpoints[levels[-1][0] :] = levels[-1][2]
        return Schedule(model.sample_hz, k, tuple(segments), setpoints)

    def duration_s(self, model: StepProtocol) -> float:
        holds = len(model.amplitudes_deg) * (2 if model.return_to_zero else 1)
        return (model.settle_ticks + holds * model.ticks(model.hold_s)) / model.sample_hz

    def uncertainty_sources(self, ev):
        """Angles here are the USM encoder's: its count, not the link's."""
        if ev.unit != "deg":
            return None
        from ..calibration.sources import encoder_resolution

        return [encoder_resolution(ev, ev.rig.usm.encoder_resolution_deg, what="USM encoder")]

    def plan(self, model: StepProtocol, rig):
        return {"steps": len(model.amplitudes_deg)}

    def analyze(self, run, model, rig) -> Analyzed:
        from ..analysis.step import step_metrics

        s = run.samples
        a = step_metrics(s["t"], s["command"], s["constraint"], rig.usm.encoder_resolution_deg)
        rows = [{"t_s": m.t_command_s, **{key: getattr(m, key) for key in _PER_STEP[1:]}} for m in a.steps]
        labels = [f"step {i} ({m.amplitude_deg:+g} deg at {m.t_command_s:.3f} s)" for i, m in enumerate(a.steps, 1)]
        results = {
            spec.name: Result(
                getattr(a, spec.name),
                spec.unit,
                # the median summarises the steps; a limit on it is judged on every step
                each=tuple(zip(labels, (getattr(m, spec.name) for m in a.steps))),
                statistic=f"the median of {len(a.steps)} steps",
            )
            for spec in self.results
            if spec.unit
        }
        results["steps"] = Result(rows, "")
        return Analyzed(results, tuple(a.warnings))

    def tables(self, results: dict[str, Any]):
        from ..formatting import fmt_number
        from ..report.plotting import Table

        steps = (results.get("steps") or {}).get("value")
        if not isinstance(steps, list) or not steps:
            return []
        keys = [k for k in _STEP_COLUMNS if any(isinstance(r, dict) and k in r for r in steps)]

        def cell(key: str, value: Any) -> str:
            if key.endswith("_s") and key != "t_s" and isinstance(value, (int, float)) and not isinstance(value, bool):
                return fmt_number(float(value) * 1000.0)
            return fmt_number(value)

        return [
            Table(
                "Per-step results (Fig. 3)",
                tuple(_STEP_COLUMNS[k] for k in keys),
                tuple(tuple(cell(k, r.get(k)) for k in keys) for r in steps if isinstance(r, dict)),
            )
        ]

    def figures(self, ctx, prefix):
        import matplotlib

        from ..report.plotting import C_CMD, C_OUT, RC, finish, legend_below, new_figure, thin

        s = ctx.run.samples
        t, command, constraint = s["t"], s["command"], s["constraint"]
        out = []
        with matplotlib.rc_context(RC):
            fig = new_figure(2.9)
            ax = fig.add_subplot()
            tt, cc, yy = thin(t, command, constraint)
            ax.step(tt, cc, where="post", color=C_CMD, lw=0.9, label="command")
            ax.plot(tt, yy, color=C_OUT, label="constraint (USM encoder)")
            ax.set_xlabel("time (s)")
            ax.set_ylabel("angle (deg)")
            ax.set_title("Steps of growing amplitude: command and response")
            legend_below(fig, ncols=2)
            out.append(finish(fig, f"{prefix}-steps", "Fig. 3: the commanded steps and the constraint's response."))
            rows = [r for r in (ctx.value("steps") or []) if isinstance(r, dict) and r.get("t_s") is not None]
            if rows:
                out.append(self._overlay(ctx, rows, prefix))
        return out

    def _overlay(self, ctx, rows: list[dict], prefix: str):
        from ..report.plotting import C_EST, finish, legend_below, new_figure

        s = ctx.run.samples
        ts = ctx.sample_period_s
        settle = [float(r["settling_time_s"]) for r in rows if isinstance(r.get("settling_time_s"), (int, float))]
        horizon = max(0.06, 1.6 * max(settle)) if settle else 0.08
        fig = new_figure(4.6)
        ax = fig.add_subplot()
        ax.axhspan(0.98, 1.02, color=C_EST, alpha=0.14, lw=0, label="±2 % of the settled value")
        ax.axhline(1.0, color=C_EST, lw=0.7)
        for level in (0.1, 0.9):
            ax.axhline(level, color="#555555", lw=0.7, ls=":", label="10 % and 90 % (rise time)")
        sizes = sorted({abs(float(r.get("amplitude_deg") or 0.0)) for r in rows})
        settled, right = [], 0.0
        for row in rows:
            amplitude = abs(float(row.get("amplitude_deg") or 0.0))
            colour = _STEP_COLOURS[sizes.index(amplitude) % len(_STEP_COLOURS)]
            drawn = _draw_one_step(ax, s, row, horizon, ts, colour)
            if drawn is not None:
                settled.append(drawn[0])
                right = max(right, drawn[1])
        self._overlay_medians(ctx, ax)
        right = right or horizon * 1000
        ax.set_xlim(-0.05 * right, right)
        ax.set_xlabel("time from the command change (ms)")
        ax.set_ylabel("response / its settled value")
        title = "Step responses overlaid (○ delay, □ settled)"
        rise = ctx.number("rise_time_s")
        if rise is not None:
            title += f"; median rise {rise * 1000:.3g} ms"
        ax.set_title(title)
        legend_below(fig, ncols=4)
        stated = (
            f" The settled values are {min(settled):.3g}–{max(settled):.3g} of the command change "
            f"(median {float(np.median(settled)):.3g}); the steady-state error is that shortfall."
            if settled
            else ""
        )
        return finish(
            fig,
            f"{prefix}-overlay",
            "Fig. 3, overlaid: each step's change divided by its own settled change (the mean of the last "
            "20 % of its hold), so 1 is where each step settled and 0.1 and 0.9 are the rise time's "
            "thresholds. Colour is the step's size, solid lines go up and dashed lines down; the delay "
            "(first move of one count) and the settling time (into ±2 % or ±1 count, whichever is "
            "larger; the count makes the band wider for the small steps) are marked; dotted grey lines "
            "are the paper's values." + stated,
        )

    def _overlay_medians(self, ctx, ax) -> None:
        from ..report.plotting import C_PAPER, fmt, vline

        for key, what, style in (
            ("delay_s", "median delay", "-."),
            ("time_to_final_s", "median target reached", "--"),
            ("settling_time_s", "median settling", (0, (6, 2, 1, 2, 1, 2))),
        ):
            value = ctx.number(key)
            ms = None if value is None else value * 1000
            vline(ax, ms, f"{what} {fmt(ms if value else None, 3)} ms", color="#111111", ls=style, lw=1.0)
        for key, label in (("delay_s", "paper: delay 7 ms"), ("settling_time_s", "paper: target ≈ 18 ms")):
            spec = self.result_spec(key)
            if spec is not None and spec.paper is not None:
                ax.axvline(spec.paper.value * 1000, color=C_PAPER, ls=":", lw=1.2, label=label)


# one colour per step size (up to 8 sizes), told apart by hue and lightness
_STEP_COLOURS = ("#1f5fa8", "#e08214", "#2a9d3c", "#8e44ad", "#c8302c", "#17becf", "#8c564b", "#555555")


def _draw_one_step(ax, s, row: dict, horizon: float, ts: float, colour) -> tuple[float, float] | None:
    """One step's response divided by its settled change, its delay and settling marked: the settled
    change as a fraction of the command change and the last time drawn (ms), or None."""
    t, command, constraint = s["t"], s["command"], s["constraint"]
    t0 = float(row["t_s"])
    i0 = int(np.searchsorted(t, t0 - ts / 2))
    if i0 <= 0 or i0 >= t.size - 3:
        return None
    before = float(command[i0 - 1])
    change = float(command[i0]) - before
    if change == 0:
        return None
    later = np.nonzero(command[i0:] != command[i0])[0]
    hold_end = i0 + int(later[0]) if later.size else t.size
    i1 = min(hold_end, int(np.searchsorted(t, t0 + horizon)))
    if i1 - i0 < 3:
        return None
    base = float(np.median(constraint[max(0, i0 - 10) : i0]))
    n_final = max(1, int(math.ceil(0.2 * (hold_end - i0))))
    settled = float(np.mean(constraint[hold_end - n_final : hold_end])) - base
    if settled * change <= 0:
        return None
    x_ms = (t[i0 - 1 : i1] - t0) * 1000.0
    y = (constraint[i0 - 1 : i1] - base) / settled
    label = f"{row.get('amplitude_deg', change):+g}°".replace("-", "−")
    ax.plot(x_ms, y, color=colour, lw=1.0, ls="-" if change > 0 else "--", label=label)
    for key, marker in (("delay_s", "o"), ("settling_time_s", "s")):
        value = row.get(key)
        if isinstance(value, (int, float)) and math.isfinite(value):
            yv = float(np.interp(value * 1000.0, x_ms, y))
            ax.plot([value * 1000.0], [yv], marker=marker, ms=5, mfc="none", color=colour, lw=0)
    return settled / change, float(x_ms[-1])


KIND = register(Step())
