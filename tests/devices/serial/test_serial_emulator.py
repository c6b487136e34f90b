"""The pty emulator, through the drivers and through raw bytes: the board, its watchdog, the faults.

The emulator serves in real time, so every test here gives the host margins no stall of a busy
machine comes near (helpers.py): a generous watchdog and driver timeouts of a second. The tests
about a deadline (the watchdog, the reply latency, the disconnect timer) are marked `realtime`:
they assert what the board does and bounds that a slow machine can only move the safe way.
"""

from __future__ import annotations

import os
import re
import time

import pytest
import serial

from coactbench.devices.serial.emulator import Emulator, Faults
from coactbench.devices.serial.sri import SriM8128
from coactbench.devices.serial.usm import CoactUsm, decode_line, encode_line
from coactbench.errors import DeviceError
from coactbench.protocol import protocol_from_text
from coactbench.rig import load_rig

from .helpers import TEST_TIMEOUT_S, TEST_WATCHDOG_MS, TWO_GRIPS, write_practice_campaign

WATCHDOG_UNDER_TEST_MS = 200.0  # short enough to wait for, long enough that the host's next P is in time


def ask(port: serial.Serial, line: bytes) -> bytes:
    port.write(line)
    return port.read_until(b"\n")


def test_the_drivers_identify_the_emulator_and_read_its_sensors(emulator):
    usm = CoactUsm(emulator.usm_port, 921600, TEST_TIMEOUT_S)
    ident = usm.identify()
    assert (ident.model, ident.serial, ident.firmware) == ("coact-usm-emu", "EMU-0001", emulator.FIRMWARE)
    assert (usm.config.res_deg, usm.config.watchdog_ms) == (0.022, TEST_WATCHDOG_MS)
    fb = usm.poll()
    assert (fb.usm_deg, fb.link_deg, fb.enabled) == (0.0, 0.0, False)
    usm.close()
    force = SriM8128(emulator.force_port, 921600, TEST_TIMEOUT_S)
    assert force.identify().firmware == emulator.SRI_FIRMWARE
    assert max(abs(v) for v in force.read_n()) < 0.1  # hands off: noise only
    force.close()


def test_the_board_time_is_when_the_world_was_read(emulator):
    """The S reply's t_us is the time of the state it reports: the world's, whole 1 ms steps, never
    after the moment the reply was asked for (decision 0021)."""
    usm = CoactUsm(emulator.usm_port, 921600, TEST_TIMEOUT_S)
    try:
        times = []
        for _ in range(20):
            asked = time.perf_counter() - emulator.t0
            times.append((asked, usm.poll().t_s))
            time.sleep(0.0013)
    finally:
        usm.close()
    for asked, board in times:
        assert board * 1000 == pytest.approx(round(board * 1000), abs=1e-3)
        assert board <= time.perf_counter() - emulator.t0 and board > asked - 0.0015
    assert [b for _, b in times] == sorted(b for _, b in times)


def test_setpoints_move_the_constraint_through_the_plant(emulator):
    usm = CoactUsm(emulator.usm_port, 921600, TEST_TIMEOUT_S)
    usm.zero()
    usm.enable()
    t_end = time.monotonic() + 0.4
    while time.monotonic() < t_end:
        fb = usm.set_point(2.0)
        time.sleep(0.01)
    # the driver's DC gain is 0.9587: a 2 deg setpoint settles at 1.92 deg, within a count
    assert fb.usm_deg == pytest.approx(2.0 * 0.9587, abs=0.03)
    assert fb.enabled and not fb.watchdog_tripped
    usm.disable()
    usm.close()
    assert emulator.saw_disable


def no_p_for_ms(event) -> int:
    """How long the board had gone without a P when its watchdog tripped (from the trip's event)."""
    return int(re.search(r"no P for (\d+) ms", event.message).group(1))


