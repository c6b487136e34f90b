"""The SRI M8128 interface box driver, for the SRI M3701 force sensor at the link tip.

ASCII commands `AT+CMD=args\\r\\n` are answered `ACK+CMD=...$OK\\r\\n`, except `AT+GOD` (one
data frame) and `AT+GSD` (a stream of data frames until `AT+GSD=STOP`). In SUM checksum
mode a data frame is 31 bytes:

    AA 55 | length u16 BE = 27 | package number u16 BE | 6 x float32 LE | sum of the 24 data bytes mod 256

`SriFrameParser` is pure and incremental: feed it bytes in any pieces, it returns the
valid frames; it resynchronises on the header, drops frames whose checksum fails, and
counts bad frames, resynchronisations and package-number gaps. `SriM8128` streams at the
run's sample rate and reads whatever has arrived on each `read_n` (no thread), returning
the latest (Fx, Fy, Fz) minus the tare; a stream silent for a few timeouts is a DeviceError.
"""

from __future__ import annotations

import re
import struct
from dataclasses import dataclass

from ...errors import DeviceError
from ..base import DeviceIdentity, LinkStats, ZeroReading, zero_reading
from .port import open_port

HEADER = b"\xaa\x55"
FRAME_BYTES = 31
LENGTH_FIELD = 27  # package number (2) + 6 floats (24) + checksum (1)
DATA_OFFSET, DATA_BYTES = 6, 24
BITS_PER_BYTE = 10
CHANNELS_COMMAND = "(A01,A02,A03,A04,A05,A06);E;1;(WMA:1)"
TARE_COMMAND = "1;1;1;1;1;1"
TARE_FRAMES = 8  # frames averaged for the software tare after the box's own zeroing
_ACK = re.compile(rb"ACK\+([A-Z]+)=([^\r\n]*)\r\n")


@dataclass(frozen=True)
class SriFrame:
    """One data frame: the box's package number and its six channels (N, N*m in engineering units)."""

    package: int
    channels: tuple[float, float, float, float, float, float]
    checksum: int
    raw: bytes = b""  # the 31 bytes it was decoded from

    @property
    def force_n(self) -> tuple[float, float, float]:
        return self.channels[0], self.channels[1], self.channels[2]


def frame_checksum(data: bytes) -> int:
    """The SUM-mode checksum: the 24 data bytes added, mod 256."""
    return sum(data) & 0xFF


def encode_frame(package: int, channels) -> bytes:
    """A 31-byte SUM-mode data frame."""
    values = list(channels) + [0.0] * (6 - len(channels))
    data = struct.pack("<6f", *values)
    return HEADER + struct.pack(">HH", LENGTH_FIELD, package & 0xFFFF) + data + bytes([frame_checksum(data)])


def decode_frame(raw: bytes) -> SriFrame:
    """Decode exactly one frame; ValueError if it is not a valid one."""
    if len(raw) != FRAME_BYTES or raw[:2] != HEADER:
        raise ValueError("not a 31-byte frame starting AA 55")
    length, package = struct.unpack_from(">HH", raw, 2)
    if length != LENGTH_FIELD:
        raise ValueError(f"length field {length}, not {LENGTH_FIELD}")
    data = raw[DATA_OFFSET : DATA_OFFSET + DATA_BYTES]
    if frame_checksum(data) != raw[30]:
        raise ValueError(f"checksum {raw[30]:02X} does not match {frame_checksum(data):02X}")
    return SriFrame(package, struct.unpack("<6f", data), raw[30], bytes(raw))


class SriFrameParser:
    """Incremental frame parser: feed(bytes) -> the valid frames completed by them, in order.

    On a bad length or checksum it moves one byte on and searches the header again, so a
    false header in noise can never hide a real frame that starts inside it.
    """

    def __init__(self) -> None:
        self._buf = bytearray()
        self.frames = 0  # valid frames returned
        self.bad_frames = 0  # header and length right, checksum wrong
        self.resyncs = 0  # times bytes had to be skipped to find a frame again
        self.skipped_bytes = 0
        self.gaps = 0  # package-number jumps
        self.missing = 0  # packages missing across those jumps
        self._last_package: int | None = None
        self._in_sync = True

    def reset_sequence(self) -> None:
        """Forget the last package number (a new stream starts: no gap to its first frame)."""
        self._last_package = None

    def _skip(self, n: int) -> None:
        if n <= 0:
            return
        self.skipped_bytes += n
        if self._in_sync:
            self.resyncs += 1
            self._in_sync = False

    def feed(self, data: bytes) -> list[SriFrame]:
        buf = self._buf
        buf += data
        out: list[SriFrame] = []
        n = len(buf)
        i = 0
        while True:
            j = buf.find(HEADER, i)
            if j < 0:
                # keep a trailing AA: it may be the first half of the next header
                keep = n - 1 if n > i and buf[n - 1] == 0xAA else n
                self._skip(keep - i)
                i = keep
                break
            self._skip(j - i)
            i = j
            if n - j < 4:
                break
            if (buf[j + 2] << 8 | buf[j + 3]) != LENGTH_FIELD:
                self._skip(1)
                i = j + 1
                continue
            if n - j < FRAME_BYTES:
                break
            data = bytes(buf[j + DATA_OFFSET : j + DATA_OFFSET + DATA_BYTES])
            cs = buf[j + 30]
            if frame_checksum(data) != cs:
                self.bad_frames += 1
                self._skip(1)
                i = j + 1
                continue
            package = buf[j + 4] << 8 | buf[j + 5]
            out.append(SriFrame(package, struct.unpack("<6f", data), cs, bytes(buf[j : j + FRAME_BYTES])))
            self.frames += 1
            self._in_sync = True
            if self._last_package is not None:
                jump = (package - self._last_package) & 0xFFFF
                if jump != 1:
                    self.gaps += 1
                    self.missing += (jump - 1) & 0xFFFF
            self._last_package = package
            i = j + FRAME_BYTES
        del buf[:i]
        return out


