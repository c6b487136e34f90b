"""Z-width (Colgate & Brown): the range of admittance walls the rig renders stably with a hand on it.

A `z_width` protocol is a grid: virtual stiffness K (N/mm) × virtual damping B (N·s/m) × the
hand's grip (mass, stiffness and damping at the tip: the coupled hand moves the limit). It
expands into one point per grid cell (`points`), each its own short run: approach the wall,
press to `press_force_n`, hold, let go. The wall is an admittance: the stop moves out by x
with B·dx/dt + K·x = F (the measured force), discretised at the command rate by the implicit
(backward) Euler rule, so the USM answers the force through its delay and the 100 Hz hold.
`rigid: true` adds the constraint held still (K = ∞) for each grip.

Each point's analysis gives its verdicts: sustained oscillation (the force's and the link's
oscillation amplitude in the hold, its growth and frequency; a safety trip or a slip during
the press counts as unstable) and the passivity observer (Hannaford & Ryu: the energy that
flowed in at the hand port, whose running minimum going below a stated tolerance says the
wall gave energy back it never took). The sweep's map, the measured and predicted boundaries
and their agreement come from `zwidth_map` over the sweep summary (coactbench/sweep.py).
"""

from __future__ import annotations

import itertools
import math
from dataclasses import dataclass
from typing import Any, Literal

import numpy as np
from pydantic import Field, ValidationInfo, field_validator

from ..devices.sim.hand import HandTarget
from ..yamlio import StrictModel
from . import register
from .base import (
    Analyzed,
    CommonProtocol,
    Kind,
    Operator,
    Result,
    ResultSpec,
    Schedule,
    SweepPoint,
    phased_schedule,
)
from .virtual_wall import WallHand, WallSide, wall_on_its_side

RELEASE_S = 0.3  # the hand lets go over this long at the end of each point
CONTACT_SETTLE_S = 0.05  # the impact's own ringing (the contact spring) is left out of the oscillation measure
ONSET_S = 0.3  # the oscillation's frequency is measured over this long from the contact's start
SETTLE_AFTER_PRESS_S = 0.2  # the force is judged held from this long after the press
PERSON_TAU_S = 0.25  # how fast a person's own force loop corrects the force they press with


class Grip(StrictModel):
    """The hand at the tip: a mass moving with the link, a spring and a damper to where it pushes from."""

    mass_kg: float = Field(ge=0, le=5)
    stiffness_n_per_mm: float = Field(gt=0, le=100)
    damping_n_s_per_m: float = Field(ge=0, le=500)


def _default_grips() -> dict[str, Grip]:
    # a light fingertip hold and a firm whole-hand grip (at the tip); the rig's own sim grip is 2 N/mm, 8 N·s/m
    return {
        "light": Grip(mass_kg=0.1, stiffness_n_per_mm=1.0, damping_n_s_per_m=1.0),
        "firm": Grip(mass_kg=0.3, stiffness_n_per_mm=3.0, damping_n_s_per_m=3.0),
    }


class ZWidthOperator(Operator):
    approach_speed_deg_s: float = Field(10.0, gt=0)
    force_ramp_n_per_s: float = Field(10.0, gt=0)
    press_force_n: float = Field(2.0, gt=0)
    hold_s: float = Field(1.5, gt=0.3)


class Criteria(StrictModel):
    """The stated thresholds of the per-point verdicts (decision 0013)."""

    # sustained oscillation: the force's amplitude (sqrt(2) x rms about its trend) in the hold's last half ...
    force_amplitude_n: float = Field(0.1, gt=0)
    # ... or its growth from the first half of the hold to the last (with the amplitude above the floor)
    growth_ratio: float = Field(3.0, gt=1)
    floor_amplitude_n: float = Field(0.03, gt=0)
    # oscillations slower than this are the operator's own motion, not the loop's
    min_frequency_hz: float = Field(5.0, gt=0)
    # the passivity observer's running minimum may dip this far below zero (force noise x encoder counts)
    energy_tolerance_mj: float = Field(0.05, ge=0)
    # the prediction's force perturbation: the contact's onset, about the force that slides the link onto
    # the wall (the rig's back-driving force); on a rotor with stiction it decides whether the loop starts
    excitation_n: float = Field(0.3, gt=0)


class ZWidthPoint(StrictModel):
    """One point of the grid (set by the sweep; a protocol written by hand leaves it out)."""

    index: int = Field(ge=0)
    stiffness_n_per_mm: float | None = Field(gt=0)  # None: the rigid wall
    damping_n_s_per_m: float = Field(ge=0)
    grip: str


