"""Tick lateness of `run --device serial` over the emulator's ptys, at 100 Hz and 1000 Hz.

The emulator runs as its own process (`coactbench sim serve`), as a board would; the run
happens in this process through open_serial_rig and the runner. Four loops, each run
`--repeats` times, interleaved, in the same benchmark:

- `sleep`: the plain sleep, the flush at once (before issue 14);
- `+spin`: the clock's sleep then spin (`SPIN_S`, commit ad783a0);
- `+sliced`: and the flush written in slices in the loop's slack (RunWriter(sliced=True)):
  the runner as it is.

For each: the tick lateness p50 / p99 / max (the median over the repeats, and over all of
their ticks pooled), the ticks more than 1 ms late, the wall time and the link statistics,
and how late the ticks that followed flush work started (the tick after each flush at once,
or after each slice): the flush's own share of the lateness.
Nothing is asserted: the figures depend on the machine and on what else runs on it.

    python benchmarks/bench_serial_timing.py [--seconds 5] [--rates 100,1000] [--repeats 3]
"""

from __future__ import annotations

import argparse
import itertools
import os
import tempfile
import time
from pathlib import Path

import numpy as np
from _emulator import emulator

STEP = """\
kind: step
name: bench-step-{hz}
command_hz: 100
sample_hz: {hz}
settle_s: 0.2
amplitudes_deg: [1, 4, 8]
hold_s: {hold_s}
return_to_zero: true
"""


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--seconds", type=float, default=5.0, help="length of each run (s)")
    parser.add_argument("--repeats", type=int, default=3, help="runs of each loop, interleaved")
    parser.add_argument("--rates", default="100,1000", help="sample rates to measure, comma-separated (Hz)")
    parser.add_argument(
        "--emulator-rt-priority",
        type=int,
        default=None,
        help="the emulator's --rt-priority (default: sim serve's own, SCHED_FIFO where permitted; 0: normal)",
    )
    args = parser.parse_args()

    from coactbench import runner
    from coactbench.devices import clock
    from coactbench.devices.serial import open_serial_rig
    from coactbench.protocol import protocol_from_text
    from coactbench.rig import load_rig
    from coactbench.runner import run_protocol
    from coactbench.storage import RunWriter, read_run

    class Counted(RunWriter):
        """The runner's recorder, noting after which tick (row) each piece of flush work was done."""

        def __init__(self, *args, **kwargs):
            super().__init__(*args, **kwargs)
            self.appended = 0
            self.worked_after: list[int] = []  # the row after which a flush or a slice was written

        def append(self, *args, **kwargs):
            self.appended += 1
            super().append(*args, **kwargs)

        def flush(self):
            self.worked_after.append(self.appended - 1)
            super().flush()

        def flush_step(self):
            self.worked_after.append(self.appended - 1)
            return super().flush_step()

    class FlushAtOnce(Counted):
        """The recorder as it was: a due flush written at once, inside the tick that made it due."""

        def __init__(self, *args, **kwargs):
            kwargs["sliced"] = False
            super().__init__(*args, **kwargs)

    writers: list[Counted] = []

    def recorder(cls):
        def make(*args, **kwargs):
            w = cls(*args, **kwargs)
            writers.append(w)
            return w

        return make

    spin = clock.SPIN_S
    loops = (
        ("sleep", 0.0, FlushAtOnce, 0),
        ("+spin", spin, FlushAtOnce, 0),
        ("+sliced", spin, Counted, 0),
        ("+fifo", spin, Counted, clock.RT_PRIORITY),  # the loop under SCHED_FIFO: `coactbench run` as it is
    )  # the clock's spin, the recorder, the loop's real-time priority
    emulator_options = () if args.emulator_rt_priority is None else ("--rt-priority", str(args.emulator_rt_priority))

    with tempfile.TemporaryDirectory() as tmp:
        tmp = Path(tmp)
        rig_path = tmp / "emulator-rig.yaml"
        with emulator(rig_path, *emulator_options) as serve:
            rig = load_rig(rig_path)
            print(
                f"serial timing over ptys ({os.cpu_count()} cores, load {os.getloadavg()[0]:.2f}); "
                f"{args.seconds:g} s step runs, commands at 100 Hz; emulator {_scheduling_of(serve.pid)}"
            )
            header = f"{'loop':>12}  {'sample_hz':>9}  {'p50 ms':>7}  {'p99 ms':>7}  {'max ms':>7}  {'>1 ms':>6}"
            print(header + f"  {'wall s':>7}  status    link usm / force_sensor")
            pooled: dict[tuple[str, float], list[np.ndarray]] = {}
            after_flush: dict[tuple[str, float], list[np.ndarray]] = {}
            summary: dict[tuple[str, float], list[tuple[float, float, float, int]]] = {}
            rates = [float(r) for r in args.rates.split(",")]
            for _, hz, (wait, spin_s, writer, priority) in itertools.product(range(args.repeats), rates, loops):
                clock.SPIN_S, runner.RunWriter = spin_s, recorder(writer)
                hold_s = max(round((args.seconds - 0.2) / 6, 2), 0.05)  # whole command periods
                loaded = protocol_from_text(
                    STEP.format(hz=f"{hz:g}", hold_s=f"{hold_s:.3f}"), rig.config, f"<bench {hz:g} Hz>"
                )
                devices = open_serial_rig(rig)
                path = tmp / f"bench-{hz:g}-{len(list(tmp.iterdir()))}.h5"
                t0 = time.perf_counter()
                with clock.realtime_scheduling(priority) as scheduling:
                    result = run_protocol(loaded, rig, devices, path, seed=0)
                wall = time.perf_counter() - t0
                if priority and scheduling.policy == "normal":
                    print(f"  ({wait}: the loop ran at normal priority: {scheduling.note})")
                run = read_run(path)
                path.unlink()
                late_ms = run.samples["tick_late"] * 1000
                # the ticks that followed flush work (a flush at once, or a slice): how late they started
                after = sorted({k + 1 for k in writers[-1].worked_after if 0 <= k + 1 < late_ms.size})
                after_flush.setdefault((wait, hz), []).append(late_ms[after])
                figures = (
                    float(np.percentile(late_ms, 50)),
                    float(np.percentile(late_ms, 99)),
                    float(late_ms.max()),
                    int(np.sum(late_ms > 1)),
                )
                pooled.setdefault((wait, hz), []).append(late_ms)
                summary.setdefault((wait, hz), []).append(figures)
                stats = {k: v for k, v in run.attrs.items() if k.startswith("link_")}
                usm = "/".join(str(stats[f"link_usm_{k}"]) for k in ("sent", "lost", "corrupted"))
                force = "/".join(str(stats[f"link_force_sensor_{k}"]) for k in ("lost", "corrupted", "gaps"))
                print(
                    f"{wait:>12}  {hz:9g}  {figures[0]:7.3f}  {figures[1]:7.3f}  {figures[2]:7.3f}  {figures[3]:6d}  "
                    f"{wall:7.2f}  {result.status:8}  sent/lost/corrupted {usm}; lost/corrupted/gaps {force}"
                )
            print(
                f"\nmedians over {args.repeats} runs of each loop; then every tick of them pooled (load {os.getloadavg()[0]:.2f})"
            )
            print(header + f"  {'pooled p50':>10}  {'p99':>6}  {'max':>6}   the ticks after flush work: n, p50, max")
            for (wait, hz), rows in summary.items():
                med = np.median(np.array(rows), axis=0)
                all_ms = np.concatenate(pooled[(wait, hz)])
                after = np.concatenate(after_flush[(wait, hz)])
                print(
                    f"{wait:>12}  {hz:9g}  {med[0]:7.3f}  {med[1]:7.3f}  {med[2]:7.3f}  {med[3]:6.0f}  "
                    f"{np.percentile(all_ms, 50):10.3f}  {np.percentile(all_ms, 99):6.3f}  {all_ms.max():6.2f}   "
                    f"{after.size:4d}, {np.percentile(after, 50) if after.size else 0:.3f}, "
                    f"{after.max() if after.size else 0:.3f} ms"
                )


def _scheduling_of(pid: int) -> str:
    """The policies of a process's threads as the kernel reports them (e.g. 'normal x1, SCHED_FIFO 20 x1')."""
    names = {os.SCHED_OTHER: "normal", os.SCHED_FIFO: "SCHED_FIFO"}
    seen: dict[str, int] = {}
    for tid in os.listdir(f"/proc/{pid}/task"):
        policy = os.sched_getscheduler(int(tid)) & ~os.SCHED_RESET_ON_FORK
        name = names.get(policy, str(policy))
        if policy == os.SCHED_FIFO:
            name += f" {os.sched_getparam(int(tid)).sched_priority}"
        seen[name] = seen.get(name, 0) + 1
    return "threads: " + ", ".join(f"{k} x{v}" for k, v in sorted(seen.items()))


if __name__ == "__main__":
    main()
