"""Peak memory of `coactbench import` on a 2-million-row CSV (issue 12, class 9).

Writes a CSV of free motion (t, constraint, link, force_z at 1 kHz; about 59 MB, the issue's size), imports it
in a fresh process and prints that process's peak resident set (getrusage RUSAGE_CHILDREN ru_maxrss)
beside the file's size, the goal (4 x the file) and the figure before the import streamed (949 MB for
the issue's 59 MB file). Also the peak of a process that only imports coactbench's modules, the floor
no streaming can go below.

    python benchmarks/bench_import_memory.py [ROWS]
"""

from __future__ import annotations

import resource
import subprocess
import sys
import tempfile
import time
from pathlib import Path

import numpy as np

OLD_PEAK_MB = 949.0  # issue 12: the 59 MB, 2-million-row CSV read whole
GOAL_FACTOR = 4.0


def write_csv(path: Path, rows: int) -> None:
    """A free-motion log: the link wanders, the force follows it; written in blocks, never held whole."""
    rng = np.random.default_rng(1)
    with path.open("w") as fh:
        fh.write("t,constraint,link,force_z\n")
        block = 200_000
        for start in range(0, rows, block):
            k = np.arange(start, min(start + block, rows))
            link = 20.0 * np.sin(2 * np.pi * 0.2 * k * 1e-3) + rng.normal(0, 0.01, k.size)
            table = np.column_stack([k * 1e-3, link - 0.6, link, 0.3 * np.cos(k * 1e-3)])
            np.savetxt(fh, table, fmt=["%.3f", "%.3f", "%.3f", "%.3f"], delimiter=",")


def child_peak_mb(cmd: list[str]) -> tuple[float, float]:
    """Run cmd in a fresh process; (its peak RSS in MB, its wall time in s). One child at a time, so the maximum is its own."""
    t0 = time.perf_counter()
    subprocess.run(cmd, check=True, capture_output=True)
    elapsed = time.perf_counter() - t0
    return resource.getrusage(resource.RUSAGE_CHILDREN).ru_maxrss / 1024.0, elapsed  # ru_maxrss is in KiB


def main() -> None:
    rows = int(sys.argv[1]) if len(sys.argv) > 1 else 2_000_000
    with tempfile.TemporaryDirectory() as folder:
        csv_path = Path(folder) / "free.csv"
        write_csv(csv_path, rows)
        size_mb = csv_path.stat().st_size / 1e6
        # the floor first: ru_maxrss of RUSAGE_CHILDREN is the largest child so far, so the smaller goes first
        floor_mb, _ = child_peak_mb([sys.executable, "-c", "import coactbench.importer, coactbench.cli"])
        out = Path(folder) / "free.h5"
        cmd = [sys.executable, "-m", "coactbench.cli", "import", str(csv_path), "--kind", "free_space", "-o", str(out)]
        peak_mb, elapsed_s = child_peak_mb(cmd)
        out_mb = out.stat().st_size / 1e6
    print(f"CSV                  {rows} rows, {size_mb:.1f} MB")
    print(f"peak RSS, import     {peak_mb:.0f} MB ({peak_mb / size_mb:.2f} x the file; goal < {GOAL_FACTOR:g} x)")
    print(f"peak RSS, modules    {floor_mb:.0f} MB (python with coactbench's modules loaded, nothing read)")
    print(f"before streaming     {OLD_PEAK_MB:.0f} MB for the issue's 59 MB file (16 x)")
    print(f"import time          {elapsed_s:.1f} s; run file {out_mb:.1f} MB")
    print("goal met" if peak_mb < GOAL_FACTOR * size_mb else "GOAL MISSED")


if __name__ == "__main__":
    main()
