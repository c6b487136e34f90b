"""Device interfaces: small typing.Protocols that every backend (sim, serial) implements.

The runner sees only these; it never asks which backend it has. The USM driver
board reads both encoders (coact-usm/1), so its feedback carries the link angle too; the
LinkEncoder of a backend may simply return the link angle of the board's latest feedback.
"""

from __future__ import annotations

from dataclasses import dataclass, field
from typing import Any, NamedTuple, Protocol, runtime_checkable


@dataclass(frozen=True)
class DeviceIdentity:
    """What a device says it is: recorded in the run's /rig."""

    role: str  # "usm" | "force_sensor" | ...
    model: str
    serial: str
    firmware: str


class UsmFeedback(NamedTuple):
    """One reply of the USM board: device time, both encoder angles, and its status flags.

    A NamedTuple rather than a frozen dataclass: one is made at every sample tick."""

    t_s: float
    usm_deg: float
    link_deg: float
    enabled: bool
    watchdog_tripped: bool = False
    slip: bool = False
    encoder_fault: bool = False


@runtime_checkable
class Usm(Protocol):
    """The ultrasonic motor and its position driver (which also reads the link encoder)."""

    def identify(self) -> DeviceIdentity: ...

    def enable(self) -> None: ...

    def disable(self) -> None: ...

    def zero(self) -> None: ...

    def set_point(self, setpoint_deg: float) -> UsmFeedback:
        """Send a position setpoint; returns the feedback read at that moment."""
        ...

    def poll(self) -> UsmFeedback:
        """Read feedback without a new setpoint."""
        ...

    def close(self) -> None: ...


@runtime_checkable
class LinkEncoder(Protocol):
    """The link's angle, in degrees, as last read."""

    def read_deg(self) -> float: ...


class ZeroReading(NamedTuple):
    """The force sensor's reading at rest over a window: per-axis mean and sd (N) and the frames read."""

    mean_n: tuple[float, float, float]
    sd_n: tuple[float, float, float]
    samples: int


def zero_reading(frames: list[tuple[float, float, float]]) -> ZeroReading:
    """The mean and sample standard deviation of raw frames, per axis."""
    n = len(frames)
    means = [sum(f[k] for f in frames) / n for k in range(3)]
    sds = [(sum((f[k] - means[k]) ** 2 for f in frames) / (n - 1)) ** 0.5 if n > 1 else 0.0 for k in range(3)]
    return ZeroReading((means[0], means[1], means[2]), (sds[0], sds[1], sds[2]), n)


@runtime_checkable
class ForceSensor(Protocol):
    """A 3-axis force sensor at the link tip; forces in N in the sensor frame, less the zero set."""

    def identify(self) -> DeviceIdentity: ...

    def measure_zero(self, window_s: float) -> ZeroReading:
        """Read the raw force (no zero subtracted) over window_s with the link at rest; not while streaming."""
        ...

    def set_zero(self, zero_n: tuple[float, float, float]) -> None:
        """Subtract this from every reading from now on."""
        ...

    def start(self, sample_hz: float) -> None:
        """Stream at sample_hz; return once read_n has a reading (the USM is enabled next)."""
        ...

    def read_n(self) -> tuple[float, float, float]:
        """The latest (Fx, Fy, Fz) in N."""
        ...

    def stop(self) -> None: ...

    def close(self) -> None: ...


@runtime_checkable
class Clock(Protocol):
    """The run's time base: virtual (as fast as possible), paced, or the hardware's real time."""

    def start(self) -> None: ...

    def wait_until(self, t_s: float) -> float:
        """Block until t_s after start; return how late (s, >= 0) the caller got there."""
        ...

    def now_s(self) -> float: ...


@runtime_checkable
class TruthSource(Protocol):
    """Noise-free states of a simulated rig, sampled at each tick (recorded under /truth)."""

    def truth_names(self) -> dict[str, str]:
        """Channel name -> unit."""
        ...

    def truth_sample(self) -> tuple[float, ...]: ...