def enable_and_set_point(emu: Emulator, usm: CoactUsm, setpoint_deg: float, tries: int = 5):
    """EN 1 then a P: the P must beat the watchdog, which a stalled host may miss. Each miss must be
    the board's correct answer to a late host (a trip logged more than watchdog_ms after the last
    P or EN 1); then it is tried again. A refused P without such a trip is a bug."""
    for _ in range(tries):
        trips = emu.watchdog_trips
        usm.enable()
        try:
            return usm.set_point(setpoint_deg)
        except DeviceError as exc:
            if "not enabled" not in str(exc) or emu.watchdog_trips != trips + 1:
                raise
            assert no_p_for_ms(emu.events("watchdog tripped")[-1]) >= emu.watchdog_s * 1000 - 1
    pytest.fail(f"the host never sent its P within the {emu.watchdog_s * 1000:g} ms watchdog in {tries} tries")


@pytest.mark.realtime
def test_the_watchdog_disables_the_motor_without_setpoints(paper_config, make_emulator):
    emu = make_emulator(paper_config, watchdog_ms=WATCHDOG_UNDER_TEST_MS)
    usm = CoactUsm(emu.usm_port, 921600, TEST_TIMEOUT_S)
    enable_and_set_point(emu, usm, 1.0)
    trips = emu.watchdog_trips  # 0, unless a stalled host already saw a trip above
    # no more P: the board disables the motor once the watchdog's time has gone by (however late it looks)
    assert emu.wait_for(lambda: emu.watchdog_trips == trips + 1, 10.0)
    assert no_p_for_ms(emu.events("watchdog tripped")[-1]) >= WATCHDOG_UNDER_TEST_MS - 1
    fb = usm.poll()
    assert fb.watchdog_tripped and not fb.enabled
    with pytest.raises(DeviceError, match="the motor is not enabled"):
        usm.set_point(1.0)
    fb = enable_and_set_point(emu, usm, 1.0)  # EN 1 clears the flag
    assert fb.enabled and not fb.watchdog_tripped
    usm.close()  # enabled: closing disables
    assert emu.received["EN 0"] == 1


def test_the_watchdog_is_what_cfg_says_and_the_built_in_one_is_50_ms(paper_config):
    assert Emulator(paper_config).watchdog_s == 0.05  # as the real board
    with Emulator(paper_config, watchdog_ms=WATCHDOG_UNDER_TEST_MS) as emu:
        usm = CoactUsm(emu.usm_port, 921600, TEST_TIMEOUT_S)
        assert usm.config.watchdog_ms == WATCHDOG_UNDER_TEST_MS
        usm.close()


def test_bad_requests_get_err_replies(emulator):
    with serial.Serial(emulator.usm_port, 921600, timeout=5) as port:
        assert ask(port, b"F 1 *00\n") == b"ERR 1 checksum *79\n"
        assert ask(port, encode_line("HELLO")) == encode_line("ERR 2 syntax")
        assert ask(port, encode_line("F x")) == encode_line("ERR 2 syntax")
        assert ask(port, encode_line("P 70000 0")) == encode_line("ERR 3 range")
        assert ask(port, encode_line("EN 2")) == encode_line("ERR 3 range")
        assert ask(port, encode_line("P 1 45")) == encode_line("ERR 4 not enabled")
        reply = decode_line(ask(port, encode_line("F 7")))
        assert reply.split()[0:2] == ["S", "7"] and reply.split()[-1] == "0"
    with serial.Serial(emulator.force_port, 921600, timeout=5) as port:
        assert ask(port, b"AT+DCKMD=XOR\r\n") == b"ACK+DCKMD=XOR$ERROR\r\n"
        assert ask(port, b"AT+NOPE=1\r\n") == b"ACK+NOPE=1$ERROR\r\n"
        port.write(b"AT+GOD\r\n")
        assert len(port.read(31)) == 31


