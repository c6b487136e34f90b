"""`report` of a folder of analysed runs: --jobs 1 against --jobs 2, end to end.

Makes `--runs` simulated runs of the five example protocols (step, mls, sweep, free, wall, seeds
1, 2, ...) on the built-in rig, analyses them, then times `coactbench report FOLDER --jobs N` as a
user runs it (a fresh process), the two alternated `--repeat` times, and prints the median wall
time of each, their ratio, whether the two pages are the same (apart from their creation time),
and this machine's own two-process ceiling beside it. Without --jobs, `report` draws the runs'
sections on a process per core from pool.SECTIONS_POOL_FROM runs on. Printed, never asserted.

    python benchmarks/bench_parallel_report.py [--runs 20] [--repeat 3]
"""

from __future__ import annotations

import argparse
import os
import re
import statistics
import subprocess
import sys
import tempfile
import time
from pathlib import Path

from _machine import machine_ceiling

REPO = Path(__file__).resolve().parents[1]
KINDS = ("step", "mls", "sweep", "free", "wall")
CREATED = re.compile(r"<time>[^<]*</time>")


def make_runs(folder: Path, n: int) -> None:
    from coactbench.backends import open_devices
    from coactbench.protocol import load_protocol
    from coactbench.rig import load_rig
    from coactbench.runner import run_protocol

    rig = load_rig()
    folder.mkdir(parents=True)
    protocols = {name: load_protocol(REPO / "protocols" / f"{name}.yaml", rig.config) for name in KINDS}
    for i in range(n):
        name, seed = KINDS[i % len(KINDS)], i // len(KINDS) + 1
        loaded = protocols[name]
        run_protocol(
            loaded, rig, open_devices("sim", rig, loaded.model, seed), folder / f"{i:02d}-{name}-{seed}.h5", seed=seed
        )


def load() -> str:
    return "load average " + " ".join(f"{x:.2f}" for x in os.getloadavg())


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--runs", type=int, default=20)
    parser.add_argument("--repeat", type=int, default=3)
    args = parser.parse_args()
    env = {k: v for k, v in os.environ.items() if k != "COACTBENCH_DB"}
    env["OPENBLAS_NUM_THREADS"] = "1"
    cli = [sys.executable, "-m", "coactbench.cli"]
    with tempfile.TemporaryDirectory(prefix="bench-report-") as tmp:
        runs = Path(tmp) / "runs"
        start = time.perf_counter()
        make_runs(runs, args.runs)
        analysed = subprocess.run([*cli, "analyze", str(runs)], env=env, capture_output=True, text=True)
        if analysed.returncode not in (0, 3):
            raise SystemExit(f"analyze failed: {analysed.stderr}")
        print(
            f"{args.runs} analysed runs ({', '.join(KINDS)}), made in {time.perf_counter() - start:.1f} s; "
            f"{os.cpu_count()} cores; medians of {args.repeat}"
        )
        ceiling, before = machine_ceiling(), load()
        times: dict[int, list[float]] = {1: [], 2: []}
        pages: dict[int, str] = {}
        for _ in range(args.repeat):
            for jobs in (1, 2):
                out = Path(tmp) / f"report-{jobs}.html"
                t0 = time.perf_counter()
                done = subprocess.run(
                    [*cli, "report", str(runs), "-o", str(out), "--jobs", str(jobs)],
                    env=env,
                    capture_output=True,
                    text=True,
                )
                times[jobs].append(time.perf_counter() - t0)
                if done.returncode not in (0, 3):
                    raise SystemExit(f"report --jobs {jobs} failed: {done.stderr}")
                pages[jobs] = CREATED.sub("", out.read_text(encoding="utf-8"))
        t1, t2 = statistics.median(times[1]), statistics.median(times[2])
        same = "the same page" if pages[1] == pages[2] else "pages DIFFER"
        print(
            f"report of {args.runs} runs  --jobs 1: {t1:6.2f} s   --jobs 2: {t2:6.2f} s   ratio {t1 / t2:.2f}x; {same}"
        )
        print(
            f"    this machine's ceiling (2 processes of arithmetic against 1): {ceiling:.2f}x before, "
            f"{machine_ceiling():.2f}x after; {before} before, {load()} after"
        )


if __name__ == "__main__":
    main()