class ZWidthProtocol(WallSide, CommonProtocol):
    kind: Literal["z_width"]
    operator: ZWidthOperator = ZWidthOperator()
    side: Literal["positive", "negative"] = "positive"  # before wall_deg: its validator reads it
    wall_deg: float
    stiffness_n_per_mm: list[float] = Field(min_length=1, max_length=200)
    damping_n_s_per_m: list[float] = Field([0.0], min_length=1, max_length=50)
    grips: dict[str, Grip] = Field(default_factory=_default_grips, min_length=1)
    rigid: bool = True
    criteria: Criteria = Criteria()
    point: ZWidthPoint | None = None

    _side = field_validator("wall_deg")(wall_on_its_side)

    @field_validator("stiffness_n_per_mm", "damping_n_s_per_m")
    @classmethod
    def _grid(cls, values: list[float], info: ValidationInfo) -> list[float]:
        low = 0.0 if info.field_name == "damping_n_s_per_m" else 1e-12
        for v in values:
            if not (math.isfinite(v) and v >= low):
                what, give = ("damping", ">= 0") if low == 0 else ("stiffness", "> 0")
                raise ValueError(f"{v:g} is not a {what} (give values {give})")
        if any(b <= a for a, b in itertools.pairwise(values)):
            raise ValueError("give the values in increasing order, each once")
        return values

    @field_validator("grips")
    @classmethod
    def _grip_names(cls, grips: dict[str, Grip]) -> dict[str, Grip]:
        for name in grips:
            if not name or not all(c.isalnum() or c in "-_" for c in name):
                raise ValueError(f"{name!r} is not a grip name (letters, digits, - and _)")
        return grips

    @property
    def push_s(self) -> float:
        return self.operator.press_force_n / self.operator.force_ramp_n_per_s

    def grid(self) -> list[ZWidthPoint]:
        """Every point: per grip, each damping with each stiffness, then the rigid wall."""
        out: list[ZWidthPoint] = []
        for grip in self.grips:
            for b in self.damping_n_s_per_m:
                for k in self.stiffness_n_per_mm:
                    out.append(ZWidthPoint(index=len(out), stiffness_n_per_mm=k, damping_n_s_per_m=b, grip=grip))
            if self.rigid:
                out.append(ZWidthPoint(index=len(out), stiffness_n_per_mm=None, damping_n_s_per_m=0.0, grip=grip))
        return out

    @property
    def the_point(self) -> ZWidthPoint:
        """The point this protocol runs (the grid's first when it is the whole sweep)."""
        return self.point if self.point is not None else self.grid()[0]


def point_label(point: ZWidthPoint) -> str:
    """A file-name-safe name of a point: its index, K, B and grip."""
    k = "rigid" if point.stiffness_n_per_mm is None else f"K{point.stiffness_n_per_mm:g}"
    return f"p{point.index:03d}_{k}_B{point.damping_n_s_per_m:g}_{point.grip}".replace(".", "p")


class ZWidthLaw:
    """The admittance wall with damping: the stop moves out by x, B·dx/dt + K·x = F, at the command rate.

    Backward Euler, x[n] = (B/T·x[n-1] + F[n]) / (K + B/T): with B = 0 it is x = F/K, the
    virtual_wall kind's admittance; the filter itself is stable for any K, B > 0, so whatever
    oscillates is the loop through the USM and the hand. The stop never moves inside its rest
    place (x >= 0). Rigid (K = None): the constraint holds at the wall.
    """

    def __init__(self, model: ZWidthProtocol, rig: Any):
        point = model.the_point
        self.sign = model.sign
        self.stop_deg = model.wall_deg - model.sign * rig.geometry.max_clearance_deg
        self.k_n_per_m = None if point.stiffness_n_per_mm is None else point.stiffness_n_per_mm * 1000.0
        self.b_per_t = point.damping_n_s_per_m * model.command_hz  # B/T, N/m
        self.deg_per_m = math.degrees(1.0 / rig.geometry.link_radius_m)
        self.axis = rig.force_sensor.axis_index
        self.x_m = 0.0

    def desired(self, tick, t_s, link_deg, constraint_deg, force_n):
        from ..storage import MODE_CONSTRAINED, MODE_FREE

        s, stop = self.sign, self.stop_deg
        if self.k_n_per_m is not None:
            x = (self.b_per_t * self.x_m + s * force_n[self.axis]) / (self.k_n_per_m + self.b_per_t)
            self.x_m = max(x, 0.0)
            stop += s * self.x_m * self.deg_per_m
        if s * link_deg >= s * stop:
            return stop, MODE_CONSTRAINED
        return link_deg, MODE_FREE


