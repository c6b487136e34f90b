"""Start-up: `coactbench --version` and one command's `--help`, beside `python -c pass` (issue 14).

Each figure is the median of 7 fresh processes. Goal: `--version` under 0.15 s on this machine.
"""

from __future__ import annotations

import shutil
import statistics
import subprocess
import sys
import time


def median_s(cmd: list[str], n: int = 7) -> float:
    times = []
    for _ in range(n):
        t0 = time.perf_counter()
        subprocess.run(cmd, capture_output=True, check=True)
        times.append(time.perf_counter() - t0)
    return statistics.median(times)


def main() -> None:
    exe = shutil.which("coactbench") or "coactbench"
    rows = [
        ("python -c pass", [sys.executable, "-c", "pass"]),
        ("coactbench --version", [exe, "--version"]),
        ("coactbench recover --help", [exe, "recover", "--help"]),
        ("coactbench --help (every command)", [exe, "--help"]),
    ]
    for label, cmd in rows:
        print(f"{label:36s} {median_s(cmd) * 1000:7.0f} ms")


if __name__ == "__main__":
    main()
