"""Virtual wall (the paper's V.C, Eq. 11, Fig. 8-9): the constraint stops at a wall angle while
the hand pushes the link into it; the force it holds without moving one count, the stiffness
that bounds, and the force at which the USM slips."""

from __future__ import annotations

import math
from typing import Any, Literal

import numpy as np
from pydantic import Field, ValidationInfo, field_validator

from ..devices.sim.hand import Hand, HandTarget
from . import register
from .base import (
    Analyzed,
    CommonProtocol,
    ContactResponse,
    Kind,
    Operator,
    PaperValue,
    Result,
    ResultSpec,
    RunEvent,
    Schedule,
    phased_schedule,
)

RELEASE_S = 1.0  # the hand lets go over this long at the end


class WallOperator(Operator):
    approach_speed_deg_s: float = Field(5.0, gt=0)
    force_ramp_n_per_s: float = Field(2.0, gt=0)
    max_force_n: float = Field(6.0, gt=0)
    hold_s: float = Field(1.0, ge=0)


def wall_on_its_side(wall_deg: float, info: ValidationInfo) -> float:
    """wall_deg's validator for a protocol with `side` before it (virtual_wall, z_width)."""
    side = info.data.get("side")
    if side is not None and (side == "positive") != (wall_deg > 0):
        raise ValueError(
            f"{wall_deg:g} deg is not on the {side} side (side: {side}); give wall_deg that sign or change side"
        )
    return wall_deg


class WallSide:
    """The wall's sign and the hand's approach, for a protocol with side, wall_deg and an operator's
    approach_speed_deg_s (virtual_wall, z_width): a mixin, so it adds no fields."""

    side: Any
    wall_deg: Any
    operator: Any

    @property
    def sign(self) -> float:
        return 1.0 if self.side == "positive" else -1.0

    @property
    def approach_s(self) -> float:
        return abs(self.wall_deg) / self.operator.approach_speed_deg_s


class VirtualWallProtocol(WallSide, CommonProtocol):
    kind: Literal["virtual_wall"]
    operator: WallOperator = WallOperator()
    side: Literal["positive", "negative"] = "positive"  # before wall_deg: its validator reads it
    wall_deg: float
    virtual_stiffness_n_per_mm: float | None = Field(None, gt=0)

    _side = field_validator("wall_deg")(wall_on_its_side)

    @property
    def push_s(self) -> float:
        return self.operator.max_force_n / self.operator.force_ramp_n_per_s


class WallLaw:
    """Rigid wall at theta_w: setpoint = min(link, theta_w - max clearance) on the positive side.
    Admittance wall (virtual stiffness K): the stop moves out by F*r/K as an angle."""

    def __init__(self, model: VirtualWallProtocol, rig):
        self.sign = model.sign
        self.stop_deg = model.wall_deg - model.sign * rig.geometry.max_clearance_deg
        self.stiffness = model.virtual_stiffness_n_per_mm
        self.radius_m = rig.geometry.link_radius_m
        self.axis = rig.force_sensor.axis_index

    def desired(self, tick, t_s, link_deg, constraint_deg, force_n):
        from ..storage import MODE_CONSTRAINED, MODE_FREE

        s, stop = self.sign, self.stop_deg
        if self.stiffness is not None:
            push_n = max(s * force_n[self.axis], 0.0)
            stop += s * math.degrees(push_n / self.stiffness / 1000.0 / self.radius_m)
        if s * link_deg >= s * stop:
            return stop, MODE_CONSTRAINED
        return link_deg, MODE_FREE


