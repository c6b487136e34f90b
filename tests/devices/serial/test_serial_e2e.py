"""End to end: `coactbench run --device serial` (a subprocess) against the emulator on real ptys.

The emulator runs in this process (a thread), so the tests can see what the board received;
the run is a separate process, as a user's would be. Runs take real time, so the protocols
are short, and they sample at 200 Hz: 1000 Hz works over the ptys on an idle machine (see
benchmarks/bench_serial_timing.py), not when other test suites share the two cores.

The runs are marked `realtime`. None of them is about the 50 ms deadlines of the real board
(its watchdog, and the loop-overrun limit the serial rig takes from it; the host's 50 ms
timeout): a stall of a busy machine must not fail them. So the emulated board has a
watchdog of TEST_WATCHDOG_MS and the rig files a timeout_s of TEST_TIMEOUT_S (helpers.py),
and what they assert about time (how many samples a run kept before a port vanished) are
bounds a slow machine cannot cross.
"""

from __future__ import annotations

import contextlib
import os
import re
import signal
import subprocess
import sys
from pathlib import Path

import numpy as np
import pytest
import yaml

from coactbench.devices.sim.devices import build_sim_rig
from coactbench.kinds import make_hand
from coactbench.protocol import load_protocol
from coactbench.rig import load_rig
from coactbench.runner import run_protocol
from coactbench.storage import read_run

from .helpers import TEST_TIMEOUT_S, TEST_WATCHDOG_MS, TWO_GRIPS, write_practice_campaign, write_test_rig

REPO = Path(__file__).resolve().parents[3]

WALL_SHORT = """\
kind: virtual_wall
name: wall-short
description: A short wall at +4 deg, pushed to 6 N so the USM slips at ~4 N.
command_hz: 100
sample_hz: 200
settle_s: 0.1
operator:
  approach_speed_deg_s: 3
  force_ramp_n_per_s: 5
  max_force_n: 6
  hold_s: 0.2
wall_deg: 4
side: positive
virtual_stiffness_n_per_mm: null
"""

STEP_SHORT = """\
kind: step
name: step-short
command_hz: 100
sample_hz: 200
settle_s: 0.1
amplitudes_deg: [1, 4]
hold_s: {hold_s}
return_to_zero: true
"""

FREE_SHORT = """\
kind: free_space
name: free-short
command_hz: 100
sample_hz: 200
settle_s: 0.1
duration_s: {duration_s}
operator: {{max_freq_hz: 0.5, amplitude_deg: 10, max_speed_rpm: 10}}
"""


def coactbench(*args: str, cwd: Path, timeout: float = 60.0) -> subprocess.CompletedProcess:
    return subprocess.run(
        [sys.executable, "-m", "coactbench.cli", *args], cwd=cwd, capture_output=True, text=True, timeout=timeout
    )


def serve(
    make_emulator,
    tmp_path: Path,
    protocol_path: Path,
    watchdog_ms: float = TEST_WATCHDOG_MS,
    timeout_s: float = TEST_TIMEOUT_S,
    **faults,
):
    """An emulator whose hand plays the protocol, and the rig file pointing at it."""
    rig = load_rig("paper-usm-linear")
    emu = make_emulator(rig.config, load_protocol(protocol_path, rig.config).model, watchdog_ms=watchdog_ms, **faults)
    rig_path = write_test_rig(emu, tmp_path / "emulator-rig.yaml", timeout_s=timeout_s)
    return emu, rig_path


def run_serial(tmp_path: Path, protocol_path: Path, rig_path: Path, name: str = "serial.h5", timeout: float = 60.0):
    out = tmp_path / name
    proc = coactbench(
        "run",
        str(protocol_path),
        "--rig",
        str(rig_path),
        "--device",
        "serial",
        "-o",
        str(out),
        "-q",
        cwd=tmp_path,
        timeout=timeout,
    )
    return proc, out


