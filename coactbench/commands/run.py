"""`coactbench run`: run a protocol on the simulated or the serial rig and record it."""

from __future__ import annotations

import sys
from collections.abc import Iterator
from contextlib import contextmanager
from datetime import UTC, datetime
from pathlib import Path

import typer
from rich.console import Console
from rich.progress import BarColumn, Progress, TextColumn, TimeElapsedColumn

from ..backends import DeviceName, open_devices
from ..devices.clock import RT_PRIORITY, rt_priority_problems
from ..errors import InputError, Interrupted
from ..protocol import load_protocol
from ..rig import load_rig
from ..runner import run_protocol
from ..storage import run_file_name
from ._render import print_sweep_results, wait_for_enter

console = Console(highlight=False, soft_wrap=True)  # a path is never broken across lines


def register(app: typer.Typer) -> None:
    app.command("run")(run)


def run(
    protocol_file: Path = typer.Argument(..., metavar="PROTOCOL.yaml", help="The protocol to run."),
    rig_file: Path | None = typer.Option(
        None, "--rig", metavar="RIG.yaml", help="Rig file (default: the built-in paper rig)."
    ),
    device: DeviceName = typer.Option(
        "sim", "--device", metavar="{sim,serial}", help="sim (the simulated rig) or serial (the real rig)."
    ),
    out_dir: Path = typer.Option(Path("runs"), "--out", metavar="DIR", help="Folder for the run file."),
    out_file: Path | None = typer.Option(
        None, "-o", metavar="FILE.h5", help="Exact run file to write (a sweep: the folder for its runs)."
    ),
    seed: int | None = typer.Option(None, "--seed", help="Seed of the simulated rig (default: the rig's)."),
    realtime: bool = typer.Option(False, "--realtime", help="Pace the simulation at wall-clock speed."),
    operator: str = typer.Option("", "--operator", metavar="NAME", help="Who runs it (recorded)."),
    dry_run: bool = typer.Option(False, "--dry-run", help="Validate and print the plan; touch no device."),
    quiet: bool = typer.Option(
        False, "--quiet", "-q", help="No progress bar; on the real rig, no operator instructions and no Enter to start."
    ),
    workers: int | None = typer.Option(
        None, "--workers", min=1, metavar="N", help="A sweep's simulated points on N processes (default: one per core)."
    ),
    scheduler: str | None = typer.Option(
        None, "--scheduler", metavar="ADDRESS", help="Run a sweep's simulated points on this Dask cluster instead."
    ),
    rt_priority: int = typer.Option(
        RT_PRIORITY,
        "--rt-priority",
        metavar="N",
        help="On the wall clock (--device serial, --realtime), run the loop under SCHED_FIFO at priority N "
        "(1-99) where the system permits; 0: normal priority.",
    ),
) -> None:
    """Run PROTOCOL.yaml and write runs/<UTC>_<name>.h5 (its path is printed); a sweep (z_width) writes a folder."""
    problems = rt_priority_problems(rt_priority)
    if problems:
        raise InputError(problems[0])
    rig = load_rig(rig_file)
    loaded = load_protocol(protocol_file, rig.config)
    err = Console(stderr=True, highlight=False, soft_wrap=True)  # one line per warning, never wrapped
    for warning in loaded.warnings:
        err.print(f"warning: {warning}", markup=False)
    from ..rig import overdue_instruments

    for what in overdue_instruments(rig.config):
        err.print(f"warning: {what} is past its calibration due date", markup=False)
    p = loaded.model
    seed = rig.config.sim.seed if seed is None else seed
    from ..devices.serial import has_ports

    real_rig = has_ports(rig.config)  # a rig without ports is refused for that first, on serial
    if device == "serial" and real_rig:
        from ..protocol import serial_link_problem

        problem = serial_link_problem(loaded, rig.config)
        if problem:
            raise InputError(problem)  # before the ports are opened: nothing moves, nothing is written
    elif device == "sim" and real_rig:
        err.print(
            f"note: {rig.source} names serial ports, but this run is on the simulated rig; "
            f"give --device serial to run the real one",
            markup=False,
        )
    if dry_run:
        _print_plan(loaded, rig)
        return
    if out_file is None and out_dir.exists() and not out_dir.is_dir():
        raise InputError(
            f"{out_dir}: --out names the folder for run files, and this is a file; name the run file with -o"
        )
    path = out_file if out_file is not None else out_dir / run_file_name(p.name, datetime.now(UTC))
    if loaded.kind.points(p):
        if out_file is not None and out_file.suffix == ".h5":
            raise InputError(
                f"-o {out_file}: {p.kind} is a sweep, one run file per point in a folder: give -o the folder "
                f"({out_file.with_suffix('')}), or --out DIR"
            )
        with _loop_scheduling(rt_priority if device == "serial" else 0, err):
            _run_sweep(loaded, rig, path.with_suffix(""), device, seed, workers, scheduler, quiet, err)
        return
    if workers is not None or scheduler is not None:
        raise InputError(f"--workers/--scheduler: {p.kind} is one run, not a sweep")
    if path.exists():
        raise InputError(f"{path}: the run file already exists; run files are never overwritten")
    wall_clock = device == "serial" or realtime
    with _loop_scheduling(rt_priority if wall_clock else 0, err):
        result = _run_one(loaded, rig, path, device, seed, realtime, operator, quiet, err)
    from ..catalog import index_if_present

    for warning in index_if_present([result.path]):
        err.print(f"warning: {warning}", markup=False)
    if result.status != "complete":
        console.print(f"{result.path}", markup=False)
        from ..errors import DeviceError

        raise DeviceError(f"run {result.status}: {result.reason}; samples kept in {result.path}")
    if result.reason and not quiet:
        Console(stderr=True, highlight=False).print(f"note: {result.reason}", markup=False)
    if not quiet:
        _print_summary(result, loaded, err)
    console.print(f"{result.path}", markup=False)