class VirtualWall(Kind):
    name = "virtual_wall"
    model = VirtualWallProtocol
    template = "wall.yaml"
    summary = "a rigid or admittance wall pushed until the USM slips (Eq. 11, Fig. 8-9)"
    watches_contact = True
    import_needs = ("t", "link")
    import_force = True
    results = (
        ResultSpec(
            "zero_penetration_force_n",
            "N",
            "the largest force held without the link moving one count",
            paper=PaperValue(4.0, "≈ 4 N", "V.C, Fig. 8"),
        ),
        ResultSpec(
            "stiffness_resolution_bound_n_per_mm",
            "N/mm",
            "Eq. 11: that force over one count at the tip",
            paper=PaperValue(
                61.5,
                "61.5 N/mm",
                "V.C, Eq. 11",
                "Eq. 11 uses 0.065 mm for one count; the exact tip resolution is 0.0614 mm, "
                "so 4 N / 0.0614 mm = 65.1 N/mm",
            ),
        ),
        ResultSpec("stiffness_regression_n_per_mm", "N/mm", "force against penetration over the loading"),
        ResultSpec(
            "breakthrough_force_n",
            "N",
            "the force at which the wall gave (the USM slipped)",
            paper=PaperValue(4.0, "≈ 4 N (0.64 N·m)", "V.C, Fig. 8"),
        ),
        ResultSpec("max_penetration_mm", "mm", "the deepest the link went past the point of contact"),
        ResultSpec(
            "tip_resolution_mm",
            "mm",
            "one link-encoder count at the tip",
            paper=PaperValue(0.065, "0.065 mm", "V.C", "0.022° at 0.16 m is 0.0614 mm"),
        ),
        ResultSpec(
            "contact_t_s",
            "s",
            "when the link met the wall: the encoders' contact (the runner's contact event, the same detector)",
            limitable=False,
        ),
        ResultSpec(
            "push_t_s",
            "s",
            "when the push into the wall passed 0.5 N (Eq. 11's penetration counts from here)",
            limitable=False,
        ),
        ResultSpec("contact_link_deg", "deg", "the link's angle at contact", limitable=False),
        ResultSpec("placement_error_deg", "deg", "where the wall stood against where it was asked"),
        ResultSpec("slip_t_s", "s", "when the USM first slipped", limitable=False),
        ResultSpec("contacts", "count", "pushes against the wall found in the force record"),
    )

    def physics(self, model: VirtualWallProtocol, rig, at):
        errors, op, g, safety = [], model.operator, rig.geometry, rig.safety
        if abs(model.wall_deg) >= g.link_range_deg:
            errors.append(
                at(("wall_deg",), f"{model.wall_deg:g} deg is outside the link range +/-{g.link_range_deg:g} deg")
            )
        if abs(model.wall_deg) <= g.max_clearance_deg:
            errors.append(
                at(
                    ("wall_deg",),
                    f"{model.wall_deg:g} deg is within the max clearance {g.max_clearance_deg:g} deg of home",
                )
            )
        if op.approach_speed_deg_s > safety.max_speed_deg_s:
            errors.append(
                at(
                    ("operator", "approach_speed_deg_s"),
                    f"{op.approach_speed_deg_s:g} deg/s exceeds the rig's {safety.max_speed_deg_s:g} deg/s",
                )
            )
        if op.max_force_n > safety.max_force_n:
            errors.append(
                at(
                    ("operator", "max_force_n"),
                    f"{op.max_force_n:g} N exceeds the rig's safety limit {safety.max_force_n:g} N",
                )
            )
        return errors, []

    def schedule(self, model: VirtualWallProtocol) -> Schedule:
        op = model.operator
        wall = "rigid" if model.virtual_stiffness_n_per_mm is None else f"{model.virtual_stiffness_n_per_mm:g} N/mm"
        parts = (
            (
                model.approach_s,
                f"approach the {wall} wall at {model.wall_deg:g} deg at {op.approach_speed_deg_s:g} deg/s",
            ),
            (model.push_s, f"press at {op.force_ramp_n_per_s:g} N/s up to {op.max_force_n:g} N"),
            (op.hold_s, f"hold {op.max_force_n:g} N"),
            (RELEASE_S, "let go"),
        )
        return phased_schedule(model, parts)

    def plan(self, model: VirtualWallProtocol, rig):
        return {
            "rigid": model.virtual_stiffness_n_per_mm is None,
            "approach_s": model.approach_s,
            "push_s": model.push_s,
        }

    def control(self, model, rig, schedule):
        return WallLaw(model, rig)

    def on_contact(self, model: VirtualWallProtocol, rig, t_s, link_deg, constraint_deg, first):
        if not first:
            return ContactResponse()
        clearance = rig.geometry.max_clearance_deg
        met = constraint_deg + model.sign * clearance
        error = met - model.wall_deg
        return ContactResponse(
            events=(
                RunEvent(
                    "placement",
                    f"placement: the wall asked at {model.wall_deg:g} deg stands at {met:.3f} deg (constraint "
                    f"{constraint_deg:.3f} deg + clearance {clearance:g} deg; error {error:+.3f} deg)",
                    {
                        "wall_deg": model.wall_deg,
                        "placed_deg": met,
                        "error_deg": error,
                        "constraint_deg": constraint_deg,
                        "clearance_deg": clearance,
                    },
                ),
            )
        )

    def hand(self, model: VirtualWallProtocol, rig, seed: int):
        r = rig.geometry.link_radius_m
        return WallHand(model, rig.sim.hand_stiffness_n_per_mm * 1000.0 * r * r, r)

    def uncertainty_sources(self, ev):
        """Eq. 11's bound K = F / one count: the unresolved penetration (up to one count) and the force."""
        from ..analysis.stiffness import tip_resolution_mm
        from ..calibration.sources import fit_interval, force_sources
        from ..calibration.uncertainty import Source

        if ev.name not in ("stiffness_resolution_bound_n_per_mm", "max_penetration_mm"):
            return None
        count_mm = tip_resolution_mm(ev.rig.link_encoder.resolution_deg, ev.rig.geometry.link_radius_m)
        if ev.name == "max_penetration_mm":
            return [
                Source(
                    "encoder resolution",
                    count_mm / 2,
                    "mm",
                    "rectangular",
                    note=f"half of one count at the tip ({count_mm:.4f} mm)",
                )
            ]
        return fit_interval(ev) + [
            Source(
                "encoder resolution",
                count_mm / 2,
                "mm",
                "rectangular",
                -ev.mean / count_mm,
                note=f"the penetration under F is unresolved within one count ({count_mm:.4f} mm at the tip)",
            ),
            *force_sources(ev, 1.0 / count_mm, reading_n=ev.mean * count_mm),
        ]

    def analyze(self, run, model: VirtualWallProtocol, rig) -> Analyzed:
        from ..analysis.stiffness import virtual_wall_analysis

        s = run.samples
        force = s["force"][:, rig.force_sensor.axis_index]
        a = virtual_wall_analysis(
            s["t"],
            s["link"],
            force,
            resolution_deg=rig.link_encoder.resolution_deg,
            link_radius_m=rig.geometry.link_radius_m,
            direction=int(model.sign),
        )
        first = a.contacts[0] if a.contacts else None
        slip = next((e for e in run.events if e.code == "slip"), None)
        results = {
            **{
                name: Result(getattr(a, name), unit)
                for name, unit in (
                    ("zero_penetration_force_n", "N"),
                    ("stiffness_resolution_bound_n_per_mm", "N/mm"),
                    ("stiffness_regression_n_per_mm", "N/mm"),
                    ("breakthrough_force_n", "N"),
                    ("max_penetration_mm", "mm"),
                    ("tip_resolution_mm", "mm"),
                )
            },
            "contact_t_s": Result(_encoder_contact_s(run, rig, first.start_s) if first else None, "s"),
            "push_t_s": Result(first.start_s if first else None, "s"),
            "contact_link_deg": Result(first.contact_deg if first else None, "deg"),
            "placement_error_deg": Result(first.contact_deg - model.wall_deg if first else None, "deg"),
            "slip_t_s": Result(slip.t if slip else None, "s"),
            "contacts": Result(len(a.contacts), "count"),
        }
        warnings = list(a.warnings)
        if not a.contacts:
            warnings.append("no push against the wall was found in the force record")
        return Analyzed(results, tuple(warnings), tuple(a.notes))

    def figures(self, ctx, prefix):
        import matplotlib

        from ..report.plotting import RC

        with matplotlib.rc_context(RC):
            view = _WallView.of(ctx)
            return [_time_figure(ctx, view, prefix, self), _stiffness_figure(ctx, view, prefix, self)]


