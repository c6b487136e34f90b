"""Where the test suite's time goes: its wall time beside the CPU it spends, per file and per test.

Runs the README's test command (`python -m pytest -q -n CORES+1 --dist loadgroup`) with a small
plugin (benchmarks/_suite_cpu.py) that records, for each test on its worker, the wall time from
its setup to its teardown and the CPU time the worker spent meanwhile, its own and that of the
processes it started and waited for (RUSAGE_SELF and RUSAGE_CHILDREN). Prints the suite's wall
time beside the floor its CPU allows on this machine's cores (CPU seconds / cores: the suite
cannot end sooner, however its tests are spread), then the files and the tests that cost most,
and how much of it is the many small tests. Issue 14's goal is 120 s. Printed, never asserted.

    python benchmarks/bench_suite.py [--top 15] [pytest arguments ...]
"""

from __future__ import annotations

import argparse
import collections
import os
import re
import subprocess
import sys
import tempfile
import time
from pathlib import Path

HERE = Path(__file__).resolve().parent
REPO = HERE.parent


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--top", type=int, default=15)
    args, pytest_args = parser.parse_known_args()
    cores = os.cpu_count() or 1
    with tempfile.TemporaryDirectory(prefix="bench-suite-") as out:
        env = dict(os.environ, COACTBENCH_SUITE_CPU_DIR=out, OPENBLAS_NUM_THREADS="1")
        env["PYTHONPATH"] = os.pathsep.join(p for p in (str(HERE), env.get("PYTHONPATH", "")) if p)
        cmd = [sys.executable, "-m", "pytest", "-q", "-n", str(cores + 1), "--dist", "loadgroup", "-p", "_suite_cpu"]
        start = time.perf_counter()
        before = os.times()
        done = subprocess.run([*cmd, *pytest_args], cwd=REPO, env=env, capture_output=True, text=True)
        wall = time.perf_counter() - start
        after = os.times()
        rows = []
        for f in Path(out).glob("*.txt"):
            for line in f.read_text().splitlines():
                took, own, kids, nodeid = line.split(" ", 3)
                rows.append((float(took), float(own), float(kids), nodeid))
        runs = [line.split() for g in Path(out).glob("*.runs") for line in g.read_text().splitlines()]
    summary = done.stdout.strip().splitlines()[-1] if done.stdout.strip() else done.stderr.strip()[-300:]
    cpu = (after.children_user + after.children_system) - (before.children_user + before.children_system)
    tests_cpu = sum(r[1] + r[2] for r in rows)
    print(f"pytest: {summary}")
    print(
        f"wall {wall:.1f} s; CPU {cpu:.0f} s over {cores} cores, so no less than {cpu / cores:.0f} s however the tests "
        f"are spread (goal 120 s); in the tests {tests_cpu:.0f} s ({sum(r[1] for r in rows):.0f} s in the workers, "
        f"{sum(r[2] for r in rows):.0f} s in processes they started), the rest collection and start-up"
    )
    small = [r for r in rows if r[1] + r[2] < 0.5]
    print(
        f"{len(small)} of {len(rows)} tests take under 0.5 s of CPU each, {sum(r[1] + r[2] for r in small):.0f} s "
        f"in all; the other {len(rows) - len(small)} take {tests_cpu - sum(r[1] + r[2] for r in small):.0f} s"
    )
    seen: set[str] = set()
    repeated = 0.0
    for cpu_s, what, _ in runs:
        if what in seen:
            repeated += float(cpu_s)
        seen.add(what)
    print(
        f"{len(runs)} runs made in the tests' own processes (runner.run_protocol; the `coactbench run` processes "
        f"they start are apart), {sum(float(r[0]) for r in runs):.0f} s of CPU; {len(seen)} distinct "
        f"(protocol, rig, seed, devices), the repeats {repeated:.0f} s"
    )
    by_file: dict[str, list[float]] = collections.defaultdict(lambda: [0.0, 0.0, 0.0])
    for took, own, kids, nodeid in rows:
        f = by_file[nodeid.split("::")[0]]
        f[0] += own + kids
        f[1] += kids
        f[2] += took
    print(f"\n{'CPU s':>7s} {'of it in started processes':>27s} {'wall s':>7s}  file")
    for name, (c, k, w) in sorted(by_file.items(), key=lambda kv: -kv[1][0])[: args.top]:
        print(f"{c:7.1f} {k:27.1f} {w:7.1f}  {name}")
    families: dict[str, list[float]] = collections.defaultdict(lambda: [0.0, 0])
    for _, own, kids, nodeid in rows:
        fam = families[re.sub(r"\[.*\]$", "", nodeid)]
        fam[0] += own + kids
        fam[1] += 1
    print(f"\n{'CPU s':>7s} {'cases':>5s}  test")
    for name, (c, n) in sorted(families.items(), key=lambda kv: -kv[1][0])[: args.top]:
        print(f"{c:7.1f} {int(n):5d}  {name}")
    if done.returncode != 0:
        raise SystemExit(f"the suite failed (exit {done.returncode}); its figures above are of a failing run")


if __name__ == "__main__":
    main()