class ZWidthHand(WallHand):
    """The wall hand (approach, press, hold, let go) with the point's grip: its own mass, stiffness, damping,
    and a person's slow force loop on top of the planned press (PERSON_TAU_S)."""

    link_attached = True

    def __init__(self, model: ZWidthProtocol, grip: Grip, radius_m: float):
        op = model.operator
        self.stiffness_n_per_mm = grip.stiffness_n_per_mm
        self.damping_n_s_per_m = grip.damping_n_s_per_m
        self.mass_kg = grip.mass_kg
        self.sign = model.sign
        self.speed_rad_s = math.radians(op.approach_speed_deg_s)
        self.ramp_n_per_s = op.force_ramp_n_per_s
        self.max_force_n = op.press_force_n
        self.hold_s = op.hold_s
        self.start_s = model.settle_ticks / model.sample_hz
        # a force F at the tip stretches the grip by F/k_hand and moves the wall out by F/K: the press is
        # planned from that far beyond the contact, the wall the person expects
        k = model.the_point.stiffness_n_per_mm
        compliance_m_per_n = (1.0 / grip.stiffness_n_per_mm + (1.0 / k if k is not None else 0.0)) / 1000.0
        self.rad_per_n = compliance_m_per_n / radius_m
        self.contact_s: float | None = None
        self.contact_rad = 0.0
        self.release_s = RELEASE_S
        self.grip_rad_per_n = 1.0 / (grip.stiffness_n_per_mm * 1000.0) / radius_m
        self.correction_rad = 0.0
        self.last_s: float | None = None

    def target(self, t_s, link_rad, contact):
        planned = super().target(t_s, link_rad, contact)
        if self.contact_s is None:
            return planned
        # a person presses to a force, not to a place: where the wall gave way further than planned (a slip
        # in the contact's first bounce) they follow it, their grip's stretch brought to the force they
        # mean; pressing to the planned place would leave them at a fraction of it (decision 0013)
        dt = 0.0 if self.last_s is None else t_s - self.last_s
        self.last_s = t_s
        force = (planned.position_rad - self.contact_rad) * self.sign / self.rad_per_n
        place = planned.position_rad + self.correction_rad
        error = link_rad + self.sign * force * self.grip_rad_per_n - place
        self.correction_rad += error * dt / PERSON_TAU_S
        return HandTarget(place, planned.velocity_rad_s + error / PERSON_TAU_S)


# ---- per point ------------------------------------------------------------------------------
POINT_RESULTS = (
    ResultSpec("stable", "", "no sustained oscillation, no safety trip, no slip in the contact", limitable=False),
    ResultSpec("passive", "", "the passivity observer's running minimum stayed above -tolerance", limitable=False),
    ResultSpec("oscillation_amplitude_n", "N", "the force's oscillation amplitude in the contact's last half"),
    ResultSpec("oscillation_growth_ratio", "ratio", "that amplitude over the contact's first half's"),
    ResultSpec("oscillation_frequency_hz", "Hz", "the force's dominant frequency in the contact"),
    ResultSpec("link_oscillation_amplitude_mm", "mm", "the link's oscillation amplitude at the tip"),
    ResultSpec("energy_min_mj", "mJ", "the passivity observer's running minimum (energy in at the hand port)"),
    ResultSpec("energy_in_mj", "mJ", "the energy that flowed in at the hand port over the contact"),
    ResultSpec("slips", "count", "the USM's slips during the contact (the board's overload flag)"),
    ResultSpec("why", "", "why the point is unstable or not passive", limitable=False),
)

SWEEP_RESULTS = (
    ResultSpec("points", "", "every point's K, B, grip and verdicts, measured and predicted", limitable=False),
    ResultSpec("boundary", "", "per grip and damping: min stable K measured and predicted", limitable=False),
    ResultSpec("smallest_stable_k_n_per_mm", "N/mm", "the softest wall rendered stably (any grip, any B)"),
    ResultSpec("largest_stable_k_n_per_mm", "N/mm", "the stiffest admittance wall rendered stably"),
    ResultSpec("boundary_frequency_hz", "Hz", "the oscillation at the measured boundary (median over B, grips)"),
    ResultSpec("boundary_agreement_percent", "%", "the largest |measured - predicted| / predicted K_min"),
    ResultSpec(
        "outside_frequency_agreement_percent",
        "%",
        "the largest |measured - model's limit cycle| / model's, at each row's softest K (farthest outside)",
    ),
    ResultSpec("rigid_stable", "", "the rigid wall (constraint held still) stable with every grip", limitable=False),
    ResultSpec("rigid_passive", "", "and passive", limitable=False),
)


def loop_model(model: ZWidthProtocol, rig: Any) -> Any:
    """The prediction's loop on this rig: the USM model every analysis uses (usm.transfer_function)."""
    from ..analysis.zwidth import LoopModel

    tf, r, sim = rig.usm.transfer_function, rig.geometry.link_radius_m, rig.sim
    return LoopModel(
        tuple(tf.num),
        tuple(tf.den),
        tf.delay_s,
        1.0 / model.command_hz,
        1.0 / model.sample_hz,  # the law reads the force of the tick before
        rig.link_inertia_kg_m2 / (r * r),
        sim.viscous_damping_n_s_per_m,
        sim.contact_stiffness_n_per_mm * 1000.0,
        sim.contact_damping_n_s_per_m,
    )


