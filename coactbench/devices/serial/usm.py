"""The coact-usm/1 driver: the USM driver board, which also reads the link encoder.

Every line, both ways, is `<body> *CS\\n`, CS the XOR of the body's bytes as two upper-case
hex digits. The host asks and the board answers, one line each:

    ID?            -> ID <model> <serial> <firmware>
    CFG?           -> CFG res_deg=<f> max_rate_hz=<n> watchdog_ms=<n>
    EN 1 | EN 0    -> OK
    Z              -> OK
    P <seq> <c>    -> S <seq> <t_us> <usm_counts> <link_counts> <flags>
    F <seq>        -> S ...
    (a bad line)   -> ERR <code> <text>    1 checksum, 2 syntax, 3 range, 4 not enabled

Replies to P and F are matched by their sequence number (0-65535, wrapping), so a late
reply to an earlier request is never taken for the current one. An ERR carries no sequence
number: it may be a late answer to an earlier request (a `P` refused while the board was
disabling, arriving after the `EN 0` that followed). So an ERR is believed only when the
request, sent again, is refused the same way; one that is not repeated was stale, and is
counted as such. Every request is safe to repeat (setpoints are absolute, EN and Z are
idempotent), so a lost or garbled reply is retried: up to ATTEMPTS requests share the
rig's `timeout_s`, and a garbled reply (bad checksum, or ERR 1 for a request the board got
garbled) is retried at once. Only when all attempts fail does the driver raise a
DeviceError. Lost, garbled and stale replies are counted in `stats` (LinkStats).

The board disables a motor that gets no `P` for its watchdog (CFG watchdog_ms), and an `F`
does not feed it. So a poll that comes a quarter watchdog or more after the last setpoint is
sent as that setpoint again (`P`, answered like `F`): a protocol whose command period is
longer than the watchdog (10 Hz against 50 ms) still runs, as long as it samples at least
every half watchdog, which keeps every gap between setpoints under three quarters of it
(the runner refuses slower sampling, `RigDevices.min_sample_hz`).
"""

from __future__ import annotations

import math
from dataclasses import dataclass

from ...errors import DeviceError
from ..base import DeviceIdentity, LinkStats, UsmFeedback
from .port import open_port

ATTEMPTS = 3
SEQ_MODULO = 65536
FLAG_ENABLED, FLAG_WATCHDOG, FLAG_SLIP, FLAG_ENCODER_FAULT = 1, 2, 4, 8
ERR_CHECKSUM, ERR_SYNTAX, ERR_RANGE, ERR_NOT_ENABLED = 1, 2, 3, 4
ERR_TEXT = {ERR_CHECKSUM: "checksum", ERR_SYNTAX: "syntax", ERR_RANGE: "range", ERR_NOT_ENABLED: "not enabled"}
BITS_PER_BYTE = 10  # 8N1: a start bit, 8 data bits, a stop bit


class NotEnabled(DeviceError):
    """The board refused a setpoint because the motor is not enabled (ERR 4)."""


class LineError(ValueError):
    """A received line that is not `<body> *CS` with a matching checksum."""


def checksum(body: bytes) -> int:
    """XOR of every byte of the body (everything before ` *`)."""
    cs = 0
    for b in body:
        cs ^= b
    return cs


def encode_line(body: str) -> bytes:
    """`body` as a line on the wire: `<body> *CS\\n`."""
    raw = body.encode("ascii")
    return raw + b" *" + f"{checksum(raw):02X}".encode("ascii") + b"\n"


def decode_line(line: bytes) -> str:
    """The body of a received line (with or without its `\\n`); LineError if it is garbled."""
    line = line.rstrip(b"\n").rstrip(b"\r")
    star = line.rfind(b" *")
    if star < 0 or len(line) != star + 4:
        raise LineError("no ' *CS' at the end of the line")
    body, cs_text = line[:star], line[star + 2 :]
    try:
        cs = int(cs_text.decode("ascii"), 16)
        text = body.decode("ascii")
    except (UnicodeDecodeError, ValueError):
        raise LineError("the checksum is not two hex digits") from None
    if cs != checksum(body):
        raise LineError(f"checksum {cs_text.decode('ascii')} does not match {checksum(body):02X}")
    return text


@dataclass(frozen=True)
class UsmBoardConfig:
    """What CFG? reports: the encoders' resolution, the board's request rate and watchdog."""

    res_deg: float
    max_rate_hz: float
    watchdog_ms: float
    link_res_deg: float  # the board may report link_res_deg= when the link encoder differs

    @classmethod
    def parse(cls, body: str) -> UsmBoardConfig:
        fields = {}
        for token in body.split()[1:]:
            key, sep, value = token.partition("=")
            if sep:
                fields[key] = value
        try:
            res = float(fields["res_deg"])
            cfg = cls(
                res_deg=res,
                max_rate_hz=float(fields["max_rate_hz"]),
                watchdog_ms=float(fields["watchdog_ms"]),
                link_res_deg=float(fields.get("link_res_deg", res)),
            )
        except (KeyError, ValueError) as exc:
            raise LineError(f"CFG reply lacks a valid {exc}") from None
        if not (cfg.res_deg > 0 and cfg.link_res_deg > 0 and cfg.max_rate_hz > 0):
            raise LineError("CFG reply has a resolution or rate that is not positive")
        return cfg


