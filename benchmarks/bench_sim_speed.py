"""Simulated seconds per wall second for each example protocol on the built-in rig.

The goal (issue 2) is >= 50x real time at physics_hz 10 kHz. Printed, never asserted.
Usage: python benchmarks/bench_sim_speed.py [--physics-hz HZ]
"""

from __future__ import annotations

import argparse
import tempfile
import time
from pathlib import Path

from coactbench.backends import open_devices
from coactbench.protocol import load_protocol
from coactbench.rig import load_rig, rig_from_text
from coactbench.runner import run_protocol

PROTOCOLS = Path(__file__).resolve().parents[1] / "protocols"


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__)
    parser.add_argument("--physics-hz", type=float, default=None)
    args = parser.parse_args()
    rig = load_rig()
    if args.physics_hz:
        rig = rig_from_text(rig.text.replace("physics_hz: 10000", f"physics_hz: {args.physics_hz:g}"))
    print(f"physics_hz {rig.config.sim.physics_hz:g}")
    print(f"{'protocol':10s} {'simulated s':>12s} {'wall s':>8s} {'x real time':>12s}")
    total_sim = total_wall = 0.0
    with tempfile.TemporaryDirectory() as folder:
        for name in ("step", "mls", "free", "sweep", "wall", "multisine"):
            loaded = load_protocol(PROTOCOLS / f"{name}.yaml", rig.config)
            devices = open_devices("sim", rig, loaded.model, 0)
            start = time.perf_counter()
            result = run_protocol(loaded, rig, devices, Path(folder) / f"{name}.h5", seed=0)
            wall = time.perf_counter() - start
            total_sim += result.duration_s
            total_wall += wall
            print(f"{name:10s} {result.duration_s:12.2f} {wall:8.2f} {result.duration_s / wall:12.1f}")
    print(f"{'all':10s} {total_sim:12.2f} {total_wall:8.2f} {total_sim / total_wall:12.1f}")


if __name__ == "__main__":
    main()