class WallHand(Hand):
    """Approach the wall at a steady speed; on contact, press with a force ramp; hold; let go."""

    link_attached = True

    def __init__(self, protocol: VirtualWallProtocol, hand_stiffness_n_m_per_rad: float, radius_m: float):
        op = protocol.operator
        self.sign = protocol.sign
        self.speed_rad_s = math.radians(op.approach_speed_deg_s)
        self.ramp_n_per_s = op.force_ramp_n_per_s
        self.max_force_n = op.max_force_n
        self.hold_s = op.hold_s
        self.start_s = protocol.settle_ticks / protocol.sample_hz
        # the torque per radian of hand-spring stretch, so a force F at the tip needs F*r/k of stretch
        self.rad_per_n = radius_m / hand_stiffness_n_m_per_rad
        self.contact_s: float | None = None
        self.contact_rad = 0.0
        self.release_s = RELEASE_S

    def target(self, t_s, link_rad, contact):
        tau = t_s - self.start_s
        if tau < 0:
            return HandTarget(0.0, 0.0)
        if self.contact_s is None:
            if contact:
                self.contact_s, self.contact_rad = t_s, link_rad
            else:
                return HandTarget(self.sign * self.speed_rad_s * tau, self.sign * self.speed_rad_s)
        dt = t_s - self.contact_s
        push_s = self.max_force_n / self.ramp_n_per_s
        if dt < push_s:
            force, rate = self.ramp_n_per_s * dt, self.ramp_n_per_s
        elif dt < push_s + self.hold_s:
            force, rate = self.max_force_n, 0.0
        else:
            # let go: the target eases back to where contact was, then the hand stays there
            back = min((dt - push_s - self.hold_s) / self.release_s, 1.0)
            force, rate = self.max_force_n * (1 - back), (-self.max_force_n / self.release_s if back < 1 else 0.0)
        return HandTarget(self.contact_rad + self.sign * force * self.rad_per_n, self.sign * rate * self.rad_per_n)


