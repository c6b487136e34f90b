"""Serial backend: coact-usm/1 and SRI M8128 drivers over pyserial, and the pty emulator.

`open_serial_rig` opens the real rig from the rig file's `connection` part: the USM board
(which reads both encoders) and the force sensor's M8128 box, a real-time clock, their
identities for the run's /rig, their link statistics, and the highest sample rate the two
links carry at their baud rates (the runner refuses a protocol that asks for more).
"""

from __future__ import annotations

import gc

from ...errors import InputError
from ...rig import Rig, RigConfig

_PORT_OF = {"usm": "the USM driver board's serial port", "force_sensor": "the SRI M8128 box's serial port"}


def port_problems(rig: Rig) -> dict[str, str]:
    """For each device whose port is not configured: `file:line: field: what` (a rig-file problem)."""
    return {
        device: f"{rig.source}:{rig.line_of(('connection', device, 'port'))}: connection.{device}.port: "
        f"no port configured; give {_PORT_OF[device]}, e.g. /dev/ttyUSB0"
        for device in _PORT_OF
        if not getattr(rig.config.connection, device).port
    }


def open_usm(rig: RigConfig):
    from .usm import CoactUsm

    c = rig.connection.usm
    return CoactUsm(c.port, c.baud, c.timeout_s)


def open_force_sensor(rig: RigConfig):
    from .sri import SriM8128

    c = rig.connection.force_sensor
    return SriM8128(c.port, c.baud, c.timeout_s, sensor_model=rig.force_sensor.model)


def has_ports(rig: RigConfig) -> bool:
    """Whether the rig file names a serial port for any device: a real rig, not only a simulated one."""
    return any(getattr(rig.connection, device).port for device in _PORT_OF)


def rig_link_capacity(rig: RigConfig) -> tuple[float, str]:
    """The sample rate the rig file's baud rates carry, and why, before any device is opened.

    The board's own request limit (CFG max_rate_hz) is known only once it answers; the encoder
    resolution is the rig file's. `run` checks again with what the board reports.
    """
    import math

    return max_sample_rate(rig, rig.usm.encoder_resolution_deg, math.inf)


def max_sample_rate(rig: RigConfig, board_res_deg: float, board_max_rate_hz: float) -> tuple[float, str]:
    """The sample rate both links carry, and why, in numbers."""
    from .sri import FRAME_BYTES, sri_max_frame_hz
    from .usm import usm_max_sample_hz

    c = rig.connection
    range_deg = max(rig.safety.angle_range_deg, rig.geometry.link_range_deg)
    usm_hz, per_tick = usm_max_sample_hz(c.usm.baud, board_res_deg, range_deg)
    sri_hz = sri_max_frame_hz(c.force_sensor.baud)
    reasons = [
        f"coact-usm/1 at {c.usm.baud} baud carries {usm_hz:.0f} samples/s "
        f"({per_tick} bytes a tick for a request and its reply, 10 bits a byte)",
        f"the SRI M8128 at {c.force_sensor.baud} baud carries {sri_hz:.0f} frames/s ({FRAME_BYTES}-byte frames)",
    ]
    limit = min(usm_hz, sri_hz)
    if board_max_rate_hz < limit:
        limit = board_max_rate_hz
        reasons.append(f"the USM board takes at most {board_max_rate_hz:g} requests/s (CFG max_rate_hz)")
    return limit, "; ".join(reasons)


class SerialStamps:
    """The devices' own clocks for the tick just read (implements devices.base.DeviceStamps): the USM
    board's time in its latest reply, and the number of the force frame the sensor's driver holds."""

    def __init__(self, usm, force):
        self.usm, self.force = usm, force

    def stamps(self) -> tuple[float, int]:
        last = self.usm.last
        return (last.t_s if last is not None else float("nan"), self.force.frame_number)


def open_serial_rig(rig: Rig):
    """Open the real rig's devices from the rig file's `connection` part (a RigDevices).

    A port left unset is the rig file's fault (InputError, exit 2); a port that does not
    answer is a device fault (DeviceError, exit 1).
    """
    from ..base import RigDevices
    from ..clock import WallClock
    from .usm import CoactLinkEncoder

    config = rig.config
    problems = port_problems(rig)
    if problems:
        raise InputError("\n".join(problems.values()))
    usm = open_usm(config)
    try:
        force = open_force_sensor(config)
    except BaseException:
        usm.close()
        raise
    hz, reason = max_sample_rate(config, usm.config.res_deg, usm.config.max_rate_hz)
    # the run's loop is paced by the wall clock and the board's watchdog: a full garbage
    # collection over every object of the process (tens of ms) would show as a late tick, or
    # an overrun; what exists now is long-lived, so take it out of the collector's walks
    gc.freeze()
    return RigDevices(
        device="serial",
        usm=usm,
        link_encoder=CoactLinkEncoder(usm),
        force_sensor=force,
        clock=WallClock(),  # the rig's time is the wall clock
        identities=[usm.identify(), force.identify()],
        link_stats={"usm": usm.stats, "force_sensor": force.stats},
        stamps=SerialStamps(usm, force),
        max_sample_hz=hz,
        max_sample_hz_reason=reason,
        # a tick later than the board's watchdog would find the motor already disabled
        max_tick_late_s=usm.config.watchdog_ms / 1000.0,
        min_sample_hz=2000.0 / usm.config.watchdog_ms,
        min_sample_hz_reason=(
            f"the USM board disables the motor after {usm.config.watchdog_ms:g} ms without a setpoint "
            f"(CFG watchdog_ms), and the driver resends the setpoint on the ticks between commands, "
            f"which must come at least every {usm.config.watchdog_ms / 2:g} ms"
        ),
    )
