"""Runs a protocol on a rig: the tick schedule, the control loop, the safety supervisor, the recorder.

One runner serves every backend and every kind: it talks to the devices only through the
Protocols of devices/base.py and to the experiment only through its kind (kinds/): the
schedule says how many ticks, the kind's control law says where the constraint goes, and the
kind answers contacts. Each sample tick waits on the clock, sends the setpoint (on command
ticks) or polls feedback, reads the link and the force, records a row, and lets the supervisor
judge it. Every way out (done, a limit, a device fault, Ctrl-C) goes through one safe stop:
hold the constraint where it is, disable the USM, then close the file with its status.
"""

from __future__ import annotations

import math
from collections.abc import Callable
from dataclasses import dataclass
from pathlib import Path

from .analysis.contact import BEGIN, END, ContactDetector
from .controller import Controller
from .devices.base import BlockSource, RigDevices, UsmFeedback, ZeroReading
from .devices.clock import WallClock, current_scheduling
from .errors import DeviceError, InputError, Interrupted, RecorderFault
from .interrupts import StopRequests
from .kinds.base import SAFETY_KEYS, CommonProtocol, PlaySetpoints
from .protocol import LoadedProtocol
from .rig import Rig
from .storage import RunWriter, check_room_for, estimated_run_bytes, os_error_reason
from .tare import tare_problem, tare_values

# a slip that resumes within this long is the same slip: the USM's stick-slip under a steady push
# sets and clears the board's flag many times a second, and one event per edge buries the log
SLIP_QUIET_S = 0.1
# On a loop that keeps real time the recorder's flush is written a slice at a time in the slack
# before the next tick (RunWriter(sliced=True), decision 0021): a slice takes 0.1-0.3 ms, and one
# is started only while this much is left before the tick's deadline (the clock's spin, 0.3 ms,
# and the slice itself)
FLUSH_SLICE_MARGIN_S = 0.0005
# command periods a block-stepped rig takes at once under a law that reads nothing of it (_reads_nothing):
# 100 ms at 100 Hz, so Ctrl-C is still answered within a few ms of wall time
OPEN_LOOP_PERIODS = 10


@dataclass
class _SlipEpisode:
    """One slip, from the first tick the board flagged it to the last, with its peak force."""

    start_s: float
    force_n: float  # at the start: the force the USM gave at
    link_deg: float
    constraint_deg: float
    last_s: float
    peak_force_n: float  # the largest |force| within it
    flags: int = 1  # how many times the flag was raised within it


class SafetyTrip(Exception):
    """A safety limit tripped; the run is aborted with this reason."""


class _StopRequested(Exception):
    """Ctrl-C or SIGTERM was asked for; the message says which."""


@dataclass(frozen=True)
class EffectiveSafety:
    max_force_n: float
    max_speed_deg_s: float
    angle_range_deg: float
    max_following_error_deg: float

    @classmethod
    def of(cls, rig: Rig, protocol: CommonProtocol) -> EffectiveSafety:
        values = {}
        for key in SAFETY_KEYS:
            tighter = getattr(protocol.safety, key)
            limit = getattr(rig.config.safety, key)
            values[key] = min(limit, tighter) if tighter is not None else limit
        return cls(**values)


