"""Peak memory of `coactbench analyze` and `report` on a 60-minute free-space run, and the run file's size
and the writer's cost with the compressed final form (issue 14, item 3; decision 0020).

Makes (or, with --reuse FILE, takes) a free-space run of --minutes (protocols/free.yaml with its
duration_s changed) and a short baseline run of --baseline-minutes, then in a fresh process each
(os.wait4's rusage of that child alone):

- `coactbench analyze` and `coactbench report` of both runs: peak RSS and wall time;
- the old whole-file path of analyze on the long run, in the same run: every channel read whole
  (`read_run`), the samples checked, and the free-space analysis on whole arrays
  (`backdrive_analysis`, `contact_intervals`), which is what `analyze` did before;
- a process that only imports what analyze imports (the floor no streaming goes below).

Then the file: bytes per sample of the long run's final form (compressed) beside the raw bytes
of its channels, and the writer's cost per row: the long run's first --writer-rows rows appended
one by one through `RunWriter` and closed, once with the compressed final form and once with the
old close (a byte copy of the SWMR file), best of --repeats. Machine load from os.getloadavg.

    python benchmarks/bench_long_run_memory.py [--minutes 60] [--reuse RUN.h5] [--keep DIR]
"""

from __future__ import annotations

import argparse
import os
import shutil
import subprocess
import sys
import tempfile
import time
from pathlib import Path

import h5py
import yaml

ROOT = Path(__file__).resolve().parents[1]
GOAL_MB = 300.0
# issue 14, as filed (60-minute free-space run): analyze 805 MB, report 571 MB, files 121 B a sample
FILED = {"analyze": 805.0, "report": 571.0}
GOAL_BYTES_PER_SAMPLE = 60.0
GOAL_US_PER_ROW = 1.0

OLD_ANALYZE = """
import sys
from coactbench.analysis.backdrive import backdrive_analysis
from coactbench.analysis.contact import contact_intervals
from coactbench.analyze import run_protocol_model, run_rig, verify_samples
from coactbench.storage import read_run
run = read_run(sys.argv[1], with_truth=False)  # every channel whole, as analyze read it before
verify_samples(run)
rig = run_rig(run)
s = run.samples
gap = s["link"] - s["constraint"]
contact_intervals(gap, rig.geometry.max_clearance_deg, rig.link_encoder.resolution_deg)
backdrive_analysis(
    s["t"], s["link"], s["force"][:, rig.force_sensor.axis_index], rig.geometry.link_radius_m,
    resolution_deg=rig.link_encoder.resolution_deg,
)
"""
FLOOR = "import coactbench.commands.analyze, coactbench.kinds.free_space, scipy.signal, scipy.stats"


def child(cmd: list[str], cwd: Path) -> tuple[float, float]:
    """Run cmd in a fresh process: (its own peak RSS in MB, its wall time in s)."""
    t0 = time.perf_counter()
    proc = subprocess.Popen(cmd, cwd=cwd, stdout=subprocess.DEVNULL, stderr=subprocess.PIPE)
    _, status, usage = os.wait4(proc.pid, 0)
    elapsed = time.perf_counter() - t0
    err = proc.stderr.read().decode() if proc.stderr else ""
    code = os.waitstatus_to_exitcode(status)
    if code not in (0, 3):  # 3: a limit failed, still a measurement
        raise SystemExit(f"{' '.join(cmd)} exited {code}:\n{err}")
    return usage.ru_maxrss / 1024.0, elapsed  # ru_maxrss is in KiB


def make_run(folder: Path, minutes: float) -> tuple[Path, float]:
    doc = yaml.safe_load((ROOT / "protocols" / "free.yaml").read_text())
    doc["duration_s"] = minutes * 60.0
    doc["name"] = f"free-{minutes:g}min"
    protocol = folder / f"free-{minutes:g}min.yaml"
    protocol.write_text(yaml.safe_dump(doc, sort_keys=False))
    out = folder / f"free-{minutes:g}min.h5"
    out.unlink(missing_ok=True)
    t0 = time.perf_counter()
    cmd = [sys.executable, "-m", "coactbench.cli", "run", str(protocol), "-o", str(out), "-q"]
    subprocess.run(cmd, check=True, stdout=subprocess.DEVNULL)
    return out, time.perf_counter() - t0


def raw_bytes_per_sample(path: Path) -> tuple[int, float, float]:
    """(samples, the file's bytes per sample, its channels' raw bytes per sample)."""
    with h5py.File(path, "r") as f:
        n = f["samples/t"].shape[0]
        raw = 0
        for group in ("samples", "truth"):
            for ds in f[group].values() if group in f else ():
                raw += ds.size * ds.dtype.itemsize
    return n, path.stat().st_size / n, raw / n