def _run_one(loaded, rig, path: Path, device: str, seed: int, realtime: bool, operator: str, quiet: bool, err):
    """Open the devices, brief the operator on the real rig, run with a progress bar at a terminal."""
    p, duration_s = loaded.model, loaded.schedule.duration_s
    devices = open_devices(device, rig, p, seed, realtime=realtime)
    if device == "serial" and not quiet:
        _brief_operator(p, duration_s, devices, err)
    show_progress = not quiet and console.is_terminal
    if show_progress:
        with Progress(
            TextColumn("[bold]{task.description}"),
            BarColumn(),
            TextColumn("{task.fields[sim]}"),
            TimeElapsedColumn(),
            TextColumn("{task.fields[live]}"),
            console=console,
            transient=True,
        ) as bar:
            task = bar.add_task(p.name, total=duration_s, sim="", live="")
            phase_of = _phases(loaded)
            # a kind that answers contacts may end before its plan (the sweep stops at its first)
            planned = f"{'at most ' if loaded.kind.watches_contact else ''}{duration_s:.2f} s"

            def progress(t_s: float, link_deg: float, force_n: float) -> None:
                bar.update(
                    task,
                    description=f"{p.name}: {phase_of(t_s)}",
                    completed=t_s,
                    sim=f"{t_s:6.2f} s of {planned}",
                    live=f"link {link_deg:+7.3f} deg  force {force_n:+6.2f} N",
                )

            result = run_protocol(loaded, rig, devices, path, seed=seed, operator=operator, progress=progress)
    else:
        result = run_protocol(loaded, rig, devices, path, seed=seed, operator=operator)
    return result


@contextmanager
def _loop_scheduling(priority: int, err: Console) -> Iterator[None]:
    """The run's loop under SCHED_FIFO (devices/clock.py) on the wall clock; a note where it cannot be."""
    from ..devices.clock import realtime_scheduling

    with realtime_scheduling(priority) as scheduling:
        if priority and scheduling.policy == "normal":
            err.print(f"note: the loop runs at normal priority: {scheduling.note}", markup=False)
        yield


def _short(text: str, width: int = 40) -> str:
    return text if len(text) <= width else text[: width - 1].rsplit(" ", 1)[0] + "…"


def _phases(loaded):
    """t_s -> the name of the schedule's segment under way (its first clause, kept short)."""
    import bisect

    schedule = loaded.schedule
    starts = [schedule.seconds(s.start_tick) for s in schedule.segments]
    names = [_short(s.what.split(";")[0].split(":")[0]) for s in schedule.segments]

    def phase_of(t_s: float) -> str:
        return names[max(bisect.bisect_right(starts, t_s) - 1, 0)] if names else ""

    return phase_of


# how many results the closing summary shows: those the protocol limits, then the paper's
SUMMARY_RESULTS = 4


