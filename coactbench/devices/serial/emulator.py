"""The pty emulator behind `coactbench sim serve`: the real rig's two serial devices, made of the sim World.

Two pseudo-terminals speak coact-usm/1 (the USM driver board) and the SRI M8128 protocol,
backed by the simulated physics advanced in real time. One thread serves both: it
advances the world to the wall clock (at least every millisecond), runs the board's
watchdog (enabled and no `P` for watchdog_ms: the motor is disabled and flag bit 1 set
until the next `EN 1`), streams force frames at the host's `AT+SMPF` rate, answers
requests and injects the faults asked for (reply latency, dropped and corrupted lines and
frames, a disconnect that closes the pty masters so the host sees its ports vanish).

The emulator keeps each pty's slave side open itself, so hosts can come and go (a
`rig check`, then a run). With a protocol, each `EN 1` from disabled starts a new take: a
fresh world whose hand plays the protocol's operator script from that moment, so a run's
time 0 is the script's time 0, as on the simulated rig. Without one the hand is off.

What the board received is kept for tests and for the operator: `log` (events such as
`EN 0`, watchdog trips, disconnects), `received` (requests counted by kind), `saw_disable`
and `watchdog_trips`.
"""

from __future__ import annotations

import collections
import fcntl
import gc
import heapq
import math
import os
import queue
import random
import select
import threading
import time
import tty
from collections.abc import Callable
from dataclasses import dataclass
from pathlib import Path
from typing import Any, ClassVar

import yaml

from ... import __version__
from ...rig import RigConfig
from ..clock import Scheduling, realtime_scheduling
from ..sim.hand import Hand
from ..sim.world import World
from . import sri as sri_protocol
from .usm import LineError, decode_line, encode_line

DEVICES = ("usm", "force_sensor")
EMULATOR_BAUD = 921600  # a pty carries any rate; the written rig says this, so 1 kHz protocols fit
ADJZF_SAMPLES = 16
# the world advances in whole milliseconds: one step size keeps the world's exact-step cache to a
# few matrix exponentials (each new step size costs one, which would show as a late reply)
QUANTUM_S = 0.001


@dataclass(frozen=True)
class Faults:
    """Faults the emulator injects once armed (after its self-test)."""

    latency_s: float = 0.0  # every reply (USM lines, SRI answers) this much late
    drop_rate: float = 0.0  # probability a USM reply line or an SRI frame is never sent
    corrupt_rate: float = 0.0  # probability a USM reply line or an SRI frame has a byte flipped
    disconnect_after_s: float | None = None  # ports vanish this long after the host first talks to them
    disconnect: str = "both"  # which ports vanish: both | usm | force_sensor

    def problems(self) -> list[str]:
        out = []
        if not (self.latency_s >= 0 and math.isfinite(self.latency_s)):
            out.append(f"--latency-ms: {self.latency_s * 1000:g} must be a number of milliseconds >= 0")
        for name, rate in (("--drop-rate", self.drop_rate), ("--corrupt-rate", self.corrupt_rate)):
            if not 0.0 <= rate <= 1.0:
                out.append(f"{name}: {rate:g} is not a probability between 0 and 1")
        if not out and self.drop_rate + self.corrupt_rate > 1.0:
            out.append(f"--drop-rate + --corrupt-rate: {self.drop_rate + self.corrupt_rate:g} exceeds 1")
        if self.disconnect_after_s is not None and not self.disconnect_after_s > 0:
            out.append(f"--disconnect-after: {self.disconnect_after_s:g} s must be more than 0")
        if self.disconnect not in ("both", *DEVICES):
            out.append(f"--disconnect-only: {self.disconnect!r} is not usm or force_sensor")
        return out


@dataclass(frozen=True)
class EmulatorEvent:
    t_s: float  # since the emulator started
    device: str  # usm | force_sensor | emulator
    message: str

    def __str__(self) -> str:
        return f"{self.t_s:9.3f} s  {self.device}: {self.message}"


