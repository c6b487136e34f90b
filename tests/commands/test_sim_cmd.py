"""`coactbench sim serve` as a user meets it: two ptys, a rig file, events, Ctrl-C.

sim serve runs in real time, but nothing here hangs on its deadlines: the tests wait for what
it does (a file, a vanished port) with deadlines far beyond a busy machine's stalls.
"""

from __future__ import annotations

import os
import select
import signal
import subprocess
import sys
import time
from pathlib import Path

import pytest
import serial

from coactbench.cli import main
from coactbench.devices.serial.usm import decode_line, encode_line
from coactbench.rig import load_rig

REPO = Path(__file__).resolve().parents[2]


def start_serve(tmp_path: Path, *args: str) -> subprocess.Popen:
    return subprocess.Popen(
        [sys.executable, "-m", "coactbench.cli", "sim", "serve", *args],
        cwd=tmp_path,
        stdout=subprocess.PIPE,
        stderr=subprocess.PIPE,
        text=True,
    )


def wait_for_file(path: Path, proc: subprocess.Popen, timeout_s: float = 20.0) -> None:
    deadline = time.monotonic() + timeout_s
    while not path.exists():
        assert proc.poll() is None, proc.communicate()
        assert time.monotonic() < deadline, "sim serve wrote no rig file"
        time.sleep(0.05)


def ctrl_c(proc: subprocess.Popen) -> tuple[str, str]:
    """Stop a serving emulator as its user does (SIGINT); its (stdout, stderr). It is killed if it does not stop."""
    try:
        proc.send_signal(signal.SIGINT)
        return proc.communicate(timeout=10)
    finally:
        if proc.poll() is None:
            proc.kill()


def test_serve_writes_a_rig_file_on_its_ptys_and_stops_cleanly_on_ctrl_c(tmp_path):
    rig_path = tmp_path / "emulator-rig.yaml"
    proc = start_serve(tmp_path, "--write-rig", str(rig_path), "--protocol", str(REPO / "protocols" / "wall.yaml"))
    try:
        wait_for_file(rig_path, proc)
        rig = load_rig(rig_path).config
        usm_port, force_port = rig.connection.usm.port, rig.connection.force_sensor.port
        assert usm_port.startswith("/dev/pts/") and force_port.startswith("/dev/pts/")
        assert Path(usm_port).exists() and Path(force_port).exists()
        assert rig.connection.usm.baud == 921600
        # a handle on the emulator's USM pty, to see it hang up: after the emulator the path may name another
        # test's new pty already (the kernel reuses the numbers), so the path alone says nothing
        ours = os.open(usm_port, os.O_RDWR | os.O_NOCTTY | os.O_NONBLOCK)
        time.sleep(0.2)
    finally:
        out, err = ctrl_c(proc)
    assert proc.returncode == 0, err
    assert err == ""
    lines = out.splitlines()
    assert f"usm (coact-usm/1): {usm_port}" in lines and f"force_sensor (sri-m8128): {force_port}" in lines
    assert f"rig file: {rig_path}" in lines
    # the rig file is announced only after both ports answered the self-test
    assert next(i for i, line in enumerate(lines) if "self-test passed" in line) < lines.index(f"rig file: {rig_path}")
    assert (
        "serving (the hand plays 'wall-10deg' from each EN 1; scheduling normal (real-time priority not asked)); "
        "Ctrl-C to stop" in lines
    )
    assert lines[-1].startswith("stopped; the board received: ")
    try:
        assert _hung_up(ours)  # the ptys are gone with the emulator
    finally:
        os.close(ours)


def _hung_up(fd: int) -> bool:
    """Whether the other side of a pty we hold has closed (POLLHUP; a read cannot tell, as a raw-mode tty reads
    empty while silent). Its path says nothing: the kernel may give the number to another test's pty."""
    watch = select.poll()
    watch.register(fd, select.POLLIN)
    return any(events & (select.POLLHUP | select.POLLERR) for _, events in watch.poll(0))