def test_drivers_count_exactly_the_faults_the_emulator_injects(paper_config, make_emulator):
    emu = make_emulator(paper_config, corrupt_rate=0.05, drop_rate=0.05)
    # exact counts need every reply that is sent to arrive within its attempt's share of the
    # timeout (else the host counts it lost too): 0.4 s, far beyond a busy machine's stalls;
    # each dropped reply costs that wait, so 150 polls (about 7 drops)
    usm = CoactUsm(emu.usm_port, 921600, 1.2)
    for _ in range(150):
        usm.poll()
    assert usm.stats.corrupted == emu.counts["usm_corrupted"] > 0
    assert usm.stats.lost == emu.counts["usm_dropped"] > 0
    usm.close()
    force = SriM8128(emu.force_port, 921600, TEST_TIMEOUT_S)
    packages = []  # the package number of every valid frame the host parses
    feed = force.parser.feed
    force.parser.feed = lambda data: [packages.append(f.package) or f for f in feed(data)]
    first = emu.counts["frames"]  # the emulator numbers its frames from 0: the stream's first package
    force.start(500)
    t_end = time.monotonic() + 0.6
    while time.monotonic() < t_end:
        force.read_n()
        time.sleep(0.002)
    force.stop()
    force.close()
    after_last = emu.counts["frames"]  # the stream stopped before its answer came
    print(f"\n150 polls: usm {usm.stats}; 0.6 s stream: force {force.stats}; emulator {dict(emu.counts)}")
    assert force.stats.corrupted == emu.counts["force_sensor_corrupted"] > 0
    # a lost frame shows as a gap in the package numbers, except before the first valid frame (a
    # new stream has no gap to its first frame) and after the last one (nothing follows)
    unseen = (packages[0] - first) + (after_last - 1 - packages[-1])
    assert force.stats.lost == emu.counts["force_sensor_dropped"] + emu.counts["force_sensor_corrupted"] - unseen > 0


@pytest.mark.realtime
def test_reply_latency(paper_config, make_emulator):
    emu = make_emulator(paper_config, latency_s=0.02)
    usm = CoactUsm(emu.usm_port, 921600, TEST_TIMEOUT_S)
    for _ in range(3):
        t0 = time.monotonic()
        usm.poll()
        assert time.monotonic() - t0 >= 0.02  # never sooner (a busy machine only makes it later)
    assert usm.stats.lost == 0 and usm.stats.sent == 3 + 2  # ID?, CFG?, then each poll answered at once
    usm.close()


@pytest.mark.realtime
def test_a_disconnect_closes_the_ports_and_the_watchdog_stops_the_motor(paper_config, make_emulator):
    emu = make_emulator(paper_config, watchdog_ms=WATCHDOG_UNDER_TEST_MS)
    usm = CoactUsm(emu.usm_port, 921600, TEST_TIMEOUT_S)
    enable_and_set_point(emu, usm, 0.5)
    trips = emu.watchdog_trips
    emu.disconnect()
    assert emu.wait_for(lambda: not os.path.exists(emu.usm_port), 10.0)
    assert not os.path.exists(emu.force_port)
    with pytest.raises(DeviceError, match=rf"^the USM board on {emu.usm_port} is gone"):
        usm.set_point(0.5)
    assert emu.wait_for(lambda: emu.watchdog_trips == trips + 1, 10.0)
    assert not emu.saw_disable
    usm.close()


@pytest.mark.realtime
def test_disconnect_after_counts_from_the_hosts_first_words(paper_config, make_emulator):
    emu = make_emulator(paper_config, disconnect_after_s=0.3, disconnect="force_sensor")
    time.sleep(0.4)
    assert os.path.exists(emu.force_port)  # nobody talked yet
    before_first_words = time.perf_counter() - emu.t0  # on the emulator's clock
    usm = CoactUsm(emu.usm_port, 921600, TEST_TIMEOUT_S)
    assert emu.wait_for(lambda: not os.path.exists(emu.force_port), 10.0)
    (gone,) = emu.events("disconnected")
    assert gone.device == "force_sensor"
    assert gone.t_s >= before_first_words + 0.3  # never sooner (a busy machine only makes it later)
    usm.poll()  # the USM board stays
    usm.close()


def test_write_rig_points_the_rig_at_the_ptys(emulator, tmp_path):
    path = emulator.write_rig(tmp_path / "rig.yaml")
    rig = load_rig(path).config
    assert (rig.connection.usm.port, rig.connection.usm.baud) == (emulator.usm_port, 921600)
    assert (rig.connection.force_sensor.port, rig.connection.force_sensor.protocol) == (
        emulator.force_port,
        "sri-m8128",
    )
    original = load_rig("paper-usm-linear").config.model_dump()
    assert {k: v for k, v in rig.model_dump().items() if k != "connection"} == {
        k: v for k, v in original.items() if k != "connection"
    }