def hand_model(grip: Grip) -> Any:
    from ..analysis.zwidth import HandModel

    return HandModel(grip.mass_kg, grip.stiffness_n_per_mm, grip.damping_n_s_per_m)


@dataclass(frozen=True)
class _Window:
    contact: int  # the first sample of the contact (or the run's end)
    pressed: slice  # the samples the oscillation is measured over: the press and the hold
    hold: slice  # the hold after the press (its force says whether the link stayed on the wall)


def _window(run: Any, model: ZWidthProtocol, rig: Any) -> _Window:
    from ..storage import MODE_CONSTRAINED

    s = run.samples
    gap = np.abs(s["link"] - s["constraint"])
    touching = (s["mode"] == MODE_CONSTRAINED) & (
        gap >= rig.geometry.max_clearance_deg - rig.link_encoder.resolution_deg
    )
    idx = np.nonzero(touching)[0]
    n = run.n
    if idx.size == 0:
        return _Window(n, slice(n, n), slice(n, n))
    c = int(idx[0])
    start = c + model.ticks(CONTACT_SETTLE_S)
    end = c + model.ticks(model.push_s + model.operator.hold_s)
    hold = c + model.ticks(model.push_s + SETTLE_AFTER_PRESS_S)
    return _Window(c, slice(min(start, n), min(end, n)), slice(min(hold, n), min(end, n)))


def frequency_band(model: ZWidthProtocol) -> tuple[float, float]:
    """The oscillation's band (Hz): above the operator's own motion, up to just past the command loop's
    Nyquist frequency (the loop's poles lie below it; the stiff contact's ringing above)."""
    return (model.criteria.min_frequency_hz, 0.55 * model.command_hz)


def analyze_point(run: Any, model: ZWidthProtocol, rig: Any) -> Analyzed:
    from ..analysis.zwidth import oscillation, passivity_observer

    s, crit = run.samples, model.criteria
    force = model.sign * s["force"][:, rig.force_sensor.axis_index]
    pos_mm = model.sign * np.radians(s["link"]) * rig.geometry.link_radius_m * 1000.0
    w = _window(run, model, rig)
    band = frequency_band(model)
    # the frequency over the contact's first ONSET_S: the oscillation as it sets in, before the operator
    # lets go (decision 0013: lost contacts and the USM's limits bound it within a cycle or two)
    onset = force[w.pressed.start : min(w.pressed.start + model.ticks(ONSET_S), w.pressed.stop)]
    osc = oscillation(force[w.hold], pos_mm[w.hold], onset, model.sample_hz, band)
    energy = passivity_observer(force[w.contact :], pos_mm[w.contact :])
    e_min = float(np.min(energy)) if energy.size else 0.0
    why: list[str] = []
    if run.status != "complete":
        why.append(f"the run {run.status}: {run.attrs.get('status_reason', '')}")
    t_in = s["t"][w.contact : w.pressed.stop]
    # a slip alone is no instability: the plant's setpoint steps ring the stiff contact past the holding torque
    slips = sum(1 for e in run.events if e.code == "slip" and t_in.size and t_in[0] <= e.t <= t_in[-1])
    held_n = float(np.mean(force[w.hold])) if force[w.hold].size else 0.0
    if w.contact < run.n and held_n < 0.5 * model.operator.press_force_n:
        why.append(f"the link did not stay on the wall (held {held_n:.2g} N)")
    if w.contact >= run.n:
        why.append("the link never met the wall")
    if osc.amplitude_n >= crit.force_amplitude_n:
        why.append(f"sustained oscillation: {osc.amplitude_n:.3g} N >= {crit.force_amplitude_n:g} N")
    elif osc.growth_ratio >= crit.growth_ratio and osc.amplitude_n >= crit.floor_amplitude_n:
        why.append(f"growing oscillation: x{osc.growth_ratio:.3g} over the hold")
    passive = e_min >= -crit.energy_tolerance_mj
    if not passive:
        why.append(f"not passive: the energy in fell to {e_min:.3g} mJ")
    stable = not [w for w in why if not w.startswith("not passive")]
    results = {
        "stable": Result(stable, ""),
        "passive": Result(passive, ""),
        "oscillation_amplitude_n": Result(osc.amplitude_n, "N"),
        "oscillation_growth_ratio": Result(osc.growth_ratio, "ratio"),
        "oscillation_frequency_hz": Result(osc.frequency_hz, "Hz"),
        "link_oscillation_amplitude_mm": Result(osc.link_amplitude_mm, "mm"),
        "energy_min_mj": Result(e_min, "mJ"),
        "energy_in_mj": Result(float(energy[-1]) if energy.size else 0.0, "mJ"),
        "slips": Result(slips, "count"),
        "why": Result("; ".join(why), ""),
    }
    return Analyzed(results)


