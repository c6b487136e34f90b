"""Sweeps: a protocol whose kind expands into points (Kind.points), each point its own seeded run.

The points of a simulated sweep run on a process pool (`workers`, the default: one per core)
or on an existing Dask cluster (`scheduler`, dask.distributed); on the real rig they run in
order, the operator prompted before each. Every point is a whole run of its own: its run file
`<label>.h5` in the sweep folder, its protocol the kind's model with the point fixed (so
`coactbench analyze` reads it like any run), its seed `seed + index` whatever ran it, so a pool
and a cluster give the same files sample for sample. Beside them `sweep.json` (the summary)
records the points, their files, seeds, statuses, sample hashes and per-point results, the
kind's sweep analysis (Kind.analyze_sweep), and how the sweep ended. The summary is rewritten
atomically as points finish, so a sweep stopped by Ctrl-C or a failed point keeps every
finished point's file and says why it stopped.
"""

from __future__ import annotations

import concurrent.futures as cf
import os
from collections.abc import Callable
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

import yaml

from .errors import InputError, Interrupted
from .interrupts import StopRequests
from .kinds.base import SweepPoint, jsonable
from .protocol import LoadedProtocol
from .rig import Rig
from .storage import utc_now, write_json_atomic

SUMMARY = "sweep.json"
FORMAT = "coactbench.sweep"


@dataclass(frozen=True)
class SweepProgress:
    """Where a sweep stands: points done, running and left (not started)."""

    done: int
    running: int
    left: int
    failed: int = 0


ProgressFn = Callable[[SweepProgress], None]
PromptFn = Callable[[SweepPoint, int], bool]  # (point, how many in all) -> go on


@dataclass(frozen=True)
class PointJob:
    """Everything a worker needs to run one point (picklable: it crosses to a process or a cluster)."""

    protocol_text: str
    protocol_source: str
    rig: Rig
    path: str
    seed: int
    index: int
    label: str
    values: dict[str, Any]
    device: str = "sim"


@dataclass
class SweepResult:
    folder: Path
    status: str  # complete, interrupted, failed
    reason: str
    points: list[dict[str, Any]] = field(default_factory=list)
    results: dict[str, Any] = field(default_factory=dict)


def point_protocol_text(point: SweepPoint) -> str:
    """The point's own protocol, as YAML (what its run file records as /protocol)."""
    return yaml.safe_dump(point.model.model_dump(mode="json"), sort_keys=False, allow_unicode=True)


def run_point(job: PointJob) -> dict[str, Any]:
    """Run and analyse one point (in a worker); never raises: a fault becomes the point's status."""
    from . import kinds
    from .backends import open_devices
    from .protocol import protocol_from_text
    from .runner import run_protocol
    from .storage import read_run

    out: dict[str, Any] = {"index": job.index, "label": job.label, "file": Path(job.path).name, "seed": job.seed}
    out["values"] = job.values
    try:
        loaded = protocol_from_text(job.protocol_text, job.rig.config, job.protocol_source)
        devices = open_devices(job.device, job.rig, loaded.model, job.seed)
        result = run_protocol(loaded, job.rig, devices, Path(job.path), seed=job.seed)
        out.update(status=result.status, reason=result.reason)
        run = read_run(job.path)
        out["samples_sha256"] = run.samples_sha256
        analyzed = kinds.kind_of(loaded.model).analyze(run, loaded.model, job.rig.config)
        out["results"] = {name: r.as_json() for name, r in analyzed.results.items()}
    except Interrupted as exc:
        out.update(status="aborted", reason=str(exc))
    except Exception as exc:  # a point that fails is reported, the others' files are kept
        out.update(status="failed", reason=f"{exc.__class__.__name__}: {exc}")
    return out


@dataclass(frozen=True)
class PredictJob:
    """The model's side of a sweep (Kind.predict_sweep) as a job of its own: it needs no run, so a pool
    computes it beside the points instead of after them (picklable, as a PointJob)."""

    protocol_text: str
    protocol_source: str
    rig: Rig