def test_serve_prints_the_boards_events_and_stops_on_sigterm(tmp_path):
    rig_path = tmp_path / "r.yaml"
    proc = start_serve(tmp_path, "--write-rig", str(rig_path), "--disconnect-after", "0.2", "--disconnect-only", "usm")
    try:
        wait_for_file(rig_path, proc)
        usm_port = load_rig(rig_path).config.connection.usm.port
        ours = os.open(usm_port, os.O_RDWR | os.O_NOCTTY | os.O_NONBLOCK)  # to see it hang up (see above)
        with serial.Serial(usm_port, 921600, timeout=10) as port:  # the host's first words start the clock
            port.write(encode_line("ID?"))
            assert decode_line(port.read_until(b"\n")).startswith("ID coact-usm-emu ")
        deadline = time.monotonic() + 20
        while not _hung_up(ours):  # 0.2 s later, or later on a busy machine
            assert time.monotonic() < deadline, "the USM port never vanished"
            time.sleep(0.02)
        os.close(ours)
        proc.send_signal(signal.SIGTERM)
        out, err = proc.communicate(timeout=10)
    finally:
        if proc.poll() is None:
            proc.kill()
    assert proc.returncode == 0, err
    assert "faults armed: disconnect (usm) 0.2 s after the host connects" in out
    assert "usm: disconnected: " in out
    assert "force_sensor: disconnected" not in out


@pytest.mark.parametrize(
    "args, message",
    [
        (["--drop-rate", "2"], "error: --drop-rate: 2 is not a probability between 0 and 1"),
        (["--corrupt-rate", "-0.1"], "error: --corrupt-rate: -0.1 is not a probability between 0 and 1"),
        (["--latency-ms", "-5"], "error: --latency-ms: -5 must be a number of milliseconds >= 0"),
        (["--disconnect-after", "0"], "error: --disconnect-after: 0 s must be more than 0"),
        (["--disconnect-only", "motor"], "error: --disconnect-only: 'motor' is not usm or force_sensor"),
        (["--baud", "0"], "error: --baud: 0 must be a positive number of bits per second"),
    ],
)
def test_bad_fault_options_are_input_errors(args, message, capsys):
    assert main(["sim", "serve", *args]) == 2
    assert capsys.readouterr().err.strip() == message


def test_a_bad_protocol_or_rig_file_is_an_input_error(tmp_path, capsys):
    assert main(["sim", "serve", "--protocol", str(tmp_path / "missing.yaml")]) == 2
    assert "missing.yaml" in capsys.readouterr().err
    assert main(["sim", "serve", "--write-rig", str(tmp_path / "no" / "such" / "dir.yaml")]) == 2
    assert "is not a file in an existing folder" in capsys.readouterr().err


def test_serve_plays_a_campaigns_runs_and_refuses_a_protocol_beside_it(tmp_path, capsys):
    campaign = str(REPO / "calibrations" / "paper-usm.yaml")
    assert main(["sim", "serve", "--campaign", campaign, "--protocol", str(REPO / "protocols" / "wall.yaml")]) == 2
    assert (
        capsys.readouterr().err.strip() == "error: give --protocol or --campaign, not both: the hand plays one of them"
    )
    assert main(["sim", "serve", "--campaign", str(tmp_path / "missing.yaml")]) == 2
    assert "missing.yaml" in capsys.readouterr().err
    rig_path = tmp_path / "emulator-rig.yaml"
    proc = start_serve(tmp_path, "--write-rig", str(rig_path), "--campaign", campaign, "-q")
    wait_for_file(rig_path, proc)
    out, err = ctrl_c(proc)
    assert proc.returncode == 0, err
    assert any(
        line.startswith("serving (the hand plays the 15 runs of campaign 'paper-usm' in turn, one from each EN 1;")
        for line in out.splitlines()
    ), out
