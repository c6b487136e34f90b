"""Clearance sweep (the paper's IV-V.A, Eq. 5-10, Fig. 6): back-and-forth motion of growing
amplitude while the constraint follows; the clearance it keeps against the amplitude, the line
through it against the model of Eq. 5-9, and the amplitude at which the link collides."""

from __future__ import annotations

import math
from typing import Annotated, Literal

import numpy as np
from pydantic import Discriminator, Field, Tag, ValidationInfo, field_validator, model_validator

from ..devices.sim.hand import Hand, HandTarget
from ..yamlio import StrictModel
from . import register
from .base import (
    Analyzed,
    CommonProtocol,
    ContactResponse,
    Kind,
    PaperValue,
    Result,
    ResultSpec,
    Schedule,
    Segment,
    settle_segment,
)
from .free_space import TrackLink

MAX_AMPLITUDES = 1000  # a sweep's amplitudes; each lasts cycles_per_amplitude cycles


class AmplitudeRange(StrictModel):
    start: float = Field(gt=0)
    stop: float = Field(gt=0)
    step: float = Field(gt=0)

    @field_validator("stop")
    @classmethod
    def _order(cls, stop: float, info: ValidationInfo) -> float:
        start = info.data.get("start")
        if start is not None and stop < start:
            raise ValueError(f"{stop:g} is below start ({start:g})")
        return stop

    @property
    def count(self) -> int:
        return int(math.floor((self.stop - self.start) / self.step + 1e-9)) + 1

    @model_validator(mode="after")
    def _not_too_many(self) -> AmplitudeRange:
        spans = (self.stop - self.start) / self.step  # infinite for a step of 1e-320: no count to take
        if not spans < 1e15:
            raise ValueError(f"makes more than 1e15 amplitudes; at most {MAX_AMPLITUDES} (take a larger step)")
        if self.count > MAX_AMPLITUDES:
            raise ValueError(f"makes {self.count} amplitudes; at most {MAX_AMPLITUDES} (take a larger step)")
        return self

    def values(self) -> list[float]:
        return [self.start + i * self.step for i in range(self.count)]


class ClearanceSweepProtocol(CommonProtocol):
    kind: Literal["clearance_sweep"]
    # a list, or a {start, stop, step} mapping; the discriminator picks by shape so that only the
    # member the user wrote reports its problems (the tags are dropped from the field names)
    amplitudes_deg: Annotated[
        Annotated[list[Annotated[float, Field(gt=0)]], Tag("list")] | Annotated[AmplitudeRange, Tag("dict")],
        Discriminator(lambda v: "dict" if isinstance(v, (dict, AmplitudeRange)) else "list"),
    ]
    frequency_hz: float = Field(gt=0, le=20)
    cycles_per_amplitude: int = Field(2, ge=1, le=100)
    stop_on_contact: bool = True

    @property
    def amplitude_list_deg(self) -> list[float]:
        a = self.amplitudes_deg
        return a.values() if isinstance(a, AmplitudeRange) else list(a)

    @property
    def cycle_s(self) -> float:
        """How long one amplitude lasts."""
        return self.cycles_per_amplitude / self.frequency_hz


def _model_slopes(rig, model: ClearanceSweepProtocol) -> tuple[float, float]:
    """The clearance coefficient of Eq. 5-9 in steady state: with the command loop's hold, and the paper's form."""
    from ..analysis.clearance import clearance_coefficient

    tf = rig.usm.transfer_function
    f_hz = model.frequency_hz
    held = clearance_coefficient(tf.num, tf.den, tf.delay_s, f_hz, command_hz=model.command_hz, transient=False)
    paper = clearance_coefficient(tf.num, tf.den, tf.delay_s, f_hz, command_hz=None, transient=False)
    return held, paper