class ZWidth(Kind):
    name = "z_width"
    model = ZWidthProtocol
    template = "z_width.yaml"
    summary = "the K-B range of admittance walls rendered stably and passively with a hand on (Z-width)"
    watches_contact = True
    import_needs = ("t", "link", "constraint")
    import_force = True
    results = POINT_RESULTS + SWEEP_RESULTS

    def physics(self, model: ZWidthProtocol, rig, at):
        errors, warnings, op, g, safety = [], [], model.operator, rig.geometry, rig.safety
        if not g.max_clearance_deg < abs(model.wall_deg) < g.link_range_deg:
            errors.append(
                at(
                    ("wall_deg",),
                    f"{model.wall_deg:g} deg is not between the max clearance {g.max_clearance_deg:g} deg "
                    f"and the link range {g.link_range_deg:g} deg",
                )
            )
        if op.approach_speed_deg_s > safety.max_speed_deg_s:
            errors.append(
                at(
                    ("operator", "approach_speed_deg_s"),
                    f"{op.approach_speed_deg_s:g} deg/s exceeds the rig's {safety.max_speed_deg_s:g} deg/s",
                )
            )
        holds_n = rig.usm.holding_torque_n_m / g.link_radius_m
        if op.press_force_n >= holds_n:
            errors.append(
                at(
                    ("operator", "press_force_n"),
                    f"{op.press_force_n:g} N is at or past what the USM holds ({holds_n:.3g} N at the tip): "
                    "every point would slip",
                )
            )
        elif op.press_force_n > 0.6 * holds_n:
            warnings.append(
                at(
                    ("operator", "press_force_n"),
                    f"{op.press_force_n:g} N leaves little margin to the USM's {holds_n:.3g} N: an oscillation slips it",
                )
            )
        if model.point is not None and model.point.grip not in model.grips:
            errors.append(at(("point", "grip"), f"{model.point.grip!r} is not one of the grips"))
        return errors, warnings

    def schedule(self, model: ZWidthProtocol) -> Schedule:
        op, point = model.operator, model.the_point
        wall = "rigid" if point.stiffness_n_per_mm is None else f"K {point.stiffness_n_per_mm:g} N/mm"
        parts = (
            (model.approach_s, f"approach the wall at {model.wall_deg:g} deg ({wall}, B {point.damping_n_s_per_m:g})"),
            (model.push_s, f"press to {op.press_force_n:g} N ({point.grip} grip)"),
            (op.hold_s, f"hold {op.press_force_n:g} N: the oscillation and energy are measured"),
            (RELEASE_S, "let go"),
        )
        return phased_schedule(model, parts)

    def points(self, model: ZWidthProtocol) -> list[SweepPoint] | None:
        if model.point is not None:
            return None  # one point of a sweep: a run of its own
        return [
            SweepPoint(
                p.index,
                point_label(p),
                model.model_copy(update={"point": p}),
                {"stiffness_n_per_mm": p.stiffness_n_per_mm, "damping_n_s_per_m": p.damping_n_s_per_m, "grip": p.grip},
            )
            for p in model.grid()
        ]

    def plan(self, model: ZWidthProtocol, rig):
        return {
            "points": len(model.grid()),
            "grips": list(model.grips),
            "contact_s": model.push_s + model.operator.hold_s,
        }

    def control(self, model, rig, schedule):
        return ZWidthLaw(model, rig)

    def hand(self, model: ZWidthProtocol, rig, seed: int):
        return ZWidthHand(model, model.grips[model.the_point.grip], rig.geometry.link_radius_m)

    def analyze(self, run, model: ZWidthProtocol, rig) -> Analyzed:
        return analyze_point(run, model, rig)

    def predict_sweep(self, model: ZWidthProtocol, rig) -> SweepPrediction:
        return predict(model, rig)

    def analyze_sweep(
        self, model: ZWidthProtocol, rig, points: list[dict[str, Any]], prediction: SweepPrediction | None = None
    ) -> Analyzed:
        return sweep_analysis(model, rig, points, prediction)

    def figures(self, ctx, prefix):
        """The sweep's Z-width map, drawn once per sweep: with the report's run of the sweep's first point."""
        import json

        summary = ctx.run.path.parent / "sweep.json"
        if not summary.exists():
            return []
        doc = json.loads(summary.read_text(encoding="utf-8"))
        points = doc.get("points") or []
        if not points or points[0].get("file") != ctx.run.path.name or not doc.get("results"):
            return []
        return [zwidth_figure(doc, f"{prefix}-zwidth")]


# ---- the sweep: the map, the boundaries, the prediction ------------------------------------------
def _value(point: dict[str, Any], name: str) -> Any:
    entry = (point.get("results") or {}).get(name)
    return entry.get("value") if isinstance(entry, dict) else None


