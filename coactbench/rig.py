"""Rig files: the schema, the built-in paper rig, and loading with line numbers."""

from __future__ import annotations

from dataclasses import dataclass
from importlib import resources
from pathlib import Path
from typing import Literal

import yaml
from pydantic import Field, ValidationInfo, field_validator, model_validator

from .yamlio import LoadedYaml, StrictModel, load_model, parse_yaml_text, read_yaml_file

BUILTIN_RIG = "paper-usm"
# the wire protocol each device's driver speaks (docs/architecture.md, "Wire protocols")
WIRE_PROTOCOLS = {"usm": "coact-usm/1", "force_sensor": "sri-m8128"}


class Provenance(StrictModel):
    """Where a model came from: a calibration (its runs, date, operator and expanded uncertainties), or a source."""

    source: str
    date: str | None = None
    operator: str | None = None
    runs: list[str] = Field(default_factory=list)
    expanded_uncertainty: dict[str, float] = Field(default_factory=dict)  # U (k 95 %) per parameter, its unit
    model_text: str = ""

    @field_validator("date", mode="before")
    @classmethod
    def _date_text(cls, value: object) -> object:
        return value.isoformat() if hasattr(value, "isoformat") else value


class TransferFunction(StrictModel):
    """A continuous-time transfer function e^(-delay s) num(s)/den(s), descending powers of s."""

    num: list[float] = Field(min_length=1)
    den: list[float] = Field(min_length=1)
    delay_s: float = Field(0.0, ge=0.0, le=1.0)
    provenance: Provenance | None = None

    @model_validator(mode="after")
    def _proper(self) -> TransferFunction:
        if self.den[0] == 0:
            raise ValueError("the leading denominator coefficient must not be 0")
        if len(self.num) > len(self.den):
            raise ValueError("the transfer function must be proper (numerator order <= denominator order)")
        if len(self.den) > 1:
            import numpy as np

            poles = np.roots(self.den)
            if not np.all(np.isfinite(poles)) or np.any(poles.real >= 0):
                worst = max(poles, key=lambda p: p.real)
                raise ValueError(
                    f"the denominator has a pole at {worst.real:.4g}{worst.imag:+.4g}j: a USM + driver model must be "
                    "stable (every pole in the left half-plane; a pole at 0 has no steady state)"
                )
        return self

    @property
    def dc_gain(self) -> float:
        return self.num[-1] / self.den[-1]


class Geometry(StrictModel):
    link_radius_m: float = Field(gt=0)
    max_clearance_deg: float = Field(gt=0, lt=45)
    link_range_deg: float = Field(gt=0, le=180)


class Usm(StrictModel):
    model: str
    rated_torque_n_m: float = Field(gt=0)
    holding_torque_n_m: float = Field(gt=0)
    rated_speed_rpm: float = Field(gt=0)
    encoder_resolution_deg: float = Field(gt=0, lt=10)
    transfer_function: TransferFunction
    command_hz_max: float = Field(gt=0)


class LinkEncoder(StrictModel):
    resolution_deg: float = Field(gt=0, lt=10)


class ForceSensor(StrictModel):
    model: str
    range_n: float = Field(gt=0)
    axis: Literal["x", "y", "z"] = "z"
    nonlinearity_percent_fs: float = Field(0.0, ge=0, le=10)
    # the accuracy its certificate states, as a half-width: accuracy_n + accuracy_percent_reading of the
    # reading (accuracy_n defaults to the non-linearity's share of the range)
    accuracy_n: float | None = Field(None, gt=0)
    accuracy_percent_reading: float = Field(0.0, ge=0, le=50)
    # the standard deviation of its reading at rest: a tare that varies more is refused
    noise_n: float = Field(0.02, gt=0)

    @property
    def axis_index(self) -> int:
        return "xyz".index(self.axis)


class Inertia(StrictModel):
    link_kg_mm2: float = Field(gt=0)
    motor_kg_mm2: float = Field(ge=0)
    gear_kg_mm2: float = Field(ge=0)
    gear_ratio: float = Field(gt=0)


class Safety(StrictModel):
    max_force_n: float = Field(gt=0)
    max_speed_deg_s: float = Field(gt=0)
    angle_range_deg: float = Field(gt=0)
    max_following_error_deg: float = Field(gt=0)


class Port(StrictModel):
    port: str | None = None
    baud: int = Field(115200, gt=0)
    protocol: str
    timeout_s: float = Field(0.05, gt=0, le=10)


