"""Runs a protocol on a rig: the tick schedule, the control loop, the safety supervisor, the recorder.

One runner serves every backend: it talks to the devices only through the Protocols of
devices/base.py. Each sample tick waits on the clock, sends the setpoint (on command ticks)
or polls feedback, reads the link and the force, records a row, and lets the supervisor
judge it. Every way out (done, a limit, a device fault, Ctrl-C) goes through one safe stop:
hold the constraint where it is, disable the USM, then close the file with its status.
"""

from __future__ import annotations

import math
from dataclasses import dataclass
from pathlib import Path
from typing import Callable

from .controller import Controller
from .devices.base import RigDevices, UsmFeedback
from .errors import DeviceError, InputError, Interrupted, RecorderFault
from .interrupts import StopRequests
from .protocol import ClearanceSweepProtocol, LoadedProtocol, MlsProtocol, StepProtocol, VirtualWallProtocol
from .rig import Rig
from .storage import RunWriter, check_room_for, estimated_run_bytes, os_error_reason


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
    def of(cls, rig: Rig, protocol) -> "EffectiveSafety":
        values = {}
        for key in ("max_force_n", "max_speed_deg_s", "angle_range_deg", "max_following_error_deg"):
            tighter = getattr(protocol.safety, key)
            values[key] = min(getattr(rig.config.safety, key), tighter) if tighter is not None else getattr(rig.config.safety, key)
        return cls(**values)


class Supervisor:
    """Independent of the control law: judges every tick against the safety limits."""

    def __init__(self, limits: EffectiveSafety, command_hz: float, max_tick_late_s: float | None):
        self.limits = limits
        self.command_hz = command_hz
        self.max_tick_late_s = max_tick_late_s if max_tick_late_s is not None else math.inf
        self._max_force_sq = limits.max_force_n ** 2
        self._link_at_last_command: float | None = None

    def check(self, link_deg: float, constraint_deg: float, setpoint_deg: float,
              force_n: tuple[float, float, float], late_s: float, feedback: UsmFeedback, command_tick: bool) -> None:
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
            raise SafetyTrip(f"limit: following error {abs(setpoint_deg - constraint_deg):.2f} deg exceeds "
                             f"{lim.max_following_error_deg:g} deg")
        if late_s > self.max_tick_late_s:
            raise SafetyTrip(f"loop overrun: a tick started {late_s * 1000:.0f} ms late "
                             f"(more than {self.max_tick_late_s * 1000:.0f} ms)")
        if command_tick:
            if self._link_at_last_command is not None:
                speed = abs(link_deg - self._link_at_last_command) * self.command_hz
                if speed > lim.max_speed_deg_s:
                    raise SafetyTrip(f"limit: link speed {speed:.0f} deg/s exceeds {lim.max_speed_deg_s:g} deg/s")
            self._link_at_last_command = link_deg


@dataclass(frozen=True)
class RunResult:
    path: Path
    status: str
    reason: str
    samples: int
    duration_s: float


ProgressFn = Callable[[float, float, float], None]  # (t_s, link_deg, force_n)


class _ContactWatch:
    """Detects the link touching the constraint from the encoders (within one count)."""

    def __init__(self, max_clearance_deg: float, resolution_deg: float):
        self.on_deg = max_clearance_deg - resolution_deg
        self.off_deg = max_clearance_deg - 3 * resolution_deg
        self.touching = False

    def update(self, gap_deg: float) -> bool:
        """True on the tick a contact begins."""
        if not self.touching and abs(gap_deg) >= self.on_deg:
            self.touching = True
            return True
        if self.touching and abs(gap_deg) < self.off_deg:
            self.touching = False
        return False