class BlockSamples(NamedTuple):
    """A block source's readings of n sample ticks, one per tick, as the per-tick reads give them
    (plain lists: a block is a command period, ten or so ticks, and the rows go to RunWriter.append)."""

    usm_deg: list[float]  # the USM encoder (the board's feedback)
    link_deg: list[float]  # the link encoder
    force_n: list[tuple[float, float, float]]  # the force, less the zero set
    slip: list[bool]  # the board's slip flag at each tick
    enabled: bool  # the board's enabled flag over the block (it changes only when the runner asks)
    truth: list[tuple[float, ...]] | None  # TruthSource.truth_sample's, or None without one


@runtime_checkable
class BlockSource(Protocol):
    """Optional: a rig that can be stepped a command period at a time (the simulated one, virtual time).

    run_block does what the per-tick loop does over ticks first_tick .. first_tick + n_ticks - 1
    with one setpoint: wait for the first tick, send the setpoint, read; wait for each next
    tick, read (never late). keep takes the last block back to just after its first n_ticks
    ticks: the run stopped there, and the rig must be where the per-tick loop would have left it.
    """

    def run_block(self, first_tick: int, n_ticks: int, sample_hz: float, setpoint_deg: float) -> BlockSamples: ...

    def run_periods(self, first_tick: int, periods: list[tuple[int, float]], sample_hz: float) -> BlockSamples:
        """run_block over several command periods in a row, (n_ticks, setpoint) each: each setpoint
        sent at its period's first tick, for a control law whose setpoints do not depend on the
        readings; keep then counts ticks from the first period's first."""
        ...

    def keep(self, n_ticks: int) -> None: ...


@runtime_checkable
class DeviceStamps(Protocol):
    """Optional: the devices' own clocks for the readings of the tick just read (the serial rig).

    Recorded per sample as /samples/usm_board_t and /samples/force_frame (layout.STAMP_CHANNELS),
    so the analysis can place each reading at the time it was taken rather than at its tick.
    """

    def stamps(self) -> tuple[float, int]:
        """(the USM board's time of its latest reply in s, the latest force frame's unwrapped package number)."""
        ...


@dataclass
class LinkStats:
    """Communication health of a serial link, counted by its driver."""

    sent: int = 0
    lost: int = 0
    corrupted: int = 0
    resynchronised: int = 0
    gaps: int = 0
    stale: int = 0  # replies that answered an earlier request (an ERR that was not repeated)

    def as_dict(self) -> dict[str, int]:
        return dict(vars(self))


@dataclass
class RigDevices:
    """Everything the runner drives: one implementation per backend behind the same interfaces."""

    device: str  # "sim" | "serial": recorded, never branched on by the runner
    usm: Usm
    link_encoder: LinkEncoder
    force_sensor: ForceSensor
    clock: Clock
    truth: TruthSource | None = None
    identities: list[DeviceIdentity] = field(default_factory=list)
    link_stats: dict[str, LinkStats] = field(default_factory=dict)
    # the highest sample rate the links can carry (None: no limit), and why, in numbers
    max_sample_hz: float | None = None
    max_sample_hz_reason: str = ""
    # how late a tick may start before the supervisor stops the run (None: lateness harms nothing,
    # as on the simulated rig, whose physics waits for the loop); the real board's watchdog sets it
    max_tick_late_s: float | None = 0.05
    # the lowest sample rate the devices allow (None: any), and why: the real board's watchdog
    # must be fed a setpoint, which the driver does on a tick at least every half watchdog
    min_sample_hz: float | None = None
    min_sample_hz_reason: str = ""
    # on the simulated rig, the parameters this run's world drew from its seed (sim.variation)
    simulated: dict[str, Any] = field(default_factory=dict)
    # the rig stepped a command period at a time (None: tick by tick, as the serial rig always is)
    blocks: BlockSource | None = None
    # the devices' own clocks, recorded beside each sample (None: the readings are taken at the tick's
    # time exactly, as on the simulated rig, and nothing is recorded)
    stamps: DeviceStamps | None = None

    def close(self) -> None:
        for closer in (self.force_sensor.close, self.usm.close):
            try:
                closer()
            except Exception:  # closing is best effort: the run file must still be closed after
                pass
