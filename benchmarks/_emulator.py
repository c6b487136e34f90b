"""The pty emulator (`coactbench sim serve`) as its own process, for the benchmarks over serial: started,
waited for until it has written the rig file that names its ports, and stopped with Ctrl-C; and the
direct run the serial one is compared with."""

from __future__ import annotations

import signal
import subprocess
import sys
import time
from collections.abc import Iterator
from contextlib import contextmanager
from pathlib import Path


@contextmanager
def emulator(rig_path: Path, *options: str) -> Iterator[subprocess.Popen]:
    """`coactbench sim serve OPTIONS --write-rig RIG_PATH -q` while the block runs; rig_path exists inside it."""
    serve = subprocess.Popen(
        [sys.executable, "-m", "coactbench.cli", "sim", "serve", *options, "--write-rig", str(rig_path), "-q"],
        stdout=subprocess.PIPE,
        stderr=subprocess.PIPE,
        text=True,
    )
    try:
        deadline = time.monotonic() + 60
        while not rig_path.exists():
            if serve.poll() is not None or time.monotonic() > deadline:
                raise SystemExit(f"sim serve did not start: {serve.communicate()}")
            time.sleep(0.05)
        yield serve
    finally:
        serve.send_signal(signal.SIGINT)
        try:
            serve.wait(timeout=10)
        except subprocess.TimeoutExpired:
            serve.kill()


def run_direct(rig, loaded, path: Path) -> Path:
    """The protocol on the simulated rig directly, with the hand and the seed `sim serve` gives its board."""
    from coactbench.devices.sim.devices import build_sim_rig
    from coactbench.kinds import make_hand
    from coactbench.runner import run_protocol

    seed = rig.config.sim.seed
    devices = build_sim_rig(rig.config, make_hand(loaded.model, rig.config, seed), seed)
    run_protocol(loaded, rig, devices, path, seed=seed)
    return path