def run_sim(tmp_path: Path, protocol_path: Path):
    rig = load_rig("paper-usm-linear")  # the emulator's rig (serve)
    loaded = load_protocol(protocol_path, rig.config)
    path = tmp_path / "sim.h5"
    seed = rig.config.sim.seed
    run_protocol(
        loaded, rig, build_sim_rig(rig.config, make_hand(loaded.model, rig.config, seed), seed), path, seed=seed
    )
    return read_run(path)


def lateness_ms(run) -> tuple[float, float, float]:
    ms = run.samples["tick_late"] * 1000
    return float(np.percentile(ms, 50)), float(np.percentile(ms, 99)), float(ms.max())


def report(name: str, run, emu) -> None:
    p50, p99, mx = lateness_ms(run)
    links = {k: v for k, v in run.attrs.items() if k.startswith("link_")}
    print(
        f"\n{name}: {run.n} samples, status {run.status}, lateness p50 {p50:.2f} / p99 {p99:.2f} / max {mx:.2f} ms; "
        f"{links}; emulator {dict(emu.counts)}"
    )


def step_finals(run, protocol) -> list[float]:
    """The constraint's mean over the last 50 ms of each step's hold."""
    t, c = run.samples["t"], run.samples["constraint"]
    out = []
    for k, _ in enumerate(protocol.amplitudes_deg):
        end = protocol.settle_s + k * 2 * protocol.hold_s + protocol.hold_s
        sel = (t >= end - 0.05) & (t < end - 0.002)
        out.append(float(c[sel].mean()))
    return out


@pytest.mark.realtime
def test_step_protocol_matches_the_simulated_rig(make_emulator, tmp_path):
    protocol_path = tmp_path / "step.yaml"
    text = (REPO / "protocols" / "step.yaml").read_text()
    protocol_path.write_text(re.sub(r"(?m)^sample_hz: 1000\b", "sample_hz: 200", text))
    emu, rig_path = serve(make_emulator, tmp_path, protocol_path)
    proc, out = run_serial(tmp_path, protocol_path, rig_path)
    assert proc.returncode == 0, proc.stderr
    serial = read_run(out)
    report("protocols/step.yaml at 200 Hz", serial, emu)
    assert serial.status == "complete" and serial.attrs["device"] == "serial"
    assert serial.n == 640
    sim = run_sim(tmp_path, protocol_path)
    p = load_protocol(protocol_path, load_rig("paper-usm-linear").config).model
    got, want = step_finals(serial, p), step_finals(sim, p)
    print("final constraint per step, serial vs sim:", [f"{g:.3f}/{w:.3f}" for g, w in zip(got, want)])
    for g, w in zip(got, want):
        assert g == pytest.approx(w, rel=0.10)
    # the devices' identities are in /rig, the link statistics in the root attributes and the events
    rig_doc = yaml.safe_load(serial.rig_yaml)
    assert {(d["role"], d["model"], d["firmware"]) for d in rig_doc["devices"]} == {
        ("usm", "coact-usm-emu", emu.FIRMWARE),
        ("force_sensor", "SRI M8128 + SRI M3701", emu.SRI_FIRMWARE),
    }
    assert rig_doc["connection"]["usm"]["port"] == emu.usm_port
    assert serial.attrs["link_usm_sent"] >= 640
    # no faults injected: nothing garbled, nothing lost (a reply later than its attempt's share of
    # timeout_s would count as lost: a third of a second here)
    assert serial.attrs["link_usm_lost"] == 0
    assert serial.attrs["link_usm_corrupted"] == 0 and serial.attrs["link_force_sensor_corrupted"] == 0
    assert len([e for e in serial.events if e.code == "link_stats"]) == 2
    assert serial.attrs["link_usm_sent"] > 0 and serial.attrs["link_force_sensor_sent"] > 0
    assert emu.saw_disable and emu.watchdog_trips == 0
    assert emu.received["P"] >= 320 and emu.received["F"] >= 320
    # the devices' own clocks beside each sample (decision 0021): the board's time of each reply,
    # never going back and whole milliseconds of the emulator's world, and the force frame taken
    board_t, frames = serial.samples["usm_board_t"], serial.samples["force_frame"]
    assert serial.units["usm_board_t"] == "s" and serial.units["force_frame"] == "frames"
    assert np.all(np.diff(board_t) >= 0) and np.all(np.diff(frames) >= 0) and frames[0] >= 0
    assert np.allclose(np.round((board_t - board_t[0]) * 1000), (board_t - board_t[0]) * 1000, atol=1e-3)
    # a tick's reading is taken after the tick (never before), on the board's clock as on the run's
    lead_s = board_t - serial.samples["t"]
    assert np.percentile(lead_s - lead_s.min(), 50) < 0.002
    # the stream runs at sample_hz: about as many frames went by as ticks (some read twice or skipped)
    assert frames[-1] - frames[0] == pytest.approx(serial.n, rel=0.2)
    # the simulated rig records no device clock: its readings are taken at their ticks
    assert "usm_board_t" not in sim.samples and "force_frame" not in sim.samples