@dataclass(frozen=True)
class SweepPrediction:
    """The model's side of a sweep, which needs no measurement: the verdict (poles) at every admittance
    point, by index, and the predicted boundary per (grip, B). A pool computes it beside the points."""

    points: dict[int, Any]
    boundaries: dict[tuple[str, float], Any]
    # the model's limit cycle (analysis.zwidth.LimitCycle) at every point the poles call unstable
    limit_cycles: dict[int, Any]


def stick_slip(model: ZWidthProtocol, rig: Any) -> Any:
    """The rotor's stick-slip the prediction carries (analysis.zwidth.StickSlip), or None for a rotor
    that follows its driver exactly (`sim.usm: linear`, or a rig file that describes no rotor)."""
    from ..analysis.zwidth import RotorModel, StickSlip
    from ..rig import UsmPhysics

    usm = getattr(rig.sim, "usm", None)
    if not isinstance(usm, UsmPhysics) or not usm.stiction_deg:
        return None
    tip_m_per_deg = math.radians(1.0) * rig.geometry.link_radius_m
    rotor = RotorModel(
        usm.stiction_deg * tip_m_per_deg,
        usm.dead_band_deg * tip_m_per_deg,
        usm.position_loop_time_constant_s,
        # into the wall is the rotor's negative direction on a wall at negative angles
        model.sign * usm.direction_gain_percent / 100.0,
    )
    return StickSlip(rotor, model.criteria.excitation_n)


def contact_limits(rig: Any) -> Any:
    """What bounds an unstable point's oscillation on this rig (analysis.zwidth.ContactLimits), at the tip:
    the link's dry friction and the USM's holding torque, and for a rotor with its own physics
    (`sim.usm`) its top speed and speed-torque line; a rotor that follows its driver has neither."""
    from ..analysis.zwidth import ContactLimits
    from ..rig import UsmPhysics

    r, usm = rig.geometry.link_radius_m, getattr(rig.sim, "usm", None)
    if isinstance(usm, UsmPhysics):
        speed_m_per_s = math.radians(usm.speed_limit_rpm * 6.0) * r  # 1 rpm = 6 deg/s
        stall_n = usm.stall_torque_n_m / r if usm.stall_torque_n_m else math.inf
    else:
        speed_m_per_s = stall_n = math.inf
    return ContactLimits(rig.sim.coulomb_friction_n, rig.usm.holding_torque_n_m / r, speed_m_per_s, stall_n)


def predict(model: ZWidthProtocol, rig: Any) -> SweepPrediction:
    """The sampled-data loop's poles over the grid, K_min(B) per grip (python-control, a few seconds), and
    the model's limit cycle at each point the poles call unstable (~15 ms a point)."""
    from ..analysis.zwidth import Press, limit_cycle, point_verdict, predicted_boundary

    loop, stick, limits = loop_model(model, rig), stick_slip(model, rig), contact_limits(rig)
    press = Press(model.operator.press_force_n, model.operator.force_ramp_n_per_s)
    # the measurement's onset window, from the contact: analyze_point's `onset`, cut at the hold's end as there
    window_s = (CONTACT_SETTLE_S, min(CONTACT_SETTLE_S + ONSET_S, model.push_s + model.operator.hold_s))
    points, cycles = {}, {}
    for p in model.grid():
        if p.stiffness_n_per_mm is not None:
            hand = hand_model(model.grips[p.grip])
            points[p.index] = v = point_verdict(loop, hand, p.stiffness_n_per_mm, p.damping_n_s_per_m, stick)
            if not v.stable:
                cycles[p.index] = limit_cycle(
                    loop,
                    hand,
                    p.stiffness_n_per_mm,
                    p.damping_n_s_per_m,
                    press,
                    limits,
                    stick,
                    sample_hz=model.sample_hz,
                    band_hz=frequency_band(model),
                    window_s=window_s,
                )
    ks = model.stiffness_n_per_mm
    k_range = (ks[0] / 8.0, ks[-1] * 8.0)
    bounds = {
        (grip, b): predicted_boundary(loop, hand_model(model.grips[grip]), b, k_range, stick=stick)
        for grip in model.grips
        for b in model.damping_n_s_per_m
    }
    return SweepPrediction(points, bounds, cycles)


def boundaries(
    model: ZWidthProtocol, points: list[dict[str, Any]], prediction: SweepPrediction
) -> list[dict[str, Any]]:
    """Per grip and damping: the measured boundary (bracketing grid points) and the predicted K_min."""
    from ..analysis.zwidth import grid_boundary

    rows = []
    for grip in model.grips:
        for b in model.damping_n_s_per_m:
            line = [
                p
                for p in points
                if p["values"]["grip"] == grip
                and p["values"]["damping_n_s_per_m"] == b
                and p["values"]["stiffness_n_per_mm"] is not None
                and _value(p, "stable") is not None
            ]
            line.sort(key=lambda p: p["values"]["stiffness_n_per_mm"])
            measured = grid_boundary(
                b,
                [p["values"]["stiffness_n_per_mm"] for p in line],
                [bool(_value(p, "stable")) for p in line],
                [_value(p, "oscillation_frequency_hz") for p in line],
            )
            row = _boundary_row(grip, measured, prediction.boundaries[(grip, b)])
            row["predicted_limit_cycle_hz"] = _limit_cycle_hz(prediction, line, measured.max_unstable_k_n_per_mm)
            row.update(_outside(prediction, line))
            rows.append(row)
    return rows


