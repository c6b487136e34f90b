"""coact-usm/1 driver: the exact bytes of every command and reply.

The exchanges run against an in-memory peer with its own clock (ExpectedPort), so retries
and timeouts are exact figures of that clock, never of the machine's speed; opening a real
port and a port that vanishes run on a pty (ExpectedPeer), with generous timeouts.
"""

from __future__ import annotations

import os

import pytest

from coactbench.devices.base import LinkEncoder, Usm
from coactbench.devices.serial.usm import (
    CoactLinkEncoder,
    CoactUsm,
    LineError,
    checksum,
    decode_line,
    encode_line,
    usm_max_sample_hz,
)
from coactbench.errors import DeviceError

from .expected_peer import ExpectedPeer, ExpectedPort

PTY_TIMEOUT_S = 3.0  # on a real pty, no stall of a busy machine comes near it

# opening the driver: identify, then read the board's configuration
OPEN = [
    (b"ID? *32\n", b"ID coact-usm-60 SN0042 1.4.2 *16\n"),
    (b"CFG? *7D\n", b"CFG res_deg=0.022 max_rate_hz=2000 watchdog_ms=50 *0B\n"),
]


def test_checksum_is_the_xor_of_the_body_as_two_upper_case_hex_digits():
    assert checksum(b"OK") == 0x4F ^ 0x4B == 0x04
    assert encode_line("OK") == b"OK *04\n"
    assert encode_line("Z") == b"Z *5A\n"
    assert encode_line("P 0 455") == b"P 0 455 *54\n"
    assert decode_line(b"S 0 1000000 450 -12 1 *5C\n") == "S 0 1000000 450 -12 1"
    for garbled in (
        b"S 0 1000000 450 -12 1 *5D\n",
        b"S 0 1000000 451 -12 1 *5C\n",
        b"S 0 1000000\n",
        b"OK *0\n",
        b"OK *GG\n",
        b"\xff\xfe *00\n",
    ):
        with pytest.raises(LineError):
            decode_line(garbled)


def test_open_asks_id_and_cfg_on_a_real_port():
    with ExpectedPeer(OPEN) as peer:
        usm = CoactUsm(peer.port, 115200, PTY_TIMEOUT_S)
        ident = usm.identify()
        assert (ident.role, ident.model, ident.serial, ident.firmware) == ("usm", "coact-usm-60", "SN0042", "1.4.2")
        assert (usm.config.res_deg, usm.config.max_rate_hz, usm.config.watchdog_ms) == (0.022, 2000, 50)
        assert usm.config.link_res_deg == 0.022
        assert isinstance(usm, Usm) and isinstance(CoactLinkEncoder(usm), LinkEncoder)
        usm._port.close()
    assert usm.stats.sent == 2 and usm.stats.lost == 0


def test_every_command_byte_for_byte():
    script = OPEN + [
        (b"Z *5A\n", b"OK *04\n"),
        (b"EN 1 *1A\n", b"OK *04\n"),
        (b"P 0 455 *54\n", b"S 0 1000000 450 -12 1 *5C\n"),  # 10.01 deg -> 455 counts
        (b"F 1 *57\n", b"S 1 1001000 451 -12 5 *59\n"),
        (b"EN 0 *1B\n", b"OK *04\n"),
    ]
    with ExpectedPort(script) as peer:
        usm = CoactUsm(peer, 115200, 0.3)
        link = CoactLinkEncoder(usm)
        usm.zero()
        usm.enable()
        fb = usm.set_point(10.01)
        assert fb.t_s == 1.0 and fb.usm_deg == pytest.approx(450 * 0.022) and fb.link_deg == pytest.approx(-12 * 0.022)
        assert fb.enabled and not fb.watchdog_tripped and not fb.slip and not fb.encoder_fault
        assert link.read_deg() == pytest.approx(-0.264)
        fb = usm.poll()
        assert fb.t_s == 1.001 and fb.usm_deg == pytest.approx(9.922) and fb.enabled and fb.slip
        usm.disable()
        usm.close()  # not enabled any more: closing sends nothing
    assert usm.stats.as_dict() == {"sent": 7, "lost": 0, "corrupted": 0, "resynchronised": 0, "gaps": 0, "stale": 0}


