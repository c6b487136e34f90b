"""`coactbench analyze`: analyse run files, print the results, write RUN.analysis.json beside each."""

from __future__ import annotations

import json
import math
from dataclasses import dataclass
from pathlib import Path
from typing import TYPE_CHECKING

import typer
from rich.console import Console

from ..errors import InputError, LimitFailed
from ._render import OUTCOME_STYLE, folder_or_files, jobs_option, runs_given

if TYPE_CHECKING:
    from ..analyze import RunAnalysis, Verified
    from ..storage import RunData

# the rest is imported when the command runs, after the pool's fork server has been started (it then
# imports what the workers need while this process imports what it needs)

console = Console(highlight=False)
err = Console(stderr=True, highlight=False)


def register(app: typer.Typer) -> None:
    app.command("analyze")(analyze)


@dataclass(frozen=True)
class Pending:
    """A run to analyse, as its header tells: what the pool needs to share out the work."""

    path: Path
    kind: str
    samples: int
    checked: Checked | None = None  # its samples verified before any file was analysed (named files)

    @property
    def cost(self) -> float:
        """Its analysis's estimated seconds (a kind not costed below is taken to cost what an MLS does)."""
        return _COST_PER_SAMPLE.get(self.kind, _COST_PER_SAMPLE["mls"]) * self.samples

    @property
    def light(self) -> bool:
        """Analysed without scipy: the command's process may analyse it while the pool imports scipy."""
        return self.kind in LIGHT_KINDS


# each kind's analysis in seconds per sample (the example protocols on the simulated rig, this 2-core
# machine, scipy imported): the pool is handed the costliest first
_COST_PER_SAMPLE = {
    "mls": 1.1e-4,
    "multisine": 3.5e-6,
    "step": 4.4e-6,
    "free_space": 2.0e-6,
    "virtual_wall": 1.5e-6,
    "clearance_sweep": 1.2e-6,
}
# the kinds whose analysis imports no part of scipy (a test checks it): with --jobs, the command's own
# process analyses those while the workers' fork server imports scipy, instead of importing it beside it
LIGHT_KINDS = frozenset({"step", "virtual_wall", "clearance_sweep"})
# below this estimate of the work, a folder of light kinds alone is analysed here whatever --jobs says: the
# pool's fork server takes about a second to import what the workers need before it forks the first
POOL_FROM_S = 1.0


def _pending_runs(folder: Path) -> tuple[list[Pending], list[str]]:
    """The runs in folder lacking a current analysis, and a reason for each file that cannot be read."""
    from ..analyze import analysis_is_current
    from ..storage import read_run, run_files_in

    pending, bad = [], []
    for p in run_files_in(folder):
        try:
            run = read_run(p, with_truth=False, channels=())
            if not analysis_is_current(run):
                pending.append(_pending(run))
        except InputError as exc:
            bad.append(str(exc))
    return pending, bad


def _pending(run: RunData, checked: Checked | None = None) -> Pending:
    return Pending(run.path, str(run.attrs.get("kind", "")), run.n, checked)


@dataclass(frozen=True)
class Checked:
    """A named file's samples as they were verified, before any file was analysed: that check's outcome, and
    the file's size and modification time then. The analysis reads the file again; if it is still the same
    file, its samples are not hashed a second time."""

    stat: tuple[int, int]
    verified: Verified


def _checked(run: RunData, allow_modified: bool) -> Checked | None:
    """verify_samples of a named file (its error raised), and what the analysis needs to trust it later."""
    from ..analyze import Verified, verify_samples
    from ..storage.files import file_identity

    before = file_identity(run.path)
    warning = verify_samples(run, allow_modified)
    after = file_identity(run.path)
    return Checked(after, Verified(warning)) if after is not None and after == before else None