class Connection(StrictModel):
    usm: Port = Port(protocol="coact-usm/1")
    force_sensor: Port = Port(protocol="sri-m8128")

    @field_validator("usm", "force_sensor")
    @classmethod
    def _protocol(cls, port: Port, info: ValidationInfo) -> Port:
        assert info.field_name is not None  # a field validator always has its field
        spoken = WIRE_PROTOCOLS[info.field_name]
        if port.protocol != spoken:
            raise ValueError(f"unsupported protocol {port.protocol!r}; this driver speaks {spoken!r}")
        return port


class Calibration(StrictModel):
    """The rig's last recorded state, and how the force zero is measured and checked before each run."""

    force_tare_n: tuple[float, float, float] = (0.0, 0.0, 0.0)  # the zero last recorded (rig tare)
    date: str | None = None
    by: str | None = None
    tare_window_s: float = Field(0.2, gt=0, le=10)  # the link at rest over this long
    tare_limit_n: float = Field(1.0, gt=0)  # how far a run's zero may lie from the recorded one, each axis
    tare_noise_factor: float = Field(5.0, ge=1)  # a tare whose sd exceeds this x the sensor's noise is refused
    tare_drift_limit_n: float = Field(0.2, gt=0)  # the analysis warns when the zero moved more over a run

    @field_validator("date", mode="before")
    @classmethod
    def _date_text(cls, value: object) -> object:
        return value.isoformat() if hasattr(value, "isoformat") else value


class Variation(StrictModel):
    """Run-to-run scatter of the simulated rig, as standard deviations; each run draws it from its seed."""

    gain_percent: float = Field(0.0, ge=0, le=20)  # of the USM's DC gain
    bandwidth_percent: float = Field(0.0, ge=0, le=20)  # of its natural frequency (its time scale)
    delay_s: float = Field(0.0, ge=0, le=0.005)
    friction_percent: float = Field(0.0, ge=0, le=50)  # of the link's Coulomb and viscous friction
    hand_stiffness_percent: float = Field(0.0, ge=0, le=50)  # of the virtual operator's grip
    force_zero_n: float = Field(0.0, ge=0, le=5)  # of the force sensor's zero, each axis


class Instrument(StrictModel):
    serial: str | None = None
    certificate: str | None = None
    calibration_due: str | None = None  # ISO date, YYYY-MM-DD

    @field_validator("calibration_due", mode="before")
    @classmethod
    def _date(cls, value: object) -> object:
        if hasattr(value, "isoformat"):
            return value.isoformat()
        if isinstance(value, str):
            from datetime import date

            try:
                date.fromisoformat(value)
            except ValueError:
                raise ValueError(f"{value!r} is not a date (YYYY-MM-DD)") from None
        return value


class Instruments(StrictModel):
    """The instrument register: each instrument's serial, certificate and calibration due date."""

    usm_board: Instrument = Instrument()
    link_encoder: Instrument = Instrument()
    force_sensor: Instrument = Instrument()


class UsmPhysics(StrictModel):
    """The simulated USM's nonlinear physics around the driver's linear T(s) (decision 0010).

    The rotor follows the plant's output: the driver feeds the plant's speed forward, through
    a direction-dependent gain, and wins back the rotor's lag with its position loop; the
    speed then goes through the motor's characteristic: stick-slip (a rotor at rest moves only
    once the lag exceeds the stiction angle; a moving one stops within the dead band), a speed
    drop under load, the rated speed as a limit; the gain and bandwidth drift as it warms.
    """

    position_loop_time_constant_s: float = Field(0.005, gt=0, le=0.1)  # how fast the driver wins back a lag
    speed_limit_rpm: float = Field(120.0, gt=0)  # the rotor's speed never exceeds this
    stiction_deg: float = Field(0.0, ge=0, le=5)  # the lag that frees a rotor at rest (stick)
    dead_band_deg: float = Field(0.0, ge=0, le=5)  # the lag within which a moving rotor stops (slip)
    direction_gain_percent: float = Field(0.0, ge=0, le=50)  # feed-forward +this % turning positive, -this % negative
    stall_torque_n_m: float | None = Field(None, gt=0)  # the speed falls linearly to 0 at this load
    thermal_gain_drift_percent: float = Field(0.0, ge=0, le=50)  # gain lost when warm
    thermal_bandwidth_drift_percent: float = Field(0.0, ge=0, le=50)  # bandwidth lost when warm
    thermal_time_constant_s: float = Field(600.0, gt=0)  # warming up from the start of the run

    @model_validator(mode="after")
    def _stick_then_slip(self) -> UsmPhysics:
        if self.stiction_deg < self.dead_band_deg:
            raise ValueError("stiction_deg must be at least dead_band_deg (a rotor at rest sticks harder)")
        return self