@pytest.mark.realtime
def test_wall_over_the_emulator_slips_like_the_simulated_rig(make_emulator, tmp_path):
    protocol_path = tmp_path / "wall-short.yaml"
    protocol_path.write_text(WALL_SHORT)
    emu, rig_path = serve(make_emulator, tmp_path, protocol_path)
    proc, out = run_serial(tmp_path, protocol_path, rig_path)
    assert proc.returncode == 0, proc.stderr
    serial, sim = read_run(out), run_sim(tmp_path, protocol_path)
    report("wall-short at 200 Hz", serial, emu)
    assert serial.status == "complete"

    def slip_force(run) -> float:
        slips = [e for e in run.events if e.code == "slip"]
        assert slips, [e.message for e in run.events]
        return slips[0].values["force_n"]

    print(f"slip at {slip_force(serial):.2f} N over serial, {slip_force(sim):.2f} N on the simulated rig")
    assert slip_force(serial) == pytest.approx(slip_force(sim), abs=0.5)
    assert float(serial.samples["link"].max()) == pytest.approx(float(sim.samples["link"].max()), rel=0.10)
    assert any(e.code == "placement" for e in serial.events)
    assert emu.saw_disable


@pytest.mark.realtime
def test_repeated_wall_runs_against_one_emulator_measure_the_wall_or_refuse_with_the_tare(make_emulator, tmp_path):
    """The emulator keeps its world between runs: the second run's zero is taken where the first left it. It must
    either measure the same wall or refuse at the tare, never give a wrong stiffness quietly."""
    from coactbench.analyze import analyze_run

    protocol_path = tmp_path / "wall-short.yaml"
    protocol_path.write_text(WALL_SHORT)
    _emu, rig_path = serve(make_emulator, tmp_path, protocol_path)
    bounds = []
    for k in range(3):
        proc, out = run_serial(tmp_path, protocol_path, rig_path, name=f"wall-{k}.h5")
        run = read_run(out)
        if proc.returncode != 0:
            assert "tare refused" in proc.stderr and run.n == 0, proc.stderr
            continue
        assert abs(run.attrs["tare_mean_n"][2]) < 0.1, run.attrs["tare_mean_n"]
        bounds.append(analyze_run(run).results["stiffness_resolution_bound_n_per_mm"].value)
    sim = analyze_run(run_sim(tmp_path, protocol_path)).results["stiffness_resolution_bound_n_per_mm"].value
    assert bounds, "every run was refused"
    for bound in bounds:
        assert bound == pytest.approx(sim, rel=0.15), (bounds, sim)


