"""What an experiment kind is: the parts every kind shares and the interface each kind implements.

A kind (step, mls, ...) is one module under `kinds/` holding one `Kind` subclass. The
subclass carries everything that is about that kind: its protocol schema, its physics checks
against a rig, its schedule (duration, segments and setpoints in whole sample ticks), its
control law, its simulated operator, its analysis and the specs of the results it reports,
its report figures and tables, and what an imported log must contain. The runner, the
controller, the importer, the report and the commands only ever talk to this interface.
"""

from __future__ import annotations

import math
from collections.abc import Callable, Mapping, Sequence
from dataclasses import dataclass, field
from typing import TYPE_CHECKING, Any, ClassVar, Literal, Protocol

import numpy as np
from pydantic import ConfigDict, Field, ValidationInfo, field_validator, model_validator

from ..storage import MODE_EXCITATION, MODE_FREE
from ..yamlio import StrictModel

if TYPE_CHECKING:  # the heavy parts are imported where they are used
    from ..devices.sim.hand import Hand
    from ..report.plotting import FigureContext, FigureSvg, Table
    from ..rig import RigConfig
    from ..storage import RunData

# ---- the protocol keys every kind shares ------------------------------------------------------


class Bounds(StrictModel):
    """A lower bound, an upper bound or both, on one result (in its unit)."""

    # what _some_bound requires, in the JSON Schema too (an editor flags a limit with neither)
    model_config = ConfigDict(
        **StrictModel.model_config,
        json_schema_extra={"anyOf": [{"required": ["min"]}, {"required": ["max"]}]},
    )

    min: float | None = None
    max: float | None = None

    @field_validator("max")
    @classmethod
    def _ordered(cls, value: float | None, info: ValidationInfo) -> float | None:
        low = info.data.get("min")
        if value is not None and low is not None and low > value:
            raise ValueError(f"{value:g} is below min ({low:g})")
        return value

    @model_validator(mode="after")
    def _some_bound(self) -> Bounds:
        if self.min is None and self.max is None:
            raise ValueError("a limit needs min, max or both")
        return self


class Limit(Bounds):
    """Pass/fail bounds on one result; `marginal` is a band inside the bounds (same unit)."""

    marginal: float | None = Field(None, ge=0)


class SafetyOverride(StrictModel):
    """Tighter safety limits than the rig's (never looser)."""

    max_force_n: float | None = Field(None, gt=0)
    max_speed_deg_s: float | None = Field(None, gt=0)
    angle_range_deg: float | None = Field(None, gt=0)
    max_following_error_deg: float | None = Field(None, gt=0)


# the one list of safety keys: the rig's `safety`, a protocol's override, the supervisor's limits
SAFETY_KEYS: tuple[str, ...] = tuple(SafetyOverride.model_fields)


class ControllerConfig(StrictModel):
    compensation: Literal["none", "integral"] = "none"
    integral_gain_per_s: float = Field(5.0, gt=0, le=100)


class Operator(StrictModel):
    instructions: str = ""


class CommonProtocol(StrictModel):
    """The keys of every protocol; a kind's model adds `kind: Literal[...]` and its own keys."""

    kind: str
    name: str = Field(pattern=r"^[a-z0-9_-]+$", max_length=64)
    description: str = ""
    # at least 1 Hz: a slower loop is no control loop (and 1e-320 Hz overflowed the tick count)
    command_hz: float = Field(100.0, ge=1, le=10000)
    sample_hz: float = Field(1000.0, ge=1, le=20000, validate_default=True)
    settle_s: float = Field(0.2, ge=0, le=60)
    limits: dict[str, Limit] = {}  # noqa: RUF012 -- a pydantic field: each model gets a copy of the default
    safety: SafetyOverride = SafetyOverride()
    controller: ControllerConfig = ControllerConfig()
    operator: Operator = Operator()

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

    def ticks(self, seconds: float) -> int:
        """A duration as a whole number of sample ticks (the schedule's unit)."""
        return int(round(seconds * self.sample_hz))

    @property
    def settle_ticks(self) -> int:
        return self.ticks(self.settle_s)

    def commands_in(self, seconds: float) -> float:
        """How many command periods a duration holds (a whole number when it fits the command loop)."""
        return seconds * self.command_hz


def jump_problem(model: CommonProtocol, rig: RigConfig, jump_deg: float, what: str) -> str | None:
    """Why a setpoint jump of jump_deg would stop the run at once, or None: the supervisor stops a run whose
    constraint is further than the following-error limit from its setpoint (the protocol's, where it is
    tighter, else the rig's), and at a jump the constraint starts the whole jump behind."""
    limit = rig.safety.max_following_error_deg
    if model.safety.max_following_error_deg is not None:
        limit = min(limit, model.safety.max_following_error_deg)
    if jump_deg <= limit:
        return None
    return (
        f"{what} makes the setpoint jump {jump_deg:g} deg, more than the following-error limit {limit:g} deg "
        f"(safety.max_following_error_deg): the constraint starts that far behind, so the run would stop there"
    )