# ---- figures (Fig. 8, 9) -----------------------------------------------------------------------


class _WallView:
    """What both wall figures draw from: force into the wall, penetration past contact, the key times."""

    def __init__(self, force, pen, one_count_mm, t_contact, t_slip):
        self.force, self.pen, self.one_count_mm = force, pen, one_count_mm
        self.t_contact, self.t_slip = t_contact, t_slip

    @classmethod
    def of(cls, ctx) -> _WallView:
        from ..storage import MODE_CONSTRAINED

        s = ctx.run.samples
        sign = -1.0 if str(ctx.protocol.get("side", "positive")) == "negative" else 1.0
        contact_link = ctx.number("contact_link_deg")
        if contact_link is None:
            constrained = np.nonzero(s["mode"] == MODE_CONSTRAINED)[0]
            contact_link = float(s["link"][constrained[0]]) if constrained.size else float(s["link"][0])
        pen = sign * np.radians(s["link"] - contact_link) * ctx.link_radius_m * 1000.0
        one_count_mm = math.radians(ctx.resolution_deg) * ctx.link_radius_m * 1000.0
        return cls(
            sign * s["force"][:, ctx.force_axis], pen, one_count_mm, ctx.number("contact_t_s"), ctx.number("slip_t_s")
        )


def _time_figure(ctx, v: _WallView, prefix: str, kind: VirtualWall):
    from ..report.plotting import (
        C_FORCE,
        C_LIMIT,
        C_MODEL,
        C_OUT,
        C_PAPER,
        finish,
        legend_below,
        new_figure,
        thin,
        vline,
    )

    t = ctx.run.samples["t"]
    t_from = max(float(t[0]), (v.t_contact if v.t_contact is not None else float(t[0])) - 1.5)
    i0 = int(np.searchsorted(t, t_from))
    fig = new_figure(5.0)
    ax_p, ax_f = fig.subplots(2, 1, sharex=True)
    tt, pp, ff = thin(t[i0:], v.pen[i0:], v.force[i0:])
    ax_p.plot(tt, pp, color=C_OUT, lw=1.0, label="penetration")
    top = max(float(np.max(v.pen[i0:])) if v.pen[i0:].size else 0.0, 2 * v.one_count_mm) * 1.15
    ax_p.axhspan(0, top, color="#9a9a9a", alpha=0.25, lw=0, label="inside the wall")
    ax_p.axhline(v.one_count_mm, color="#555555", lw=0.6, ls=":", label=f"one count ({v.one_count_mm:.4f} mm)")
    # the approach comes from far outside: show its last part, keep the scale for what happens inside
    ax_p.set_ylim(-max(0.5, 0.6 * top), top)
    ax_p.set_ylabel("penetration (mm)")
    ax_p.set_title("Virtual wall: penetration and force")
    ax_f.plot(tt, ff, color=C_FORCE, lw=0.9, label="force into the wall")
    bt = ctx.number("breakthrough_force_n")
    if bt is not None:
        ax_f.axhline(bt, color=C_MODEL, lw=0.9, ls="--", label=f"breakthrough {bt:.3g} N")
    paper = kind.paper("breakthrough_force_n")
    ax_f.axhline(paper.value, color=C_PAPER, lw=1.1, ls=":", label=f"paper ≈ {paper.value:g} N")
    for ax in (ax_p, ax_f):
        vline(ax, v.t_contact, "contact" if ax is ax_f else None, color="#333333", lw=0.8, ls="--")
        vline(ax, v.t_slip, "slip" if ax is ax_f else None, color=C_LIMIT, lw=0.9, ls="-.")
    if v.t_contact is not None:
        ax_f.axvspan(v.t_contact, v.t_slip if v.t_slip is not None else float(t[-1]), color="#9a9a9a", alpha=0.18, lw=0)
    ax_f.set_ylabel("force (N)")
    ax_f.set_xlabel("time (s)")
    legend_below(fig, ncols=3)
    return finish(
        fig,
        f"{prefix}-time",
        "Fig. 8: penetration beyond the point of contact (top; grey: inside the "
        "wall) and the force pushing into it (bottom).",
    )


