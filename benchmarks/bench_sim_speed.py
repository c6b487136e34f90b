"""Simulated seconds per wall second for each example protocol on the built-in rig, the
block-stepped loop (decision 0019) beside the per-tick loop, both measured in this run.

Two figures per loop: end to end (run_protocol, with the run file's creation and closing and
the two tare windows), and the loop alone (the wall time between the first and the last
progress report). The goal (issue 14) is >= 200x real time for every example (the wall >= 120x).
Printed, never asserted.
Usage: python benchmarks/bench_sim_speed.py [--physics-hz HZ] [--repeat N]
"""

from __future__ import annotations

import argparse
import os
import tempfile
import time
from pathlib import Path

from coactbench.backends import open_devices
from coactbench.protocol import load_protocol
from coactbench.rig import load_rig, rig_from_text
from coactbench.runner import run_protocol

PROTOCOLS = Path(__file__).resolve().parents[1] / "protocols"
EXAMPLES = ("step", "mls", "free", "sweep", "wall", "multisine")
GOAL_X = {"wall": 120.0}  # issue 14's goal per example, x real time; the rest 200


def _timed(loaded, rig, folder: Path, block: bool, n: int) -> tuple[float, float, float]:
    """(simulated s, end-to-end wall s, loop-alone x real time) of one run."""
    marks: list[tuple[float, float]] = []
    devices = open_devices("sim", rig, loaded.model, 0)
    start = time.perf_counter()
    result = run_protocol(
        loaded,
        rig,
        devices,
        folder / f"{n}.h5",
        seed=0,
        block_stepping=block,
        progress=lambda t, link, force: marks.append((t, time.perf_counter())),
    )
    wall = time.perf_counter() - start
    (t0, w0), (t1, w1) = marks[0], marks[-1]
    return result.duration_s, wall, (t1 - t0) / (w1 - w0)


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__)
    parser.add_argument("--physics-hz", type=float, default=None)
    parser.add_argument("--repeat", type=int, default=3, help="runs per loop and example; the best is shown")
    args = parser.parse_args()
    rig = load_rig()
    if args.physics_hz:
        rig = rig_from_text(rig.text.replace("physics_hz: 10000", f"physics_hz: {args.physics_hz:g}"))
    print(f"physics_hz {rig.config.sim.physics_hz:g}; load average {os.getloadavg()[0]:.2f}; best of {args.repeat}")
    print(f"{'':10s} {'':>9s} {'x real time, per tick':>26s}   {'x real time, block':>24s}")
    print(f"{'protocol':10s} {'sim s':>9s} {'end to end':>13s} {'loop':>12s}   {'end to end':>12s} {'loop':>11s}")
    totals = {False: [0.0, 0.0], True: [0.0, 0.0]}
    met: dict[str, list[str]] = {"end to end": [], "loop": []}
    n = 0
    with tempfile.TemporaryDirectory() as folder:
        for name in EXAMPLES:
            loaded = load_protocol(PROTOCOLS / f"{name}.yaml", rig.config)
            row = {}
            for block in (False, True):
                best = None
                for _ in range(args.repeat):
                    n += 1
                    sim_s, wall, loop = _timed(loaded, rig, Path(folder), block, n)
                    if best is None or wall < best[1]:
                        best = (sim_s, wall, loop)
                assert best is not None
                row[block] = best
                totals[block][0] += best[0]
                totals[block][1] += best[1]
            (s, wt, lt), (_, wb, lb) = row[False], row[True]
            print(f"{name:10s} {s:9.2f} {s / wt:12.1f}x {lt:11.1f}x   {s / wb:11.1f}x {lb:10.1f}x")
            goal = GOAL_X.get(name, 200.0)
            met["end to end"] += [name] if s / wb >= goal else []
            met["loop"] += [name] if lb >= goal else []
    (s, wt), (_, wb) = totals[False], totals[True]
    print(f"{'all':10s} {s:9.2f} {s / wt:12.1f}x {'':>12s}   {s / wb:11.1f}x")
    for what, names in met.items():
        print(f"block loop at the goal (200x, wall 120x), {what}: {', '.join(names) or 'none'}")
    print(f"load average after: {os.getloadavg()[0]:.2f}")


if __name__ == "__main__":
    main()