class Supervisor:
    """Independent of the control law: judges every tick against the safety limits."""

    def __init__(self, limits: EffectiveSafety, command_hz: float, max_tick_late_s: float | None):
        self.limits = limits
        self.command_hz = command_hz
        self.max_tick_late_s = max_tick_late_s if max_tick_late_s is not None else math.inf
        self._max_force_sq = limits.max_force_n**2
        self._link_at_last_command: float | None = None

    def check(
        self,
        link_deg: float,
        constraint_deg: float,
        setpoint_deg: float,
        force_n: tuple[float, float, float],
        late_s: float,
        feedback: UsmFeedback,
        command_tick: bool,
    ) -> None:
        lim = self.limits
        if feedback.watchdog_tripped:
            raise DeviceError("the USM board's watchdog tripped (no setpoint within its timeout)")
        if feedback.encoder_fault:
            raise DeviceError("the USM board reports an encoder fault")
        if not feedback.enabled:
            raise DeviceError("the USM board disabled the motor on its own")
        if abs(link_deg) > lim.angle_range_deg:
            raise SafetyTrip(f"limit: link at {link_deg:.2f} deg is outside +/-{lim.angle_range_deg:g} deg")
        if abs(constraint_deg) > lim.angle_range_deg:
            raise SafetyTrip(f"limit: constraint at {constraint_deg:.2f} deg is outside +/-{lim.angle_range_deg:g} deg")
        fx, fy, fz = force_n
        if fx * fx + fy * fy + fz * fz > self._max_force_sq:
            force = math.sqrt(fx * fx + fy * fy + fz * fz)
            raise SafetyTrip(f"limit: force {force:.2f} N exceeds {lim.max_force_n:g} N")
        if abs(setpoint_deg - constraint_deg) > lim.max_following_error_deg:
            raise SafetyTrip(
                f"limit: following error {abs(setpoint_deg - constraint_deg):.2f} deg exceeds "
                f"{lim.max_following_error_deg:g} deg"
            )
        if late_s > self.max_tick_late_s:
            raise SafetyTrip(
                f"loop overrun: a tick started {late_s * 1000:.0f} ms late "
                f"(more than {self.max_tick_late_s * 1000:.0f} ms)"
            )
        if command_tick:
            if self._link_at_last_command is not None:
                speed = abs(link_deg - self._link_at_last_command) * self.command_hz
                if speed > lim.max_speed_deg_s:
                    raise SafetyTrip(f"limit: link speed {speed:.0f} deg/s exceeds {lim.max_speed_deg_s:g} deg/s")
            self._link_at_last_command = link_deg

    def quiet(
        self,
        link_deg: list[float],
        constraint_deg: list[float],
        setpoint_deg: float,
        force_n: list[tuple[float, float, float]],
        enabled: bool,
        late_s: float,
    ) -> bool:
        """Whether check would pass every tick of a block (its first tick a command tick and late
        by late_s, the others not late); if so its command tick's link is taken as check takes
        it. Else the block is judged tick by tick (check), which finds the first tick that fails.
        The same comparisons as check's, over plain lists (a block is ten or so ticks)."""
        lim = self.limits
        if not enabled or not link_deg or late_s > self.max_tick_late_s:
            return False
        # |x| > limit at some tick is the largest x above it or the smallest below -limit, and
        # setpoint - c is largest at the smallest c (rounding keeps the order): the same verdicts
        angle, cons_lo, cons_hi = lim.angle_range_deg, min(constraint_deg), max(constraint_deg)
        if max(link_deg) > angle or min(link_deg) < -angle or cons_hi > angle or cons_lo < -angle:
            return False
        if max([fx * fx + fy * fy + fz * fz for fx, fy, fz in force_n]) > self._max_force_sq:
            return False
        error = lim.max_following_error_deg
        if setpoint_deg - cons_lo > error or setpoint_deg - cons_hi < -error:
            return False
        first = link_deg[0]
        if self._link_at_last_command is not None:
            if abs(first - self._link_at_last_command) * self.command_hz > lim.max_speed_deg_s:
                return False
        self._link_at_last_command = first
        return True


def _reads_nothing(controller: Controller) -> bool:
    """Whether the controller's setpoints never depend on the readings: an excitation kind's
    PlaySetpoints without the integral compensation. Its setpoints for the next periods can be
    asked for before the rig is stepped through them (the same calls, with the same answers)."""
    return type(controller.law) is PlaySetpoints and not controller.integral


def _contact_may_change(detector: ContactDetector, link_deg: list[float], constraint_deg: list[float]) -> bool:
    """Whether ContactDetector.update would report a change at some tick of a block."""
    th = detector.thresholds
    if detector.touching:
        return min(abs(lk - c) for lk, c in zip(link_deg, constraint_deg)) < th.off_deg
    return max(abs(lk - c) for lk, c in zip(link_deg, constraint_deg)) >= th.on_deg


@dataclass(frozen=True)
class RunResult:
    path: Path
    status: str
    reason: str
    samples: int
    duration_s: float


ProgressFn = Callable[[float, float, float], None]  # (t_s, link_deg, force_n)


class _TareRefused(Exception):
    """The force zero could not be trusted; the motor was never enabled."""


class _Stop(Exception):
    """The kind ended the run early by design (e.g. the sweep's first contact); the message says why."""