def _stiffness_figure(ctx, v: _WallView, prefix: str, kind: VirtualWall):
    from ..report.plotting import C_EST, C_FORCE, C_MODEL, C_PAPER, even_pick, finish, legend_below, new_figure

    t = ctx.run.samples["t"]
    fig = new_figure(4.6)
    ax = fig.add_subplot()
    j0 = int(np.searchsorted(t, v.t_contact)) if v.t_contact is not None else 0
    j1 = int(np.searchsorted(t, v.t_slip)) + 1 if v.t_slip is not None else t.size
    sel = np.arange(j0, min(max(j1, j0 + 1), t.size))
    sel = sel[even_pick(sel.size)]
    pen, force, one = v.pen, v.force, v.one_count_mm
    ax.plot(
        pen[sel], force[sel], ls="none", marker=".", ms=3, alpha=0.6, color=C_FORCE, label="loading, contact to slip"
    )
    f_zero = ctx.number("zero_penetration_force_n")
    k_bound, k_reg = ctx.number("stiffness_resolution_bound_n_per_mm"), ctx.number("stiffness_regression_n_per_mm")
    x_hi = max(float(np.max(pen[sel])) if sel.size else 0.0, 3 * one) * 1.1
    if k_bound is not None:
        ax.plot(
            [0, one],
            [0, k_bound * one],
            color=C_MODEL,
            lw=1.4,
            label=f"Eq. 11 bound: F over one count = {k_bound:.4g} N/mm",
        )
    if k_reg is not None and sel.size:
        # a least-squares line passes through the centroid of its data: draw it there
        x0, f0 = float(np.mean(pen[sel])), float(np.mean(force[sel]))
        xs = np.linspace(max(0.0, x0 - 0.6 * x_hi), x_hi, 20)
        ax.plot(
            xs,
            f0 + k_reg * (xs - x0),
            color=C_EST,
            lw=1.2,
            ls="--",
            label=f"regression over the loading {k_reg:.4g} N/mm",
        )
    paper = kind.paper("stiffness_resolution_bound_n_per_mm").value
    ax.plot([0, one], [0, paper * one], color=C_PAPER, lw=1.1, ls=":", label=f"paper {paper:g} N/mm (Eq. 11)")
    if f_zero is not None:
        ax.axhline(f_zero, color="#333333", lw=0.7, ls="--", label=f"largest force at zero penetration {f_zero:.3g} N")
    ax.axvline(one, color="#555555", lw=0.6, ls=":")
    ax.set_xlim(-one, x_hi)
    ax.set_xlabel("penetration (mm)")
    ax.set_ylabel("force (N)")
    ax.set_title("Force against penetration: the wall's stiffness")
    legend_below(fig, ncols=1)
    return finish(
        fig,
        f"{prefix}-stiffness",
        "Fig. 9: force against penetration from contact to slip; with the "
        f"encoder's {one:.4f} mm count, a wall that does not move by one count "
        "under F is at least F/count stiff (Eq. 11).",
    )


KIND = register(VirtualWall())


def _encoder_contact_s(run, rig, push_s: float) -> float:
    """The contact the encoders saw last at or before the push passed its threshold: the runner's
    contact_begin event, or (a run without events, e.g. imported) the same detector on the record."""
    begins = [e.t for e in run.events if e.code == "contact_begin" and e.t <= push_s + 1e-9]
    if begins:
        return float(begins[-1])
    from ..analysis.contact import contact_intervals

    s = run.samples
    starts = [
        float(s["t"][a])
        for a, _ in contact_intervals(
            s["link"] - s["constraint"], rig.geometry.max_clearance_deg, rig.link_encoder.resolution_deg
        )
        if s["t"][a] <= push_s + 1e-9
    ]
    return starts[-1] if starts else push_s