def test_one_percent_corrupted_and_dropped_lines_and_frames_are_counted(make_emulator, tmp_path):
    protocol_path = tmp_path / "free-short.yaml"
    protocol_path.write_text(FREE_SHORT.format(duration_s=4))
    # every dropped USM reply holds the loop for an attempt's share of timeout_s (about 8 of them):
    # 0.2 s, still beyond a busy machine's stalls (a reply that late would count as lost too); the
    # loop catches up after each, and the overrun limit (the watchdog) leaves room for several in a row
    emu, rig_path = serve(
        make_emulator, tmp_path, protocol_path, watchdog_ms=10_000, timeout_s=0.6, corrupt_rate=0.01, drop_rate=0.01
    )
    proc, out = run_serial(tmp_path, protocol_path, rig_path)
    assert proc.returncode == 0, proc.stderr
    run = read_run(out)
    report("free-short, 1 % corrupted + 1 % dropped", run, emu)
    assert run.status == "complete" and run.n == run_sim(tmp_path, protocol_path).n  # every tick of the schedule
    a = run.attrs
    assert a["link_usm_corrupted"] > 0 and a["link_usm_lost"] > 0
    assert a["link_force_sensor_corrupted"] > 0 and a["link_force_sensor_lost"] > 0 and a["link_force_sensor_gaps"] > 0
    # what the host counted is what the emulator did (give or take replies in flight at the end)
    assert abs(a["link_usm_corrupted"] - emu.counts["usm_corrupted"]) <= 2
    assert abs(a["link_usm_lost"] - emu.counts["usm_dropped"]) <= 2
    assert abs(a["link_force_sensor_corrupted"] - emu.counts["force_sensor_corrupted"]) <= 2
    assert (
        abs(a["link_force_sensor_lost"] - emu.counts["force_sensor_dropped"] - emu.counts["force_sensor_corrupted"])
        <= 2
    )
    assert emu.saw_disable


@pytest.mark.realtime
def test_disconnect_after_5_s_fails_the_run_and_keeps_the_samples(make_emulator, tmp_path):
    protocol_path = tmp_path / "free-8s.yaml"
    protocol_path.write_text(FREE_SHORT.format(duration_s=8))
    emu, rig_path = serve(make_emulator, tmp_path, protocol_path, disconnect_after_s=5.0)
    proc, out = run_serial(tmp_path, protocol_path, rig_path)
    assert proc.returncode == 1
    assert "Traceback" not in proc.stderr
    lines = proc.stderr.strip().splitlines()
    # both ports vanish at once: the tick's USM exchange notices first (or, rarely, its force read)
    assert len(lines) == 1 and re.match(
        r"error: run failed: device fault: the (USM board|force sensor) on /dev/pts/\d+ "
        r"is gone \((read|write) failed: .*\); samples kept in ",
        lines[0],
    ), proc.stderr
    run = read_run(out)
    report("disconnect after 5 s", run, emu)
    assert run.status == "failed" and "is gone" in run.attrs["status_reason"]
    # the samples up to the fault are kept: the run's clock started at its EN 1, the ports vanished
    # 5 s after the host opened them; a busy machine may lag the loop behind its clock, by less than
    # the overrun limit (the board's watchdog), else the run would have stopped for that
    enabled, gone = emu.events("EN 1")[0], emu.events("disconnected")[0]
    assert run.samples["t"][-1] >= gone.t_s - enabled.t_s - TEST_WATCHDOG_MS / 1000 - 0.05
    assert len(run.samples["t"]) == run.n
    # the USM line itself is gone, so no EN 0 can reach the board: its watchdog stops the motor
    assert emu.wait_for(lambda: emu.watchdog_trips == 1, 10.0 + TEST_WATCHDOG_MS / 1000)
    assert not emu.saw_disable