class ClearanceSweep(Kind):
    name = "clearance_sweep"
    model = ClearanceSweepProtocol
    template = "sweep.yaml"
    summary = "clearance against amplitude while the constraint follows, up to the collision (Fig. 6)"
    watches_contact = True
    import_needs = ("t", "link", "constraint")
    results = (
        ResultSpec(
            "clearance_slope",
            "deg/deg",
            "slope of the half-cycles' peak clearance against amplitude",
            paper=PaperValue(0.0464, "0.0464", "V.A, Eq. 10"),
        ),
        ResultSpec(
            "clearance_intercept_deg",
            "deg",
            "intercept of that line",
            paper=PaperValue(-0.0379, "−0.0379°", "V.A, Eq. 10"),
        ),
        ResultSpec("r_squared", "", "R² of that line", paper=PaperValue(0.9799, "0.9799", "V.A, Eq. 10")),
        ResultSpec(
            "model_slope",
            "deg/deg",
            "Eq. 5-9 on the rig's T(s) with the command loop's hold",
            paper=PaperValue(
                0.0416, "0.0416", "IV, Eq. 9", "the paper's model leaves out the 100 Hz command hold that ours includes"
            ),
        ),
        ResultSpec(
            "model_slope_paper",
            "deg/deg",
            "Eq. 5-9 on the rig's T(s) as the paper writes it",
            paper=PaperValue(0.0416, "0.0416", "IV, Eq. 9"),
        ),
        ResultSpec(
            "slope_error_percent",
            "%",
            "the model's slope against the measured one",
            paper=PaperValue(10.3, "10.3 %", "V.A (Eq. 9 against Eq. 10)"),
        ),
        ResultSpec("collision_amplitude_deg", "deg", "the amplitude at which the link collided"),
        ResultSpec("predicted_collision_amplitude_deg", "deg", "where the fitted line reaches the max clearance"),
        ResultSpec("half_cycles", "", "each half-cycle's peak amplitude and clearance", limitable=False),
        ResultSpec("first_contact_t_s", "s", "when the runner saw the first contact", limitable=False),
        ResultSpec("contacts", "count", "contacts between link and constraint (the runner's rule)"),
    )

    def physics(self, model: ClearanceSweepProtocol, rig, at):
        errors = []
        amplitudes = model.amplitude_list_deg
        for a in amplitudes:
            if a > rig.geometry.link_range_deg:
                errors.append(
                    at(
                        ("amplitudes_deg",),
                        f"{a:g} deg is outside the link range +/-{rig.geometry.link_range_deg:g} deg",
                    )
                )
                break
        peak_deg_s = 2 * math.pi * model.frequency_hz * max(amplitudes)
        if peak_deg_s > rig.safety.max_speed_deg_s:
            errors.append(
                at(
                    ("frequency_hz",),
                    f"the largest amplitude at {model.frequency_hz:g} Hz moves at "
                    f"{peak_deg_s:.0f} deg/s, above the rig's {rig.safety.max_speed_deg_s:g} deg/s",
                )
            )
        return errors, []

    def schedule(self, model: ClearanceSweepProtocol) -> Schedule:
        segments = settle_segment(model)
        k = model.settle_ticks
        for i, a in enumerate(model.amplitude_list_deg, start=1):
            end = model.settle_ticks + model.ticks(i * model.cycle_s)  # from the start: no rounding builds up
            segments.append(
                Segment(k, end, f"{model.cycles_per_amplitude} cycle(s) of +/-{a:g} deg at {model.frequency_hz:g} Hz")
            )
            k = end
        if model.stop_on_contact:
            segments.append(Segment(k, k, "the run stops at the first contact"))
        return Schedule(model.sample_hz, k, tuple(segments))

    def duration_s(self, model: ClearanceSweepProtocol) -> float:
        a = model.amplitudes_deg
        n = a.count if isinstance(a, AmplitudeRange) else len(a)
        return (model.settle_ticks + model.ticks(n * model.cycle_s)) / model.sample_hz

    def plan(self, model: ClearanceSweepProtocol, rig):
        amps = model.amplitude_list_deg
        return {"amplitude_list_deg": amps, "peak_speed_deg_s": 2 * math.pi * model.frequency_hz * max(amps)}

    def control(self, model, rig, schedule):
        return TrackLink()

    def tables(self, results):
        from ..formatting import fmt_number
        from ..report.plotting import Table

        half = (results.get("half_cycles") or {}).get("value")
        if not isinstance(half, list) or not half:
            return []
        return [
            Table(
                "Half-cycles (Fig. 6 c)",
                ("t (s)", "amplitude (deg)", "clearance (deg)"),
                tuple(
                    (fmt_number(r.get("t_s")), fmt_number(r.get("amplitude_deg")), fmt_number(r.get("clearance_deg")))
                    for r in half
                    if isinstance(r, dict)
                ),
                collapsed=len(half) > 12,
            )
        ]

    def on_contact(self, model: ClearanceSweepProtocol, rig, t_s, link_deg, constraint_deg, first):
        if model.stop_on_contact:
            return ContactResponse(stop_reason=f"stopped on contact at {t_s:.3f} s (link {link_deg:.2f} deg)")
        return ContactResponse()

    def hand(self, model: ClearanceSweepProtocol, rig, seed: int):
        return SweepHand(model)

    def analyze(self, run, model: ClearanceSweepProtocol, rig) -> Analyzed:
        from ..analysis.clearance import clearance_sweep_fit
        from ..analysis.contact import contact_intervals

        s = run.samples
        held, paper = _model_slopes(rig, model)
        fit = clearance_sweep_fit(
            s["t"],
            s["link"],
            s["constraint"],
            rig.geometry.max_clearance_deg,
            resolution_deg=rig.link_encoder.resolution_deg,
            model_slope=held,
        )
        contacts = contact_intervals(
            s["link"] - s["constraint"], rig.geometry.max_clearance_deg, rig.link_encoder.resolution_deg
        )
        results = {
            "clearance_slope": Result(fit.slope, "deg/deg"),
            "clearance_intercept_deg": Result(fit.intercept_deg, "deg"),
            "r_squared": Result(fit.r_squared, ""),
            "model_slope": Result(held, "deg/deg"),
            "model_slope_paper": Result(paper, "deg/deg"),
            "slope_error_percent": Result(fit.slope_error_percent, "%"),
            "collision_amplitude_deg": Result(fit.collision_amplitude_deg, "deg"),
            "predicted_collision_amplitude_deg": Result(fit.predicted_collision_amplitude_deg, "deg"),
            "half_cycles": Result(
                [
                    {"t_s": t, "amplitude_deg": a, "clearance_deg": c}
                    for t, a, c in zip(fit.half_cycle_start_s, fit.amplitudes_deg, fit.clearances_deg)
                ],
                "",
            ),
            "contacts": Result(len(contacts), "count"),
        }
        first = next((e for e in run.events if e.code == "contact_begin"), None)
        if first is not None:
            results["first_contact_t_s"] = Result(first.t, "s")
        notes = [
            f"at {model.frequency_hz:g} Hz the paper's model (Eq. 5-9 on T(s)) needs {paper:.4f} deg/deg; the "
            f"{model.command_hz:g} Hz command loop's sample-and-hold lifts it to {held:.4f}"
        ]
        return Analyzed(results, tuple(fit.warnings), tuple(notes))

    def figures(self, ctx, prefix):
        import matplotlib

        from ..report.plotting import RC

        with matplotlib.rc_context(RC):
            return [_motion_figure(ctx, prefix), _fit_figure(ctx, prefix, self)]


