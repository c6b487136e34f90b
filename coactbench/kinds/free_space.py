"""Free space (the paper's V.B, Fig. 7): the constraint follows the link while a hand moves it
at random; the back-driving force the hand needs, and the friction and apparent mass behind it."""

from __future__ import annotations

import math
from typing import Literal

import numpy as np
from pydantic import Field

from ..devices.sim.hand import Hand, HandTarget
from . import register
from .base import (
    Analyzed,
    CommonProtocol,
    Kind,
    Operator,
    PaperValue,
    Result,
    ResultSpec,
    Schedule,
    Segment,
    settle_segment,
)

# around a contact the force is the collision's, not back-driving: leave this much out on each side
CONTACT_MARGIN_S = 0.05


class FreeOperator(Operator):
    max_freq_hz: float = Field(0.2, gt=0, le=20)
    amplitude_deg: float = Field(30.0, gt=0)
    max_speed_rpm: float = Field(60.0, gt=0)


class FreeSpaceProtocol(CommonProtocol):
    kind: Literal["free_space"]
    operator: FreeOperator = FreeOperator()
    duration_s: float = Field(gt=0, le=3600)  # of the motion, after the settle
    target_clearance_deg: float = 0.0


class TrackLink:
    """Free space: the setpoint is the link (plus a target clearance), so the constraint stays centred."""

    def __init__(self, offset_deg: float = 0.0):
        self.offset_deg = offset_deg

    def desired(self, tick, t_s, link_deg, constraint_deg, force_n):
        from ..storage import MODE_FREE

        return link_deg + self.offset_deg, MODE_FREE


def contact_mask(
    run, max_clearance_deg: float, resolution_deg: float, sample_hz: float, margin_s: float = CONTACT_MARGIN_S
) -> tuple[np.ndarray, int]:
    """Samples within margin_s of a contact (the shared contact rule), and the number of contacts.

    The gap is taken a block of rows at a time (`contact_intervals_in_blocks`): only the mask,
    a byte a sample, is held whole.
    """
    from ..analysis.backdrive import BLOCK_ROWS
    from ..analysis.contact import contact_intervals_in_blocks

    n, link, constraint = run.n, run.column("link"), run.column("constraint")
    gaps = (
        np.asarray(link[a : a + BLOCK_ROWS], dtype=float) - np.asarray(constraint[a : a + BLOCK_ROWS], dtype=float)
        for a in range(0, n, BLOCK_ROWS)
    )
    intervals = contact_intervals_in_blocks(gaps, max_clearance_deg, resolution_deg)
    near = np.zeros(n, dtype=bool)
    margin = int(round(margin_s * sample_hz))
    for start, end in intervals:
        near[max(start - margin, 0) : end + margin] = True
    return near, len(intervals)


