"""SRI M8128 driver: the exact bytes of every command, answer and frame.

The exchanges run against an in-memory peer with its own clock (ExpectedPort): the stream's
stall limit and the timeouts are exact figures of that clock, never of the machine's speed.
Opening the box and reading a binary frame also run once on a real pty (ExpectedPeer), with
a generous timeout.
"""

from __future__ import annotations

import struct

import pytest

from coactbench.devices.base import ForceSensor
from coactbench.devices.serial.sri import SriFrameParser, SriM8128, decode_frame, encode_frame, sri_max_frame_hz
from coactbench.errors import DeviceError

from .expected_peer import ExpectedPeer, ExpectedPort

PTY_TIMEOUT_S = 3.0  # on a real pty, no stall of a busy machine comes near it

# the manual's example answer to AT+GOD
EXAMPLE = bytes.fromhex("AA 55 00 1B C4 C7 01 6A F4 C0 EF 7D 33 C0 49 62 C9 C0 A2 5C C6 BD A6 19 8F BD AF DA 69 3E 6E")
EXAMPLE_CHANNELS = (-7.637940, -2.804561, -6.293248, -0.096856, -0.069873, 0.228373)

OPEN = [
    (b"AT+GSD=STOP\r\n", b"ACK+GSD=STOP$OK\r\n"),
    (b"AT+SFWV=?\r\n", b"ACK+SFWV=M8128B1_V3.20$OK\r\n"),
    (b"AT+DCKMD=SUM\r\n", b"ACK+DCKMD=SUM$OK\r\n"),
    (b"AT+SGDM=(A01,A02,A03,A04,A05,A06);E;1;(WMA:1)\r\n", b"ACK+SGDM=(A01,A02,A03,A04,A05,A06);E;1;(WMA:1)$OK\r\n"),
]


def frame(package: int, fx: float, fy: float = 0.0, fz: float = 0.0) -> bytes:
    return encode_frame(package, (fx, fy, fz, 0.0, 0.0, 0.0))


def test_the_manuals_example_frame_decodes_byte_for_byte():
    assert len(EXAMPLE) == 31
    length, package = struct.unpack(">HH", EXAMPLE[2:6])
    assert (length, package) == (27, 50375)
    f = decode_frame(EXAMPLE)
    assert f.package == 50375 and f.checksum == 0x6E
    assert f.channels == pytest.approx(EXAMPLE_CHANNELS, abs=5e-7)
    assert sum(EXAMPLE[6:30]) % 256 == 0x6E
    assert SriFrameParser().feed(EXAMPLE) == [f]
    # and encoding it again gives the same 31 bytes
    assert encode_frame(f.package, f.channels) == EXAMPLE


def test_open_stops_a_stream_reads_the_firmware_and_configures_the_box():
    with ExpectedPort(OPEN) as peer:
        sri = SriM8128(peer, 115200, 0.3)
        ident = sri.identify()
        assert (ident.role, ident.firmware) == ("force_sensor", "M8128B1_V3.20")
        assert isinstance(sri, ForceSensor)
        sri.close()
    assert sri.stats.sent == 4


def test_open_discards_a_stream_left_running():
    running = [(b"AT+GSD=STOP\r\n", frame(7, 1.0) + frame(8, 1.0)[:12] + b"ACK+GSD=STOP$OK\r\n")] + OPEN[1:]
    with ExpectedPort(running) as peer:
        SriM8128(peer, 115200, 0.3).close()


def test_open_goes_on_when_stop_is_not_answered():
    silent = [(b"AT+GSD=STOP\r\n", None)] + OPEN[1:]
    with ExpectedPort(silent) as peer:
        SriM8128(peer, 115200, 0.05).close()
        assert peer.monotonic() == pytest.approx(0.05)  # it waited one timeout for the answer, then went on


def test_god_returns_one_frame_untared():
    with ExpectedPort(OPEN + [(b"AT+GOD\r\n", EXAMPLE)]) as peer:
        sri = SriM8128(peer, 115200, 0.3)
        assert sri.read_n() == pytest.approx(EXAMPLE_CHANNELS[:3], abs=5e-7)
        sri.close()


def test_a_binary_frame_passes_a_real_port_untouched():
    # the tty layer must not translate CR/LF or swallow XON/XOFF bytes inside a frame
    with ExpectedPeer(OPEN + [(b"AT+GOD\r\n", EXAMPLE)]) as peer:
        sri = SriM8128(peer.port, 115200, PTY_TIMEOUT_S)
        assert sri.identify().firmware == "M8128B1_V3.20"
        assert sri.read_frame().raw == EXAMPLE
        sri.close()


def test_tare_zeroes_the_box_then_subtracts_the_mean_of_eight_frames():
    script = OPEN + [(b"AT+ADJZF=1;1;1;1;1;1\r\n", b"ACK+ADJZF=1;1;1;1;1;1$OK\r\n")]
    script += [(b"AT+GOD\r\n", frame(10 + i, 0.25 * (i % 2), -0.5, 0.125)) for i in range(8)]
    script += [(b"AT+GOD\r\n", frame(20, 1.25, -0.5, 2.125))]
    with ExpectedPort(script) as peer:
        sri = SriM8128(peer, 115200, 0.3)
        sri.tare()
        assert sri.tare_n == pytest.approx((0.125, -0.5, 0.125))
        assert sri.read_n() == pytest.approx((1.125, 0.0, 2.0))
        sri.close()


