"""`analyze` and `catalog index` of a folder of 20 runs: --jobs 1 against --jobs 2 (issue 14, deliverable 5).

Makes 20 simulated runs (protocols/step.yaml and mls.yaml, ten seeds each) in a temporary folder,
then times each command end to end as a user runs it (a fresh process, `coactbench ... --jobs N`),
on a fresh copy of the folder each time (no analysis files, no catalog), and prints the median wall
time of each, their ratio, and that the outputs are the same. BLAS is single-threaded in both
(OPENBLAS_NUM_THREADS=1, as CI runs): the serial figure is then the best one process does on these
small matrices, not one slowed by OpenBLAS's threads fighting over the two cores.

`catalog index` reads the changed files on the pool only when the estimated reading is worth a pool's
start (store.POOL_FROM_S); the third catalog line forces the pool to show what it would cost.

The machine may be shared: each figure is printed with the load average, and beside the analyze figure
this machine's own ceiling, what two processes of pure arithmetic gain over one at that moment (about
2.0x on an idle 2-core machine; less when something else runs), and the analysis's own: the same runs
analysed (read and analysed, nothing written) on two processes that have imported everything and
analysed a run already, against one such process. That is what --jobs 2 would gain with no start-up,
no imports and no files written; a run's analysis on two processes at once takes longer than alone
where the two share what arithmetic does not (memory, caches). `--all-mls` adds a second, separately
labelled figure: a folder of as many MLS runs and no step runs (the costly kind alone).

    python benchmarks/bench_parallel_analyze.py [--runs 20] [--repeat 3] [--all-mls]
"""

from __future__ import annotations

import argparse
import json
import os
import shutil
import statistics
import subprocess
import sys
import tempfile
import time
from pathlib import Path

from _machine import machine_ceiling

REPO = Path(__file__).resolve().parents[1]
FORCED_POOL = "from coactbench.catalog import store; store.POOL_FROM_S = 0.0; from coactbench.cli import main; import sys; sys.exit(main(sys.argv[1:]))"


def load() -> str:
    return "load average " + " ".join(f"{x:.2f}" for x in os.getloadavg())


def make_runs(folder: Path, n: int, kinds: tuple[str, ...] = ("step", "mls")) -> None:
    from coactbench.backends import open_devices
    from coactbench.protocol import load_protocol
    from coactbench.rig import load_rig
    from coactbench.runner import run_protocol

    rig = load_rig()
    folder.mkdir(parents=True)
    protocols = {name: load_protocol(REPO / "protocols" / f"{name}.yaml", rig.config) for name in kinds}
    for i in range(n):
        name = kinds[i % len(kinds)]
        seed = i // len(kinds) + 1
        loaded = protocols[name]
        run_protocol(
            loaded, rig, open_devices("sim", rig, loaded.model, seed), folder / f"{i:02d}-{name}-{seed}.h5", seed=seed
        )


def _analyse(path: str) -> float:
    """Read and analyse one run here, nothing written; its CPU seconds."""
    from coactbench.analyze import analyze_run
    from coactbench.storage import read_run

    start = time.process_time()
    analyze_run(read_run(path, with_truth=False, channels=()))
    return time.process_time() - start


def analysis_ceiling(runs: Path) -> tuple[float, float, float]:
    """(ratio, CPU s a run alone, CPU s a run two at a time): the runs analysed on one warm process against two."""
    import multiprocessing

    # the costly kind first, as --jobs hands them out
    os.environ["OPENBLAS_NUM_THREADS"] = "1"  # read by the spawned workers' numpy, as by the commands'
    paths = sorted((str(p) for p in runs.glob("*.h5")), key=lambda p: "mls" not in Path(p).name)
    walls, cpus = {}, {}
    for workers in (1, 2):
        # spawn, not the fork server (see _machine.machine_ceiling); each worker analyses a run as it starts, so
        # that its imports are done before the clock starts
        with multiprocessing.get_context("spawn").Pool(workers, initializer=_analyse, initargs=(paths[0],)) as pool:
            pool.map(_analyse, paths[:workers], chunksize=1)  # returns once the workers are up
            t0 = time.perf_counter()
            cpus[workers] = pool.map(_analyse, paths, chunksize=1)
            walls[workers] = time.perf_counter() - t0
    return walls[1] / walls[2], statistics.mean(cpus[1]), statistics.mean(cpus[2])


def timed(cmd: list[str], cwd: Path, env: dict[str, str]) -> tuple[float, subprocess.CompletedProcess]:
    start = time.perf_counter()
    proc = subprocess.run(cmd, cwd=cwd, env=env, capture_output=True, text=True)
    return time.perf_counter() - start, proc