def open_run_writer(
    loaded: LoadedProtocol, rig: Rig, devices: RigDevices, path: Path, *, seed: int, operator: str
) -> RunWriter:
    """Create the run file, or refuse (InputError) with nothing moved; a refusal closes the devices."""
    p = loaded.model
    identities = [vars(i) for i in devices.identities]
    truth_names = devices.truth.truth_names() if devices.truth is not None else None
    try:
        if devices.max_sample_hz is not None and p.sample_hz > devices.max_sample_hz:
            raise InputError(
                f"{loaded.source}: sample_hz: {p.sample_hz:g} Hz is more than the links carry: "
                f"{devices.max_sample_hz_reason}"
            )
        if devices.min_sample_hz is not None and p.sample_hz < devices.min_sample_hz:
            raise InputError(
                f"{loaded.source}: sample_hz: {p.sample_hz:g} Hz is too slow for the rig: "
                f"{devices.min_sample_hz_reason} (sample_hz {devices.min_sample_hz:g} or more)"
            )
        check_room_for(path, estimated_run_bytes(loaded.schedule.n_ticks, len(truth_names or {})))
        try:
            return RunWriter(
                path,
                attrs={
                    "kind": p.kind,
                    "name": p.name,
                    "device": devices.device,
                    "operator": operator,
                    "rig_id": rig.config.rig_id,
                    "seed": int(seed),
                    "protocol_sha256": loaded.sha256,
                    "sample_hz": p.sample_hz,
                    "command_hz": p.command_hz,
                    # how the loop's thread is scheduled (`run --rt-priority`): it explains a wall-clock run's timing
                    "loop_scheduling": str(current_scheduling()),
                },
                protocol_yaml=loaded.text,
                rig_yaml=rig.resolved_yaml(
                    {
                        **({"devices": identities} if identities else {}),
                        **({"simulated": devices.simulated} if devices.simulated else {}),
                    }
                    or None
                ),
                truth_names=truth_names,
                stamps=devices.stamps is not None,
                # a loop on the wall clock (the serial rig, --realtime) flushes in its slack; the
                # virtual clock waits for the loop, so a flush at once costs it nothing but time
                sliced=isinstance(devices.clock, WallClock),
            )
        except OSError as exc:
            raise InputError(f"{path}: cannot create the run file ({os_error_reason(exc)}); nothing was run") from None
    except BaseException:
        devices.close()
        raise


def run_protocol(
    loaded: LoadedProtocol,
    rig: Rig,
    devices: RigDevices,
    path: Path,
    *,
    seed: int,
    operator: str = "",
    progress: ProgressFn | None = None,
    progress_every_s: float = 0.05,
    block_stepping: bool = True,
) -> RunResult:
    """Run one protocol to its end (or its fault) and record it in `path`; returns how it ended.

    block_stepping: step a rig that can (RigDevices.blocks) a command period at a time; False
    keeps the per-tick loop on every rig (the benchmark's and the equivalence tests' baseline).
    """
    writer = open_run_writer(loaded, rig, devices, path, seed=seed, operator=operator)
    loop = _RunLoop(loaded, rig, devices, writer, progress, progress_every_s)
    loop.block_stepping = block_stepping
    with StopRequests() as stops:
        try:
            loop.run(stops)
        finally:
            loop.finish()
    if loop.recorder_fault:
        raise RecorderFault(f"run {loop.status}: {loop.reason}; the motor was stopped, and {path} may be incomplete")
    if loop.status == "aborted" and loop.reason.startswith(("interrupted", "terminated")):
        raise Interrupted(f"{loop.reason}; run saved to {path} (status aborted)")
    return RunResult(path, loop.status, loop.reason, writer.n_rows, writer.n_rows / loaded.model.sample_hz)


