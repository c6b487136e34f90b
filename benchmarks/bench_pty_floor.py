"""The floor of tick lateness over a pseudo-terminal at 1 kHz: what the serial loop's goal meets on this machine.

Issue 14 asks for p99 tick lateness <= 0.3 ms and max <= 2 ms at 1 kHz over the emulator. This
benchmark measures what a pty round trip alone gives, with none of coactbench's loop: a host that
waits for each tick with the runner's own clock (devices.clock.WallClock: sleep, then spin) and
then does one request and reply through a pty, the size of the USM's P and S lines, against a
board process that only answers (select, read, write; no physics, no parsing), and against one
that polls its port without sleeping, as a board's processor does. Their tick lateness
is measured as the runner's: how late each tick's wait ended. Beside it, in the same run and
interleaved, `coactbench run --device serial` of a step protocol at 1 kHz against the emulator
(`sim serve`), its `tick_late` read from the run file. Both hosts run at the normal priority and
under SCHED_FIFO (the runner's default, devices.clock.RT_PRIORITY) where the system permits it.

If the bare round trip's p99 is near the serial loop's, what is left of the lateness is the
kernel's pty path (each write is handed to the reader by a kernel worker of normal priority), not
the loop: the goal cannot be met over ptys on this machine, whatever the loop does. Measured
2026-12-17 (idle, load 0.1-0.6): the bare round trip p99 0.8-1.9 ms and max 21-26 ms, the spinning
board the worst; the serial loop p99 0.5-1.0 ms and max 3.9-8.9 ms. Printed, never asserted.

    python benchmarks/bench_pty_floor.py [--seconds 5] [--repeats 3]
"""

from __future__ import annotations

import argparse
import os
import select
import statistics
import subprocess
import sys
import tempfile
import time
import tty
from pathlib import Path

import numpy as np
from _emulator import emulator

REQUEST = b"P 12345 -123456\n"  # the USM's setpoint line, as long as the runner's
REPLY = b"S 12345 4294967295 -123456 -123456 1\n"  # and the board's status reply

BOARD = r"""
import os, select, sys
fd = int(sys.argv[1])
reply = sys.argv[2].encode("ascii") + b"\n"
spin = sys.argv[3] == "spin"  # poll the port without sleeping, as a board's processor does
os.set_blocking(fd, False)
buffer = b""
while True:
    if not spin:
        select.select([fd], [], [], 1.0)
    try:
        data = os.read(fd, 4096)
    except BlockingIOError:
        continue
    except OSError:
        break
    if not data:
        break
    buffer += data
    while b"\n" in buffer:
        _, buffer = buffer.split(b"\n", 1)
        os.write(fd, reply)
"""

STEP = """\
kind: step
name: bench-floor
command_hz: 100
sample_hz: 1000
settle_s: 0.2
amplitudes_deg: [1, 4, 8]
hold_s: {hold_s}
return_to_zero: true
"""


def bare_round_trips(seconds: float, rt_priority: int, spin: bool = False) -> np.ndarray:
    """Tick lateness (ms) of a 1 kHz loop doing one pty round trip a tick against a board that only answers."""
    from coactbench.devices.clock import WallClock, realtime_scheduling

    master, slave = os.openpty()
    tty.setraw(slave)
    board = subprocess.Popen(
        [sys.executable, "-c", BOARD, str(master), REPLY.decode("ascii").rstrip("\n"), "spin" if spin else "select"],
        pass_fds=(master,),
    )
    os.close(master)
    late = []
    try:
        with realtime_scheduling(rt_priority):
            clock = WallClock()
            clock.start()
            for k in range(int(seconds * 1000)):
                late.append(clock.wait_until(k / 1000.0))
                os.write(slave, REQUEST)
                got = b""
                while not got.endswith(b"\n"):
                    if not select.select([slave], [], [], 1.0)[0]:
                        raise SystemExit("the board did not answer within 1 s")
                    got += os.read(slave, 4096)
    finally:
        os.close(slave)
        board.wait(timeout=5)
    return np.asarray(late) * 1000.0


def serial_loop(folder: Path, seconds: float, rt_priority: int) -> np.ndarray:
    """`coactbench run --device serial` at 1 kHz against `sim serve`: its tick lateness (ms)."""
    from coactbench.storage import read_run

    protocol = folder / "floor.yaml"
    protocol.write_text(STEP.format(hold_s=max(round(seconds / 6.0, 2), 0.2)))  # whole 10 ms command periods
    rig = folder / "emulator-rig.yaml"
    rig.unlink(missing_ok=True)
    out = folder / f"serial-{time.monotonic_ns()}.h5"
    with emulator(rig):
        done = subprocess.run(
            [sys.executable, "-m", "coactbench.cli", "run", str(protocol), "--rig", str(rig), "--device", "serial"]
            + ["--rt-priority", str(rt_priority), "-o", str(out), "-q"],
            capture_output=True,
            text=True,
        )
    if done.returncode != 0:
        raise SystemExit(f"the serial run failed: {done.stderr}")
    return np.asarray(read_run(out).samples["tick_late"]) * 1000.0


def _figures(ms: np.ndarray) -> tuple[float, float, float, int]:
    return float(np.percentile(ms, 50)), float(np.percentile(ms, 99)), float(ms.max()), int(np.sum(ms > 1.0))


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__)
    parser.add_argument("--seconds", type=float, default=5.0)
    parser.add_argument("--repeats", type=int, default=3)
    args = parser.parse_args()
    from coactbench.devices.clock import RT_PRIORITY

    print(
        f"1 kHz, {args.seconds:g} s a loop, {args.repeats} repeats interleaved; load average {os.getloadavg()[0]:.2f}"
    )
    loops = {
        "bare pty round trip, normal": lambda f: bare_round_trips(args.seconds, 0),
        f"bare pty round trip, SCHED_FIFO {RT_PRIORITY}": lambda f: bare_round_trips(args.seconds, RT_PRIORITY),
        "bare pty round trip, spinning board": lambda f: bare_round_trips(args.seconds, 0, spin=True),
        "coactbench serial loop, normal": lambda f: serial_loop(f, args.seconds, 0),
        f"coactbench serial loop, SCHED_FIFO {RT_PRIORITY}": lambda f: serial_loop(f, args.seconds, RT_PRIORITY),
    }
    got: dict[str, list[tuple[float, float, float, int]]] = {name: [] for name in loops}
    with tempfile.TemporaryDirectory() as folder:
        for _ in range(args.repeats):
            for name, loop in loops.items():
                got[name].append(_figures(loop(Path(folder))))
    print(f"{'loop':40s} {'p50 ms':>8s} {'p99 ms':>8s} {'max ms':>8s} {'> 1 ms':>7s}   (medians of the repeats)")
    for name, rows in got.items():
        p50, p99, mx, over = (statistics.median(r[i] for r in rows) for i in range(4))
        print(f"{name:40s} {p50:8.3f} {p99:8.3f} {mx:8.2f} {over:7.0f}")
    print("goal (issue 14): p99 <= 0.3 ms, max <= 2 ms over the emulator on an idle machine")
    print(f"load average after: {os.getloadavg()[0]:.2f}")


if __name__ == "__main__":
    main()