def analyses(runs: Path) -> dict[str, dict]:
    out = {}
    for p in sorted(runs.glob("*.analysis.json")):
        doc = json.loads(p.read_text(encoding="utf-8"))
        doc.pop("created_utc", None)
        out[p.name] = doc
    return out


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--runs", type=int, default=20)
    parser.add_argument("--repeat", type=int, default=3)
    parser.add_argument("--all-mls", action="store_true", help="also a folder of as many MLS runs (a second figure)")
    args = parser.parse_args()
    env = {k: v for k, v in os.environ.items() if k != "COACTBENCH_DB"}
    env["OPENBLAS_NUM_THREADS"] = "1"
    cli = [sys.executable, "-m", "coactbench.cli"]
    with tempfile.TemporaryDirectory(prefix="bench-parallel-") as tmp:
        root = Path(tmp)
        start = time.perf_counter()
        make_runs(root / "made", args.runs)
        size = sum(p.stat().st_size for p in (root / "made").iterdir())
        print(
            f"{args.runs} runs (step and mls, seeds 1-{(args.runs + 1) // 2}), {size / 1e6:.1f} MB, "
            f"made in {time.perf_counter() - start:.1f} s; {os.cpu_count()} cores; medians of {args.repeat}"
        )

        def fresh(tag: str, made: str = "made") -> Path:
            where = root / tag
            shutil.rmtree(where, ignore_errors=True)
            shutil.copytree(root / made, where / "runs")
            return where

        def analyze_figure(made: str, label: str) -> None:
            """analyze of a fresh copy of root/made: --jobs 1 and --jobs 2 alternated, their medians, ratio, ceiling."""
            ceiling = machine_ceiling()
            workload, cpu_alone, cpu_two = analysis_ceiling(root / made)
            before = load()
            times: dict[int, list[float]] = {1: [], 2: []}
            outputs: dict[int, tuple] = {}
            for _ in range(args.repeat):
                for jobs in (1, 2):
                    where = fresh(f"analyze-{jobs}", made)
                    took, proc = timed([*cli, "analyze", "--jobs", str(jobs)], where, env)
                    times[jobs].append(took)
                    outputs[jobs] = (proc.returncode, proc.stdout, proc.stderr, analyses(where / "runs"))
            same = outputs[1] == outputs[2]
            t1, t2 = statistics.median(times[1]), statistics.median(times[2])
            print(
                f"analyze {label}  --jobs 1: {t1:6.2f} s   --jobs 2: {t2:6.2f} s   ratio {t1 / t2:.2f}x (goal >= 1.7x)   "
                f"exit {outputs[1][0]}/{outputs[2][0]}, {len(outputs[1][3])} analyses, output {'identical' if same else 'DIFFERS'}"
            )
            print(
                f"    this machine's ceiling (2 processes of arithmetic against 1): {ceiling:.2f}x before, "
                f"{machine_ceiling():.2f}x after; {before} before, {load()} after"
            )
            print(
                f"    the analysis's own ceiling (the same runs on 2 warm processes against 1, nothing written): "
                f"{workload:.2f}x; a run's CPU {cpu_alone:.3f} s alone, {cpu_two:.3f} s two at a time"
            )

        # analyze: every run in runs/ lacking a current analysis
        analyze_figure("made", f"{args.runs} runs (step and mls)")
        if args.all_mls:
            make_runs(root / "made-mls", args.runs, ("mls",))
            analyze_figure("made-mls", f"{args.runs} MLS runs, no step run (a second figure, not the goal's)")

        # catalog index of the analysed folder (results to record), into a new SQLite catalog each time
        analysed = root / "analyze-1"
        rows: dict[str, list[tuple[float, float]]] = {"1": [], "2": [], "2 (pool forced)": []}
        for _ in range(args.repeat):
            for label in rows:
                db = root / "catalog.sqlite"
                db.unlink(missing_ok=True)
                jobs = label.split()[0]
                head = [sys.executable, "-c", FORCED_POOL] if "forced" in label else cli
                took, proc = timed(
                    [*head, "catalog", "index", "runs", "--db", str(db), "--jobs", jobs, "--json"], analysed, env
                )
                if proc.returncode != 0:
                    raise SystemExit(f"catalog index --jobs {jobs} failed: {proc.stderr}")
                rows[label].append((took, json.loads(proc.stdout)["seconds"]))
        print(f"catalog index ({load()})")
        base = statistics.median(w for w, _ in rows["1"])
        base_index = statistics.median(s for _, s in rows["1"])
        for label, figures in rows.items():
            wall = statistics.median(w for w, _ in figures)
            index = statistics.median(s for _, s in figures)
            print(
                f"catalog index  --jobs {label:<16} {wall:6.2f} s wall (ratio {base / wall:.2f}x), "
                f"indexing {index:5.3f} s (ratio {base_index / index:.2f}x)"
            )


if __name__ == "__main__":
    main()
