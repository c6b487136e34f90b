"""The pty emulator, through the drivers and through raw bytes: the board, its watchdog, the faults."""

from __future__ import annotations

import os
import time

import pytest
import serial

from coactbench.devices.serial.emulator import Emulator, Faults
from coactbench.devices.serial.sri import SriM8128
from coactbench.devices.serial.usm import CoactUsm, decode_line, encode_line
from coactbench.errors import DeviceError
from coactbench.protocol import protocol_from_text
from coactbench.rig import load_rig


def ask(port: serial.Serial, line: bytes) -> bytes:
    port.write(line)
    return port.read_until(b"\n")


def test_the_drivers_identify_the_emulator_and_read_its_sensors(emulator):
    usm = CoactUsm(emulator.usm_port, 921600, 0.3)
    ident = usm.identify()
    assert (ident.model, ident.serial, ident.firmware) == ("coact-usm-emu", "EMU-0001", emulator.FIRMWARE)
    assert (usm.config.res_deg, usm.config.watchdog_ms) == (0.022, 50)
    fb = usm.poll()
    assert (fb.usm_deg, fb.link_deg, fb.enabled) == (0.0, 0.0, False)
    usm.close()
    force = SriM8128(emulator.force_port, 921600, 0.3)
    assert force.identify().firmware == emulator.SRI_FIRMWARE
    assert max(abs(v) for v in force.read_n()) < 0.1  # hands off: noise only
    force.close()


def test_setpoints_move_the_constraint_through_the_plant(emulator):
    usm = CoactUsm(emulator.usm_port, 921600, 0.3)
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


def test_the_watchdog_disables_the_motor_without_setpoints(emulator):
    usm = CoactUsm(emulator.usm_port, 921600, 0.3)
    usm.enable()
    usm.set_point(1.0)
    time.sleep(0.1)
    fb = usm.poll()
    assert fb.watchdog_tripped and not fb.enabled
    assert emulator.watchdog_trips == 1 and emulator.events("watchdog tripped")
    with pytest.raises(DeviceError, match="the motor is not enabled"):
        usm.set_point(1.0)
    usm.enable()  # EN 1 clears the flag
    fb = usm.set_point(1.0)
    assert fb.enabled and not fb.watchdog_tripped
    usm.close()  # enabled: closing disables
    assert emulator.received["EN 0"] == 1


def test_bad_requests_get_err_replies(emulator):
    with serial.Serial(emulator.usm_port, 921600, timeout=1) as port:
        assert ask(port, b"F 1 *00\n") == b"ERR 1 checksum *79\n"
        assert ask(port, encode_line("HELLO")) == encode_line("ERR 2 syntax")
        assert ask(port, encode_line("F x")) == encode_line("ERR 2 syntax")
        assert ask(port, encode_line("P 70000 0")) == encode_line("ERR 3 range")
        assert ask(port, encode_line("EN 2")) == encode_line("ERR 3 range")
        assert ask(port, encode_line("P 1 45")) == encode_line("ERR 4 not enabled")
        reply = decode_line(ask(port, encode_line("F 7")))
        assert reply.split()[0:2] == ["S", "7"] and reply.split()[-1] == "0"
    with serial.Serial(emulator.force_port, 921600, timeout=1) as port:
        assert ask(port, b"AT+DCKMD=XOR\r\n") == b"ACK+DCKMD=XOR$ERROR\r\n"
        assert ask(port, b"AT+NOPE=1\r\n") == b"ACK+NOPE=1$ERROR\r\n"
        port.write(b"AT+GOD\r\n")
        assert len(port.read(31)) == 31


