"""Protocol files (DESIGN 3.1): schema, loading with line numbers, and the physics checks.

A protocol is validated in two passes: the pydantic schema (types, ranges, unknown keys),
then physics against the rig it will run on (Eq. 2 is an error, Eq. 1 a warning, the wall
inside the link range, speeds within the rig). Every problem is reported as
`file:line: field: what is wrong`.
"""

from __future__ import annotations

import functools
import hashlib
import math
from dataclasses import dataclass, field
from pathlib import Path
from typing import Annotated, Literal, Union

from pydantic import BaseModel, ConfigDict, Discriminator, Field, Tag, ValidationInfo, field_validator, model_validator

from .errors import InputErrors
from .rig import RigConfig
from .yamlio import LoadedYaml, _dotted, load_model, parse_yaml_text, read_yaml_file

KINDS = ("step", "mls", "free_space", "clearance_sweep", "virtual_wall")

# the numeric results each kind's analysis reports (DESIGN 3.4): what `limits` may name
RESULT_NAMES: dict[str, tuple[str, ...]] = {
    "step": ("delay_s", "rise_time_s", "settling_time_s", "overshoot_percent", "steady_state_error_percent",
             "steady_state_error_deg"),
    "mls": ("fit_percent", "fit_percent_estimation", "dc_gain", "natural_frequency_hz", "damping_ratio",
            "cutoff_hz", "delay_s"),
    "free_space": ("back_driving_force_max_n", "back_driving_force_rms_n", "back_driving_force_p95_n",
                   "coulomb_friction_n", "viscous_damping_n_s_per_m", "apparent_mass_kg", "contacts"),
    "clearance_sweep": ("clearance_slope", "clearance_intercept_deg", "r_squared", "model_slope",
                        "model_slope_paper", "slope_error_percent", "collision_amplitude_deg",
                        "predicted_collision_amplitude_deg"),
    "virtual_wall": ("zero_penetration_force_n", "stiffness_resolution_bound_n_per_mm",
                     "stiffness_regression_n_per_mm", "breakthrough_force_n", "max_penetration_mm",
                     "placement_error_deg"),
}


class _Strict(BaseModel):
    model_config = ConfigDict(extra="forbid", frozen=True)


class Limit(_Strict):
    """Pass/fail bounds on one result; `marginal` is a band inside the bounds (same unit)."""

    min: float | None = None
    max: float | None = None
    marginal: float | None = Field(None, ge=0)

    @field_validator("max")
    @classmethod
    def _ordered(cls, value: float | None, info: ValidationInfo) -> float | None:
        low = info.data.get("min")
        if value is not None and low is not None and low > value:
            raise ValueError(f"{value:g} is below min ({low:g})")
        return value

    @model_validator(mode="after")
    def _some_bound(self) -> "Limit":
        if self.min is None and self.max is None:
            raise ValueError("a limit needs min, max or both")
        return self


class SafetyOverride(_Strict):
    """Tighter safety limits than the rig's (never looser)."""

    max_force_n: float | None = Field(None, gt=0)
    max_speed_deg_s: float | None = Field(None, gt=0)
    angle_range_deg: float | None = Field(None, gt=0)
    max_following_error_deg: float | None = Field(None, gt=0)


class ControllerConfig(_Strict):
    compensation: Literal["none", "integral"] = "none"
    integral_gain_per_s: float = Field(5.0, gt=0, le=100)


class Operator(_Strict):
    instructions: str = ""


class FreeOperator(Operator):
    max_freq_hz: float = Field(0.2, gt=0, le=20)
    amplitude_deg: float = Field(30.0, gt=0)
    max_speed_rpm: float = Field(60.0, gt=0)


class WallOperator(Operator):
    approach_speed_deg_s: float = Field(5.0, gt=0)
    force_ramp_n_per_s: float = Field(2.0, gt=0)
    max_force_n: float = Field(6.0, gt=0)
    hold_s: float = Field(1.0, ge=0)


