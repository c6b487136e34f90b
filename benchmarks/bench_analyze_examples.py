"""Time `analyze` on the five example runs (goal: < 3 s for all five together).

Run: python benchmarks/bench_analyze_examples.py. The runs are made first (not timed), then
each is read and analysed as `coactbench analyze` does. Prints the times; asserts nothing.
"""

from __future__ import annotations

import tempfile
import time
from pathlib import Path

from coactbench.analyze import analysis_document, analyze_run
from coactbench.devices.sim.devices import build_sim_rig
from coactbench.protocol import load_protocol
from coactbench.rig import load_rig
from coactbench.runner import run_protocol
from coactbench.storage import read_run

PROTOCOLS = Path(__file__).resolve().parents[1] / "protocols"


def main() -> None:
    rig = load_rig()
    with tempfile.TemporaryDirectory() as folder:
        paths = []
        for name in ("step", "mls", "free", "sweep", "wall"):
            loaded = load_protocol(PROTOCOLS / f"{name}.yaml", rig.config)
            path = Path(folder) / f"{name}.h5"
            run_protocol(loaded, rig, build_sim_rig(rig.config, loaded.model, 0), path, seed=0)
            paths.append(path)
        total = 0.0
        for path in paths:
            start = time.perf_counter()
            run = read_run(path)
            analysis_document(run, analyze_run(run))
            elapsed = time.perf_counter() - start
            total += elapsed
            print(f"{path.stem:6s} {run.n:7d} samples  {elapsed:6.2f} s")
        print(f"all five: {total:.2f} s (goal < 3 s)")


if __name__ == "__main__":
    main()