class SweepHand(Hand):
    """Growing sinusoids: cycles_per_amplitude cycles at each amplitude, at frequency_hz."""

    link_attached = True

    def __init__(self, protocol: ClearanceSweepProtocol):
        self.amplitudes_rad = [math.radians(a) for a in protocol.amplitude_list_deg]
        self.w = 2 * math.pi * protocol.frequency_hz
        self.cycle_s = protocol.cycle_s
        self.start_s = protocol.settle_ticks / protocol.sample_hz

    def amplitude_at(self, t_s: float) -> float:
        k = int((t_s - self.start_s) // self.cycle_s)
        return self.amplitudes_rad[min(max(k, 0), len(self.amplitudes_rad) - 1)]

    def target(self, t_s, link_rad, contact):
        tau = t_s - self.start_s
        if tau < 0 or tau >= self.cycle_s * len(self.amplitudes_rad):
            return HandTarget(0.0, 0.0)
        a = self.amplitude_at(t_s)
        return HandTarget(a * math.sin(self.w * tau), a * self.w * math.cos(self.w * tau))


# ---- figures (Fig. 6) --------------------------------------------------------------------------


def _motion_figure(ctx, prefix: str):
    from ..report.plotting import C_LIMIT, C_MODEL, C_OUT, finish, legend_below, new_figure, thin

    s = ctx.run.samples
    t, link, constraint = s["t"], s["link"], s["constraint"]
    max_c = ctx.max_clearance_deg
    contacts = [e.t for e in ctx.run.events if e.code == "contact_begin"]
    fig = new_figure(5.0)
    ax_a, ax_b = fig.subplots(2, 1, sharex=True)
    tt, ll, cc = thin(t, link, constraint)
    ax_a.plot(tt, ll, color=C_OUT, lw=0.9, label="link")
    ax_a.plot(tt, cc, color=C_MODEL, lw=0.8, ls="--", label="constraint")
    ax_a.set_ylabel("angle (deg)")
    ax_a.set_title("(a) link motion")
    tt, gap = thin(t, link - constraint)
    ax_b.plot(tt, gap, color=C_OUT, lw=0.8, label="link − constraint")
    for sign in (1, -1):
        ax_b.axhline(
            sign * max_c, color=C_LIMIT, lw=0.9, ls="--", label=f"max clearance ±{max_c:g}°" if sign > 0 else None
        )
    for k, tc in enumerate(contacts):
        for ax in (ax_a, ax_b):
            ax.axvline(tc, color=C_LIMIT, lw=0.8, ls=":", label="contact" if (k == 0 and ax is ax_b) else None)
    ax_b.set_ylabel("clearance (deg)")
    ax_b.set_xlabel("time (s)")
    ax_b.set_title("(b) clearance over time")
    legend_below(fig, ncols=3)
    return finish(
        fig,
        f"{prefix}-motion",
        "Fig. 6 (a, b): the link's motion with the constraint following it, and the clearance between them.",
    )


def _fit_figure(ctx, prefix: str, kind: ClearanceSweep):
    from ..report.plotting import C_LIMIT, C_MODEL, C_OUT, C_PAPER, finish, fmt, legend_below, new_figure

    max_c = ctx.max_clearance_deg
    rows = [
        r
        for r in (ctx.value("half_cycles") or [])
        if isinstance(r, dict) and r.get("amplitude_deg") is not None and r.get("clearance_deg") is not None
    ]
    amps = np.array([abs(float(r["amplitude_deg"])) for r in rows])
    gaps = np.array([abs(float(r["clearance_deg"])) for r in rows])
    fig = new_figure(4.6)
    ax = fig.add_subplot()
    if amps.size:
        ax.plot(amps, gaps, ls="none", marker="o", ms=4, color=C_OUT, label="half-cycles")
    collision = ctx.number("collision_amplitude_deg")
    predicted = ctx.number("predicted_collision_amplitude_deg")
    a_hi = max([float(amps.max()) if amps.size else 0.0, collision or 0.0, predicted or 0.0, 10.0]) * 1.08
    grid = np.linspace(0, a_hi, 50)
    slope, intercept, r2 = ctx.number("clearance_slope"), ctx.number("clearance_intercept_deg"), ctx.number("r_squared")
    if slope is not None:
        ax.plot(
            grid,
            slope * grid + (intercept or 0.0),
            color=C_OUT,
            lw=1.2,
            label=f"fit {slope:.4f}·A {(intercept or 0.0):+.4f}°" + (f" (R² {r2:.4f})" if r2 is not None else ""),
        )
    model = ctx.number("model_slope")
    if model is not None:
        ax.plot(grid, model * grid, color=C_MODEL, lw=1.2, ls="--", label=f"model {model:.4f}·A (Eq. 5–9)")
    p_slope = kind.paper("clearance_slope").value
    p_icpt = kind.paper("clearance_intercept_deg").value
    ax.plot(
        grid,
        p_slope * grid + p_icpt,
        color=C_PAPER,
        lw=1.1,
        ls=":",
        label=f"paper {p_slope:g}·A − {abs(p_icpt):g}° (Eq. 10)",
    )
    ax.axhline(max_c, color="#333333", lw=0.9, ls=(0, (1, 1.5)), label=f"max clearance {max_c:g}°")
    # the collision as measured (a solid line and a filled marker where it meets the max clearance) and
    # as the model predicts it (dashed, an open marker): two styles, not two shades
    if collision is not None:
        ax.axvline(collision, color=C_LIMIT, lw=1.4, ls="-", alpha=0.85)
        ax.plot(
            [collision],
            [max_c],
            marker="X",
            ms=9,
            color=C_LIMIT,
            ls="-",
            lw=1.4,
            label=f"collision, measured: {fmt(collision, 4)}°",
        )
    if predicted is not None:
        ax.axvline(predicted, color=C_MODEL, lw=1.2, ls="--")
        ax.plot(
            [predicted],
            [max_c],
            marker="o",
            ms=8,
            mfc="white",
            mew=1.6,
            color=C_MODEL,
            ls="--",
            lw=1.2,
            label=f"collision, predicted (Eq. 5–9): {fmt(predicted, 4)}°",
        )
    ax.set_xlim(0, a_hi)
    ax.set_ylim(bottom=0)
    ax.set_xlabel("link amplitude A (deg)")
    ax.set_ylabel("clearance (deg)")
    ax.set_title("(c) clearance against amplitude")
    legend_below(fig, ncols=2)
    return finish(
        fig,
        f"{prefix}-fit",
        "Fig. 6 (c): per half-cycle the peak clearance against the peak link "
        "amplitude, the fitted line, our model and the paper's fit.",
    )


KIND = register(ClearanceSweep())