def _print_summary(result, loaded, err: Console) -> None:
    """The run in a few lines: how it ended, a quick analysis's headline results and verdicts (not
    saved: `analyze` writes the analysis), and the commands to type next. On stderr, so that
    stdout stays the run file's path for scripts."""
    from ..analyze import analyze_run, overall_outcome
    from ..errors import CoactError
    from ..formatting import fmt_number
    from ..storage import read_run
    from ._render import OUTCOME_STYLE

    p = loaded.model
    planned_s = loaded.schedule.duration_s
    ended = f"{result.duration_s:.2f} s" + (
        f" of {planned_s:.2f} s planned" if result.duration_s < planned_s - 1e-9 else ""
    )
    err.print(
        f"[bold]{p.name}[/]: {result.status}, {ended}, {result.samples} samples at {p.sample_hz:g} Hz",
        highlight=False,
    )
    try:
        analysis = analyze_run(read_run(result.path, with_truth=False))
    except (CoactError, ValueError) as exc:
        err.print(f"quick analysis: not possible ({exc})", markup=False)
        analysis = None
    if analysis is not None:
        specs = {s.name: s for s in loaded.kind.results}
        numeric = {n: r for n, r in analysis.results.items() if isinstance(r.value, (int, float))}
        chosen = [n for n in analysis.verdicts if n in numeric]
        chosen += [n for n, s in specs.items() if s.paper is not None and n in numeric and n not in chosen]
        chosen += [n for n in numeric if n not in chosen]
        for name in chosen[:SUMMARY_RESULTS]:
            r, verdict = numeric[name], analysis.verdicts.get(name)
            judged = ""
            if verdict is not None:
                style = OUTCOME_STYLE[verdict.outcome]
                bounds = " ".join(f"{k} {fmt_number(v)}" for k, v in verdict.limit.items() if v is not None)
                judged = f"  [{style}]{verdict.outcome.upper()}[/] ({bounds})"
            err.print(f"  {name} = {fmt_number(r.value)} {r.unit}".rstrip() + judged, highlight=False)
        if analysis.verdicts:
            outcome = overall_outcome({n: {"outcome": v.outcome} for n, v in analysis.verdicts.items()}, result.status)
            err.print(
                f"  verdict: [{OUTCOME_STYLE[outcome]}]{outcome.upper()}[/] on {len(analysis.verdicts)} limit(s)",
                highlight=False,
            )
    err.print(
        f"next: coactbench analyze {result.path}   (judges it and writes its .analysis.json), then coactbench report",
        markup=False,
    )


def _run_sweep(
    loaded, rig, folder: Path, device: str, seed: int, workers, scheduler, quiet: bool, err: Console
) -> None:
    """A sweep: its points on a pool, a Dask cluster or (the real rig) in order with a prompt before each."""
    from ..errors import DeviceError
    from ..sweep import SweepProgress, run_sweep

    n = len(loaded.kind.points(loaded.model) or [])
    before: dict = {}  # the previous point's values, to say what changed (the grip is the operator's to change)

    def prompt(point, total: int) -> bool:
        if quiet or not sys.stdin.isatty():
            return True
        values = ", ".join(f"{k} {v}" for k, v in point.values.items())
        err.print(f"point {point.index + 1}/{total}: {point.label} ({values})", markup=False)
        changed = [f"{k} {before[k]} to {v}" for k, v in point.values.items() if k in before and before[k] != v]
        if changed:
            err.print(f"changed since the last point: {', '.join(changed)}", markup=False)
        before.update(point.values)
        if loaded.model.operator.instructions:
            err.print(f"operator: {loaded.model.operator.instructions}", markup=False)
        return wait_for_enter(err, "Press Enter to run it (Ctrl-C stops the sweep) ")

    show = not quiet and console.is_terminal and device != "serial"
    with Progress(
        TextColumn("[bold]{task.description}"),
        BarColumn(),
        TextColumn("{task.fields[counts]}"),
        TimeElapsedColumn(),
        console=console,
        transient=True,
        disable=not show,
    ) as bar:
        task = bar.add_task(loaded.model.name, total=n, counts="")

        def progress(at: SweepProgress) -> None:
            counts = f"{at.done} done, {at.running} running, {at.left} left" + (
                f", {at.failed} failed" if at.failed else ""
            )
            bar.update(task, completed=at.done, counts=counts)
            if not show and not quiet:
                err.print(f"sweep: {counts}", markup=False)

        result = run_sweep(
            loaded,
            rig,
            folder,
            seed=seed,
            device=device,
            workers=workers,
            scheduler=scheduler,
            progress=progress,
            prompt=prompt if device == "serial" else None,
        )
    console.print(f"{result.folder}", markup=False)
    if result.status == "interrupted":
        raise Interrupted(f"sweep stopped: {result.reason}; finished points kept in {result.folder}")
    if result.status != "complete":
        raise DeviceError(f"sweep {result.status}: {result.reason}; finished points kept in {result.folder}")
    if not quiet:
        print_sweep_results(console, result.results)


def _brief_operator(p, duration_s: float, devices, err: Console) -> None:
    """On the real rig a person is the hand: tell them what to do, and at a terminal wait for them.

    The devices are open (so a missing one fails before anyone gets ready) but the USM is
    not enabled yet; cancelling here writes nothing.
    """
    if p.operator.instructions:
        err.print(f"operator: {p.operator.instructions}", markup=False)
    if not sys.stdin.isatty():
        return  # a script drives this run: start at once
    if not wait_for_enter(err, f"{p.name}: {duration_s:.1f} s. Press Enter to start (Ctrl-C cancels) "):
        devices.close()
        err.print("", markup=False)
        raise Interrupted("cancelled before the start; no run file was written")


def _print_plan(loaded, rig) -> None:
    from ..planning import plan
    from ._render import render_plan

    render_plan(console, plan(loaded, rig), segments=True)
    console.print("dry run: no device was touched and no file was written")