def _limit_cycle_hz(prediction: SweepPrediction, line: list[dict[str, Any]], k: float | None) -> float | None:
    point = next((p for p in line if p["values"]["stiffness_n_per_mm"] == k), None)
    cycle = None if point is None else prediction.limit_cycles.get(point["index"])
    return None if cycle is None else cycle.frequency_hz


def _outside(prediction: SweepPrediction, line: list[dict[str, Any]]) -> dict[str, Any]:
    """The row's point farthest outside the boundary, its softest K: the oscillation measured there beside
    the model's limit cycle (and the poles' frequency, which holds only while the contact does)."""
    if not line:
        return {}
    p = line[0]
    measured = _value(p, "oscillation_frequency_hz") if _value(p, "stable") is False else None
    model = _limit_cycle_hz(prediction, line, p["values"]["stiffness_n_per_mm"])
    poles = prediction.points.get(p["index"])
    return {
        "outside_k_n_per_mm": p["values"]["stiffness_n_per_mm"],
        "outside_measured_frequency_hz": measured,
        "outside_predicted_frequency_hz": model,
        "outside_poles_frequency_hz": None if poles is None or poles.stable else poles.frequency_hz,
        "outside_frequency_agreement_percent": (
            100.0 * (measured - model) / model if measured is not None and model is not None else None
        ),
    }


def _boundary_row(grip: str, measured: Any, predicted: Any) -> dict[str, Any]:
    est, k_pred = measured.estimate_n_per_mm, predicted.min_stable_k_n_per_mm
    agree = None
    if est is not None and k_pred is not None and not predicted.below_range:
        agree = 100.0 * (est - k_pred) / k_pred
    return {
        "grip": grip,
        "damping_n_s_per_m": measured.damping_n_s_per_m,
        "measured_min_stable_k_n_per_mm": measured.min_stable_k_n_per_mm,
        "measured_max_unstable_k_n_per_mm": measured.max_unstable_k_n_per_mm,
        "measured_boundary_k_n_per_mm": est,
        "measured_frequency_hz": measured.frequency_hz,
        "predicted_min_stable_k_n_per_mm": None if predicted.below_range else k_pred,
        "predicted_frequency_hz": predicted.frequency_hz,
        "agreement_percent": agree,
        # the prediction within the grid's bracket: as close as this grid can tell
        "within_bracket": (
            k_pred is not None
            and measured.max_unstable_k_n_per_mm is not None
            and measured.min_stable_k_n_per_mm is not None
            and measured.max_unstable_k_n_per_mm <= k_pred <= measured.min_stable_k_n_per_mm
        ),
    }


def sweep_analysis(
    model: ZWidthProtocol, rig: Any, points: list[dict[str, Any]], prediction: SweepPrediction | None = None
) -> Analyzed:
    """The Z-width map from the points' own results: boundaries measured and predicted, their agreement.

    `prediction` is predict(model, rig) made beforehand (by a pool, beside the points), or None to make it now.
    """
    prediction = prediction if prediction is not None else predict(model, rig)
    predicted = prediction.points
    done = [p for p in points if _value(p, "stable") is not None]
    warnings = [f"point {p['index']} ({p['label']}) has no result: {p.get('status')}" for p in points if p not in done]
    table = []
    for p in points:
        v = predicted.get(p["index"])
        table.append(
            {
                **p["values"],
                "index": p["index"],
                "file": p.get("file"),
                "status": p.get("status"),
                "stable": _value(p, "stable"),
                "passive": _value(p, "passive"),
                "frequency_hz": _value(p, "oscillation_frequency_hz"),
                "amplitude_n": _value(p, "oscillation_amplitude_n"),
                "energy_min_mj": _value(p, "energy_min_mj"),
                "predicted_stable": None if v is None else v.stable,
                "predicted_frequency_hz": None if v is None else v.frequency_hz,
                "predicted_growth_per_s": None if v is None else v.growth_per_s,
                "predicted_limit_cycle_hz": getattr(prediction.limit_cycles.get(p["index"]), "frequency_hz", None),
            }
        )
    rows = boundaries(model, done, prediction)
    admittance = [t for t in table if t["stiffness_n_per_mm"] is not None and t["stable"] is not None]
    stable_k = [t["stiffness_n_per_mm"] for t in admittance if t["stable"]]
    agreements = [abs(r["agreement_percent"]) for r in rows if r["agreement_percent"] is not None]
    freqs = [r["measured_frequency_hz"] for r in rows if r["measured_frequency_hz"] is not None]
    outside = [
        abs(r["outside_frequency_agreement_percent"])
        for r in rows
        if r.get("outside_frequency_agreement_percent") is not None
    ]
    rigid = [t for t in table if t["stiffness_n_per_mm"] is None and t["stable"] is not None]
    results = {
        "points": Result(table, ""),
        "boundary": Result(rows, ""),
        "smallest_stable_k_n_per_mm": Result(min(stable_k) if stable_k else None, "N/mm"),
        "largest_stable_k_n_per_mm": Result(max(stable_k) if stable_k else None, "N/mm"),
        "boundary_frequency_hz": Result(float(np.median(freqs)) if freqs else None, "Hz"),
        "boundary_agreement_percent": Result(max(agreements) if agreements else None, "%"),
        "outside_frequency_agreement_percent": Result(max(outside) if outside else None, "%"),
        "rigid_stable": Result(all(t["stable"] for t in rigid) if rigid else None, ""),
        "rigid_passive": Result(all(t["passive"] for t in rigid) if rigid else None, ""),
    }
    if len(agreements) < len(rows):
        warnings.append("some boundaries are not bracketed by the grid (all stable or all unstable along K)")
    return Analyzed(results, tuple(warnings))