@pytest.mark.realtime
def test_ctrl_c_stops_the_run_and_disables_the_motor(make_emulator, tmp_path):
    protocol_path = tmp_path / "step-long.yaml"
    protocol_path.write_text(STEP_SHORT.format(hold_s=1.0))
    emu, rig_path = serve(make_emulator, tmp_path, protocol_path)
    out = tmp_path / "interrupted.h5"
    proc = subprocess.Popen(
        [
            sys.executable,
            "-m",
            "coactbench.cli",
            "run",
            str(protocol_path),
            "--rig",
            str(rig_path),
            "--device",
            "serial",
            "-o",
            str(out),
            "-q",
        ],
        cwd=tmp_path,
        stdout=subprocess.PIPE,
        stderr=subprocess.PIPE,
        text=True,
    )
    try:
        assert emu.wait_for(lambda: emu.received["P"] >= 50, 15.0), "the run did not start"
        os.kill(proc.pid, signal.SIGINT)
        _, stderr = proc.communicate(timeout=20)
    finally:
        if proc.poll() is None:
            proc.kill()
    assert proc.returncode == 130, stderr
    assert "Traceback" not in stderr
    run = read_run(out)
    assert run.status == "aborted" and run.attrs["status_reason"] == "interrupted by the user (Ctrl-C)"
    assert emu.saw_disable and emu.watchdog_trips == 0
    print(f"\nCtrl-C after {run.n / 200:.2f} s: EN 0 received, events {[e.message for e in emu.log][-3:]}")


@pytest.mark.realtime
def test_a_safety_limit_aborts_the_run_and_disables_the_motor(make_emulator, tmp_path):
    protocol_path = tmp_path / "wall-limited.yaml"
    protocol_path.write_text(WALL_SHORT + "safety: {max_force_n: 3}\n")
    emu, rig_path = serve(make_emulator, tmp_path, protocol_path)
    proc, out = run_serial(tmp_path, protocol_path, rig_path)
    assert proc.returncode == 1
    run = read_run(out)
    assert run.status == "aborted" and run.attrs["status_reason"].startswith("limit: force")
    assert proc.stderr.strip().splitlines() == [
        f"error: run aborted: {run.attrs['status_reason']}; samples kept in {out}"
    ]
    assert emu.saw_disable and emu.watchdog_trips == 0


@pytest.mark.realtime
def test_the_force_sensor_vanishing_fails_the_run_and_disables_the_motor(make_emulator, tmp_path):
    protocol_path = tmp_path / "free-3s.yaml"
    protocol_path.write_text(FREE_SHORT.format(duration_s=3))
    emu, rig_path = serve(make_emulator, tmp_path, protocol_path, disconnect_after_s=1.5, disconnect="force_sensor")
    proc, out = run_serial(tmp_path, protocol_path, rig_path)
    assert proc.returncode == 1 and "Traceback" not in proc.stderr
    run = read_run(out)
    assert run.status == "failed"
    assert run.attrs["status_reason"].startswith(f"device fault: the force sensor on {emu.force_port} is gone")
    assert emu.saw_disable and emu.watchdog_trips == 0
    # the port vanished 1.5 s after the host opened it, the run's clock started after that: at most
    # 1.5 s of samples (a busy machine only makes it fewer), and some
    assert 0 < run.n / 200 <= 1.6


def test_a_sample_rate_the_baud_rate_cannot_carry_is_refused(make_emulator, tmp_path):
    protocol_path = REPO / "protocols" / "step.yaml"
    emu = make_emulator(load_rig("paper-usm-linear").config)
    rig_path = write_test_rig(emu, tmp_path / "slow-rig.yaml", baud=115200)
    proc, out = run_serial(tmp_path, protocol_path, rig_path)
    assert proc.returncode == 2
    line = next(i for i, text in enumerate(protocol_path.read_text().splitlines(), 1) if text.startswith("sample_hz:"))
    assert proc.stderr.strip() == (
        f"error: {protocol_path}:{line}: sample_hz: 1000 Hz is more than the links carry: coact-usm/1 at 115200 baud "
        "carries 206 samples/s (56 bytes a tick for a request and its reply, 10 bits a byte); "
        "the SRI M8128 at 115200 baud carries 372 frames/s (31-byte frames); "
        "on the real rig use sample_hz 200 or less, or faster baud rates in the rig file"
    )
    assert not out.exists()
    assert emu.received["EN 1"] == 0 and emu.received["P"] == 0  # refused from the rig file's baud rates