class _RunLoop:
    """One run's loop state: the tick loop, how it ended, and the closing of the file."""

    def __init__(
        self,
        loaded: LoadedProtocol,
        rig: Rig,
        devices: RigDevices,
        writer: RunWriter,
        progress: ProgressFn | None,
        progress_every_s: float,
    ):
        self.p, self.kind, self.schedule = loaded.model, loaded.kind, loaded.schedule
        self.rig, self.devices, self.writer = rig, devices, writer
        self.progress, self.progress_every_s = progress, progress_every_s
        cfg = rig.config
        self.controller = Controller(self.p, self.kind.control(self.p, cfg, self.schedule))
        self.supervisor = Supervisor(EffectiveSafety.of(rig, self.p), self.p.command_hz, devices.max_tick_late_s)
        self.contact = (
            ContactDetector(cfg.geometry.max_clearance_deg, cfg.link_encoder.resolution_deg)
            if self.kind.watches_contact
            else None
        )
        self.contacts_seen = 0
        self.axis = cfg.force_sensor.axis_index
        self.status, self.reason, self.recorder_fault = "complete", "", False
        self.t = 0.0
        self.last_constraint = 0.0
        self.tare: ZeroReading | None = None
        self.slip: _SlipEpisode | None = None
        self._slip_flag = False  # the board's slip flag at the last tick
        self._next_progress = 0.0
        # a rig that can be stepped a command period at a time is, unless the per-tick loop is asked for
        self.block_stepping = True

    def run(self, stops: StopRequests) -> None:
        """The run from the devices' start to its last tick; a fault or stop becomes the status."""
        w = self.writer
        try:
            self._start()
            self._ticks(stops)
        except _Stop as exc:
            self.reason = str(exc)
            w.event(self.t, "info", self.reason, code="stop")
        except _TareRefused as exc:
            self.status, self.reason = "aborted", f"tare refused: {exc}"
        except SafetyTrip as exc:
            self.status, self.reason = "aborted", str(exc)
            w.event(self.t, "error", f"abort: {exc}", code="limit")
        except (KeyboardInterrupt, _StopRequested) as exc:
            # KeyboardInterrupt only when signals could not be taken over (not the main thread)
            self.status = "aborted"
            self.reason = str(exc) if isinstance(exc, _StopRequested) else "interrupted by the user (Ctrl-C)"
            w.event(self.t, "error", f"abort: {self.reason}", code="interrupted")
        except DeviceError as exc:
            self.status, self.reason = "failed", f"device fault: {exc}"
            w.event(self.t, "error", self.reason, code="device_fault")
        except OSError as exc:  # the recorder: the disk filled, or the file's medium went away
            self.status = "failed"
            self.reason = f"recorder fault: cannot write the run file ({os_error_reason(exc)})"
            self.recorder_fault = True
        except Exception as exc:
            self.status, self.reason = "failed", f"internal error: {exc.__class__.__name__}: {exc}"
            w.event(self.t, "error", self.reason, code="internal_error")
            raise

    def _start(self) -> None:
        d = self.devices
        for identity in d.identities:
            self.writer.event(
                0.0,
                "info",
                f"{identity.role}: {identity.model} serial {identity.serial} firmware {identity.firmware}",
                code="identity",
            )
        d.usm.zero()
        self._tare_before()
        d.force_sensor.start(self.p.sample_hz)
        d.usm.enable()
        d.clock.start()

    def _tare_before(self) -> None:
        """Measure the force zero at rest; refuse the run (nothing moves) when it cannot be trusted."""
        cal = self.rig.config.calibration
        reading = self.devices.force_sensor.measure_zero(cal.tare_window_s)
        self.tare = reading
        problem = tare_problem(reading, self.rig.config)
        values = tare_values(reading)
        axis = self.axis
        self.writer.event(
            0.0,
            "error" if problem else "info",
            f"tare: F{'xyz'[axis]} zero {reading.mean_n[axis]:+.4f} N, sd {reading.sd_n[axis]:.4f} N "
            f"over {reading.samples} frames ({cal.tare_window_s:g} s)" + (f"; refused: {problem}" if problem else ""),
            code="tare",
            values=values,
        )
        if problem:
            raise _TareRefused(problem)
        self.devices.force_sensor.set_zero(reading.mean_n)

    def _tare_after(self) -> dict[str, object]:
        """The zero again after the safe stop: its drift over the run, as root attributes."""
        if self.tare is None:
            return {}
        before = self.tare
        out: dict[str, object] = {
            "tare_mean_n": list(before.mean_n),
            "tare_sd_n": list(before.sd_n),
            "tare_samples": before.samples,
            "tare_window_s": self.rig.config.calibration.tare_window_s,
        }
        if self.reason.startswith("tare refused"):
            return out  # nothing ran: there is no drift to measure
        try:
            after = self.devices.force_sensor.measure_zero(self.rig.config.calibration.tare_window_s)
        except BaseException as exc:  # a device that stopped answering: the run keeps its first zero
            self.writer.event(
                self.t, "warning", f"tare after the run: not measured ({exc.__class__.__name__})", code="tare"
            )
            return out
        drift = after.mean_n[self.axis] - before.mean_n[self.axis]
        self.writer.event(
            self.t,
            "info",
            f"tare after the run: F{'xyz'[self.axis]} zero {after.mean_n[self.axis]:+.4f} N, drift {drift:+.4f} N",
            code="tare",
            values={**tare_values(after), "drift_n": drift},
        )
        out.update(tare_after_mean_n=list(after.mean_n), tare_after_sd_n=list(after.sd_n), tare_drift_n=drift)
        return out

    def _ticks(self, stops: StopRequests) -> None:
        d, p = self.devices, self.p
        if d.blocks is not None and self.block_stepping:
            self._blocks(stops, d.blocks)
            return
        fb = d.usm.poll()
        link, force = d.link_encoder.read_deg(), d.force_sensor.read_n()
        setpoint, mode = 0.0, 0
        # bound methods as locals: this loop runs at sample_hz for the whole run
        wait_until, poll, set_point, update = d.clock.wait_until, d.usm.poll, d.usm.set_point, self.controller.update
        read_link, read_force, judge = d.link_encoder.read_deg, d.force_sensor.read_n, self._judge
        truth_sample = d.truth.truth_sample if d.truth is not None else (lambda: None)
        stamps = d.stamps.stamps if d.stamps is not None else (lambda: None)
        writer, now_s = self.writer, d.clock.now_s
        sample_hz, spc = p.sample_hz, p.samples_per_command
        margin_s = FLUSH_SLICE_MARGIN_S
        for k in range(self.schedule.n_ticks):
            if stops.reason is not None:
                raise _StopRequested(stops.reason)
            self.t = t = k / sample_hz
            late = wait_until(t)
            command_tick = k % spc == 0
            if command_tick:
                cmd = update(k, t, link, fb.usm_deg, force)
                setpoint, mode = cmd.setpoint_deg, cmd.mode
                fb = set_point(setpoint)
            else:
                fb = poll()
            link = read_link()
            force = read_force()
            judge(t, setpoint, mode, fb, link, force, late, truth_sample(), command_tick, stamps())
            if writer.flushing:  # the flush under way, a slice at a time while the next tick is far enough
                next_s = (k + 1) / sample_hz - margin_s
                while now_s() < next_s and writer.flush_step():
                    pass

    def _judge(
        self,
        t: float,
        setpoint: float,
        mode: int,
        fb: UsmFeedback,
        link: float,
        force: tuple[float, float, float],
        late: float,
        truth: tuple[float, ...] | None,
        command_tick: bool,
        stamps: tuple[float, int] | None = None,
    ) -> None:
        """One tick's readings: record the row, then the slip, the contact, the supervisor, the progress."""
        self.last_constraint = fb.usm_deg
        self.writer.append(t, setpoint, fb.usm_deg, link, force, mode, late, truth, stamps)
        if fb.slip:
            self._slipping(t, link, fb.usm_deg, force[self.axis], not self._slip_flag)
        elif self.slip is not None and t - self.slip.last_s >= SLIP_QUIET_S:
            self._slip_ended()
        self._slip_flag = fb.slip
        if self.contact is not None:
            change = self.contact.update(link - fb.usm_deg)
            if change:
                self._contact(change, t, link, fb.usm_deg)
        self.supervisor.check(link, fb.usm_deg, setpoint, force, late, fb, command_tick)
        if self.progress is not None and t >= self._next_progress:
            self.progress(t, link, force[self.axis])
            self._next_progress = t + self.progress_every_s

    def _blocks(self, stops: StopRequests, blocks: BlockSource) -> None:
        """The ticks a command period at a time (decision 0019), with the per-tick loop's semantics.

        The rig gives a block's readings at once. A block in which nothing can happen (no slip
        flag or slip under way, no contact change, no limit near, Supervisor.quiet) is recorded
        as it is; any other is judged tick by tick as _ticks does, and a stop at a tick keeps the
        rig and the file at that tick (BlockSource.keep): the rows after it are never recorded.
        A control law that reads nothing of the rig (_reads_nothing) has its setpoints for
        OPEN_LOOP_PERIODS command periods asked for first, and the rig steps them as one block.
        """
        d, p = self.devices, self.p
        fb = d.usm.poll()
        link, force = d.link_encoder.read_deg(), d.force_sensor.read_n()
        constraint = fb.usm_deg
        sample_hz, spc, n_ticks = p.sample_hz, p.samples_per_command, self.schedule.n_ticks
        writer, supervisor = self.writer, self.supervisor
        append, append_rows, update, quiet = writer.append, writer.append_rows, self.controller.update, supervisor.quiet
        wait_until = d.clock.wait_until
        detector = self.contact
        per_block = spc * (OPEN_LOOP_PERIODS if _reads_nothing(self.controller) else 1)
        for k0 in range(0, n_ticks, per_block):
            if stops.reason is not None:
                raise _StopRequested(stops.reason)
            self.t = t0 = k0 / sample_hz
            late = wait_until(t0)  # the rest of the block is never late: the rig's time is virtual
            periods = []  # (first tick, ticks, setpoint, mode) of each command period in the block
            for kk in range(k0, min(n_ticks, k0 + per_block), spc):
                cmd = update(kk, kk / sample_hz, link, constraint, force)
                periods.append((kk, min(spc, n_ticks - kk), cmd.setpoint_deg, cmd.mode))
            if len(periods) == 1:
                b = blocks.run_block(k0, periods[0][1], sample_hz, periods[0][2])
            else:
                b = blocks.run_periods(k0, [(nn, sp) for _, nn, sp, _ in periods], sample_hz)
            usm_l, lnk_l, force_l = b.usm_deg, b.link_deg, b.force_n
            n = len(usm_l)
            ts = [k / sample_hz for k in range(k0, k0 + n)]
            link_before = supervisor._link_at_last_command
            calm = (
                self.slip is None
                and True not in b.slip
                and (detector is None or not _contact_may_change(detector, lnk_l, usm_l))
            )
            for kk, nn, sp, _ in periods:
                if not calm:
                    break
                a = kk - k0
                calm = quiet(
                    lnk_l[a : a + nn], usm_l[a : a + nn], sp, force_l[a : a + nn], b.enabled, late if a == 0 else 0.0
                )
            truth_l = b.truth if b.truth is not None else [None] * n
            j = 0
            try:
                if calm:
                    for kk, nn, sp, mode in periods:
                        a = kk - k0
                        if nn < writer.rows_to_chunk:
                            # a write that fails (a flush due by wall time) stops the run at the period's last tick
                            j = a + nn - 1
                            self.t, self.last_constraint = ts[j], usm_l[j]
                            append_rows(
                                ts[a : a + nn],
                                sp,
                                usm_l[a : a + nn],
                                lnk_l[a : a + nn],
                                force_l[a : a + nn],
                                mode,
                                late if a == 0 else 0.0,
                                b.truth[a : a + nn] if b.truth is not None else None,
                            )
                        else:  # the row that fills the chunk flushes (or fails) where the per-tick loop's does
                            for j in range(a, a + nn):
                                self.t, self.last_constraint = ts[j], usm_l[j]
                                tick_late = late if j == 0 else 0.0
                                append(ts[j], sp, usm_l[j], lnk_l[j], force_l[j], mode, tick_late, truth_l[j])
                    self._slip_flag = False
                    if self.progress is not None and ts[-1] >= self._next_progress:
                        for i in range(n):  # not j: every row of the block is recorded by now
                            if ts[i] >= self._next_progress:
                                self.progress(ts[i], lnk_l[i], force_l[i][self.axis])
                                self._next_progress = ts[i] + self.progress_every_s
                else:
                    supervisor._link_at_last_command = link_before  # quiet took the periods' links
                    for kk, nn, sp, mode in periods:
                        for j in range(kk - k0, kk - k0 + nn):
                            self.t = ts[j]
                            feedback = UsmFeedback(ts[j], usm_l[j], lnk_l[j], b.enabled, False, b.slip[j], False)
                            tick_late = late if j == 0 else 0.0
                            self._judge(
                                ts[j], sp, mode, feedback, lnk_l[j], force_l[j], tick_late, truth_l[j], j + k0 == kk
                            )
            except BaseException:
                blocks.keep(j + 1)  # the rig stops where the run stopped
                raise
            constraint, link, force = usm_l[-1], lnk_l[-1], force_l[-1]

    def _slipping(self, t: float, link: float, constraint: float, force_n: float, raised: bool) -> None:
        """A tick with the board's slip flag set: a new slip, or more of the one under way."""
        s = self.slip
        if s is None:
            self.slip = _SlipEpisode(t, force_n, link, constraint, t, abs(force_n))
            return
        s.last_s, s.peak_force_n = t, max(s.peak_force_n, abs(force_n))
        s.flags += raised

    def _slip_ended(self, still: bool = False) -> None:
        """Record the slip under way as one event at its start: its end, duration and peak force."""
        s, self.slip = self.slip, None
        if s is None:
            return
        until = "still slipping when the run ended" if still else f"until {s.last_s:.3f} s"
        self.writer.event(
            s.start_s,
            "warning",
            f"slip: the USM was back-driven at {s.force_n:.2f} N (link {s.link_deg:.3f} deg, constraint "
            f"{s.constraint_deg:.3f} deg), {until} ({s.last_s - s.start_s:.3f} s, flagged {s.flags} "
            f"time{'s' if s.flags > 1 else ''}), peak {s.peak_force_n:.2f} N",
            code="slip",
            values={
                "force_n": s.force_n,
                "link_deg": s.link_deg,
                "constraint_deg": s.constraint_deg,
                "end_t_s": s.last_s,
                "duration_s": s.last_s - s.start_s,
                "peak_force_n": s.peak_force_n,
                "flags": s.flags,
            },
        )

    def _contact(self, change: int, t: float, link: float, constraint: float) -> None:
        """A contact began or ended: record it, and let the kind answer (events, or a stop)."""
        gap = link - constraint
        values = {"link_deg": link, "constraint_deg": constraint, "gap_deg": gap}
        if change == END:
            self.writer.event(
                t,
                "info",
                f"contact ends: link {link:.3f} deg, constraint {constraint:.3f} deg, clearance {abs(gap):.3f} deg",
                code="contact_end",
                values=values,
            )
            return
        assert change == BEGIN
        self.writer.event(
            t,
            "info",
            f"contact: link {link:.3f} deg, constraint {constraint:.3f} deg, clearance {abs(gap):.3f} deg",
            code="contact_begin",
            values=values,
        )
        self.contacts_seen += 1
        answer = self.kind.on_contact(self.p, self.rig.config, t, link, constraint, self.contacts_seen == 1)
        for e in answer.events:
            self.writer.event(t, e.level, e.message, code=e.code, values=dict(e.values))
        if answer.stop_reason:
            raise _Stop(answer.stop_reason)

    def finish(self) -> None:
        """The safe stop, the links' statistics, the file's final status; then the devices close."""
        d, w, t = self.devices, self.writer, self.t
        self._slip_ended(still=self.slip is not None and t - self.slip.last_s < SLIP_QUIET_S)
        _safe_stop(d, self.last_constraint, w, t)
        extra: dict[str, object] = {
            f"link_{name}_{key}": value
            for name, stats in d.link_stats.items()
            for key, value in stats.as_dict().items()
        }
        extra.update(self._tare_after())
        for name, stats in d.link_stats.items():
            numbers = {k: float(v) for k, v in stats.as_dict().items() if isinstance(v, (int, float))}
            w.event(
                t,
                "info",
                f"link {name}: " + ", ".join(f"{k} {v}" for k, v in stats.as_dict().items()),
                code="link_stats",
                values=numbers,
            )
        try:
            w.close(self.status, self.reason, extra)
        except OSError as exc:
            if not self.recorder_fault:
                self.status = "failed"
                self.reason = f"recorder fault: cannot close the run file ({os_error_reason(exc)})"
            self.recorder_fault = True
        d.close()


def _safe_stop(devices: RigDevices, hold_deg: float, writer: RunWriter, t: float) -> None:
    """Hold the constraint where it stands, then disable the USM; never raises."""
    try:
        devices.usm.set_point(hold_deg)
    except BaseException as exc:  # the device may be gone: disabling is still worth trying
        writer.event(
            t, "warning", f"safe stop: could not send the hold setpoint ({exc.__class__.__name__})", code="safe_stop"
        )
    try:
        devices.usm.disable()
        writer.event(t, "info", "safe stop: USM held and disabled", code="safe_stop")
    except BaseException as exc:
        writer.event(
            t, "error", f"safe stop: could not disable the USM ({exc}); its watchdog stops it", code="safe_stop"
        )
    try:
        devices.force_sensor.stop()
    except BaseException:
        pass