class FreeSpace(Kind):
    name = "free_space"
    model = FreeSpaceProtocol
    template = "free.yaml"
    summary = "the back-driving force while the constraint follows free motion (Fig. 7)"
    watches_contact = True
    import_needs = ("t", "link")
    import_force = True
    results = (
        ResultSpec(
            "back_driving_force_max_n",
            "N",
            "the largest |force| at the tip, smoothed, contacts left out",
            paper=PaperValue(0.4, "< 0.4 N", "V.B, Fig. 7"),
        ),
        ResultSpec("back_driving_force_rms_n", "N", "the rms force at the tip, contacts left out"),
        ResultSpec("back_driving_force_p95_n", "N", "the 95th percentile of |force|, contacts left out"),
        ResultSpec("coulomb_friction_n", "N", "Coulomb friction of the regression F = f_c sign(v) + b v + m a"),
        ResultSpec("viscous_damping_n_s_per_m", "N*s/m", "viscous damping b of the regression"),
        ResultSpec("apparent_mass_kg", "kg", "apparent mass m at the tip of the regression"),
        ResultSpec("friction_fit_r_squared", "", "R² of the friction regression"),
        ResultSpec("friction_fit_window_s", "s", "the regression's smoothing window", limitable=False),
        ResultSpec("peak_tip_speed_m_per_s", "m/s", "the fastest the tip moved"),
        ResultSpec("contacts", "count", "contacts between link and constraint (the runner's rule)"),
        ResultSpec("contact_excluded_s", "s", "time left out of the statistics around contacts"),
    )

    def physics(self, model: FreeSpaceProtocol, rig, at):
        op, errors = model.operator, []
        if op.amplitude_deg > rig.geometry.link_range_deg:
            errors.append(
                at(
                    ("operator", "amplitude_deg"),
                    f"{op.amplitude_deg:g} deg is outside the link range +/-{rig.geometry.link_range_deg:g} deg",
                )
            )
        rig_rpm = rig.safety.max_speed_deg_s / 6.0
        if op.max_speed_rpm > rig_rpm:
            errors.append(
                at(("operator", "max_speed_rpm"), f"{op.max_speed_rpm:g} rpm exceeds the rig's {rig_rpm:g} rpm")
            )
        if abs(model.target_clearance_deg) >= rig.geometry.max_clearance_deg:
            errors.append(
                at(
                    ("target_clearance_deg",),
                    f"{model.target_clearance_deg:g} deg is not inside the max "
                    f"clearance {rig.geometry.max_clearance_deg:g} deg",
                )
            )
        return errors, []

    def schedule(self, model: FreeSpaceProtocol) -> Schedule:
        op = model.operator
        start = model.settle_ticks
        end = start + model.ticks(model.duration_s)
        motion = Segment(
            start,
            end,
            f"free motion up to {op.amplitude_deg:g} deg, below {op.max_freq_hz:g} Hz and "
            f"{op.max_speed_rpm:g} rpm; constraint tracks the link",
        )
        return Schedule(model.sample_hz, end, (*settle_segment(model), motion))

    def control(self, model: FreeSpaceProtocol, rig, schedule):
        return TrackLink(model.target_clearance_deg)

    def hand(self, model: FreeSpaceProtocol, rig, seed: int):
        return RandomMotionHand(model, seed)

    def analyze(self, run, model: FreeSpaceProtocol, rig) -> Analyzed:
        from ..analysis.backdrive import backdrive_analysis_in_blocks
        from ..analysis.inertia import apparent_mass_kg
        from ..storage.layout import FORCE_COLUMNS

        # the channels a block at a time (run.column reads a file-backed run's rows as sliced): an hour at
        # 1 kHz is 29 MB a channel, and the analysis needs four of them and a dozen filtered copies
        force = run.column(FORCE_COLUMNS[rig.force_sensor.axis_index])
        constraint_known = not any(e.code == "absent_channel" and "constraint_deg" in e.values for e in run.events)
        near, contacts = (
            contact_mask(run, rig.geometry.max_clearance_deg, rig.link_encoder.resolution_deg, model.sample_hz)
            if constraint_known
            else (np.zeros(run.n, bool), None)
        )
        a = backdrive_analysis_in_blocks(
            run.column("t"),
            run.column("link"),
            force,
            rig.geometry.link_radius_m,
            free_space=~near,
            resolution_deg=rig.link_encoder.resolution_deg,
        )
        ci = a.ci95 or {}
        results = {
            "back_driving_force_max_n": Result(a.force_max_n, "N"),
            "back_driving_force_rms_n": Result(a.force_rms_n, "N"),
            "back_driving_force_p95_n": Result(a.force_p95_n, "N"),
            **{
                name: Result(getattr(a, name), unit, ci.get(name))
                for name, unit in (
                    ("coulomb_friction_n", "N"),
                    ("viscous_damping_n_s_per_m", "N*s/m"),
                    ("apparent_mass_kg", "kg"),
                )
            },
            "friction_fit_r_squared": Result(a.r_squared, ""),
            "friction_fit_window_s": Result(a.regression_window_s, "s"),
            "peak_tip_speed_m_per_s": Result(a.speed_max_m_per_s, "m/s"),
            "contacts": Result(contacts, "count"),
            "contact_excluded_s": Result(float(np.count_nonzero(near)) / model.sample_hz, "s"),
        }
        notes = [
            f"the link's own inertia ({rig.inertia.link_kg_mm2:g} kg*mm^2) is "
            f"{apparent_mass_kg(rig.inertia.link_kg_mm2, rig.geometry.link_radius_m):.4f} kg at the tip; "
            f"the regression separates it from friction",
            f"back-driving force statistics on the force smoothed over {a.smoothing_window_s * 1e3:.0f} ms; the "
            f"friction regression on kinematics smoothed over {a.regression_window_s * 1e3:.0f} ms "
            f"(friction_fit_window_s), where the acceleration's quantisation noise is small enough not to bias "
            f"the mass",
        ]
        warnings = list(a.warnings)
        if contacts:
            warnings.append(
                f"the link touched the constraint {contacts} time(s): the statistics and the regression "
                f"leave out {results['contact_excluded_s'].value:.2f} s around them"
            )
        elif contacts is None:
            notes.append("the constraint was not recorded: contacts cannot be found and nothing was left out")
        return Analyzed(results, tuple(warnings), tuple(notes))

    def figures(self, ctx, prefix):
        import matplotlib

        from ..report.plotting import RC

        with matplotlib.rc_context(RC):
            return [_force_figure(ctx, prefix, self), _friction_figure(ctx, prefix)]