def test_a_poll_a_quarter_watchdog_after_the_last_setpoint_resends_it():
    """The board's 50 ms watchdog is fed by P only: a poll 12.5 ms or more after the last setpoint
    goes out as that setpoint again (a command period of 100 ms still keeps the motor enabled);
    a poll sooner, or with the motor disabled, is an F."""
    s = b"S 0 1000000 450 -12 1 *5C\n"
    script = OPEN + [
        (b"EN 1 *1A\n", b"OK *04\n"),
        (b"P 0 455 *54\n", s),
        (b"F 1 *57\n", b"S 1 1001000 451 -12 1 *5D\n"),  # 12 ms after P: a poll
        (b"P 2 455 *56\n", b"S 2 1013000 452 -12 1 *5E\n"),  # 13 ms after P: the setpoint again
        (b"F 3 *55\n", b"S 3 1014000 452 -12 1 *58\n"),  # 1 ms after that P: a poll
        (b"EN 0 *1B\n", b"OK *04\n"),
        (b"F 4 *52\n", b"S 4 1100000 452 -12 0 *5A\n"),  # disabled: never a setpoint
    ]
    with ExpectedPort(script) as peer:
        usm = CoactUsm(peer, 115200, 0.3)
        assert usm.keepalive_s == pytest.approx(0.0125)
        usm.enable()
        usm.set_point(10.01)
        peer.sleep(0.012)
        usm.poll()
        peer.sleep(0.001)
        usm.poll()
        peer.sleep(0.001)
        usm.poll()
        usm.disable()
        peer.sleep(0.1)
        usm.poll()
        usm.close()


def test_a_resent_setpoint_the_board_refuses_as_disabled_becomes_a_poll_that_says_so():
    """The watchdog tripped before the poll: its resent P is refused (twice: an ERR is believed only
    when repeated), and the poll reports the board's state with an F instead of raising."""
    err4 = b"ERR 4 not enabled *41\n"
    script = OPEN + [
        (b"EN 1 *1A\n", b"OK *04\n"),
        (b"P 0 455 *54\n", b"S 0 1000000 450 -12 1 *5C\n"),
        (b"P 1 455 *55\n", err4),
        (b"P 2 455 *56\n", err4),
        (b"F 3 *55\n", b"S 3 1020000 452 -12 2 *5C\n"),
        (b"F 4 *52\n", b"S 4 1020000 452 -12 2 *5B\n"),  # no setpoint to resend any more
    ]
    with ExpectedPort(script) as peer:
        usm = CoactUsm(peer, 115200, 0.3)
        usm.enable()
        usm.set_point(10.01)
        peer.sleep(0.02)
        fb = usm.poll()
        assert fb.watchdog_tripped and not fb.enabled
        peer.sleep(0.02)
        usm.poll()
        usm._port.close()


def test_flags_decode_to_feedback():
    script = OPEN + [(b"F 0 *56\n", b"S 0 2001000 -90 3 14 *62\n")]
    assert encode_line("S 0 2001000 -90 3 14") == b"S 0 2001000 -90 3 14 *62\n"
    with ExpectedPort(script) as peer:
        usm = CoactUsm(peer, 115200, 0.3)
        fb = usm.poll()
        assert (fb.enabled, fb.watchdog_tripped, fb.slip, fb.encoder_fault) == (False, True, True, True)
        usm.close()


def test_sequence_numbers_wrap_after_65535():
    script = OPEN + [
        (b"P 65535 -91 *45\n", b"S 65535 2000000 -90 3 1 *57\n"),
        (b"F 0 *56\n", b"S 0 2001000 -90 3 3 *54\n"),
    ]
    with ExpectedPort(script) as peer:
        usm = CoactUsm(peer, 115200, 0.3)
        usm.next_seq = 65535
        assert usm.set_point(-2.0).usm_deg == pytest.approx(-1.98)
        fb = usm.poll()
        assert fb.watchdog_tripped and fb.enabled
        usm.close()


