"""30 SIGKILLs at random moments of `coactbench run --realtime` (issue 12, class 2).

A third of the kills land uniformly over the whole run, the rest within 30 ms of the moment the
close began in an unkilled run (its `ended_utc`, from the start of its process) (the close window: the final state recorded, the SWMR file closed,
the final form copied, fsynced and renamed). For each kill: does the file open in coactbench, and
is every sample older than 1 s at the moment of the kill in it? Prints one line per kill and the
totals. The moments are random (seeded), the checks are not timed: a sample is "older than 1 s" by
the run's own clock, from its recorded start and its ticks' recorded lateness.

    python benchmarks/campaign_sigkill.py [KILLS] [SEED]
"""

from __future__ import annotations

import random
import signal
import subprocess
import sys
import tempfile
import time
from collections import Counter
from datetime import UTC, datetime
from pathlib import Path

PROTOCOL = Path(__file__).resolve().parents[1] / "protocols" / "step.yaml"
CLOCK_START_S = 0.3  # the paced clock starts after the devices open and the force zero is measured (0.2 s)


def command(out: Path) -> list[str]:
    return [sys.executable, "-m", "coactbench.cli", "run", str(PROTOCOL), "-o", str(out), "--realtime", "--quiet"]


def one_run_s(folder: Path) -> tuple[float, float]:
    """An unkilled run, from the start of its process: (when its close began, when it exited), in s."""
    from coactbench.storage import read_run

    t0_wall, t0 = time.time(), time.monotonic()
    out = folder / "whole.h5"
    subprocess.run(command(out), check=True, capture_output=True)
    whole_s = time.monotonic() - t0
    ended = datetime.strptime(read_run(out).attrs["ended_utc"], "%Y-%m-%dT%H:%M:%S.%fZ").replace(tzinfo=UTC)
    return ended.timestamp() - t0_wall, whole_s


def kill_at(out: Path, after_s: float) -> tuple[str, float | None]:
    """Start a run, SIGKILL it after_s later; (how it ended, the wall time of the kill or None)."""
    proc = subprocess.Popen(command(out), stdout=subprocess.DEVNULL, stderr=subprocess.DEVNULL)
    time.sleep(after_s)
    if proc.poll() is not None:
        return "finished before the kill", None
    proc.send_signal(signal.SIGKILL)
    killed_at = time.time()
    proc.wait()
    return "killed", killed_at


def check(out: Path, killed_at: float | None) -> tuple[str, str]:
    """(the moment the file shows it was killed at, "" or what is wrong)."""
    from coactbench.errors import InputError
    from coactbench.storage import read_run

    if not out.exists():
        return "before the file existed", ""
    try:
        run = read_run(out)
    except InputError as exc:
        return "?", f"does not open: {exc}"
    if run.interrupted:
        moment = "mid-run"
    elif run.final_form:
        moment = "after the close" if killed_at is None else "killed after the final form"
    else:
        moment = "close window: state recorded" if run.left_open else "close window: SWMR file closed"
    if run.samples_sha256 != run.computed_samples_sha256():  # recorded, or for a killed run of what it holds
        return moment, "samples_sha256 does not match the samples"
    if killed_at is not None and run.interrupted:
        started = datetime.strptime(run.attrs["started_utc"], "%Y-%m-%dT%H:%M:%S.%fZ").replace(tzinfo=UTC)
        elapsed_s = killed_at - started.timestamp()
        lag_s = float(run.samples["tick_late"].max()) if run.n else 0.0
        need_s = elapsed_s - 1.0 - CLOCK_START_S - lag_s  # the run's time of the newest sample older than 1 s
        last_s = float(run.samples["t"][-1]) if run.n else -1.0
        if need_s > 0 and last_s < need_s - 1e-9:
            return moment, f"samples end at {last_s:.3f} s; those to {need_s:.3f} s are older than 1 s"
    if not run.interrupted and run.status != "complete":
        return moment, f"status {run.status}"
    return moment, ""


def main() -> None:
    kills = int(sys.argv[1]) if len(sys.argv) > 1 else 30
    rng = random.Random(int(sys.argv[2]) if len(sys.argv) > 2 else 12)
    with tempfile.TemporaryDirectory() as tmp:
        folder = Path(tmp)
        close_s, whole_s = one_run_s(folder)
        print(
            f"an unkilled --realtime run of {PROTOCOL.name}: its close began {close_s:.3f} s after its process "
            f"started, which exited at {whole_s:.3f} s"
        )
        moments, failures = Counter(), 0
        for i in range(kills):
            if i % 3 == 0:
                after_s = rng.uniform(0.2, whole_s)
            else:
                after_s = rng.uniform(close_s - 0.03, close_s + 0.03)
            out = folder / f"kill-{i:02d}.h5"
            how, killed_at = kill_at(out, after_s)
            moment, wrong = check(out, killed_at)
            moments[moment] += 1
            failures += bool(wrong)
            print(f"{i + 1:3d}  kill at {after_s:6.3f} s  {how:26s} {moment:32s} {wrong or 'ok'}")
            for leftover in folder.glob(".*.closing"):
                leftover.unlink()
    print()
    print(f"kills: {kills}; every file opened and kept every sample older than 1 s: {kills - failures} of {kills}")
    for moment, count in sorted(moments.items()):
        print(f"  {moment:36s} {count}")


if __name__ == "__main__":
    main()