STEP_WITH_INSTRUCTIONS = STEP_SHORT.format(hold_s=0.3).replace(
    "settle_s: 0.1\n", "settle_s: 0.1\noperator:\n  instructions: Take the link off; the constraint moves on its own.\n"
)


@pytest.mark.realtime
def test_the_operator_is_told_what_to_do(make_emulator, tmp_path):
    protocol_path = tmp_path / "step.yaml"
    protocol_path.write_text(STEP_WITH_INSTRUCTIONS)
    _emu, rig_path = serve(make_emulator, tmp_path, protocol_path)
    out = tmp_path / "briefed.h5"
    # stdin is not a terminal (a script runs this): the instructions are shown and it starts at once
    proc = subprocess.run(
        [
            sys.executable,
            "-m",
            "coactbench.cli",
            "run",
            str(protocol_path),
            "--rig",
            str(rig_path),
            "--device",
            "serial",
            "-o",
            str(out),
        ],
        cwd=tmp_path,
        stdin=subprocess.DEVNULL,
        capture_output=True,
        text=True,
        timeout=60,
    )
    assert proc.returncode == 0, proc.stderr
    lines = proc.stderr.splitlines()
    # the briefing first, then the run's closing summary and nothing else
    assert lines[0] == "operator: Take the link off; the constraint moves on its own."
    assert lines[1].startswith("step-short: complete") and lines[-1].startswith(f"next: coactbench analyze {out}")
    assert read_run(out).status == "complete"


def _until_prompt(proc, seen: bytes = b"", timeout_s: float = 30.0) -> bytes:
    """stderr read until it shows a prompt past `seen` ("Press Enter to ...", calibrate's "press Enter to ..."), or
    the process ends, or the time is up."""
    import select
    import time

    start = len(seen)
    deadline = time.monotonic() + timeout_s
    while b"ress Enter to " not in seen[start:] and time.monotonic() < deadline and proc.poll() is None:
        if select.select([proc.stderr], [], [], 0.2)[0]:
            seen += os.read(proc.stderr.fileno(), 4096)
    return seen


def _at_a_terminal(args: list[str], cwd: Path) -> tuple[subprocess.Popen, int]:
    """`coactbench ARGS` started with a pseudo-terminal as stdin, as a technician starts it: (process, pty master)."""
    import pty

    master, slave = pty.openpty()
    proc = subprocess.Popen(
        [sys.executable, "-m", "coactbench.cli", *args],
        cwd=cwd,
        stdin=slave,
        stdout=subprocess.PIPE,
        stderr=subprocess.PIPE,
    )
    os.close(slave)
    return proc, master


@contextlib.contextmanager
def _run_at_a_terminal(make_emulator, tmp_path: Path, text: str = STEP_WITH_INSTRUCTIONS, sweep: bool = False):
    """The step run (or `text`'s) started with a pseudo-terminal as stdin, as a technician starts it.

    Yields (emulator, process, pty master fd, what stderr showed up to the prompt, run file: a sweep's folder).
    """
    protocol_path = tmp_path / "protocol.yaml"
    protocol_path.write_text(text)
    emu, rig_path = serve(make_emulator, tmp_path, protocol_path)
    out = tmp_path / ("sweeps" if sweep else "at-terminal.h5")
    proc, master = _at_a_terminal(
        ["run", str(protocol_path), "--rig", str(rig_path), "--device", "serial", "--out" if sweep else "-o", str(out)],
        tmp_path,
    )
    try:
        yield emu, proc, master, _until_prompt(proc).decode(), out
    finally:
        os.close(master)
        if proc.poll() is None:
            proc.kill()