def whole_commands_problem(model: CommonProtocol, seconds: float) -> str | None:
    """Why a duration does not fit the command loop (the schedule changes only on command ticks), or None."""
    n = model.commands_in(seconds)
    if abs(n - round(n)) > 1e-6:
        return (
            f"{seconds:g} s is not a whole number of command periods ({1 / model.command_hz:g} s); "
            f"the setpoint changes only on command ticks"
        )
    return None


# ---- results ---------------------------------------------------------------------------------


@dataclass(frozen=True)
class PaperValue:
    """A value the paper reports for a result: in our unit, as the paper says it, and where."""

    value: float
    text: str
    where: str
    note: str = ""


@dataclass(frozen=True)
class ResultSpec:
    """A result a kind's analysis reports. Structured results (tables, curves, a model) have unit
    "" and are not limitable."""

    name: str
    unit: str
    description: str
    limitable: bool = True
    paper: PaperValue | None = None


@dataclass(frozen=True)
class Result:
    """One named result: a value (number, or structured data with unit ""), its unit, a 95 % interval.

    A value that summarises several (the median of a run's steps) carries them in `each`, as
    (label, value) pairs, and says which statistic it is in `statistic`: a limit on it is then
    judged on every one of them (analyze.judge), and the verdict names the worst.
    """

    value: Any
    unit: str
    ci95: tuple[float, float] | None = None
    each: tuple[tuple[str, float | None], ...] | None = None
    statistic: str = ""

    def as_json(self) -> dict[str, Any]:
        out: dict[str, Any] = {"value": jsonable(self.value), "unit": self.unit}
        if self.ci95 is not None:
            out["ci95"] = [jsonable(self.ci95[0]), jsonable(self.ci95[1])]
        return out


@dataclass(frozen=True)
class Analyzed:
    """What a kind's analyser returns."""

    results: dict[str, Result]
    warnings: tuple[str, ...] = ()
    notes: tuple[str, ...] = ()


def jsonable(value: Any) -> Any:
    """Plain JSON data: numpy scalars and arrays as numbers and lists, non-finite numbers as None."""
    if isinstance(value, dict):
        return {str(k): jsonable(v) for k, v in value.items()}
    if isinstance(value, (list, tuple)):
        return [jsonable(v) for v in value]
    if isinstance(value, np.ndarray):
        return [jsonable(v) for v in value.tolist()]
    if isinstance(value, (np.floating, float)):
        v = float(value)
        return v if math.isfinite(v) else None
    if isinstance(value, np.integer):
        return int(value)
    return value


# ---- the schedule ----------------------------------------------------------------------------


@dataclass(frozen=True)
class Segment:
    """One stretch of a schedule, in sample ticks from the start (end exclusive)."""

    start_tick: int
    end_tick: int
    what: str


@dataclass(frozen=True)
class Schedule:
    """The one source of a run's length, its segments and (for excitation kinds) its setpoints.

    `setpoints_deg[k]` is the setpoint at sample tick k; the runner sends it on command ticks.
    """

    sample_hz: float
    n_ticks: int
    segments: tuple[Segment, ...]
    setpoints_deg: np.ndarray | None = None

    @property
    def duration_s(self) -> float:
        return self.n_ticks / self.sample_hz

    def seconds(self, tick: int) -> float:
        return tick / self.sample_hz


def settle_segment(model: CommonProtocol) -> list[Segment]:
    n = model.settle_ticks
    return [Segment(0, n, "settle: constraint at home")] if n > 0 else []


def phased_schedule(model: CommonProtocol, phases: Sequence[tuple[float, str]]) -> Schedule:
    """The settle, then each (seconds, what) phase in turn; no setpoints (the kind's law makes them)."""
    segments, k, elapsed_s = settle_segment(model), model.settle_ticks, 0.0
    for seconds, what in phases:
        elapsed_s += seconds
        end = model.settle_ticks + model.ticks(elapsed_s)  # from the start: no rounding builds up
        segments.append(Segment(k, end, what))
        k = end
    return Schedule(model.sample_hz, k, tuple(segments))


# ---- the control loop's hooks ----------------------------------------------------------------


class ControlLaw(Protocol):
    """A kind's law at each command tick: where the constraint should be, and the sample mode."""

    def desired(
        self, tick: int, t_s: float, link_deg: float, constraint_deg: float, force_n: tuple[float, float, float]
    ) -> tuple[float, int]: ...


@dataclass(frozen=True)
class RunEvent:
    """An event a kind asks the runner to record (code from the run file's event codes)."""

    code: str
    message: str
    values: Mapping[str, float] = field(default_factory=dict)
    level: str = "info"


@dataclass(frozen=True)
class ContactResponse:
    """What a kind does when a contact begins: events to record, and a reason to stop the run."""

    events: tuple[RunEvent, ...] = ()
    stop_reason: str | None = None


At = Callable[[tuple, str], str]  # (field path, what is wrong) -> "file:line: field: what is wrong"