def run_protocol(loaded: LoadedProtocol, rig: Rig, devices: RigDevices, path: Path, *,
                 seed: int, operator: str = "", progress: ProgressFn | None = None,
                 progress_every_s: float = 0.05) -> RunResult:
    """Run one protocol to its end (or its fault) and record it in `path`; returns how it ended."""
    p = loaded.model
    cfg = rig.config
    identities = [vars(i) for i in devices.identities]
    n_ticks = int(math.ceil(p.duration_s * p.sample_hz))
    truth_names = devices.truth.truth_names() if devices.truth is not None else None
    try:  # nothing has moved yet: a refusal closes the devices and leaves no file
        if devices.max_sample_hz is not None and p.sample_hz > devices.max_sample_hz:
            raise InputError(f"{loaded.source}: sample_hz: {p.sample_hz:g} Hz is more than the links carry: "
                             f"{devices.max_sample_hz_reason}")
        check_room_for(path, estimated_run_bytes(n_ticks, len(truth_names or {})))
        try:
            writer = RunWriter(
                path,
                attrs={"kind": p.kind, "name": p.name, "device": devices.device, "operator": operator,
                       "rig_id": cfg.rig_id, "seed": int(seed), "protocol_sha256": loaded.sha256,
                       "sample_hz": p.sample_hz, "command_hz": p.command_hz},
                protocol_yaml=loaded.text,
                rig_yaml=rig.resolved_yaml({"devices": identities} if identities else None),
                truth_names=truth_names,
            )
        except OSError as exc:
            raise InputError(f"{path}: cannot create the run file ({os_error_reason(exc)}); nothing was run") from None
    except BaseException:
        devices.close()
        raise
    controller = Controller(p, cfg)
    supervisor = Supervisor(EffectiveSafety.of(rig, p), p.command_hz, devices.max_tick_late_s)
    contact = _ContactWatch(cfg.geometry.max_clearance_deg, cfg.link_encoder.resolution_deg)
    watch_contact = not isinstance(p, (StepProtocol, MlsProtocol))
    axis = cfg.force_sensor.axis_index
    spc = p.samples_per_command
    usm, link_enc, force_sensor, clock, truth = (devices.usm, devices.link_encoder, devices.force_sensor,
                                                  devices.clock, devices.truth)
    status, reason = "complete", ""
    t = 0.0
    last_constraint = 0.0
    setpoint = 0.0
    placement_logged = False
    slipping = False
    recorder_fault = False
    with StopRequests() as stops:
        try:
            for identity in devices.identities:
                writer.event(0.0, "info", f"{identity.role}: {identity.model} serial {identity.serial} firmware {identity.firmware}")
            usm.zero()
            force_sensor.tare()
            force_sensor.start(p.sample_hz)
            usm.enable()
            clock.start()
            fb = usm.poll()
            link, force = link_enc.read_deg(), force_sensor.read_n()
            next_progress = 0.0
            # bound methods as locals: this loop runs at sample_hz for the whole run
            wait_until, poll, set_point = clock.wait_until, usm.poll, usm.set_point
            read_link, read_force, append, check = link_enc.read_deg, force_sensor.read_n, writer.append, supervisor.check
            truth_sample = truth.truth_sample if truth is not None else (lambda: None)
            sample_hz = p.sample_hz
            for k in range(n_ticks):
                if stops.reason is not None:
                    raise _StopRequested(stops.reason)
                t = k / sample_hz
                late = wait_until(t)
                command_tick = k % spc == 0
                if command_tick:
                    cmd = controller.update(t, link, fb.usm_deg, force)
                    setpoint, mode = cmd.setpoint_deg, cmd.mode
                    fb = set_point(setpoint)
                else:
                    fb = poll()
                link = read_link()
                force = read_force()
                last_constraint = fb.usm_deg
                append(t, setpoint, last_constraint, link, force, mode, late, truth_sample())
                if fb.slip and not slipping:
                    writer.event(t, "warning", f"slip: the USM was back-driven at {force[axis]:.2f} N "
                                 f"(link {link:.3f} deg, constraint {fb.usm_deg:.3f} deg)")
                slipping = fb.slip
                if watch_contact and contact.update(link - fb.usm_deg):
                    writer.event(t, "info", f"contact: link {link:.3f} deg, constraint {fb.usm_deg:.3f} deg, "
                                 f"clearance {abs(link - fb.usm_deg):.3f} deg")
                    if isinstance(p, VirtualWallProtocol) and not placement_logged:
                        placement_logged = True
                        met = fb.usm_deg + p.sign * cfg.geometry.max_clearance_deg
                        writer.event(t, "info", f"placement: the wall asked at {p.wall_deg:g} deg stands at "
                                     f"{met:.3f} deg (constraint {fb.usm_deg:.3f} deg + clearance "
                                     f"{cfg.geometry.max_clearance_deg:g} deg; error {met - p.wall_deg:+.3f} deg)")
                    if isinstance(p, ClearanceSweepProtocol) and p.stop_on_contact:
                        reason = f"stopped on contact at {t:.3f} s (link {link:.2f} deg)"
                        break
                check(link, last_constraint, setpoint, force, late, fb, command_tick)
                if progress is not None and t >= next_progress:
                    progress(t, link, force[axis])
                    next_progress = t + progress_every_s
        except SafetyTrip as exc:
            status, reason = "aborted", str(exc)
            writer.event(t, "error", f"abort: {exc}")
        except (KeyboardInterrupt, _StopRequested) as exc:
            # KeyboardInterrupt only when signals could not be taken over (not the main thread)
            status = "aborted"
            reason = str(exc) if isinstance(exc, _StopRequested) else "interrupted by the user (Ctrl-C)"
            writer.event(t, "error", f"abort: {reason}")
        except DeviceError as exc:
            status, reason = "failed", f"device fault: {exc}"
            writer.event(t, "error", reason)
        except OSError as exc:  # the recorder: the disk filled, or the file's medium went away
            status, reason = "failed", f"recorder fault: cannot write the run file ({os_error_reason(exc)})"
            recorder_fault = True
        except Exception as exc:
            status, reason = "failed", f"internal error: {exc.__class__.__name__}: {exc}"
            writer.event(t, "error", reason)
            raise
        finally:
            _safe_stop(devices, last_constraint, writer, t)
            extra = {f"link_{name}_{key}": value for name, stats in devices.link_stats.items()
                     for key, value in stats.as_dict().items()}
            for name, stats in devices.link_stats.items():
                writer.event(t, "info", f"link {name}: " + ", ".join(f"{k} {v}" for k, v in stats.as_dict().items()))
            try:
                writer.close(status, reason, extra)
            except OSError as exc:
                if not recorder_fault:
                    status, reason = "failed", f"recorder fault: cannot close the run file ({os_error_reason(exc)})"
                recorder_fault = True
            devices.close()
    if recorder_fault:
        raise RecorderFault(f"run {status}: {reason}; the motor was stopped, and {path} may be incomplete")
    result = RunResult(path, status, reason, writer.n_rows, writer.n_rows / p.sample_hz)
    if status == "aborted" and reason.startswith(("interrupted", "terminated")):
        raise Interrupted(f"{reason}; run saved to {path} (status aborted)")
    return result


def _safe_stop(devices: RigDevices, hold_deg: float, writer: RunWriter, t: float) -> None:
    """Hold the constraint where it stands, then disable the USM; never raises."""
    try:
        devices.usm.set_point(hold_deg)
    except BaseException as exc:  # the device may be gone: disabling is still worth trying
        writer.event(t, "warning", f"safe stop: could not send the hold setpoint ({exc.__class__.__name__})")
    try:
        devices.usm.disable()
        writer.event(t, "info", "safe stop: USM held and disabled")
    except BaseException as exc:
        writer.event(t, "error", f"safe stop: could not disable the USM ({exc}); its watchdog stops it")
    try:
        devices.force_sensor.stop()
    except BaseException:
        pass