class _Pty:
    """A pseudo-terminal: the master the emulator serves, and a slave fd it keeps open."""

    def __init__(self, device: str):
        self.device = device
        self.master, self.slave = os.openpty()
        tty.setraw(self.slave)  # no echo, no CR/LF translation, no XON/XOFF: binary frames pass untouched
        flags = fcntl.fcntl(self.master, fcntl.F_GETFL)
        fcntl.fcntl(self.master, fcntl.F_SETFL, flags | os.O_NONBLOCK)
        self.path = os.ttyname(self.slave)
        self.open = True
        self.inbox = bytearray()

    def write(self, data: bytes) -> bool:
        """False when the host does not read and the pty's buffer is full (the bytes are lost)."""
        if not self.open:
            return False
        try:
            return os.write(self.master, data) == len(data)
        except (BlockingIOError, OSError):
            return False

    def close(self) -> None:
        if self.open:
            self.open = False
            for fd in (self.master, self.slave):
                try:
                    os.close(fd)
                except OSError:
                    pass


class Emulator:
    """The rig on two ptys; start(), then self_test(), arm_faults(), write_rig(); stop() at the end."""

    USM_MODEL = "coact-usm-emu"
    USM_SERIAL = "EMU-0001"
    FIRMWARE = f"emu-{__version__}"
    SRI_FIRMWARE = f"M8128-EMU-{__version__}"
    MAX_RATE_HZ = 2000

    def __init__(
        self,
        rig: RigConfig,
        hand_script: Callable[[], Hand] | None = None,
        *,
        seed: int | None = None,
        faults: Faults | None = None,
        watchdog_ms: float = 50.0,
        on_event: Callable[[EmulatorEvent], None] | None = None,
        rt_priority: int = 0,
    ):
        self.rig = rig
        # the board has a processor of its own: its thread may run under SCHED_FIFO (devices/clock.py)
        self.rt_priority = rt_priority
        self.scheduling: Scheduling | None = None  # how the serving thread was scheduled, once it runs
        # makes the operator's hand afresh for each take (a protocol's script); None: hands off
        self.hand_script = hand_script
        self.seed = rig.sim.seed if seed is None else int(seed)
        self.faults = faults or Faults()
        bad = self.faults.problems()
        if bad:
            raise ValueError("; ".join(bad))
        self.watchdog_s = watchdog_ms / 1000.0
        self.on_event = on_event
        self.res_deg = rig.usm.encoder_resolution_deg
        self.link_res_deg = rig.link_encoder.resolution_deg
        self.log: list[EmulatorEvent] = []
        self.received: collections.Counter[str] = collections.Counter()
        self.counts: collections.Counter[str] = collections.Counter()
        self.watchdog_trips = 0
        self.takes = 0
        self.armed = False
        self._rng = random.Random(self.seed + 7919)
        self._ptys: dict[str, _Pty] = {}
        self._thread: threading.Thread | None = None
        self._stop = threading.Event()
        self._actions: queue.SimpleQueue = queue.SimpleQueue()
        self._delayed: list[tuple[float, int, str, bytes]] = []
        self._delayed_n = 0
        self.t0 = time.perf_counter()
        # board and world state (touched by the serving thread only)
        self.world = World(rig, Hand(), self.seed)
        self._take_t0 = self.t0
        self._world_q = 0
        self._last_p = self.t0
        self._watchdog_tripped = False
        self._first_contact: float | None = None
        self._disconnect_fired = False
        self._streaming = False
        self._stream_period = 0.0
        self._next_frame = 0.0
        self._smpf_hz = 100.0
        self._package = 0
        self._force_zero = (0.0, 0.0, 0.0)
        self.error: BaseException | None = None

    # ---- life cycle ------------------------------------------------------------------------
    def start(self) -> Emulator:
        for device in DEVICES:
            self._ptys[device] = _Pty(device)
        self.t0 = time.perf_counter()
        self._take_t0 = self._last_p = self.t0
        # a full garbage collection walks every object of the process (tens of ms with numpy and
        # scipy loaded, over 100 ms on a busy machine), stalling the board past its host's tick
        # deadline: what exists now is long-lived, so take it out of the collector's walks
        gc.freeze()
        self._thread = threading.Thread(target=self._serve, name="coactbench-emulator", daemon=True)
        self._thread.start()
        self._event("emulator", f"serving coact-usm/1 on {self.usm_port} and sri-m8128 on {self.force_port}")
        return self

    def stop(self) -> None:
        self._stop.set()
        if self._thread is not None:
            self._thread.join(timeout=5.0)
        for p in self._ptys.values():
            p.close()

    def __enter__(self) -> Emulator:
        return self.start() if self._thread is None else self

    def __exit__(self, *exc) -> None:
        self.stop()

    @property
    def usm_port(self) -> str:
        return self._ptys["usm"].path

    @property
    def force_port(self) -> str:
        return self._ptys["force_sensor"].path

    @property
    def saw_disable(self) -> bool:
        """Whether an `EN 0` reached the board."""
        return self.received["EN 0"] > 0

    @property
    def alive(self) -> bool:
        return self._thread is not None and self._thread.is_alive()

    def events(self, text: str = "") -> list[EmulatorEvent]:
        return [e for e in list(self.log) if text in e.message]

    def wait_for(self, predicate: Callable[[], bool], timeout_s: float) -> bool:
        deadline = time.monotonic() + timeout_s
        while time.monotonic() < deadline:
            if predicate():
                return True
            time.sleep(0.01)
        return predicate()

    def self_test(self, timeout_s: float = 1.0) -> None:
        """Talk to both ptys through the drivers, as a host would (faults are not armed yet)."""
        from .sri import SriM8128
        from .usm import CoactUsm

        usm = CoactUsm(self.usm_port, EMULATOR_BAUD, timeout_s)
        try:
            usm.poll()
        finally:
            usm.close()
        force = SriM8128(self.force_port, EMULATOR_BAUD, timeout_s)
        try:
            force.read_frame()
        finally:
            force.close()
        self._event("emulator", "self-test passed: both ports answer")

    def arm_faults(self) -> None:
        self.armed = True
        f = self.faults
        active = [
            text
            for text, on in (
                (f"latency {f.latency_s * 1000:g} ms", f.latency_s > 0),
                (f"drop rate {f.drop_rate:g}", f.drop_rate > 0),
                (f"corrupt rate {f.corrupt_rate:g}", f.corrupt_rate > 0),
                (
                    f"disconnect ({f.disconnect}) {f.disconnect_after_s:g} s after the host connects"
                    if f.disconnect_after_s
                    else "",
                    f.disconnect_after_s is not None,
                ),
            )
            if on
        ]
        if active:
            self._event("emulator", "faults armed: " + ", ".join(active))

    def write_rig(self, path: Path | str, baud: int = EMULATOR_BAUD) -> Path:
        """Write the rig with its connection pointing at the ptys (atomically)."""
        path = Path(path)
        data = self.rig.model_dump(mode="json")
        data["connection"]["usm"].update(port=self.usm_port, baud=int(baud))
        data["connection"]["force_sensor"].update(port=self.force_port, baud=int(baud))
        text = (
            "# written by `coactbench sim serve`: the rig with its connection on the emulator's ptys\n"
            + yaml.safe_dump(data, sort_keys=False)
        )
        tmp = path.with_name(f".{path.name}.{os.getpid()}.tmp")
        tmp.write_text(text, encoding="utf-8")
        os.replace(tmp, path)
        return path

    def disconnect(self, which: str = "both") -> None:
        """Close the chosen ptys now (from any thread): the host sees the ports vanish."""
        self._actions.put(("disconnect", which))

    # ---- the serving thread ----------------------------------------------------------------
    def _event(self, device: str, message: str) -> None:
        event = EmulatorEvent(time.perf_counter() - self.t0, device, message)
        self.log.append(event)
        if self.on_event is not None:
            try:
                self.on_event(event)
            except Exception:
                pass

    def _serve(self) -> None:
        with realtime_scheduling(self.rt_priority) as scheduling:
            self.scheduling = scheduling
            self._serve_scheduled()

    def _serve_scheduled(self) -> None:
        try:
            while not self._stop.is_set():
                now = time.perf_counter()
                fds = {p.master: p for p in self._ptys.values() if p.open}
                timeout = 0.001
                if self._streaming:
                    timeout = min(timeout, self._next_frame - now)
                if self._delayed:
                    timeout = min(timeout, self._delayed[0][0] - now)
                if fds:
                    select.select(list(fds), [], [], max(timeout, 0.0))  # a request, or the next deadline
                else:
                    time.sleep(max(timeout, 0.0))
                # the clock first, then the requests, then the board at that clock: if this thread was
                # not scheduled for a while (even between the wait and now), a P that reached the pty
                # before `now` is served before the watchdog looks (a real board would have seen it)
                now = time.perf_counter()
                ready = select.select(list(fds), [], [], 0)[0] if fds else []
                for fd in ready:
                    pty = fds[fd]
                    try:
                        data = os.read(fd, 65536)
                    except (BlockingIOError, OSError):
                        continue
                    if data:
                        self._incoming(pty, data, time.perf_counter())
                self._tick(now)
        except BaseException as exc:  # keep the reason: tests and the CLI report it
            self.error = exc
            self._event("emulator", f"internal error: {exc.__class__.__name__}: {exc}")
            raise

    def _tick(self, now: float) -> None:
        while True:
            try:
                action, arg = self._actions.get_nowait()
            except queue.Empty:
                break
            if action == "disconnect":
                self._disconnect(arg)
        self._advance(now)
        if self.world.enabled and now - self._last_p > self.watchdog_s:
            self.world.set_enabled(False)
            self._watchdog_tripped = True
            self.watchdog_trips += 1
            self._event("usm", f"watchdog tripped: no P for {(now - self._last_p) * 1000:.0f} ms; motor disabled")
        f = self.faults
        if (
            f.disconnect_after_s is not None
            and self._first_contact is not None
            and not self._disconnect_fired
            and now - self._first_contact >= f.disconnect_after_s
        ):
            self._disconnect_fired = True
            self._disconnect(f.disconnect)
        if self._streaming and now >= self._next_frame:
            self._send_frame(stream=True)
            self._next_frame += self._stream_period
            if self._next_frame < now - 2 * self._stream_period:
                self._next_frame = now + self._stream_period  # fell behind: do not burst
        while self._delayed and self._delayed[0][0] <= now:
            _, _, device, data = heapq.heappop(self._delayed)
            self._write(device, data)

    def _advance(self, now: float) -> None:
        """The world to the wall clock, in whole quanta."""
        due = int((now - self._take_t0) / QUANTUM_S)
        while self._world_q < due:
            self._world_q += 1
            self.world.advance_to(self._world_q * QUANTUM_S)

    def _disconnect(self, which: str) -> None:
        for device in DEVICES if which == "both" else (which,):
            pty = self._ptys.get(device)
            if pty is not None and pty.open:
                pty.close()
                if device == "force_sensor":
                    self._streaming = False
                self._event(device, f"disconnected: {pty.path} closed")

    def _incoming(self, pty: _Pty, data: bytes, now: float) -> None:
        if self.armed and self._first_contact is None and not self._disconnect_fired:
            self._first_contact = now  # the host's first words: the disconnect timer starts
        pty.inbox += data
        while True:
            nl = pty.inbox.find(b"\n")
            if nl < 0:
                if len(pty.inbox) > 4096:
                    pty.inbox.clear()  # no line end in 4 KiB: noise, not a command
                return
            line = bytes(pty.inbox[: nl + 1])
            del pty.inbox[: nl + 1]
            if pty.device == "usm":
                self._usm_line(line, now)
            else:
                self._sri_line(line.rstrip(b"\r\n").decode("ascii", "replace"), now)

    # ---- output with faults ----------------------------------------------------------------
    def _write(self, device: str, data: bytes) -> None:
        pty = self._ptys[device]
        if pty.open and not pty.write(data):
            self.counts[f"{device}_overflow"] += 1

    def _out(self, device: str, data: bytes, kind: str, reply: bool = True) -> None:
        """Send a USM line ('line'), an SRI frame ('frame') or an SRI answer ('text'), with the faults."""
        f = self.faults
        if self.armed and kind in ("line", "frame"):
            r = self._rng.random()
            if r < f.drop_rate:
                self.counts[f"{device}_dropped"] += 1
                return
            if r < f.drop_rate + f.corrupt_rate:
                data = self._corrupt(data, kind)
                self.counts[f"{device}_corrupted"] += 1
        if self.armed and reply and f.latency_s > 0:
            self._delayed_n += 1
            heapq.heappush(self._delayed, (time.perf_counter() + f.latency_s, self._delayed_n, device, data))
            return
        self._write(device, data)

    def _corrupt(self, data: bytes, kind: str) -> bytes:
        raw = bytearray(data)
        if kind == "frame":
            # a data byte: flipping all its bits always changes the sum mod 256 (255 - 2x is odd)
            i = self._rng.randrange(sri_protocol.DATA_OFFSET, sri_protocol.DATA_OFFSET + sri_protocol.DATA_BYTES)
            raw[i] ^= 0xFF
        else:
            # a body byte (before " *"): flipping its low bit keeps it printable and breaks the XOR
            i = self._rng.randrange(0, max(1, raw.rfind(b" *")))
            raw[i] ^= 0x01
        return bytes(raw)

    # ---- coact-usm/1 ------------------------------------------------------------------------
    def _usm_reply(self, body: str) -> None:
        self._out("usm", encode_line(body), "line")

    def _usm_line(self, raw: bytes, now: float) -> None:
        """One request line: checked, counted by kind, answered by its command's handler."""
        try:
            body = decode_line(raw)
        except LineError:
            self.received["(bad checksum)"] += 1
            self._usm_reply("ERR 1 checksum")
            return
        words = body.split()
        kind = " ".join(words[:2]) if words[:1] == ["EN"] else (words[0] if words else "")
        self.received[kind] += 1
        handler = self._USM_COMMANDS.get(words[0] if words else "", Emulator._usm_unknown)
        handler(self, body, words, now)

    def _usm_unknown(self, body: str, words: list[str], now: float) -> None:
        self._usm_reply("ERR 2 syntax")

    def _usm_identify(self, body: str, words: list[str], now: float) -> None:
        """ID?: the board's model, serial number and firmware."""
        if body != "ID?":
            return self._usm_unknown(body, words, now)
        self._usm_reply(f"ID {self.USM_MODEL} {self.USM_SERIAL} {self.FIRMWARE}")

    def _usm_configuration(self, body: str, words: list[str], now: float) -> None:
        """CFG?: the encoders' resolution, the highest request rate, the watchdog."""
        if body != "CFG?":
            return self._usm_unknown(body, words, now)
        extra = f" link_res_deg={self.link_res_deg:g}" if self.link_res_deg != self.res_deg else ""
        self._usm_reply(
            f"CFG res_deg={self.res_deg:g} max_rate_hz={self.MAX_RATE_HZ} watchdog_ms={self.watchdog_s * 1000:g}{extra}"
        )

    def _usm_zero(self, body: str, words: list[str], now: float) -> None:
        """Z: both encoders read 0 where they are."""
        if words != ["Z"]:
            return self._usm_unknown(body, words, now)
        self.world.zero()
        self._event("usm", "Z: both encoders zeroed")
        self._usm_reply("OK")

    def _usm_enable(self, body: str, words: list[str], now: float) -> None:
        """EN 1 powers the motor (from disabled: a new take), EN 0 disables it."""
        if len(words) != 2:
            return self._usm_unknown(body, words, now)
        w = self.world
        if words[1] == "1":
            if not w.enabled:
                self._start_take(now)
            self._usm_reply("OK")
        elif words[1] == "0":
            was = w.enabled
            w.set_enabled(False)
            self._event("usm", "EN 0: motor disabled" + ("" if was else " (it was not enabled)"))
            self._usm_reply("OK")
        else:
            self._usm_reply("ERR 3 range")

    def _usm_motion(self, body: str, words: list[str], now: float) -> None:
        """P <seq> <counts> (a setpoint, which feeds the watchdog) and F <seq> (a poll): both answer S."""
        args = self._usm_motion_args(words)
        if args is None:
            return
        seq, counts = args
        w = self.world
        if words[0] == "P":
            if not w.enabled:
                self._usm_reply("ERR 4 not enabled")
                return
            self._last_p = now
            self._advance(now)
            w.set_setpoint(counts * self.res_deg)
        else:
            self._advance(now)
        self._usm_reply(self._usm_status(seq, now))

    def _usm_motion_args(self, words: list[str]) -> tuple[int, int] | None:
        """A P's or an F's (seq, counts); None once its syntax or range error is answered."""
        n_args = 3 if words[0] == "P" else 2
        try:
            if len(words) != n_args:
                raise ValueError
            seq = int(words[1])
            counts = int(words[2]) if words[0] == "P" else 0
        except ValueError:
            self._usm_reply("ERR 2 syntax")
            return None
        if not 0 <= seq <= 65535 or abs(counts * self.res_deg) > 180.0:
            self._usm_reply("ERR 3 range")
            return None
        return seq, counts

    def _usm_status(self, seq: int, now: float) -> str:
        """The S reply: the board's microsecond clock, both encoders in counts, the flags.

        The time is when the encoders were read, as a real board stamps its reply: here the world's
        time (it moves in whole QUANTUM_S steps, so up to 1 ms before `now`), on the board's clock.
        A setpoint in the same request took effect at that time too (decision 0021).
        """
        w = self.world
        flags = (1 if w.enabled else 0) | (2 if self._watchdog_tripped else 0) | (4 if w.take_slip() else 0)
        read_at = self._take_t0 + self._world_q * QUANTUM_S
        t_us = int(round((read_at - self.t0) * 1e6)) & 0xFFFFFFFF
        return f"S {seq} {t_us} {round(w.usm_deg() / self.res_deg)} {round(w.link_deg() / self.link_res_deg)} {flags}"

    _USM_COMMANDS: ClassVar[dict[str, Callable[..., Any]]] = {
        "ID?": _usm_identify,
        "CFG?": _usm_configuration,
        "Z": _usm_zero,
        "EN": _usm_enable,
        "P": _usm_motion,
        "F": _usm_motion,
    }

    def _start_take(self, now: float) -> None:
        if self.hand_script is not None:
            # a fresh world: the operator's script starts with the run
            self.world = World(self.rig, self.hand_script(), self.seed)
            self._take_t0 = now
            self._world_q = 0
        self.takes += 1
        self.world.set_enabled(True)
        self._watchdog_tripped = False
        self._last_p = now
        take = ""
        if self.hand_script is not None:
            playing = getattr(self.hand_script, "playing", None)  # a sweep's point (kinds.HandsInTurn)
            take = f" (take {self.takes} of the operator script{': ' + playing if playing else ''})"
        self._event("usm", "EN 1: motor enabled" + take)

    # ---- SRI M8128 --------------------------------------------------------------------------
    def _sri_answer(self, cmd: str, args: str, ok: bool = True) -> None:
        self._out("force_sensor", f"ACK+{cmd}={args}${'OK' if ok else 'ERROR'}\r\n".encode("ascii"), "text")

    def _sri_line(self, line: str, now: float) -> None:
        """One AT+ command: counted, answered by its command's handler (an unknown one: $ERROR)."""
        if not line:
            return
        if not line.startswith("AT+"):
            self.received["(not AT)"] += 1
            return
        cmd, has_args, args = line[3:].partition("=")
        self.received[f"AT+{cmd}" + ("=STOP" if cmd == "GSD" and args == "STOP" else "")] += 1
        handler = self._SRI_COMMANDS.get(cmd, Emulator._sri_refuse)
        handler(self, cmd, bool(has_args), args, now)

    def _sri_refuse(self, cmd: str, has_args: bool, args: str, now: float) -> None:
        self._sri_answer(cmd, args, False)

    def _sri_one_frame(self, cmd: str, has_args: bool, args: str, now: float) -> None:
        """AT+GOD: one data frame."""
        if has_args:
            return self._sri_refuse(cmd, has_args, args, now)
        self._send_frame(stream=False)

    def _sri_stream(self, cmd: str, has_args: bool, args: str, now: float) -> None:
        """AT+GSD starts the stream of frames at the AT+SMPF rate (no answer), AT+GSD=STOP ends it."""
        if not has_args:
            self._streaming = True
            self._stream_period = 1.0 / self._smpf_hz
            self._next_frame = now + self._stream_period
            self._event("force_sensor", f"AT+GSD: streaming at {self._smpf_hz:g} frames/s")
        elif args == "STOP":
            if self._streaming:
                self._event("force_sensor", "AT+GSD=STOP: stream stopped")
            self._streaming = False
            self._sri_answer(cmd, args)
        else:
            self._sri_refuse(cmd, has_args, args, now)

    def _sri_sample_rate(self, cmd: str, has_args: bool, args: str, now: float) -> None:
        """AT+SMPF=<hz>: the stream's frame rate."""
        try:
            hz = float(args)
            ok = 0 < hz <= 20000
        except ValueError:
            ok = False
        if ok:
            self._smpf_hz = hz
        self._sri_answer(cmd, args, ok)

    def _sri_checksum_mode(self, cmd: str, has_args: bool, args: str, now: float) -> None:
        """AT+DCKMD=SUM: the only checksum mode the emulator speaks."""
        self._sri_answer(cmd, args, args == "SUM")

    def _sri_channels(self, cmd: str, has_args: bool, args: str, now: float) -> None:
        """AT+SGDM=...: the channel layout the driver asks for, and no other."""
        self._sri_answer(cmd, args, args == sri_protocol.CHANNELS_COMMAND)

    def _sri_zero(self, cmd: str, has_args: bool, args: str, now: float) -> None:
        """AT+ADJZF=1;1;1;1;1;1: the box zeroes its channels on the mean of a few readings."""
        ok = args == sri_protocol.TARE_COMMAND
        if ok:
            self._advance(now)
            samples = [self.world.force_n() for _ in range(ADJZF_SAMPLES)]
            zero = [sum(s[k] for s in samples) / ADJZF_SAMPLES for k in range(3)]
            self._force_zero = (zero[0], zero[1], zero[2])
            self._event("force_sensor", "AT+ADJZF: channels zeroed")
        self._sri_answer(cmd, args, ok)

    def _sri_firmware(self, cmd: str, has_args: bool, args: str, now: float) -> None:
        """AT+SFWV=?: the box's firmware version."""
        if args != "?":
            return self._sri_refuse(cmd, has_args, args, now)
        self._sri_answer(cmd, self.SRI_FIRMWARE)

    _SRI_COMMANDS: ClassVar[dict[str, Callable[..., Any]]] = {
        "GOD": _sri_one_frame,
        "GSD": _sri_stream,
        "SMPF": _sri_sample_rate,
        "DCKMD": _sri_checksum_mode,
        "SGDM": _sri_channels,
        "ADJZF": _sri_zero,
        "SFWV": _sri_firmware,
    }

    def _send_frame(self, stream: bool) -> None:
        f = self.world.force_n()
        z = self._force_zero
        frame = sri_protocol.encode_frame(self._package, (f[0] - z[0], f[1] - z[1], f[2] - z[2]))
        self._package = (self._package + 1) & 0xFFFF
        self.counts["frames"] += 1
        self._out("force_sensor", frame, "frame", reply=not stream)


__all__ = ["EMULATOR_BAUD", "Emulator", "EmulatorEvent", "Faults"]