def analyze(
    run_files: list[Path] = typer.Argument(
        None,
        metavar="RUN.h5|FOLDER",
        help="Run files, or a folder of them (default: every run in ./runs lacking a current analysis).",
    ),
    as_json: bool = typer.Option(False, "--json", help='Print {"analyses": [...]} on stdout and nothing else.'),
    allow_modified: bool = typer.Option(
        False, "--allow-modified", help="Analyse runs whose samples no longer match their recorded SHA-256."
    ),
    allow_incomplete: bool = typer.Option(
        False, "--allow-incomplete", help="Exit 0 for runs that did not finish (their verdict stays INCOMPLETE)."
    ),
    jobs: int | None = jobs_option(
        "Analyse N files at a time on N processes (default: one per core; 1: one after the other, here). "
        "The output, the analysis files and the exit code are the same whatever N."
    ),
) -> None:
    """Analyse runs by kind, judge them against their protocol's limits, write RUN.analysis.json.

    Named files are all checked before anything is written: one bad file is an error and
    nothing is analysed. Without names, every good run in runs/ (or in the one folder named) that
    lacks a current analysis is analysed, the bad ones are listed with their reasons, and the
    command exits 2 at the end.
    """
    from ..pool import default_jobs, map_in_order, warm_up

    named, folder = folder_or_files(run_files)
    n_jobs = default_jobs() if jobs is None else jobs
    if n_jobs > 1 and runs_given(named, folder, 2) > 1:  # files to share out
        warm_up(_PRELOAD)  # the workers' imports, while this process imports its own and checks the files
    from ..storage import read_run, run_files_in

    bad: list[str] = []
    if named:
        # check every file before writing anything, so bad input leaves no partial work; then read
        # them again one at a time, so a folder of long runs never sits in memory at once
        pending = []
        for path in named:
            run = read_run(path, with_truth=False, channels=())
            pending.append(_pending(run, _checked(run, allow_modified)))
    else:
        pending, bad = _pending_runs(folder)
    paths = [p.path for p in pending]
    if not paths and not bad and not as_json:
        empty = not named and not run_files_in(folder)
        console.print(
            f"nothing to analyse: {folder}/ holds no run files"
            if empty
            else f"nothing to analyse: every run in {folder}/ has a current analysis"
        )
    if all(p.light for p in pending) and sum(p.cost for p in pending) < POOL_FROM_S:
        n_jobs = 1  # less than a pool's start (the fork server's imports) to do, and none of it needs scipy
    documents, failed, incomplete = [], [], []
    # the workers read and analyse; the files are written here, in order, and the first write that fails
    # stops the command (the analyses after it, computed or not, are dropped): the same as one at a time
    outcomes = map_in_order(
        _analysed,
        [(str(p.path), allow_modified, p.checked) for p in pending],
        jobs=n_jobs,
        preload=_PRELOAD,
        costs=[p.cost for p in pending],
        here=[p.light for p in pending],
    )
    try:
        for path, outcome in zip(paths, outcomes):
            if isinstance(outcome, str):  # the reason it could not be analysed
                if named:
                    raise InputError(outcome)
                bad.append(outcome)
                continue
            _write(outcome)
            documents.append(outcome.doc)
            if outcome.failed:
                failed.append(path)
            elif outcome.incomplete:
                incomplete.append(path)
            if not as_json:
                _render(outcome, outcome.doc)
    finally:
        outcomes.close()  # stops the workers (a generator's close runs its clean-up now, not at collection)
    from ..catalog import index_if_present

    for warning in index_if_present(paths):
        err.print(f"warning: {warning}", markup=False)
    if as_json:
        print(json.dumps({"analyses": documents}, indent=2, allow_nan=False))
    if bad:
        for reason in bad:
            err.print(f"not analysed: {reason}", markup=False)
        raise InputError(f"{len(bad)} run file(s) in {folder}/ could not be analysed (listed above); the others were")
    if failed:
        raise LimitFailed(f"a limit failed in {', '.join(str(p) for p in failed)}")
    if incomplete and not allow_incomplete:
        raise LimitFailed(
            f"incomplete: {', '.join(str(p) for p in incomplete)} did not finish, so no verdict passes "
            f"(give --allow-incomplete to exit 0)"
        )


class WriteFailed(InputError):
    """An analysis file that cannot be written (a read-only folder, a full disk): it stops the command, since
    the next one would fail the same way. The write is atomic, so no partial file is left."""


# what _analysed needs, imported by the fork server before it forks the workers
# (and the kinds, their analysis methods and the parts of scipy they import when they first run: 0.65 s
# in every worker otherwise)
_PRELOAD = (
    "coactbench.commands.analyze",
    "coactbench.analyze",
    "coactbench.storage",
    *(f"coactbench.kinds.{k}" for k in ("step", "mls", "multisine", "free_space", "clearance_sweep", "virtual_wall")),
    "coactbench.kinds.z_width",
    "scipy.signal",
    "scipy.optimize",
    "scipy.stats",
    "scipy.interpolate",
    "scipy.integrate",
    "scipy.ndimage",
    "coactbench.analysis.sysid",
    "coactbench.analysis.validation",
)


@dataclass(frozen=True)
class Analysed:
    """A run's analysis as a worker hands it back: what the table, the file and the exit code need."""

    path: Path
    status: str
    doc: dict
    failed: bool
    incomplete: bool