def test_a_late_reply_to_an_earlier_request_is_skipped():
    # F 0 is answered too late for its call (which then got F 1's answer): the next call skips it
    script = OPEN + [
        (b"F 0 *56\n", None),
        (b"F 1 *57\n", b"S 1 20 7 7 1 *71\n"),
        (b"F 2 *54\n", b"S 0 10 0 0 1 *73\n" + b"S 2 30 8 8 1 *73\n"),
    ]
    assert encode_line("S 0 10 0 0 1") == b"S 0 10 0 0 1 *73\n"
    assert encode_line("S 1 20 7 7 1") == b"S 1 20 7 7 1 *71\n" and encode_line("S 2 30 8 8 1") == b"S 2 30 8 8 1 *73\n"
    with ExpectedPort(script) as peer:
        usm = CoactUsm(peer, 115200, 0.3)
        assert usm.poll().usm_deg == pytest.approx(7 * 0.022)
        fb = usm.poll()
        assert fb.t_s == 30e-6 and fb.usm_deg == pytest.approx(8 * 0.022)
        usm.close()
    assert usm.stats.lost == 1


def test_a_lost_reply_is_retried_and_counted():
    script = OPEN + [(b"F 0 *56\n", None), (b"F 1 *57\n", b"S 1 1001000 451 -12 5 *59\n")]
    with ExpectedPort(script) as peer:
        usm = CoactUsm(peer, 115200, 0.3)
        t0 = peer.monotonic()
        fb = usm.poll()
        assert fb.usm_deg == pytest.approx(451 * 0.022)
        assert peer.monotonic() - t0 == pytest.approx(0.1)  # it waited one attempt's share of timeout_s (0.3 s / 3)
        usm.close()
    assert (usm.stats.sent, usm.stats.lost, usm.stats.corrupted) == (4, 1, 0)


def test_a_garbled_reply_is_retried_at_once_and_counted():
    script = OPEN + [
        (b"F 0 *56\n", b"S 0 1000000 450 -12 1 *5D\n"),  # checksum off by one
        (b"F 1 *57\n", b"ERR 1 checksum *79\n"),  # the board got our request garbled
        (b"F 2 *54\n", b"S 2 3 4 5 1 *42\n"),
    ]
    with ExpectedPort(script) as peer:
        usm = CoactUsm(peer, 115200, 0.3)
        t0 = peer.monotonic()
        assert usm.poll().usm_deg == pytest.approx(4 * 0.022)
        assert peer.monotonic() == t0  # no attempt waited out its share of the timeout
        usm.close()
    assert (usm.stats.sent, usm.stats.lost, usm.stats.corrupted) == (5, 0, 2)


def test_no_reply_is_a_device_error_after_three_attempts_within_the_timeout():
    script = OPEN + [(b"F 0 *56\n", None), (b"F 1 *57\n", None), (b"F 2 *54\n", None)]
    with ExpectedPort(script) as peer:
        usm = CoactUsm(peer, 115200, 0.06)
        t0 = peer.monotonic()
        with pytest.raises(DeviceError) as err:
            usm.poll()
        assert peer.monotonic() - t0 == pytest.approx(0.06)  # three attempts of 0.02 s each
        assert str(err.value) == f"the USM board on {peer.port} did not answer F within 0.06 s (3 attempts)"
        usm.close()
    assert usm.stats.lost == 3


def test_replies_that_all_come_back_garbled_are_not_called_no_answer():
    script = OPEN + [
        (b"F 0 *56\n", b"S 0 1000000 450 -12 1 *5D\n"),
        (b"F 1 *57\n", b"S 1 10\xff00 450 -12 1 *5C\n"),
        (b"F 2 *54\n", b"ERR 1 checksum *79\n"),
    ]
    with ExpectedPort(script) as peer:
        usm = CoactUsm(peer, 115200, 0.06)
        with pytest.raises(DeviceError) as err:
            usm.poll()
        assert str(err.value) == (
            f"the USM board on {peer.port} answered F with 3 garbled line(s) of 3 attempts within 0.06 s "
            "(bad checksum or framing): check the baud rate and the cable"
        )
        usm.close()