def usm_bytes_per_tick(res_deg: float, range_deg: float) -> int:
    """The longest request plus reply of one sample tick (a P and its S), in bytes on the wire."""
    counts = len(str(-int(math.ceil(range_deg / res_deg))))
    request = len("P 65535 ") + counts + len(" *CS\n")
    reply = len("S 65535 4294967295 ") + 2 * (counts + 1) + len("15 *CS\n")
    return request + reply


def usm_max_sample_hz(baud: int, res_deg: float, range_deg: float) -> tuple[float, int]:
    """The sample rate a coact-usm/1 link carries (one P or F and its S each tick), and the bytes a tick."""
    per_tick = usm_bytes_per_tick(res_deg, range_deg)
    return baud / (BITS_PER_BYTE * per_tick), per_tick


class CoactUsm:
    """The USM driver board on a serial port (implements devices.base.Usm)."""

    def __init__(self, port, baud: int = 115200, timeout_s: float = 0.05):
        """`port`: the board's device path, or an already open port (see port.open_port)."""
        self.timeout_s = float(timeout_s)
        self.stats = LinkStats()
        self.last: UsmFeedback | None = None
        self.enabled = False
        self._buf = bytearray()
        self._seq = 0
        self._setpoint_counts: int | None = None  # the last P's, while enabled
        self._setpoint_at = 0.0  # when it was sent (the port's monotonic clock)
        self._t_wraps = 0
        self._last_t_us: int | None = None
        self._port = open_port(port, baud, "USM board")
        self.port_name = self._port.port
        try:
            self._port.discard_input()
            self.identity = self._identify()
            self.config = self._configure()
        except BaseException:
            self._port.close()
            raise

    # ---- the Usm Protocol -------------------------------------------------------------------
    def identify(self) -> DeviceIdentity:
        return self.identity

    def enable(self) -> None:
        self._command("EN 1", "OK")
        self.enabled = True
        self._setpoint_counts = None  # nothing to resend until the first setpoint

    def disable(self) -> None:
        self._command("EN 0", "OK")
        self.enabled = False
        self._setpoint_counts = None

    def zero(self) -> None:
        self._command("Z", "OK")

    def set_point(self, setpoint_deg: float) -> UsmFeedback:
        counts = int(round(setpoint_deg / self.config.res_deg))
        self._setpoint_counts, self._setpoint_at = counts, self._port.monotonic()
        return self._feedback(lambda seq: f"P {seq} {counts}")

    def poll(self) -> UsmFeedback:
        counts = self._setpoint_counts
        if counts is not None and self._port.monotonic() - self._setpoint_at >= self.keepalive_s:
            # feed the watchdog: the same setpoint again, which the board answers as a poll
            self._setpoint_at = self._port.monotonic()
            try:
                return self._feedback(lambda seq: f"P {seq} {counts}")
            except NotEnabled:
                # the board disabled the motor on its own (its watchdog, a fault): a poll reports
                # that state, as an F would have; it is the runner's to judge, not the driver's
                self._setpoint_counts = None
        return self._feedback(lambda seq: f"F {seq}")

    @property
    def keepalive_s(self) -> float:
        """How long after a setpoint a poll resends it: a quarter of the board's watchdog."""
        return self.config.watchdog_ms / 4000.0

    def close(self) -> None:
        if self._port.closed:
            return
        if self.enabled:
            # never leave the motor powered behind a closed port (the watchdog would stop it anyway)
            try:
                self.disable()
            except DeviceError:
                pass
        self._port.close()

    # ---- helpers ---------------------------------------------------------------------------
    @property
    def next_seq(self) -> int:
        return self._seq

    @next_seq.setter
    def next_seq(self, value: int) -> None:
        self._seq = value % SEQ_MODULO

    def _identify(self) -> DeviceIdentity:
        body = self._command("ID?", "ID")
        parts = body.split()
        if len(parts) < 4:
            raise DeviceError(
                f"the USM board on {self.port_name} answered ID? with {body!r}, not 'ID <model> <serial> <firmware>'"
            )
        return DeviceIdentity("usm", parts[1], parts[2], " ".join(parts[3:]))

    def _configure(self) -> UsmBoardConfig:
        body = self._command("CFG?", "CFG")
        try:
            return UsmBoardConfig.parse(body)
        except LineError as exc:
            raise DeviceError(f"the USM board on {self.port_name} answered CFG? with {body!r}: {exc}") from None

    def _command(self, body: str, reply_word: str) -> str:
        """Send a command without a sequence number; return the first reply starting with reply_word."""
        return self._exchange(None, body, lambda words: words[0] == reply_word)

    def _feedback(self, make_body) -> UsmFeedback:
        sent: set[int] = set()

        def make(seq: int) -> str:
            sent.add(seq)
            return make_body(seq)

        def matches(words: list[str]) -> bool:
            return words[0] == "S" and len(words) >= 2 and words[1].isdigit() and int(words[1]) in sent

        body = self._exchange(make, make_body(self._seq).split()[0], matches)
        fb = self._parse_feedback(body)
        self.last = fb
        return fb

    def _exchange(self, make, what: str, matches) -> str:
        """Send a request until a reply `matches`; up to ATTEMPTS within timeout_s.

        make(seq) builds a request that takes the next sequence number; make None sends `what`.
        """
        attempt_s = self.timeout_s / ATTEMPTS
        refused: str | None = None  # an ERR not yet confirmed by a refusal of the request sent again
        refused_in = -1  # the attempt it came in
        garbled_before = self.stats.corrupted
        for attempt in range(ATTEMPTS):
            if make is None:
                body = what
            else:
                body = make(self._seq)
                self._seq = (self._seq + 1) % SEQ_MODULO
            self._port.write(encode_line(body))
            self.stats.sent += 1
            deadline = self._port.monotonic() + attempt_s
            while True:
                line = self._read_line(deadline)
                if line is None:
                    self.stats.lost += 1
                    break
                try:
                    body = decode_line(line)
                except LineError:
                    self.stats.corrupted += 1
                    break  # the answer to this request is garbled: ask again at once
                words = body.split()
                if not words:
                    self.stats.corrupted += 1
                    break
                if words[0] == "ERR":
                    code = int(words[1]) if len(words) > 1 and words[1].isdigit() else 0
                    if code == ERR_CHECKSUM:
                        self.stats.corrupted += 1  # the board got our request garbled
                        break
                    if refused is not None and attempt > refused_in:
                        self._refuse(what, words)  # the request sent again is refused too: it was meant for it
                    if refused is None:
                        # maybe a late answer to an earlier request: wait out this attempt for the real one
                        refused, refused_in = body, attempt
                    continue
                if matches(words):
                    if refused is not None:
                        self.stats.stale += 1  # the ERR was not repeated: it answered an earlier request
                    return body
                # anything else is a late answer to an earlier request: skip it
        if refused is not None:
            self._refuse(what, refused.split())
        garbled = self.stats.corrupted - garbled_before
        if garbled:
            # it answered, but nothing came through intact: a baud rate, a cable or noise, not a silent board
            raise DeviceError(
                f"the USM board on {self.port_name} answered {what} with {garbled} garbled line(s) of {ATTEMPTS} "
                f"attempts within {self.timeout_s:g} s (bad checksum or framing): check the baud rate and the cable"
            )
        raise DeviceError(
            f"the USM board on {self.port_name} did not answer {what} within {self.timeout_s:g} s ({ATTEMPTS} attempts)"
        )

    def _refuse(self, what: str, words: list[str]) -> None:
        code = int(words[1]) if len(words) > 1 and words[1].isdigit() else 0
        text = " ".join(words[2:]) or ERR_TEXT.get(code, "unknown")
        if code == ERR_NOT_ENABLED:
            raise NotEnabled(
                f"the USM board on {self.port_name} refused {what}: the motor is not enabled (ERR 4 {text})"
            )
        raise DeviceError(f"the USM board on {self.port_name} refused {what} (ERR {code} {text})")

    def _read_line(self, deadline: float) -> bytes | None:
        buf = self._buf
        while True:
            nl = buf.find(b"\n")
            if nl >= 0:
                line = bytes(buf[: nl + 1])
                del buf[: nl + 1]
                return line
            left = deadline - self._port.monotonic()
            if left <= 0:
                return None
            buf += self._port.read_available(left)

    def _parse_feedback(self, body: str) -> UsmFeedback:
        words = body.split()
        try:
            _, _, t_text, usm_text, link_text, flags_text = words[:6]
            t_us, usm_counts, link_counts, flags = int(t_text), int(usm_text), int(link_text), int(flags_text)
        except ValueError:
            raise DeviceError(
                f"the USM board on {self.port_name} sent feedback {body!r}, not "
                f"'S <seq> <t_us> <usm_counts> <link_counts> <flags>'"
            ) from None
        if self._last_t_us is not None and t_us < self._last_t_us - 2**31:
            self._t_wraps += 1  # the board's microsecond counter wraps at 2^32 (71 minutes)
        self._last_t_us = t_us
        cfg = self.config
        return UsmFeedback(
            t_s=(t_us + self._t_wraps * 2**32) / 1e6,
            usm_deg=usm_counts * cfg.res_deg,
            link_deg=link_counts * cfg.link_res_deg,
            enabled=bool(flags & FLAG_ENABLED),
            watchdog_tripped=bool(flags & FLAG_WATCHDOG),
            slip=bool(flags & FLAG_SLIP),
            encoder_fault=bool(flags & FLAG_ENCODER_FAULT),
        )


class CoactLinkEncoder:
    """The link encoder, read by the USM board: the link angle of the board's latest feedback."""

    def __init__(self, usm: CoactUsm):
        self.usm = usm

    def read_deg(self) -> float:
        fb = self.usm.last if self.usm.last is not None else self.usm.poll()
        return fb.link_deg