def test_stream_at_the_sample_rate_counts_gaps_and_bad_frames_then_stops():
    bad = bytearray(frame(3, 9.0))
    bad[10] ^= 0xFF  # a data byte: the checksum fails
    script = OPEN + [
        (b"AT+SMPF=500\r\n", b"ACK+SMPF=500$OK\r\n"),
        (b"AT+GSD\r\n", frame(1, 1.0) + frame(2, 2.0) + bytes(bad) + frame(4, 4.0, 0.5, -3.0)),
        (b"AT+GSD=STOP\r\n", frame(5, 5.0) + b"ACK+GSD=STOP$OK\r\n"),
    ]
    with ExpectedPort(script) as peer:
        sri = SriM8128(peer, 115200, 0.3)
        sri.start(500)
        peer.sleep(0.05)
        assert sri.read_n() == (4.0, 0.5, -3.0)
        assert sri.read_n() == (4.0, 0.5, -3.0)  # nothing new: the latest frame again
        sri.stop()
        sri.close()  # already stopped: closing sends nothing
    assert sri.stats.as_dict() == {"sent": 7, "lost": 1, "corrupted": 1, "resynchronised": 1, "gaps": 1, "stale": 0}


def test_start_returns_with_the_first_frame_so_the_motor_is_enabled_after_it():
    """At 10 frames/s the first frame takes 100 ms, two of the USM board's watchdogs: start() waits
    for it, so the runner, which enables the USM next, sends its first setpoint at once."""
    script = OPEN + [
        (b"AT+SMPF=10\r\n", b"ACK+SMPF=10$OK\r\n"),
        (b"AT+GSD\r\n", [(0.1, frame(1, 2.5))]),
        (b"AT+GSD=STOP\r\n", b"ACK+GSD=STOP$OK\r\n"),
    ]
    with ExpectedPort(script) as peer:
        sri = SriM8128(peer, 115200, 0.05)
        sri.start(10)
        assert peer.now == pytest.approx(0.1)  # start() returned when the frame came, not before
        assert sri.read_n() == (2.5, 0.0, 0.0) and peer.now == pytest.approx(0.1)  # the first read waits no more
        sri.close()


def test_a_stream_that_stops_is_a_device_error():
    script = OPEN + [
        (b"AT+SMPF=100\r\n", b"ACK+SMPF=100$OK\r\n"),
        (b"AT+GSD\r\n", frame(1, 1.0)),
        (b"AT+GSD=STOP\r\n", b"ACK+GSD=STOP$OK\r\n"),
    ]
    with ExpectedPort(script) as peer:
        sri = SriM8128(peer, 115200, 0.05)
        sri.start(100)  # returns with the first frame, which came at once
        peer.sleep(0.03)
        assert sri.read_n() == (1.0, 0.0, 0.0)
        peer.sleep(0.16)  # 0.19 s after it, within the stall limit, 4 timeouts (0.2 s): the latest frame again
        assert sri.read_n() == (1.0, 0.0, 0.0)
        peer.sleep(0.02)
        with pytest.raises(
            DeviceError, match=rf"^the force sensor on {peer.port} stopped streaming: no valid frame for 0\.21 s$"
        ):
            sri.read_n()
        sri.close()


def test_a_refused_command_is_a_device_error():
    script = OPEN + [(b"AT+SMPF=30000\r\n", b"ACK+SMPF=30000$ERROR\r\n")]
    with ExpectedPort(script) as peer:
        sri = SriM8128(peer, 115200, 0.3)
        with pytest.raises(DeviceError, match=r"refused AT\+SMPF=30000: ACK\+SMPF=30000\$ERROR$"):
            sri.start(30000)
        sri.close()


def test_an_unanswered_command_and_a_lost_frame_are_device_errors():
    script = OPEN + [
        (b"AT+ADJZF=1;1;1;1;1;1\r\n", None),
        (b"AT+GOD\r\n", None),
        (b"AT+GOD\r\n", None),
        (b"AT+GOD\r\n", None),
    ]
    with ExpectedPort(script) as peer:
        sri = SriM8128(peer, 115200, 0.06)
        with pytest.raises(
            DeviceError, match=rf"^the force sensor on {peer.port} did not answer AT\+ADJZF=1;1;1;1;1;1 within 0\.06 s$"
        ):
            sri.tare()
        with pytest.raises(DeviceError, match=r"did not answer AT\+GOD within 0\.06 s \(3 attempts\)$"):
            sri.read_frame()
        sri.close()


def test_115200_baud_carries_about_370_frames_a_second():
    assert sri_max_frame_hz(115200) == pytest.approx(371.6, abs=0.1)


def test_the_frame_number_counts_the_stream_across_the_wrap_and_the_frames_missed():
    """force_frame (decision 0021): the latest frame's package number unwrapped, 0 for the stream's
    first frame; a read between frames repeats the number, the frames missed count too."""
    script = OPEN + [
        (b"AT+SMPF=100\r\n", b"ACK+SMPF=100$OK\r\n"),
        (b"AT+GSD\r\n", [(0.01, frame(65534, 1.0)), (0.01, frame(65535, 2.0)), (0.01, frame(0, 3.0) + frame(2, 4.0))]),
        (b"AT+GSD=STOP\r\n", b"ACK+GSD=STOP$OK\r\n"),
    ]
    with ExpectedPort(script) as peer:
        sri = SriM8128(peer, 115200, 0.3)
        assert sri.frame_number == -1  # no stream yet
        sri.start(100)
        numbers = [sri.frame_number]
        for _ in range(3):
            peer.sleep(0.01)
            sri.read_n()
            numbers.append(sri.frame_number)
        sri.read_n()  # nothing new
        numbers.append(sri.frame_number)
        assert numbers == [0, 1, 4, 4, 4]
        assert sri.read_n() == (4.0, 0.0, 0.0)
        sri.close()
    assert sri.stats.gaps == 1 and sri.stats.lost == 1