@pytest.mark.realtime
def test_at_a_terminal_the_run_waits_for_enter(make_emulator, tmp_path):
    with _run_at_a_terminal(make_emulator, tmp_path) as (emu, proc, master, prompt, out):
        assert "operator: Take the link off" in prompt and "step-short: 1.3 s. Press Enter to start" in prompt, prompt
        assert emu.received["EN 1"] == 0 and not out.exists()  # nothing moves, nothing written, until Enter
        os.write(master, b"\n")
        proc.communicate(timeout=60)
    assert proc.returncode == 0
    assert read_run(out).status == "complete" and emu.received["EN 1"] == 1


@pytest.mark.realtime
def test_at_a_terminal_a_sweep_asks_before_each_point_and_says_what_changed(make_emulator, tmp_path):
    """A z_width grid over serial: each point waits for Enter, named with its values, and the second says the grip
    changes; a Ctrl-C at its prompt stops the sweep with the first point kept."""
    with _run_at_a_terminal(make_emulator, tmp_path, TWO_GRIPS, sweep=True) as (emu, proc, master, prompt, out):
        assert "point 1/2: p000_K0p5_B3_light (stiffness_n_per_mm 0.5, damping_n_s_per_m 3.0, grip light)" in prompt
        assert "changed since" not in prompt and "operator: Move the link into the wall" in prompt, prompt
        assert emu.received["EN 1"] == 0  # nothing moves until Enter
        os.write(master, b"\n")
        second = _until_prompt(proc, prompt.encode(), timeout_s=60).decode()[len(prompt) :]
        assert "point 2/2: p001_K0p5_B3_firm (stiffness_n_per_mm 0.5, damping_n_s_per_m 3.0, grip firm)" in second
        assert "changed since the last point: grip light to firm" in second, second
        assert emu.received["EN 1"] == 1
        proc.send_signal(signal.SIGINT)
        _, stderr = proc.communicate(timeout=30)
    assert proc.returncode == 130, stderr
    (folder,) = out.iterdir()
    assert stderr.decode().strip().splitlines()[-1] == (
        "error: sweep stopped: the operator stopped before point 2 (p001_K0p5_B3_firm); 1 of 2 points done; "
        f"finished points kept in {folder}"
    )
    assert sorted(p.name for p in folder.glob("*.h5")) == ["p000_K0p5_B3_light.h5"]
    assert read_run(folder / "p000_K0p5_B3_light.h5").status == "complete" and emu.received["EN 1"] == 1


@pytest.mark.realtime
def test_a_campaign_practised_on_the_emulator_stops_at_a_prompt_and_resumes_to_its_calibration(make_emulator, tmp_path):
    """The technician's practice of step 9 over `sim serve --campaign`: at a terminal `calibrate` asks before each
    protocol (not before a repeat); a Ctrl-C at the wall's prompt keeps the two step runs, and `--resume` runs the
    wall (the emulator's next take is the wall's hand) and writes the calibration."""
    from coactbench.calibration.campaign import load_campaign

    rig = load_rig("paper-usm-linear")
    campaign = write_practice_campaign(tmp_path)
    emu = make_emulator(rig.config, load_campaign(campaign, rig.config).hands(rig.config))
    rig_path = write_test_rig(emu, tmp_path / "emulator-rig.yaml")
    out = tmp_path / "runs"
    proc, master = _at_a_terminal(
        [
            "calibrate",
            str(campaign),
            "--rig",
            str(rig_path),
            "--device",
            "serial",
            "--out",
            str(out),
            "--operator",
            "ana",
        ],
        tmp_path,
    )
    try:
        first = _until_prompt(proc).decode()
        assert "operator: Take the link off." in first, first
        assert "01-step-short-r1.h5: press Enter to start (Ctrl-C stops; resume later)" in first, first
        assert emu.received["EN 1"] == 0
        os.write(master, b"\n")
        second = _until_prompt(proc, first.encode(), timeout_s=60).decode()[len(first) :]
        assert "01-step-short-r2.h5: press Enter" not in second  # a repeat starts at once
        assert "operator: Push the link into the wall." in second and "02-wall-short-r1.h5: press Enter" in second
        assert emu.received["EN 1"] == 2
        proc.send_signal(signal.SIGINT)
        _, stderr = proc.communicate(timeout=30)
    finally:
        os.close(master)
        if proc.poll() is None:
            proc.kill()
    assert proc.returncode == 130, stderr
    (folder,) = out.iterdir()
    assert stderr.decode().strip().splitlines()[-1] == (
        f"error: stopped before 02-wall-short-r1.h5; resume with `coactbench calibrate --resume {folder}`"
    )
    assert sorted(p.name for p in folder.glob("*.h5")) == ["01-step-short-r1.h5", "01-step-short-r2.h5"]
    assert not (folder / "calibration.json").exists()
    resumed = subprocess.run(
        [sys.executable, "-m", "coactbench.cli", "calibrate", "--resume", str(folder), "-q"],
        cwd=tmp_path,
        capture_output=True,
        text=True,
    )
    assert resumed.returncode == 0, resumed.stderr
    assert (folder / "calibration.json").is_file() and emu.received["EN 1"] == 3
    assert np.max(read_run(folder / "01-step-short-r1.h5").samples["link"]) == 0.0  # the step's link stayed off
    assert np.max(read_run(folder / "02-wall-short-r1.h5").samples["link"]) > 3.5  # the wall's was pressed to it