# ---- the simulated operator --------------------------------------------------------------------


class RandomMotionHand(Hand):
    """Band-limited random motion: a few sinusoids below max_freq_hz, faded in, scaled to the
    operator's amplitude and capped at their speed. The motion is tabulated once (position and
    velocity) and read back by cubic Hermite interpolation: exact to well below an encoder count
    at 50 table points per period of the highest frequency, and cheap at every tick."""

    link_attached = True

    def __init__(self, protocol: FreeSpaceProtocol, seed: int):
        op = protocol.operator
        rng = np.random.default_rng(seed)
        n = 6
        freqs_hz = rng.uniform(0.25 * op.max_freq_hz, op.max_freq_hz, n)
        phases = rng.uniform(0, 2 * math.pi, n)
        weights = rng.uniform(0.5, 1.0, n)
        self.start_s = protocol.settle_ticks / protocol.sample_hz
        self.duration_s = protocol.duration_s
        self.step_s = 1.0 / max(50.0 * op.max_freq_hz, 100.0)
        tau = np.arange(0.0, protocol.duration_s + 2 * self.step_s, self.step_s)
        w = 2 * math.pi * freqs_hz
        arg = np.multiply.outer(tau, w) + phases
        # zero-mean, so the link wanders to both sides of home; the raised-cosine fade-in
        # starts it from home at rest
        pos = np.sin(arg) @ weights
        vel = (np.cos(arg) * w) @ weights
        fade_s = max(min(2.0, protocol.duration_s / 4), self.step_s)  # a motion of 1e-300 s still fades over a step
        x = np.clip(tau / fade_s, 0, 1)
        env = 0.5 - 0.5 * np.cos(math.pi * x)
        denv = np.where(x < 1, 0.5 * math.pi / fade_s * np.sin(math.pi * x), 0.0)
        pos, vel = pos * env, vel * env + pos * denv
        scale = math.radians(op.amplitude_deg) / (float(np.max(np.abs(pos))) or 1.0)
        limit = math.radians(op.max_speed_rpm * 6.0)  # 1 rpm = 6 deg/s
        scale = min(scale, limit / (float(np.max(np.abs(vel))) or 1.0))
        self.pos, self.vel = (pos * scale).tolist(), (vel * scale).tolist()

    def target(self, t_s, link_rad, contact):
        tau = t_s - self.start_s
        if tau <= 0.0:
            return HandTarget(0.0, 0.0)
        moving = tau < self.duration_s
        tau = min(tau, self.duration_s)
        h = self.step_s
        i = int(tau / h)
        u = tau / h - i
        p0, p1, v0, v1 = self.pos[i], self.pos[i + 1], self.vel[i] * h, self.vel[i + 1] * h
        u2, u3 = u * u, u * u * u
        pos = (2 * u3 - 3 * u2 + 1) * p0 + (u3 - 2 * u2 + u) * v0 + (-2 * u3 + 3 * u2) * p1 + (u3 - u2) * v1
        if not moving:
            return HandTarget(pos, 0.0)
        vel = ((6 * u2 - 6 * u) * p0 + (3 * u2 - 4 * u + 1) * v0 + (-6 * u2 + 6 * u) * p1 + (3 * u2 - 2 * u) * v1) / h
        return HandTarget(pos, vel)


# ---- figures (Fig. 7) --------------------------------------------------------------------------