class _Common(_Strict):
    name: str = Field(pattern=r"^[a-z0-9_-]+$", max_length=64)
    description: str = ""
    command_hz: float = Field(100.0, gt=0, le=10000)
    sample_hz: float = Field(1000.0, gt=0, le=20000, validate_default=True)
    settle_s: float = Field(0.2, ge=0, le=60)
    limits: dict[str, Limit] = {}
    safety: SafetyOverride = SafetyOverride()
    controller: ControllerConfig = ControllerConfig()

    # a field validator (not a model one) so that the problem is reported at sample_hz's line
    @field_validator("sample_hz")
    @classmethod
    def _rates(cls, sample_hz: float, info: ValidationInfo) -> float:
        command_hz = info.data.get("command_hz")
        if command_hz is None:  # command_hz itself is invalid and reported
            return sample_hz
        ratio = sample_hz / command_hz
        if abs(ratio - round(ratio)) > 1e-9 or round(ratio) < 1:
            raise ValueError(f"{sample_hz:g} Hz must be a whole multiple of command_hz ({command_hz:g} Hz)")
        return sample_hz

    @property
    def samples_per_command(self) -> int:
        return int(round(self.sample_hz / self.command_hz))


class StepProtocol(_Common):
    kind: Literal["step"]
    operator: Operator = Operator()
    amplitudes_deg: list[float] = Field(min_length=1)
    hold_s: float = Field(gt=0, le=60)
    return_to_zero: bool = True

    @field_validator("amplitudes_deg")
    @classmethod
    def _nonzero(cls, values: list[float]) -> list[float]:
        if any(v == 0 for v in values):
            raise ValueError("a step amplitude of 0 deg moves nothing")
        return values

    @property
    def duration_s(self) -> float:
        per = 2 * self.hold_s if self.return_to_zero else self.hold_s
        return self.settle_s + per * len(self.amplitudes_deg)


class MlsModel(_Strict):
    poles: int = Field(2, ge=1, le=6)
    zeros: int = Field(1, ge=0, le=5)
    delay: bool = True

    @model_validator(mode="after")
    def _proper(self) -> "MlsModel":
        if self.zeros >= self.poles:
            raise ValueError(f"zeros ({self.zeros}) must be fewer than poles ({self.poles})")
        return self


class MlsProtocol(_Common):
    kind: Literal["mls"]
    operator: Operator = Operator()
    amplitude_deg: float = Field(gt=0)
    shift_period_s: float = Field(gt=0)
    bits: int = Field(ge=2, le=16)
    periods: int = Field(ge=1, le=10000)
    estimation_fraction: float = Field(0.5, gt=0, lt=1)
    model: MlsModel = MlsModel()

    @property
    def length(self) -> int:
        return 2**self.bits - 1

    @property
    def duration_s(self) -> float:
        return self.settle_s + self.length * self.shift_period_s * self.periods


class FreeSpaceProtocol(_Common):
    kind: Literal["free_space"]
    operator: FreeOperator = FreeOperator()
    duration_s: float = Field(gt=0, le=3600)
    target_clearance_deg: float = 0.0


class AmplitudeRange(_Strict):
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

    def values(self) -> list[float]:
        n = int(math.floor((self.stop - self.start) / self.step + 1e-9)) + 1
        return [self.start + i * self.step for i in range(n)]