def _analyse_one(path: Path, allow_modified: bool, checked: Checked | None = None) -> tuple[RunData, dict, RunAnalysis]:
    from ..analyze import analysis_document, analyze_run
    from ..storage import read_run
    from ..storage.files import file_identity

    # the analysis never looks at the simulator's truth; the samples are hashed and checked a block at a time,
    # and the kind reads the channels it uses when it uses them (a long run is never read whole)
    run = read_run(path, with_truth=False, channels=())
    # a named file checked before: not hashed again, unless it changed since (then checked as any other)
    verified = checked.verified if checked is not None and file_identity(path) == checked.stat else None
    try:
        analysis = analyze_run(run, allow_modified, verified=verified)
    except ValueError as exc:
        raise InputError(f"{run.path}: cannot analyse it: {exc}") from None
    return run, analysis_document(run, analysis), analysis


def _analysed(job: tuple[str, bool, Checked | None]) -> Analysed | str:
    """Read and analyse one run (in a worker, or here with one job); an input problem comes back as its message."""
    path, allow_modified, checked = job
    try:
        run, doc, analysis = _analyse_one(Path(path), allow_modified, checked)
    except InputError as exc:
        return str(exc)
    return Analysed(run.path, run.status, doc, analysis.failed, analysis.incomplete)


def _write(outcome: Analysed) -> None:
    from ..storage import analysis_path, os_error_reason, write_json_atomic

    target = analysis_path(outcome.path)
    try:
        write_json_atomic(target, outcome.doc)  # a temporary file beside it, renamed over it: all or nothing
    except OSError as exc:
        raise WriteFailed(
            f"{target}: cannot write the analysis ({os_error_reason(exc)}); nothing was written for {outcome.path}"
        ) from None


def _fmt(value) -> str:
    if isinstance(value, (list, dict)):
        return "(see the report)"
    from ..formatting import fmt_number

    return fmt_number(value, unicode=False)


def _fmt_ci(value, ci) -> str:
    """A 95 % interval as ± half-width when it is centred on the value, else as its two ends."""
    if not ci or not isinstance(value, (int, float)) or not all(math.isfinite(c) for c in ci):
        return f"{_fmt(ci[0])} .. {_fmt(ci[1])}" if ci else ""
    half = (ci[1] - ci[0]) / 2.0
    if abs((ci[0] + ci[1]) / 2.0 - value) <= 0.05 * abs(half):
        return f"± {half:.2g}"
    return f"{_fmt(ci[0])} .. {_fmt(ci[1])}"


def _render(run, doc) -> None:
    from rich.table import Table

    from ..lti import format_tf
    from ..storage import analysis_path

    status = run.status
    title = f"{run.path}  [{doc['kind']}]" + ("" if status == "complete" else f"  status: {status}")
    columns = ("result", "value", "unit", "95 % CI", "limit", "verdict")
    rows = []
    for name, r in doc["results"].items():
        value = r["value"]
        if isinstance(value, (list, dict)):
            continue  # structured results (tables, curves, models) are for the report
        ci = r.get("ci95")
        verdict = doc["verdicts"].get(name)
        limit = ""
        outcome = ""
        if verdict:
            lim = verdict["limit"]
            limit = " ".join(f"{k} {lim[k]:g}" for k in ("min", "max") if lim.get(k) is not None)
            style = OUTCOME_STYLE[verdict["outcome"]]
            outcome = f"[{style}]{verdict['outcome'].upper()}[/]"
        rows.append((name, _fmt(value), r["unit"], _fmt_ci(value, ci), limit, outcome))
    # a column no result fills (no intervals, no limits) only takes width from the others
    shown = [i for i, col in enumerate(columns) if i < 3 or any(row[i] for row in rows)]
    table = Table(title=title, title_justify="left")
    for i in shown:
        col = columns[i]
        table.add_column(col, justify="right" if col == "value" else "left", no_wrap=True)
    for row in rows:
        table.add_row(*(row[i] for i in shown))
    console.print(table)
    # what each verdict judged: a median's limit is judged on every step, and the worst is named
    for name, verdict in doc["verdicts"].items():
        statistic = verdict.get("statistic", "")
        if verdict["outcome"] != "pass" or statistic not in ("", "the value"):
            why = verdict.get("why")
            console.print(
                f"{name}: {verdict['outcome'].upper()}, judged on {statistic or 'the value'}"
                + (f"; {why}" if why else ""),
                markup=False,
            )
    # identified models as one line `model clearance --tf` reads back
    for name, r in doc["results"].items():
        m = r["value"]
        if isinstance(m, dict) and m.get("num") and m.get("den"):
            console.print(f"{name}: {format_tf(m['num'], m['den'], m.get('delay_s') or 0.0)}", markup=False)
    used = doc.get("rig_model")
    if used:
        console.print(f"model used: {used['text']} ({used['source']})", markup=False)
    for warning in doc["warnings"]:
        err.print(f"warning: {warning}", markup=False)
    for note in doc["notes"]:
        console.print(f"note: {note}", markup=False)
    console.print(f"wrote {analysis_path(run.path)}", markup=False)