WALL = """\
kind: virtual_wall
name: wall-take
command_hz: 100
sample_hz: 200
settle_s: 0.1
operator: {approach_speed_deg_s: 4, force_ramp_n_per_s: 5, max_force_n: 6, hold_s: 0.2}
wall_deg: 10
"""


def test_each_enable_starts_a_take_of_the_operator_script(paper_config, make_emulator):
    wall = protocol_from_text(WALL, paper_config).model
    emu = make_emulator(paper_config, wall)
    usm = CoactUsm(emu.usm_port, 921600, TEST_TIMEOUT_S)
    time.sleep(0.3)
    assert usm.poll().link_deg == 0.0  # the operator waits for the motor
    usm.enable()
    t_end = time.monotonic() + 0.5
    while time.monotonic() < t_end:
        fb = usm.set_point(usm.last.link_deg if usm.last else 0.0)
        time.sleep(0.01)
    # the hand approaches at 4 deg/s after settle_s (0.1 s), the constraint following: on the
    # board's clock (the feedback's time, from the take's start), however late the host looked
    (take,) = emu.events("take 1 of the operator script")
    assert fb.link_deg == pytest.approx(4.0 * (fb.t_s - take.t_s - 0.1), abs=0.25)
    assert fb.usm_deg == pytest.approx(fb.link_deg, abs=0.5)
    assert emu.takes == 1
    usm.close()


def three_takes(emu: Emulator) -> list:
    """The emulator's hand at each of three takes (EN 1, then EN 0)."""
    usm = CoactUsm(emu.usm_port, 921600, TEST_TIMEOUT_S)
    hands = []
    for _ in range(3):
        usm.enable()
        hands.append(emu.world.hand)
        usm.disable()
    usm.close()
    return hands


def test_a_sweeps_points_are_played_one_from_each_enable(paper_config, make_emulator):
    """Over serial a z_width grid runs its points one after the other, each from its own EN 1: the emulator's hand
    plays point k at the k-th take (its grip), then the first again, and its log says which."""
    emu = make_emulator(paper_config, protocol_from_text(TWO_GRIPS, paper_config).model)
    assert [hand.mass_kg for hand in three_takes(emu)] == [0.1, 0.3, 0.1]  # light, firm, light
    assert [e.message for e in emu.events("EN 1")] == [
        "EN 1: motor enabled (take 1 of the operator script: point 1 of 2, p000_K0p5_B3_light)",
        "EN 1: motor enabled (take 2 of the operator script: point 2 of 2, p001_K0p5_B3_firm)",
        "EN 1: motor enabled (take 3 of the operator script: point 1 of 2, p000_K0p5_B3_light)",
    ]


def test_a_campaigns_runs_are_played_one_from_each_enable(paper_config, make_emulator, tmp_path):
    """`sim serve --campaign`: `calibrate --device serial` enables the motor once a run, so the k-th take plays the
    k-th planned run's protocol: the step with the link off the hand, the wall pressed by it."""
    from coactbench.calibration.campaign import load_campaign

    emu = make_emulator(
        paper_config, load_campaign(write_practice_campaign(tmp_path), paper_config).hands(paper_config)
    )
    assert [hand.link_attached for hand in three_takes(emu)] == [False, False, True]
    assert [e.message.split("script: ")[1] for e in emu.events("EN 1")] == [
        "run 1 of 3, 01-step-short-r1.h5)",
        "run 2 of 3, 01-step-short-r2.h5)",
        "run 3 of 3, 02-wall-short-r1.h5)",
    ]


def test_faults_are_checked():
    with pytest.raises(ValueError, match=r"--drop-rate: 1.5 is not a probability between 0 and 1"):
        Emulator(load_rig().config, faults=Faults(drop_rate=1.5))
    assert Faults(disconnect_after_s=0, disconnect="motor").problems() == [
        "--disconnect-after: 0 s must be more than 0",
        "--disconnect-only: 'motor' is not usm or force_sensor",
    ]