@dataclass(frozen=True)
class SweepPoint:
    """One point of a kind that expands into several runs (coactbench/sweep.py runs each as its own run)."""

    index: int
    label: str  # file-name-safe: the point's run file is <label>.h5 in the sweep folder
    model: Any  # the point's own protocol: the kind's model with the point fixed
    values: Mapping[str, Any]  # what the point is, for the sweep summary (JSON numbers and strings)


# ---- the interface ---------------------------------------------------------------------------


class Kind:
    """An experiment kind. Subclasses set the class attributes and override what applies."""

    name: ClassVar[str]
    model: ClassVar[type[CommonProtocol]]
    template: ClassVar[str]  # the example protocol in coactbench/protocols/
    summary: ClassVar[str]  # one line for `--kind` help and `protocol new`
    results: ClassVar[tuple[ResultSpec, ...]]
    # an excitation kind drives the constraint on its own (hands off the link)
    excitation: ClassVar[bool] = False
    # the runner watches for contact between link and constraint
    watches_contact: ClassVar[bool] = False
    # the channels an imported log must have (besides the force axis when `import_force`)
    import_needs: ClassVar[tuple[str, ...]] = ("t",)
    import_force: ClassVar[bool] = False

    def physics(self, model: Any, rig: RigConfig, at: At) -> tuple[list[str], list[str]]:
        """Errors and warnings of this protocol on this rig, beyond the common checks."""
        return [], []

    def schedule(self, model: Any) -> Schedule:
        raise NotImplementedError

    def duration_s(self, model: Any) -> float:
        """How long the run is planned to last, in s. A kind whose schedule holds per-tick arrays
        overrides it with the arithmetic, so that a protocol asking for days is refused before
        anything that size is built (protocol.py holds every kind to MAX_RUN_S)."""
        return self.schedule(model).duration_s

    def points(self, model: Any) -> list[SweepPoint] | None:
        """The runs a sweep protocol expands into (each its own seeded run), or None: one run."""
        return None

    def predict_sweep(self, model: Any, rig: RigConfig) -> Any:
        """A sweep's model side, which needs no run (picklable): a pool computes it beside the points
        and hands it to analyze_sweep; None when the kind predicts nothing."""
        return None

    def control(self, model: Any, rig: RigConfig, schedule: Schedule) -> ControlLaw:
        """The law for the whole run; excitation kinds play the schedule's setpoints."""
        return PlaySetpoints(schedule, model.settle_ticks)

    def on_contact(
        self, model: Any, rig: RigConfig, t_s: float, link_deg: float, constraint_deg: float, first: bool
    ) -> ContactResponse:
        return ContactResponse()

    def hand(self, model: Any, rig: RigConfig, seed: int) -> Hand:
        """The simulated operator's script; by default hands off the link."""
        from ..devices.sim.hand import Hand

        return Hand()

    def analyze(self, run: RunData, model: Any, rig: RigConfig) -> Analyzed:
        raise NotImplementedError

    def figures(self, ctx: FigureContext, prefix: str) -> list[FigureSvg]:
        return []

    def tables(self, results: dict[str, Any]) -> list[Table]:
        """Tables of structured results for the report."""
        return []

    def plan(self, model: Any, rig: RigConfig) -> dict[str, Any]:
        """Derived figures the dry-run plan shows."""
        return {}

    def uncertainty_sources(self, evidence: Any) -> list[Any] | None:
        """The Type B components of a result in a calibration (calibration.sources.Evidence in,
        calibration.uncertainty.Source list out); None: the defaults its unit calls for."""
        return None

    def identified_model(self, runs_results: list[dict[str, Any]]) -> dict[str, Any] | None:
        """The T(s) a calibration's repeats of this kind identify (their analysis results in), or None."""
        return None

    def template_text(self) -> str:
        """The kind's commented example protocol (what `protocol new` starts from)."""
        from importlib import resources

        return resources.files("coactbench.protocols").joinpath(self.template).read_text(encoding="utf-8")

    # ---- derived from the class attributes ---------------------------------------------------
    def result_spec(self, name: str) -> ResultSpec | None:
        return next((r for r in self.results if r.name == name), None)

    def paper(self, name: str) -> PaperValue:
        """The paper's value of one of this kind's results (a KeyError when the paper gives none)."""
        spec = self.result_spec(name)
        if spec is None or spec.paper is None:
            raise KeyError(f"{self.name} has no paper value for {name!r}")
        return spec.paper

    @property
    def limitable(self) -> tuple[str, ...]:
        return tuple(r.name for r in self.results if r.limitable)


class PlaySetpoints:
    """The control law of an excitation kind: the schedule's setpoint, mode 2 after the settle."""

    def __init__(self, schedule: Schedule, settle_ticks: int):
        if schedule.setpoints_deg is None:
            raise TypeError("this kind's schedule has no setpoints; it needs its own control law")
        self.setpoints = schedule.setpoints_deg.tolist()  # floats: read once a command tick
        self.last = len(self.setpoints) - 1
        self.settle_ticks = settle_ticks

    def desired(self, tick, t_s, link_deg, constraint_deg, force_n):
        mode = MODE_EXCITATION if tick >= self.settle_ticks else MODE_FREE
        return self.setpoints[min(tick, self.last)], mode