def test_drivers_count_exactly_the_faults_the_emulator_injects(paper_config, make_emulator):
    emu = make_emulator(paper_config, corrupt_rate=0.05, drop_rate=0.05)
    usm = CoactUsm(emu.usm_port, 921600, 0.15)
    for _ in range(300):
        usm.poll()
    assert usm.stats.corrupted == emu.counts["usm_corrupted"] > 0
    assert usm.stats.lost == emu.counts["usm_dropped"] > 0
    usm.close()
    force = SriM8128(emu.force_port, 921600, 0.15)
    force.start(500)
    t_end = time.monotonic() + 0.6
    while time.monotonic() < t_end:
        force.read_n()
        time.sleep(0.002)
    force.stop()
    force.close()
    print(f"\n300 polls: usm {usm.stats}; 0.6 s stream: force {force.stats}; emulator {dict(emu.counts)}")
    assert force.stats.corrupted == emu.counts["force_sensor_corrupted"] > 0
    assert force.stats.lost == emu.counts["force_sensor_dropped"] + emu.counts["force_sensor_corrupted"]


def test_reply_latency(paper_config, make_emulator):
    emu = make_emulator(paper_config, latency_s=0.02)
    usm = CoactUsm(emu.usm_port, 921600, 0.2)
    t0 = time.monotonic()
    usm.poll()
    assert 0.02 <= time.monotonic() - t0 < 0.06
    assert usm.stats.lost == 0
    usm.close()


def test_a_disconnect_closes_the_ports_and_the_watchdog_stops_the_motor(emulator):
    usm = CoactUsm(emulator.usm_port, 921600, 0.3)
    usm.enable()
    usm.set_point(0.5)
    emulator.disconnect()
    assert emulator.wait_for(lambda: not os.path.exists(emulator.usm_port), 1.0)
    assert not os.path.exists(emulator.force_port)
    with pytest.raises(DeviceError, match=rf"^the USM board on {emulator.usm_port} is gone"):
        usm.set_point(0.5)
    assert emulator.wait_for(lambda: emulator.watchdog_trips == 1, 1.0)
    assert not emulator.saw_disable
    usm.close()


def test_disconnect_after_counts_from_the_hosts_first_words(paper_config, make_emulator):
    emu = make_emulator(paper_config, disconnect_after_s=0.3, disconnect="force_sensor")
    time.sleep(0.4)
    assert os.path.exists(emu.force_port)  # nobody talked yet
    usm = CoactUsm(emu.usm_port, 921600, 0.3)
    t0 = time.monotonic()
    assert emu.wait_for(lambda: not os.path.exists(emu.force_port), 1.0)
    assert 0.25 < time.monotonic() - t0 < 0.5
    usm.poll()  # the USM board stays
    usm.close()


def test_write_rig_points_the_rig_at_the_ptys(emulator, tmp_path):
    path = emulator.write_rig(tmp_path / "rig.yaml")
    rig = load_rig(path).config
    assert (rig.connection.usm.port, rig.connection.usm.baud) == (emulator.usm_port, 921600)
    assert (rig.connection.force_sensor.port, rig.connection.force_sensor.protocol) == (emulator.force_port, "sri-m8128")
    original = load_rig().config.model_dump()
    assert {k: v for k, v in rig.model_dump().items() if k != "connection"} == {
        k: v for k, v in original.items() if k != "connection"}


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
    usm = CoactUsm(emu.usm_port, 921600, 0.3)
    time.sleep(0.3)
    assert usm.poll().link_deg == 0.0  # the operator waits for the motor
    usm.enable()
    t_end = time.monotonic() + 0.5
    while time.monotonic() < t_end:
        fb = usm.set_point(usm.last.link_deg if usm.last else 0.0)
        time.sleep(0.01)
    # the hand approaches at 4 deg/s after settle_s (0.1 s): ~1.6 deg after 0.5 s, the constraint following
    assert fb.link_deg == pytest.approx(1.6, abs=0.25)
    assert fb.usm_deg == pytest.approx(fb.link_deg, abs=0.5)
    assert emu.takes == 1 and emu.events("take 1 of the operator script")
    usm.close()


def test_faults_are_checked():
    with pytest.raises(ValueError, match=r"--drop-rate: 1.5 is not a probability between 0 and 1"):
        Emulator(load_rig().config, faults=Faults(drop_rate=1.5))
    assert Faults(disconnect_after_s=0, disconnect="motor").problems() == [
        "--disconnect-after: 0 s must be more than 0", "--disconnect-only: 'motor' is not usm or force_sensor"]