def _force_figure(ctx, prefix: str, kind: FreeSpace):
    from ..report.plotting import C_MODEL, C_OUT, C_PAPER, finish, legend_below, new_figure, thin
    from ..storage.layout import FORCE_COLUMNS

    # min/max envelopes read a block at a time: the same points as thinning the whole channels
    run = ctx.run
    t = run.column("t")
    force = run.column(FORCE_COLUMNS[ctx.force_axis])
    f_max, f_rms = ctx.number("back_driving_force_max_n"), ctx.number("back_driving_force_rms_n")
    fig = new_figure(4.4)
    ax_l, ax_f = fig.subplots(2, 1, sharex=True, height_ratios=[1.2, 2])
    tt, ll, cc = thin(t, run.column("link"), run.column("constraint"))
    ax_l.plot(tt, ll, color=C_OUT, lw=0.9, label="link (top)")
    ax_l.plot(tt, cc, color=C_MODEL, lw=0.8, ls="--", label="constraint (top)")
    ax_l.set_ylabel("angle (deg)")
    tt, ff = thin(t, force)
    ax_f.plot(tt, ff, color="#0b6e69", lw=0.7, label="back-driving force (bottom)")
    if f_max is not None:
        ax_f.axhline(f_max, color=C_MODEL, lw=0.9, ls="--", label=f"max |F| {f_max:.3g} N")
        ax_f.axhline(-f_max, color=C_MODEL, lw=0.9, ls="--")
    paper = kind.paper("back_driving_force_max_n")
    ax_f.axhline(paper.value, color=C_PAPER, lw=1.1, ls=":", label="paper: < 0.4 N")
    ax_f.axhline(-paper.value, color=C_PAPER, lw=1.1, ls=":")
    ax_f.set_ylabel("force at the tip (N)")
    ax_f.set_xlabel("time (s)")
    ax_f.set_title("Back-driving force in free space" + (f" (rms {f_rms:.3g} N)" if f_rms is not None else ""))
    reach = max([float(np.max(np.abs(ff))) if ff.size else 0.0, paper.value, f_max or 0.0])
    ax_f.set_ylim(-1.15 * reach, 1.15 * reach)
    legend_below(fig, ncols=3)
    return finish(
        fig,
        f"{prefix}-force",
        "Fig. 7: the link's motion (top) and the force the hand needs to move "
        "it while the constraint follows (bottom).",
    )


def _friction_figure(ctx, prefix: str):
    from ..analysis.backdrive import tip_kinematics_at
    from ..report.plotting import C_FORCE, C_MODEL, even_pick, finish, fmt, legend_below, new_figure
    from ..storage.layout import FORCE_COLUMNS

    run = ctx.run
    # the regression's own view: Savitzky-Golay velocity, acceleration and force on one kernel, computed
    # a block at a time at the samples drawn only (the values the whole record's filters give there)
    window_s = ctx.number("friction_fit_window_s") or 0.05
    near, _ = contact_mask(run, ctx.max_clearance_deg, ctx.resolution_deg, 1.0 / ctx.sample_period_s)
    idx = np.nonzero(~near)[0]
    idx = idx[even_pick(idx.size)]
    v, acc, smooth, _ = tip_kinematics_at(
        run.column("t"),
        run.column("link"),
        run.column(FORCE_COLUMNS[ctx.force_axis]),
        idx,
        ctx.link_radius_m,
        smoothing_window_s=window_s,
    )
    mass = ctx.number("apparent_mass_kg")
    friction = smooth - (mass or 0.0) * acc
    fig = new_figure(4.0)
    ax = fig.add_subplot()
    ax.plot(
        v,
        friction,
        ls="none",
        marker=".",
        ms=2.0,
        alpha=0.45,
        color=C_FORCE,
        label=f"samples (smoothed over the regression's {window_s * 1e3:.0f} ms)",
    )
    fc, b = ctx.number("coulomb_friction_n"), ctx.number("viscous_damping_n_s_per_m")
    if fc is not None or b is not None:
        vmax = float(np.max(np.abs(v))) if idx.size else 0.1
        grid = np.linspace(-vmax, vmax, 401)
        ax.plot(
            grid,
            (fc or 0.0) * np.sign(grid) + (b or 0.0) * grid,
            color=C_MODEL,
            lw=1.5,
            label=f"F = {fmt(fc, 3)} N·sign(v) + {fmt(b, 3)} N·s/m·v",
        )
    ax.set_xlabel("tip velocity v (m/s)")
    ax.set_ylabel("force − m·a (N)" if mass is not None else "force (N)")
    title = "Force against velocity: Coulomb and viscous friction"
    r2 = ctx.number("friction_fit_r_squared")
    if r2 is not None:
        title += f" (R² {r2:.3f})"
    if mass is not None:
        title += f"\ninertia m·a removed, m = {mass:.3g} kg"
    ax.set_title(title)
    legend_below(fig, ncols=1)
    return finish(
        fig,
        f"{prefix}-friction",
        "Force against tip velocity (Savitzky-Golay derivatives of the link "
        "encoder) with the friction fit F = f_c·sign(v) + b·v; samples near a "
        "reversal are in stick and were left out of the fit.",
    )


KIND = register(FreeSpace())