class EncoderPhysics(StrictModel):
    """A simulated encoder's errors beyond its resolution (decision 0010)."""

    jitter_counts: float = Field(0.0, ge=0, le=10)  # white reading noise before quantising, sd in counts
    eccentricity_deg: float = Field(0.0, ge=0, le=1)  # once-per-revolution error, amplitude
    eccentricity_phase_deg: float = Field(0.0, ge=-360, le=360)


class Sim(StrictModel):
    # what the simulated USM really is; analysis never reads it (it uses usm.transfer_function)
    plant: TransferFunction
    usm: UsmPhysics | Literal["linear"] = "linear"  # linear: the rotor is exactly the plant's output
    usm_encoder: EncoderPhysics = EncoderPhysics()
    link_encoder: EncoderPhysics = EncoderPhysics()
    physics_hz: float = Field(10000, ge=1000, le=100000)
    coulomb_friction_n: float = Field(ge=0)
    viscous_damping_n_s_per_m: float = Field(ge=0)
    contact_stiffness_n_per_mm: float = Field(gt=0)
    contact_damping_n_s_per_m: float = Field(ge=0)
    hand_stiffness_n_per_mm: float = Field(gt=0)
    hand_damping_n_s_per_m: float = Field(ge=0)
    force_noise_n: float = Field(ge=0)
    seed: int = Field(0, ge=0, le=2**32 - 1)  # numpy's generators take 0 .. 2^32 - 1
    variation: Variation | Literal["none"] = "none"


class RigConfig(StrictModel):
    rig_id: str = Field(pattern=r"^[A-Za-z0-9_.-]+$")
    description: str = ""
    geometry: Geometry
    usm: Usm
    link_encoder: LinkEncoder
    force_sensor: ForceSensor
    inertia: Inertia
    safety: Safety
    connection: Connection = Connection()
    calibration: Calibration = Calibration()
    instruments: Instruments = Instruments()
    sim: Sim

    @property
    def tip_resolution_mm(self) -> float:
        """One link-encoder count as arc length at the force sensor, in mm."""
        from .analysis.stiffness import tip_resolution_mm

        return tip_resolution_mm(self.link_encoder.resolution_deg, self.geometry.link_radius_m)

    @property
    def link_inertia_kg_m2(self) -> float:
        return self.inertia.link_kg_mm2 * 1e-6


@dataclass(frozen=True)
class Rig:
    """A loaded rig: the validated configuration and the text it came from."""

    config: RigConfig
    source: str
    text: str

    def line_of(self, path: tuple) -> int:
        """The line of the file where `path` (a tuple of keys) is, or its deepest present parent."""
        return parse_yaml_text(self.text, self.source).line_of(path)

    def resolved_yaml(self, extra: dict | None = None) -> str:
        """The rig as YAML with every default filled in (and optional device identities)."""
        data = self.config.model_dump(mode="json")
        if extra:
            data.update(extra)
        return yaml.safe_dump(data, sort_keys=False)


def _from_doc(doc: LoadedYaml) -> Rig:
    config = load_model(RigConfig, doc)
    return Rig(config=config, source=doc.source, text=doc.text)


# the rigs shipped in the package: the paper's prototype with its run-to-run scatter, and the same
# rig without it (every run of a seed exactly the nominal physics, for tests against the truth)
BUILTIN_RIGS = ("paper-usm", "paper-usm-linear")


def builtin_rig_text(name: str = BUILTIN_RIG) -> str:
    return resources.files("coactbench.rigs").joinpath(f"{name}.yaml").read_text(encoding="utf-8")


def load_rig(path: Path | str | None = None) -> Rig:
    """Load a rig file; no path, or the name of a built-in rig that is not a file here, loads a built-in rig."""
    if path is None or (str(path) in BUILTIN_RIGS and not Path(path).exists()):
        name = BUILTIN_RIG if path is None else str(path)
        return _from_doc(parse_yaml_text(builtin_rig_text(name), f"<built-in {name}.yaml>"))
    return _from_doc(read_yaml_file(path))


def rig_from_text(text: str, source: str = "<rig>") -> Rig:
    return _from_doc(parse_yaml_text(text, source))


def overdue_instruments(cfg: RigConfig, today: str | None = None) -> list[str]:
    """The instruments whose calibration due date has passed (today: an ISO date, default the UTC date)."""
    from datetime import UTC, datetime

    day = today or datetime.now(UTC).date().isoformat()
    return [
        f"{name} (serial {inst.serial or '?'}, due {inst.calibration_due})"
        for name, inst in cfg.instruments
        if inst.calibration_due is not None and inst.calibration_due < day
    ]