class ClearanceSweepProtocol(_Common):
    kind: Literal["clearance_sweep"]
    operator: Operator = Operator()
    # a list, or a {start, stop, step} mapping; the discriminator picks by shape so that only the
    # member the user wrote reports its problems (the tags are dropped from the field names)
    amplitudes_deg: Annotated[
        Union[Annotated[list[Annotated[float, Field(gt=0)]], Tag("list")], Annotated[AmplitudeRange, Tag("dict")]],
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
    def duration_s(self) -> float:
        return self.settle_s + len(self.amplitude_list_deg) * self.cycles_per_amplitude / self.frequency_hz


class VirtualWallProtocol(_Common):
    kind: Literal["virtual_wall"]
    operator: WallOperator = WallOperator()
    side: Literal["positive", "negative"] = "positive"  # before wall_deg: its validator reads it
    wall_deg: float
    virtual_stiffness_n_per_mm: float | None = Field(None, gt=0)

    @field_validator("wall_deg")
    @classmethod
    def _side(cls, wall_deg: float, info: ValidationInfo) -> float:
        side = info.data.get("side")
        if side is not None and (side == "positive") != (wall_deg > 0):
            raise ValueError(f"{wall_deg:g} deg is not on the {side} side (side: {side}); "
                             f"give wall_deg that sign or change side")
        return wall_deg

    @property
    def sign(self) -> float:
        return 1.0 if self.side == "positive" else -1.0

    @property
    def approach_s(self) -> float:
        return abs(self.wall_deg) / self.operator.approach_speed_deg_s

    @property
    def push_s(self) -> float:
        return self.operator.max_force_n / self.operator.force_ramp_n_per_s

    @property
    def duration_s(self) -> float:
        return self.settle_s + self.approach_s + self.push_s + self.operator.hold_s + 1.0


ProtocolModel = Annotated[
    Union[StepProtocol, MlsProtocol, FreeSpaceProtocol, ClearanceSweepProtocol, VirtualWallProtocol],
    Field(discriminator="kind"),
]


class _Document(_Strict):
    protocol: ProtocolModel


@dataclass(frozen=True)
class LoadedProtocol:
    """A validated protocol, its verbatim text and hash, and the physics warnings it raised."""

    model: StepProtocol | MlsProtocol | FreeSpaceProtocol | ClearanceSweepProtocol | VirtualWallProtocol
    source: str
    text: str
    warnings: tuple[str, ...] = field(default_factory=tuple)

    @property
    def sha256(self) -> str:
        return hashlib.sha256(self.text.encode("utf-8")).hexdigest()


def _validate(doc: LoadedYaml):
    kind = doc.data.get("kind")
    if kind not in KINDS:
        what = "required key is missing" if kind is None else f"unknown kind {kind!r}; expected one of {', '.join(KINDS)}"
        raise InputErrors([f"{doc.source}:{doc.line_of(('kind',))}: kind: {what}"])
    wrapped = LoadedYaml(doc.source, doc.text, {"protocol": doc.data},
                         {("protocol",) + k: v for k, v in doc.lines.items()})
    try:
        return load_model(_Document, wrapped).protocol
    except InputErrors as exc:
        # the wrapper key is ours, not the user's: strip it from the field names
        # (a problem of the whole document is located at the kind's model: `protocol.<kind>`)
        raise InputErrors([p.replace(f": protocol.{kind}: ", ": (document): ", 1)
                           .replace(": protocol.", ": ", 1).replace(": protocol:", ": (document):", 1)
                           for p in exc.problems]) from None


def physics_problems(model, rig: RigConfig, doc: LoadedYaml) -> tuple[list[str], list[str]]:
    """Errors and warnings from the physics of the protocol on this rig (DESIGN 3.1)."""
    errors: list[str] = []
    warnings: list[str] = []

    def at(path: tuple, text: str) -> str:
        return f"{doc.source}:{doc.line_of(path)}: {_dotted(path)}: {text}"

    for name in model.limits:
        if name not in RESULT_NAMES[model.kind]:
            errors.append(at(("limits", name), f"{model.kind} has no result called {name!r}; it reports "
                             + ", ".join(RESULT_NAMES[model.kind])))
    if model.command_hz > rig.usm.command_hz_max:
        errors.append(at(("command_hz",), f"{model.command_hz:g} Hz exceeds the driver's maximum of {rig.usm.command_hz_max:g} Hz"))
    if isinstance(model, MlsProtocol):
        from .analysis.signals import MLS_BITS_RANGE

        if not MLS_BITS_RANGE[0] <= model.bits <= MLS_BITS_RANGE[1]:
            errors.append(at(("bits",), f"must be within {MLS_BITS_RANGE[0]}..{MLS_BITS_RANGE[1]}"))
        settle_s = rig_settling_time_s(rig)
        if model.length * model.shift_period_s <= settle_s:
            errors.append(at(("bits",), f"Eq. 2 fails: N*shift_period = {model.length}*{model.shift_period_s:g} s = "
                             f"{model.length * model.shift_period_s:g} s must exceed the rig's settling time {settle_s:.3f} s"))
        step_s = 1.0 / model.command_hz
        ratio = model.shift_period_s / step_s
        if abs(ratio - round(ratio)) > 1e-6 or round(ratio) < 1:
            errors.append(at(("shift_period_s",), f"{model.shift_period_s:g} s must be a whole number of command periods ({step_s:g} s)"))
        band_hz = 1.0 / (3.0 * model.shift_period_s)
        cutoff_hz = rig_cutoff_hz(rig)
        if cutoff_hz is not None and band_hz <= cutoff_hz:
            warnings.append(at(("shift_period_s",), f"Eq. 1 fails: 1/(3*shift_period) = {band_hz:.1f} Hz does not exceed the "
                               f"rig's cut-off {cutoff_hz:.1f} Hz, so the MLS under-excites the top of the band"))
        if model.amplitude_deg > rig.geometry.link_range_deg:
            errors.append(at(("amplitude_deg",), f"{model.amplitude_deg:g} deg exceeds the link range +/-{rig.geometry.link_range_deg:g} deg"))
    if isinstance(model, StepProtocol):
        for i, a in enumerate(model.amplitudes_deg):
            if abs(a) > rig.geometry.link_range_deg:
                errors.append(at(("amplitudes_deg", i), f"{a:g} deg is outside the link range +/-{rig.geometry.link_range_deg:g} deg"))
    if isinstance(model, FreeSpaceProtocol):
        op = model.operator
        if op.amplitude_deg > rig.geometry.link_range_deg:
            errors.append(at(("operator", "amplitude_deg"), f"{op.amplitude_deg:g} deg is outside the link range +/-{rig.geometry.link_range_deg:g} deg"))
        rig_rpm = rig.safety.max_speed_deg_s / 6.0
        if op.max_speed_rpm > rig_rpm:
            errors.append(at(("operator", "max_speed_rpm"), f"{op.max_speed_rpm:g} rpm exceeds the rig's {rig_rpm:g} rpm"))
        if abs(model.target_clearance_deg) >= rig.geometry.max_clearance_deg:
            errors.append(at(("target_clearance_deg",), f"{model.target_clearance_deg:g} deg is not inside the max clearance {rig.geometry.max_clearance_deg:g} deg"))
    if isinstance(model, ClearanceSweepProtocol):
        for i, a in enumerate(model.amplitude_list_deg):
            if a > rig.geometry.link_range_deg:
                errors.append(at(("amplitudes_deg",), f"{a:g} deg is outside the link range +/-{rig.geometry.link_range_deg:g} deg"))
                break
        peak_deg_s = 2 * math.pi * model.frequency_hz * max(model.amplitude_list_deg)
        if peak_deg_s > rig.safety.max_speed_deg_s:
            errors.append(at(("frequency_hz",), f"the largest amplitude at {model.frequency_hz:g} Hz moves at {peak_deg_s:.0f} deg/s, "
                             f"above the rig's {rig.safety.max_speed_deg_s:g} deg/s"))
    if isinstance(model, VirtualWallProtocol):
        if abs(model.wall_deg) >= rig.geometry.link_range_deg:
            errors.append(at(("wall_deg",), f"{model.wall_deg:g} deg is outside the link range +/-{rig.geometry.link_range_deg:g} deg"))
        if abs(model.wall_deg) <= rig.geometry.max_clearance_deg:
            errors.append(at(("wall_deg",), f"{model.wall_deg:g} deg is within the max clearance {rig.geometry.max_clearance_deg:g} deg of home"))
        if model.operator.approach_speed_deg_s > rig.safety.max_speed_deg_s:
            errors.append(at(("operator", "approach_speed_deg_s"), f"{model.operator.approach_speed_deg_s:g} deg/s exceeds the rig's {rig.safety.max_speed_deg_s:g} deg/s"))
        if model.operator.max_force_n > rig.safety.max_force_n:
            errors.append(at(("operator", "max_force_n"), f"{model.operator.max_force_n:g} N exceeds the rig's safety limit {rig.safety.max_force_n:g} N"))
    for key in ("max_force_n", "max_speed_deg_s", "angle_range_deg", "max_following_error_deg"):
        value = getattr(model.safety, key)
        if value is not None and value > getattr(rig.safety, key):
            errors.append(at(("safety", key), f"{value:g} loosens the rig's limit {getattr(rig.safety, key):g}; a protocol may only tighten it"))
    return errors, warnings


def rig_cutoff_hz(rig: RigConfig) -> float | None:
    """-3 dB frequency of the rig's identified T(s) (the delay does not change it); None if it never falls 3 dB."""
    from .analysis.sysid import cutoff_hz

    tf = rig.usm.transfer_function
    return cutoff_hz(tf.num, tf.den)


def rig_settling_time_s(rig: RigConfig) -> float:
    """The time the rig's T(s) takes to reach its final value on a step (t_s of Eq. 2, delay included)."""
    tf = rig.usm.transfer_function
    return _first_reach_s(tuple(tf.num), tuple(tf.den), tf.delay_s)


@functools.lru_cache(maxsize=16)
def _first_reach_s(num: tuple[float, ...], den: tuple[float, ...], delay_s: float) -> float:
    import numpy as np
    from scipy import signal

    t = np.linspace(0, 1.0, 20001)
    _, y = signal.step(signal.lti(num, den), T=t)
    final = num[-1] / den[-1]
    reached = np.nonzero(y >= final)[0]
    first = t[reached[0]] if reached.size else t[np.argmax(y)]
    return float(first + delay_s)


def _finish(doc: LoadedYaml, rig: RigConfig) -> LoadedProtocol:
    model = _validate(doc)
    errors, warnings = physics_problems(model, rig, doc)
    if errors:
        raise InputErrors(errors)
    return LoadedProtocol(model=model, source=doc.source, text=doc.text, warnings=tuple(warnings))


def load_protocol(path: Path | str, rig: RigConfig) -> LoadedProtocol:
    """Load and validate a protocol file for this rig; raise InputErrors listing every problem."""
    return _finish(read_yaml_file(path), rig)


def protocol_from_text(text: str, rig: RigConfig, source: str = "<protocol>") -> LoadedProtocol:
    return _finish(parse_yaml_text(text, source), rig)


@dataclass(frozen=True)
class Segment:
    """One stretch of a protocol's schedule, in seconds from the start."""

    start_s: float
    end_s: float
    what: str


def segments(model) -> list[Segment]:
    """The schedule of a protocol as its runner and operator script will play it."""
    out = [Segment(0.0, model.settle_s, "settle: constraint at home")] if model.settle_s > 0 else []
    t = model.settle_s
    if isinstance(model, StepProtocol):
        for a in model.amplitudes_deg:
            out.append(Segment(t, t + model.hold_s, f"step to {a:g} deg, hold"))
            t += model.hold_s
            if model.return_to_zero:
                out.append(Segment(t, t + model.hold_s, "back to 0 deg, hold"))
                t += model.hold_s
    elif isinstance(model, MlsProtocol):
        period = model.length * model.shift_period_s
        out.append(Segment(t, t + period * model.periods,
                           f"MLS +/-{model.amplitude_deg:g} deg: {model.periods} periods of N = {model.length} "
                           f"x {model.shift_period_s:g} s; first {model.estimation_fraction:.0%} for estimation"))
    elif isinstance(model, FreeSpaceProtocol):
        op = model.operator
        out.append(Segment(t, t + model.duration_s, f"free motion up to {op.amplitude_deg:g} deg, "
                           f"below {op.max_freq_hz:g} Hz and {op.max_speed_rpm:g} rpm; constraint tracks the link"))
    elif isinstance(model, ClearanceSweepProtocol):
        cycle = model.cycles_per_amplitude / model.frequency_hz
        for a in model.amplitude_list_deg:
            out.append(Segment(t, t + cycle, f"{model.cycles_per_amplitude} cycle(s) of +/-{a:g} deg at {model.frequency_hz:g} Hz"))
            t += cycle
        if model.stop_on_contact:
            out.append(Segment(t, t, "the run stops at the first contact"))
    elif isinstance(model, VirtualWallProtocol):
        op = model.operator
        wall = "rigid" if model.virtual_stiffness_n_per_mm is None else f"{model.virtual_stiffness_n_per_mm:g} N/mm"
        out.append(Segment(t, t + model.approach_s, f"approach the {wall} wall at {model.wall_deg:g} deg at {op.approach_speed_deg_s:g} deg/s"))
        t += model.approach_s
        out.append(Segment(t, t + model.push_s, f"press at {op.force_ramp_n_per_s:g} N/s up to {op.max_force_n:g} N"))
        t += model.push_s
        out.append(Segment(t, t + op.hold_s, f"hold {op.max_force_n:g} N"))
        t += op.hold_s
        out.append(Segment(t, model.duration_s, "let go"))
    return out