def sri_max_frame_hz(baud: int) -> float:
    """The frame rate a baud rate carries: 31-byte frames at 10 bits a byte (115200 -> ~372/s)."""
    return baud / (BITS_PER_BYTE * FRAME_BYTES)


class SriM8128:
    """The force sensor behind an SRI M8128 box on a serial port (implements devices.base.ForceSensor)."""

    def __init__(self, port, baud: int = 115200, timeout_s: float = 0.05, sensor_model: str = "SRI M3701"):
        """`port`: the box's device path, or an already open port (see port.open_port)."""
        self.timeout_s = float(timeout_s)
        self.sensor_model = sensor_model
        self.stats = LinkStats()
        self.parser = SriFrameParser()
        self.tare_n = (0.0, 0.0, 0.0)
        self.latest: SriFrame | None = None
        # the latest streamed frame's package number unwrapped (frames since the stream began, the
        # missing ones counted): which frame a sample took, recorded as /samples/force_frame
        self.frame_number = -1
        self.streaming = False
        self.stream_hz = 0.0
        self._stall_s = 0.0
        self._last_frame_at = 0.0
        self._text = bytearray()  # bytes received while waiting for an ACK
        self._port = open_port(port, baud, "force sensor")
        self.port_name = self._port.port
        try:
            # a stream left running by an earlier session would bury the answers: stop it first
            self._send("AT+GSD=STOP")
            self._wait_ack("GSD", required=False)
            self._port.discard_input()
            self._text.clear()
            self.firmware = self._ask("SFWV", "?")
            self._ask("DCKMD", "SUM")
            self._ask("SGDM", CHANNELS_COMMAND)
        except BaseException:
            self._port.close()
            raise

    # ---- the ForceSensor Protocol ----------------------------------------------------------
    def identify(self) -> DeviceIdentity:
        return DeviceIdentity("force_sensor", f"SRI M8128 + {self.sensor_model}", "n/a", self.firmware)

    def tare(self) -> None:
        """Zero the box's channels (AT+ADJZF), then average a few frames as the software tare."""
        self._ask("ADJZF", TARE_COMMAND)
        frames = [self.read_frame() for _ in range(TARE_FRAMES)]
        self.tare_n = tuple(sum(f.force_n[k] for f in frames) / len(frames) for k in range(3))  # type: ignore[assignment]

    def measure_zero(self, window_s: float) -> ZeroReading:
        """Poll frames (AT+GOD) for window_s, at least three: the raw zero, without the box's own zeroing.

        The box's AT+ADJZF would zero out whatever rests on the link; the runner checks the raw
        zero against the rig's recorded one instead.
        """
        frames: list[tuple[float, float, float]] = []
        end = self._port.monotonic() + window_s
        while len(frames) < 3 or self._port.monotonic() < end:
            frames.append(self.read_frame().force_n)
        return zero_reading(frames)

    def set_zero(self, zero_n: tuple[float, float, float]) -> None:
        self.tare_n = zero_n

    def start(self, sample_hz: float) -> None:
        """Stream frames at sample_hz; returns once the first frame is in.

        Waiting here, not at the first read, matters: the runner enables the USM next, and the
        board's watchdog runs from then on; at 10 frames/s the first frame takes 100 ms, two
        watchdogs, which the first setpoint must not wait for.
        """
        self._ask("SMPF", f"{sample_hz:g}")
        self.parser.reset_sequence()
        self.frame_number = -1  # the next streamed frame is frame 0
        self._send("AT+GSD")
        self.streaming = True
        self.stream_hz = float(sample_hz)
        # "the stream stopped": no frame for a few timeouts (and never less than a few frame periods)
        self._stall_s = max(4.0 * self.timeout_s, 4.0 / self.stream_hz)
        self._last_frame_at = self._port.monotonic()
        self._wait_first_frame()

    def read_n(self) -> tuple[float, float, float]:
        """The latest (Fx, Fy, Fz) minus the tare, in N."""
        if self.streaming:
            self._take_stream()
            if self.latest is None:
                self._wait_first_frame()
        else:
            self.latest = self.read_frame()
        assert self.latest is not None  # _wait_first_frame returns only once a frame came (else it raises)
        f, t = self.latest.force_n, self.tare_n
        return (f[0] - t[0], f[1] - t[1], f[2] - t[2])

    def stop(self) -> None:
        if not self.streaming:
            return
        self.streaming = False
        self._text.clear()
        self._send("AT+GSD=STOP")
        self._wait_ack("GSD", parse_before=True)  # the frames still in flight count in the statistics
        self._sync_stats()

    def close(self) -> None:
        if self._port.closed:
            return
        try:
            self.stop()
        except DeviceError:
            pass
        self._port.close()

    # ---- one frame on request --------------------------------------------------------------
    def read_frame(self) -> SriFrame:
        """Ask for one frame (AT+GOD), retrying a lost or garbled one within the timeout."""
        attempts = 3
        for _ in range(attempts):
            self._send("AT+GOD")
            deadline = self._port.monotonic() + self.timeout_s / attempts
            while self._port.monotonic() < deadline:
                frames = self.parser.feed(self._port.read_available(deadline - self._port.monotonic()))
                if frames:
                    self._sync_stats()
                    return frames[-1]
        self._sync_stats()
        raise DeviceError(
            f"the force sensor on {self.port_name} did not answer AT+GOD within {self.timeout_s:g} s "
            f"({attempts} attempts)"
        )

    # ---- helpers ---------------------------------------------------------------------------
    def _take_stream(self) -> None:
        data = self._port.read_available(0.0)
        now = self._port.monotonic()
        if data:
            frames = self.parser.feed(data)
            self._sync_stats()
            if frames:
                self._took(frames[-1])
                self._last_frame_at = now
                return
        if now - self._last_frame_at > self._stall_s:
            raise DeviceError(
                f"the force sensor on {self.port_name} stopped streaming: no valid frame for "
                f"{now - self._last_frame_at:.2f} s"
            )

    def _wait_first_frame(self) -> None:
        deadline = self._last_frame_at + self._stall_s
        while self.latest is None:
            left = deadline - self._port.monotonic()
            if left <= 0:
                raise DeviceError(
                    f"the force sensor on {self.port_name} sent no frame within {self._stall_s:.2f} s of AT+GSD"
                )
            frames = self.parser.feed(self._port.read_available(left))
            self._sync_stats()
            if frames:
                self._took(frames[-1])
                self._last_frame_at = self._port.monotonic()

    def _took(self, frame: SriFrame) -> None:
        """A streamed frame is the latest: its package number, unwrapped, from the stream's first frame."""
        if self.latest is None or self.frame_number < 0:
            self.frame_number = 0
        else:
            self.frame_number += (frame.package - self.latest.package) & 0xFFFF
        self.latest = frame

    def _sync_stats(self) -> None:
        p, s = self.parser, self.stats
        s.corrupted, s.resynchronised, s.gaps, s.lost = p.bad_frames, p.resyncs, p.gaps, p.missing

    def _send(self, command: str) -> None:
        self._port.write(command.encode("ascii") + b"\r\n")
        self.stats.sent += 1

    def _ask(self, cmd: str, args: str) -> str:
        """Send AT+cmd=args and return the text of its ACK (between '=' and '$OK')."""
        self._text.clear()  # an answer to this request cannot have come before it
        self._send(f"AT+{cmd}={args}")
        return self._wait_ack(cmd, f"AT+{cmd}={args}")

    def _wait_ack(self, cmd: str, what: str | None = None, required: bool = True, parse_before: bool = False) -> str:
        what = what or f"AT+{cmd}"
        deadline = self._port.monotonic() + self.timeout_s
        buf = self._text
        while True:
            for m in _ACK.finditer(bytes(buf)):
                if m.group(1).decode() == cmd:
                    if parse_before:
                        self.parser.feed(bytes(buf[: m.start()]))
                    del buf[: m.end()]
                    text = m.group(2).decode("ascii", "replace")
                    value, _, status = text.rpartition("$")
                    if status != "OK":
                        raise DeviceError(f"the force sensor on {self.port_name} refused {what}: ACK+{cmd}={text}")
                    return value
            left = deadline - self._port.monotonic()
            if left <= 0:
                if len(buf) > 4096:
                    del buf[:-4096]
                if not required:
                    return ""
                raise DeviceError(
                    f"the force sensor on {self.port_name} did not answer {what} within {self.timeout_s:g} s"
                )
            buf += self._port.read_available(left)