def predict(job: PredictJob) -> Any:
    """Kind.predict_sweep in a worker (python-control is imported there, not in the fork server)."""
    from .protocol import protocol_from_text

    loaded = protocol_from_text(job.protocol_text, job.rig.config, job.protocol_source)
    return loaded.kind.predict_sweep(loaded.model, job.rig.config)


def plan_jobs(loaded: LoadedProtocol, rig: Rig, folder: Path, *, seed: int, device: str = "sim") -> list[PointJob]:
    """The sweep's points as jobs: each its file in the folder and its seed (seed + index)."""
    points = loaded.kind.points(loaded.model)
    if not points:
        raise InputError(f"{loaded.source}: kind: {loaded.model.kind} is not a sweep (it has no points)")
    return [
        PointJob(
            point_protocol_text(p),
            f"{loaded.source} point {p.index}",
            rig,
            str(folder / f"{p.label}.h5"),
            seed + p.index,
            p.index,
            p.label,
            dict(p.values),
            device,
        )
        for p in points
    ]


class _Summary:
    """The sweep folder's sweep.json, rewritten (atomically) whenever a point finishes."""

    def __init__(self, loaded: LoadedProtocol, rig: Rig, folder: Path, jobs: list[PointJob], how: str, seed: int):
        self.path = folder / SUMMARY
        self.doc: dict[str, Any] = {
            "format": FORMAT,
            "format_version": 1,
            "kind": loaded.model.kind,
            "name": loaded.model.name,
            "protocol": loaded.text,
            "rig": rig.resolved_yaml(),
            "seed": seed,
            "runner": how,
            "started_utc": utc_now(),
            "status": "running",
            "reason": "",
            "points": [{**_planned(j), "status": "pending"} for j in jobs],
            "results": {},
        }
        self.write()

    def point(self, out: dict[str, Any]) -> None:
        self.doc["points"][out["index"]] = {**self.doc["points"][out["index"]], **out}
        self.write()

    def finish(self, status: str, reason: str, results: dict[str, Any]) -> None:
        self.doc.update(status=status, reason=reason, results=results, finished_utc=utc_now())
        self.write()

    def write(self) -> None:
        write_json_atomic(self.path, jsonable(self.doc))


def _planned(job: PointJob) -> dict[str, Any]:
    return {"index": job.index, "label": job.label, "file": Path(job.path).name, "seed": job.seed, "values": job.values}


def run_sweep(
    loaded: LoadedProtocol,
    rig: Rig,
    folder: Path,
    *,
    seed: int,
    device: str = "sim",
    workers: int | None = None,
    scheduler: str | None = None,
    progress: ProgressFn | None = None,
    prompt: PromptFn | None = None,
) -> SweepResult:
    """Run every point of a sweep protocol into `folder` (which must not exist yet) and write its summary."""
    if folder.exists():
        raise InputError(f"{folder}: the sweep folder already exists; sweeps are never overwritten")
    if device == "serial" and (workers not in (None, 1) or scheduler):
        raise InputError("--workers/--scheduler: the real rig runs its points one after the other")
    n_workers = max(1, workers if workers is not None else (os.cpu_count() or 1))
    if device != "serial" and scheduler is None and n_workers > 1:
        from .pool import POINT_PRELOAD, warm_up

        warm_up(POINT_PRELOAD)  # the fork server imports what a point needs while the points are planned here
    jobs = plan_jobs(loaded, rig, folder, seed=seed, device=device)
    # a cluster that cannot be reached is bad input: found before the folder is made, so nothing is written
    client = _dask_client(scheduler) if scheduler is not None else None
    try:
        folder.mkdir(parents=True)
        how = "sequential" if device == "serial" else (f"dask {scheduler}" if scheduler else f"pool of {n_workers}")
        summary = _Summary(loaded, rig, folder, jobs, how, seed)
        tally = _Tally(len(jobs), progress)
        # on a pool or a cluster the prediction runs beside the points; in order, after them (as before)
        prediction: dict[str, Any] = {}
        predict_job = PredictJob(loaded.text, loaded.source, rig)
        with StopRequests() as stops:
            try:
                if client is not None:
                    status, reason = _on_dask(jobs, client, summary, tally, stops, predict_job, prediction)
                elif device == "serial" or n_workers == 1:
                    status, reason = _sequential(jobs, loaded, summary, tally, stops, prompt)
                else:
                    status, reason = _on_pool(jobs, n_workers, summary, tally, stops, predict_job, prediction)
            except BaseException as exc:
                summary.finish("failed", f"{exc.__class__.__name__}: {exc}", {})
                raise
    finally:
        if client is not None:
            client.close()
    points = summary.doc["points"]
    results = _sweep_results(loaded, rig, points, prediction.get("value")) if status == "complete" else {}
    summary.finish(status, reason, results)
    return SweepResult(folder, status, reason, points, results)