def writer_cost(source: Path, rows: int, folder: Path, compressed: bool) -> tuple[float, float]:
    """(µs per row appending `rows` rows of `source` one by one and closing, the final file's bytes per sample)."""
    from coactbench.storage import writer as writer_module
    from coactbench.storage.writer import RunWriter

    with h5py.File(source, "r") as f:
        s = {name: f["samples"][name][:rows] for name in f["samples"]}
        truth = {name: f["truth"][name][:rows] for name in f["truth"]} if "truth" in f else {}
    columns = list(zip(s["t"], s["command"], s["constraint"], s["link"], s["force"], s["mode"], s["tick_late"]))
    truth_rows = list(zip(*truth.values())) if truth else [None] * rows
    saved = writer_module._copy_compressed
    if not compressed:
        writer_module._copy_compressed = shutil.copyfile  # the old close: the SWMR file copied byte for byte
    try:
        path = folder / f"writer-{'deflate' if compressed else 'raw'}.h5"
        path.unlink(missing_ok=True)
        w = RunWriter(
            path,
            attrs={"kind": "free_space", "name": "bench"},
            protocol_yaml="kind: free_space\n",
            rig_yaml="rig_id: bench\n",
            truth_names=dict.fromkeys(truth, ""),
        )
        t0 = time.perf_counter()
        for (t, cmd, con, link, force, mode, late), tr in zip(columns, truth_rows):
            w.append(float(t), float(cmd), float(con), float(link), tuple(force), int(mode), float(late), tr)
        w.close("complete")
        elapsed = time.perf_counter() - t0
    finally:
        writer_module._copy_compressed = saved
    return elapsed / rows * 1e6, path.stat().st_size / rows


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    parser.add_argument("--minutes", type=float, default=60.0, help="length of the long run (default 60)")
    parser.add_argument("--baseline-minutes", type=float, default=5.0, help="length of the baseline run (default 5)")
    parser.add_argument("--reuse", type=Path, help="a long free-space run file to measure instead of making one")
    parser.add_argument("--keep", type=Path, help="a folder to keep the runs in (default: a temporary one)")
    parser.add_argument("--writer-rows", type=int, default=300_000, help="rows for the writer's cost (default 300000)")
    parser.add_argument("--repeats", type=int, default=3, help="best of this many writer timings (default 3)")
    args = parser.parse_args()
    with tempfile.TemporaryDirectory() as tmp:
        folder = args.keep or Path(tmp)
        folder.mkdir(parents=True, exist_ok=True)
        if args.reuse:
            long_run, made_s = folder / args.reuse.name, None
            if long_run.resolve() != args.reuse.resolve():
                shutil.copyfile(args.reuse, long_run)
        else:
            long_run, made_s = make_run(folder, args.minutes)
        short_run, _ = make_run(folder, args.baseline_minutes)
        print(f"load average          {' '.join(f'{x:.2f}' for x in os.getloadavg())} (2 cores shared)")
        if made_s is not None:
            print(f"long run made in      {made_s:.1f} s")
        cli = [sys.executable, "-m", "coactbench.cli"]
        floor_mb, _ = child([sys.executable, "-c", FLOOR], folder)
        old_mb, old_s = child([sys.executable, "-c", OLD_ANALYZE, str(long_run)], folder)
        rows = []
        for run in (short_run, long_run):
            n, _, _ = raw_bytes_per_sample(run)
            minutes = n / 1000.0 / 60.0
            a_mb, a_s = child([*cli, "analyze", str(run)], folder)
            r_mb, r_s = child([*cli, "report", str(run), "-o", str(folder / f"{run.stem}.html")], folder)
            rows.append((minutes, a_mb, a_s, r_mb, r_s))
        print(f"imports alone         {floor_mb:6.0f} MB peak RSS (what analyze imports)")
        print(f"{'run':>9} {'analyze MB':>11} {'s':>6} {'report MB':>10} {'s':>6}")
        for minutes, a_mb, a_s, r_mb, r_s in rows:
            print(f"{minutes:6.1f} min {a_mb:11.0f} {a_s:6.1f} {r_mb:10.0f} {r_s:6.1f}")
        minutes = rows[-1][0]
        print(f"old whole-file analysis of the {minutes:.0f}-min run: {old_mb:.0f} MB peak RSS, {old_s:.1f} s")
        print(
            f"goal: under {GOAL_MB:.0f} MB each; as filed: analyze {FILED['analyze']:.0f} MB, "
            f"report {FILED['report']:.0f} MB for 60 min"
        )
        n, file_bps, raw_bps = raw_bytes_per_sample(long_run)
        print(
            f"run file              {file_bps:.1f} B per sample (its channels raw: {raw_bps:.1f} B); "
            f"goal <= {GOAL_BYTES_PER_SAMPLE:.0f}"
        )
        wrows = min(args.writer_rows, n)
        costs = {}
        for compressed in (False, True):
            best = min(writer_cost(long_run, wrows, folder, compressed) for _ in range(args.repeats))
            costs[compressed] = best
        (raw_us, raw_b), (z_us, z_b) = costs[False], costs[True]
        print(f"writer, {wrows} rows, appended one by one and closed (best of {args.repeats}):")
        print(f"  old close (byte copy)    {raw_us:.2f} us/row, {raw_b:.1f} B per sample")
        print(f"  compressed final form    {z_us:.2f} us/row, {z_b:.1f} B per sample")
        print(f"  compression costs        {z_us - raw_us:+.2f} us/row (goal < {GOAL_US_PER_ROW:g})")
        print(f"load average          {' '.join(f'{x:.2f}' for x in os.getloadavg())}")


if __name__ == "__main__":
    main()