def zwidth_figure(doc: dict[str, Any], figure_id: str) -> Any:
    """The K-B plane per grip: stable and unstable points, the measured and predicted boundaries, and the
    paper's rigid wall (Eq. 11's bound) for reference."""
    import matplotlib

    from ..report.plotting import C_EST, C_MODEL, C_PAPER, C_VAL, RC, finish, new_figure

    results = doc["results"]
    table, rows = results["points"]["value"], results["boundary"]["value"]
    grips = list(dict.fromkeys(t["grip"] for t in table))
    paper = kinds_paper_rigid()
    with matplotlib.rc_context(RC):
        fig = new_figure(3.4)
        axes = fig.subplots(1, len(grips), sharey=True, squeeze=False)[0]
        for ax, grip in zip(axes, grips):
            mine = [t for t in table if t["grip"] == grip and t["stiffness_n_per_mm"] is not None]
            for stable, marker, color, label in ((True, "o", C_EST, "stable"), (False, "x", C_VAL, "unstable")):
                sel = [t for t in mine if t["stable"] is stable]
                ax.scatter(
                    [t["damping_n_s_per_m"] for t in sel],
                    [t["stiffness_n_per_mm"] for t in sel],
                    marker=marker,
                    s=14,
                    color=color,
                    label=label,
                    zorder=3,
                )
            active = [t for t in mine if t["passive"] is False]
            ax.scatter(
                [t["damping_n_s_per_m"] for t in active],
                [t["stiffness_n_per_mm"] for t in active],
                marker="o",
                s=46,
                facecolors="none",
                edgecolors="#333333",
                lw=0.7,
                label="not passive",
                zorder=2,
            )
            line = sorted((r for r in rows if r["grip"] == grip), key=lambda r: r["damping_n_s_per_m"])
            ax.plot(
                [r["damping_n_s_per_m"] for r in line],
                [r["measured_boundary_k_n_per_mm"] for r in line],
                color="#333333",
                lw=1.2,
                label="measured boundary",
            )
            ax.plot(
                [r["damping_n_s_per_m"] for r in line],
                [r["predicted_min_stable_k_n_per_mm"] for r in line],
                color=C_MODEL,
                lw=1.2,
                ls="--",
                label="predicted (poles)",
            )
            ax.axhline(paper, color=C_PAPER, lw=1.0, ls=":", label=f"rigid wall, paper ≥ {paper:g} N/mm")
            ax.set_yscale("log")
            ax.set_title(f"{grip} grip")
            ax.set_xlabel("virtual damping B (N·s/m)")
        axes[0].set_ylabel("virtual stiffness K (N/mm)")
        axes[-1].legend(loc="upper left", bbox_to_anchor=(1.01, 1.0), borderaxespad=0)
        worst = results.get("boundary_agreement_percent", {}).get("value")
        return finish(
            fig,
            figure_id,
            "Z-width: the admittance walls rendered stably with a hand on them (above the boundary), "
            "measured point by point and predicted from the sampled-data loop's poles"
            + (f" (largest disagreement in K {worst:.0f} %)" if worst is not None else "")
            + "; the rigid wall (the constraint held still) for reference.",
        )


def kinds_paper_rigid() -> float:
    """The paper's rigid-wall stiffness (Eq. 11's bound), from the virtual_wall kind's paper value."""
    from . import get

    wall = get("virtual_wall")
    return wall.paper("stiffness_resolution_bound_n_per_mm").value if wall is not None else 61.5


KIND = register(ZWidth())