def test_ctrl_c_at_the_prompt_cancels_and_writes_nothing(make_emulator, tmp_path):
    with _run_at_a_terminal(make_emulator, tmp_path) as (emu, proc, _master, prompt, out):
        assert "Press Enter" in prompt, prompt
        proc.send_signal(signal.SIGINT)
        _, stderr = proc.communicate(timeout=20)
    assert proc.returncode == 130
    assert stderr.decode().strip().splitlines()[-1] == "error: cancelled before the start; no run file was written"
    assert not out.exists() and emu.received["EN 1"] == 0


STEP_SLOW = """\
kind: step
name: step-slow
command_hz: 1
sample_hz: 5
settle_s: 1
amplitudes_deg: [1]
hold_s: 2
return_to_zero: true
"""


@pytest.mark.realtime
def test_a_command_period_longer_than_the_watchdog_keeps_the_motor_enabled(make_emulator, tmp_path):
    """1 Hz setpoints against an 800 ms watchdog: the polls between them resend the setpoint (every
    quarter watchdog, 200 ms), so the board never trips, and the run completes at 5 samples/s (a
    sample every 200 ms, within half the watchdog; the slack to the watchdog is 400 ms)."""
    protocol_path = tmp_path / "step-slow.yaml"
    protocol_path.write_text(STEP_SLOW)
    emu, rig_path = serve(make_emulator, tmp_path, protocol_path, watchdog_ms=800.0)
    proc, out = run_serial(tmp_path, protocol_path, rig_path)
    assert proc.returncode == 0, proc.stderr
    run = read_run(out)
    assert run.status == "complete" and emu.watchdog_trips == 0
    commands = int(run.n / 5)  # one per second
    assert emu.received["P"] > 2 * commands  # the setpoints, and as many again resent between them


def test_a_sample_rate_too_slow_for_the_watchdog_is_refused(make_emulator, tmp_path):
    """At 5 samples/s a 50 ms watchdog cannot be fed: refused before the motor is enabled, with why."""
    protocol_path = tmp_path / "step-slow.yaml"
    protocol_path.write_text(STEP_SLOW)
    emu, rig_path = serve(make_emulator, tmp_path, protocol_path, watchdog_ms=50.0)
    proc, out = run_serial(tmp_path, protocol_path, rig_path)
    assert proc.returncode == 2
    assert proc.stderr.strip() == (
        f"error: {protocol_path}: sample_hz: 5 Hz is too slow for the rig: the USM board disables the motor "
        "after 50 ms without a setpoint (CFG watchdog_ms), and the driver resends the setpoint on the ticks "
        "between commands, which must come at least every 25 ms (sample_hz 40 or more)"
    )
    assert not out.exists() and emu.received["EN 1"] == 0