def test_a_setpoint_to_a_disabled_motor_is_refused_when_the_request_sent_again_is_refused_too():
    # an ERR carries no sequence number: the driver waits out the attempt for the real answer,
    # then asks again; refused again, it is the board's answer
    script = OPEN + [(b"P 0 455 *54\n", b"ERR 4 not enabled *41\n"), (b"P 1 455 *55\n", b"ERR 4 not enabled *41\n")]
    with ExpectedPort(script) as peer:
        usm = CoactUsm(peer, 115200, 0.3)
        t0 = peer.monotonic()
        with pytest.raises(DeviceError, match=r"refused P: the motor is not enabled \(ERR 4 not enabled\)$"):
            usm.set_point(10.01)
        assert peer.monotonic() - t0 == pytest.approx(0.1)  # one attempt's share of timeout_s
        usm.close()
    assert usm.stats.stale == 0


def test_a_late_err_meant_for_an_earlier_request_is_not_taken_for_en_0():
    # the board refused a setpoint while it was disabling; that ERR arrives after EN 0 went out,
    # just before EN 0's own OK: the motor is disabled, once, and the stale reply is counted
    script = OPEN + [
        (b"EN 1 *1A\n", b"OK *04\n"),
        (b"EN 0 *1B\n", [(0.0, b"ERR 4 not enabled *41\n"), (0.002, b"OK *04\n")]),
    ]
    with ExpectedPort(script) as peer:
        usm = CoactUsm(peer, 115200, 0.3)
        usm.enable()
        usm.disable()
        assert not usm.enabled
        usm.close()
    assert (usm.stats.sent, usm.stats.stale, usm.stats.lost) == (4, 1, 0)


def test_an_err_that_comes_alone_is_confirmed_before_it_is_believed():
    # EN 0's answer is lost after a stale ERR: asked again, the board says OK
    script = OPEN + [
        (b"EN 1 *1A\n", b"OK *04\n"),
        (b"EN 0 *1B\n", b"ERR 3 range *09\n"),
        (b"EN 0 *1B\n", b"OK *04\n"),
    ]
    with ExpectedPort(script) as peer:
        usm = CoactUsm(peer, 115200, 0.3)
        usm.enable()
        usm.disable()
        usm.close()
    assert (usm.stats.stale, usm.stats.lost) == (1, 1)


def test_closing_an_enabled_board_disables_the_motor():
    script = OPEN + [(b"EN 1 *1A\n", b"OK *04\n"), (b"EN 0 *1B\n", b"OK *04\n")]
    with ExpectedPort(script) as peer:
        usm = CoactUsm(peer, 115200, 0.3)
        usm.enable()
        usm.close()


def test_a_missing_port_and_a_vanished_port_are_one_sentence_device_errors(tmp_path):
    with pytest.raises(
        DeviceError, match=r"^USM board: cannot open /nonexistent/tty at 115200 baud \(\[Errno 2\] No such file"
    ):
        CoactUsm("/nonexistent/tty")
    peer = ExpectedPeer(OPEN)
    with peer:
        usm = CoactUsm(peer.port, 115200, PTY_TIMEOUT_S)
    # the peer closed its master: the port is gone
    assert not os.path.exists(peer.port)
    with pytest.raises(DeviceError, match=rf"^the USM board on {peer.port} is gone \((read|write) failed"):
        usm.poll()
    usm._port.close()


def test_baud_rate_limits_the_sample_rate():
    hz, per_tick = usm_max_sample_hz(115200, 0.022, 55.0)
    assert per_tick == 56  # "P 65535 -2500 *CS\n" (18) + "S 65535 4294967295 -2500 -2500 15 *CS\n" (38)
    assert hz == pytest.approx(115200 / 560)
    assert usm_max_sample_hz(921600, 0.022, 55.0)[0] > 1000