def _sweep_results(
    loaded: LoadedProtocol, rig: Rig, points: list[dict[str, Any]], prediction: Any = None
) -> dict[str, Any]:
    """The kind's sweep analysis, with the prediction a pool made (None: the kind makes it now)."""
    analyze = getattr(loaded.kind, "analyze_sweep", None)
    if analyze is None:
        return {}
    analyzed = analyze(loaded.model, rig.config, points, prediction)
    return {name: r.as_json() for name, r in analyzed.results.items()}


class _Tally:
    def __init__(self, total: int, progress: ProgressFn | None):
        self.total, self.done, self.failed, self.progress = total, 0, 0, progress
        self.last: tuple[int, int] | None = None  # only changes are shown

    def show(self, running: int) -> None:
        if self.progress is not None and (self.done, running) != self.last:
            self.last = (self.done, running)
            left = self.total - self.done - running
            self.progress(SweepProgress(self.done, running, max(left, 0), self.failed))

    def finished(self, out: dict[str, Any]) -> str | None:
        """Count a finished point; the reason to stop the sweep if it failed."""
        self.done += 1
        if out.get("status") in ("failed", "aborted"):
            self.failed += 1
            return f"point {out['index']} ({out['label']}) {out['status']}: {out.get('reason', '')}"
        return None


def _sequential(jobs, loaded, summary: _Summary, tally: _Tally, stops: StopRequests, prompt) -> tuple[str, str]:
    points = loaded.kind.points(loaded.model) or []
    for job in jobs:
        if stops.reason:
            return "interrupted", f"{stops.reason}; {tally.done} of {tally.total} points done"
        if prompt is not None and not prompt(points[job.index], tally.total):
            return (
                "interrupted",
                # numbered from 1, as the prompt numbers it ("point 2/72: ...")
                f"the operator stopped before point {job.index + 1} ({job.label}); {tally.done} of {tally.total} "
                "points done",
            )
        tally.show(1)
        out = run_point(job)
        summary.point(out)
        why = tally.finished(out)
        tally.show(0)
        if why:
            status = "interrupted" if out["status"] == "aborted" else "failed"
            return status, f"{why}; {tally.done} of {tally.total} points done"
    return "complete", ""


def _drain(futures: dict[Any, PointJob], summary, tally, stops, wait, running_of, cancel) -> tuple[str, str]:
    """Collect finished points until all are done, a point fails, or a stop is asked for."""
    pending, stop = set(futures), None
    while pending:
        finished, pending = wait(pending)
        for fut in finished:
            out = _outcome(fut, futures[fut])
            summary.point(out)
            why = tally.finished(out)
            if why and stop is None:
                stop = ("interrupted" if out["status"] == "aborted" else "failed", why)
        if stops.reason and stop is None:
            stop = ("interrupted", stops.reason)
        if stop is not None and pending:
            pending = cancel(pending)  # the points not started are dropped; the running ones finish
        tally.show(running_of(pending))
    if stop is not None:
        return stop[0], f"{stop[1]}; {tally.done} of {tally.total} points done"
    return "complete", ""


def _outcome(fut: Any, job: PointJob) -> dict[str, Any]:
    try:
        return dict(fut.result())
    except BaseException as exc:  # the worker itself died (a point's own faults come back as its status)
        return {**_planned(job), "status": "failed", "reason": f"{exc.__class__.__name__}: {exc}"}


def _take_prediction(future: Any, prediction: dict[str, Any], status: str) -> None:
    """The pool's prediction for the analysis; a prediction that failed is made again in this process by
    the analysis, which then reports its error in its own words."""
    if status != "complete":
        future.cancel()
        return
    try:
        prediction["value"] = future.result()
    except Exception:
        prediction.pop("value", None)


def _on_pool(jobs, n_workers: int, summary, tally, stops, predict_job, prediction) -> tuple[str, str]:
    from .pool import POINT_PRELOAD, process_pool

    # the fork server imports what a point needs once, so that each worker is forked with it loaded
    # instead of paying the imports itself (a point takes ~0.3 s; the imports took longer)
    with process_pool(n_workers, POINT_PRELOAD) as pool:
        # first, so that a worker takes it at once: its imports and poles take as long as several points
        predicted = pool.submit(predict, predict_job)
        futures = {pool.submit(run_point, job): job for job in jobs}
        tally.show(min(n_workers, len(jobs)))

        def wait(pending):
            done, rest = cf.wait(pending, timeout=0.2, return_when=cf.FIRST_COMPLETED)
            return done, rest

        def cancel(pending):
            return {f for f in pending if not f.cancel()}

        # the executor hands a worker its next point early: "running" is at most one per worker
        status, reason = _drain(futures, summary, tally, stops, wait, lambda p: min(n_workers, len(p)), cancel)
        _take_prediction(predicted, prediction, status)
        return status, reason


def _dask_client(scheduler: str) -> Any:
    """A client of the Dask cluster at `scheduler` (InputError if it cannot be reached)."""
    try:
        from distributed import Client
    except ImportError as exc:  # pragma: no cover - distributed is a dependency
        raise InputError(f"--scheduler: dask.distributed is not installed ({exc})") from exc
    try:
        return Client(scheduler, timeout=10)
    except OSError as exc:
        raise InputError(f"--scheduler: cannot reach the Dask scheduler at {scheduler} ({exc})") from exc


def _on_dask(jobs, client, summary, tally, stops, predict_job, prediction) -> tuple[str, str]:
    """The points on a Dask cluster, through the caller's client (run_sweep closes it)."""
    from distributed import wait as dask_wait

    threads = sum(client.nthreads().values()) or 1
    predicted = client.submit(predict, predict_job, pure=False, key=f"predict-{os.getpid()}")
    # pure=False: a point is a run with side effects (its file), never to be deduplicated or cached
    futures = {client.submit(run_point, job, pure=False, key=f"point-{job.label}-{os.getpid()}"): job for job in jobs}
    tally.show(min(threads, len(jobs)))

    def wait(pending):
        try:
            res = dask_wait(list(pending), timeout=0.2, return_when="FIRST_COMPLETED")
        except TimeoutError:
            return set(), pending
        return set(res.done), set(res.not_done)

    def cancel(pending):
        waiting = [f for f in pending if f.status == "pending" and f.key not in _processing(client)]
        client.cancel(waiting)
        return set(pending) - set(waiting)

    def running_of(pending):
        return min(threads, len(pending))

    status, reason = _drain(futures, summary, tally, stops, wait, running_of, cancel)
    _take_prediction(predicted, prediction, status)
    return status, reason


def _processing(client: Any) -> set[str]:
    return {key for keys in client.processing().values() for key in keys}


def read_summary(folder: Path) -> dict[str, Any]:
    """A sweep folder's summary (InputError if it is not one)."""
    import json

    path = Path(folder) / SUMMARY
    try:
        doc = json.loads(path.read_text(encoding="utf-8"))
    except FileNotFoundError:
        raise InputError(f"{folder}: not a sweep folder (no {SUMMARY})") from None
    except (OSError, ValueError) as exc:
        raise InputError(f"{path}: cannot read the sweep summary ({exc})") from None
    if not isinstance(doc, dict) or doc.get("format") != FORMAT:
        raise InputError(f"{path}: format: not a coactbench sweep summary")
    return doc
