"""`coactbench report`: render analysed runs into one self-contained HTML file."""

from __future__ import annotations

from pathlib import Path

import typer
from rich.console import Console

from ..errors import InputError, LimitFailed
from ._render import folder_or_files, jobs_option, runs_given

console = Console(highlight=False, soft_wrap=True)  # a path is never broken across lines
err = Console(stderr=True, highlight=False, soft_wrap=True)


def register(app: typer.Typer) -> None:
    app.command("report")(report)


def report(
    run_files: list[Path] = typer.Argument(
        None,
        metavar="RUN.h5|FOLDER",
        help="Analysed run files, or a folder of them (default: every analysed run in ./runs).",
    ),
    output: Path = typer.Option(
        None,
        "-o",
        "--output",
        metavar="report.html",
        help="The HTML file to write (default: report.html, or FOLDER/report.html for a folder's runs).",
    ),
    allow_modified: bool = typer.Option(
        False, "--allow-modified", help="Report runs whose samples no longer match their recorded SHA-256."
    ),
    jobs: int | None = jobs_option(
        "Draw the runs' sections on N processes at a time (default: one per core from 8 runs on, else 1). "
        "The page is the same whatever N."
    ),
) -> None:
    """Write one HTML report (figures inline, no network needed) of analysed runs; exit 3 if a limit failed."""
    from .. import pool

    named, folder = folder_or_files(run_files)
    # how many runs the page will have, guessed from the names or the folder's run files (those without a current
    # analysis are left out later): from SECTIONS_POOL_FROM on, or with --jobs N, the workers' fork server starts
    # now and imports what they need while this process imports its own (matplotlib, scipy) and checks the runs
    guess = runs_given(named, folder, pool.SECTIONS_POOL_FROM)
    n_jobs = pool.section_jobs(jobs, guess)
    if n_jobs > 1 and guess > 1:
        pool.warm_up(pool.SECTION_PRELOAD)
    from ..report import analyzed_runs_in, write_report  # matplotlib is slow to import: only when needed

    if named:
        paths = list(named)
        out = output or Path("report.html")
    else:
        paths, skipped = analyzed_runs_in(folder)
        if not paths:
            again = "" if folder == Path("runs") else f" {folder}"
            raise InputError(f"{folder}: no run there has a current analysis; run `coactbench analyze{again}` first")
        for path in skipped:
            err.print(f"note: {path} left out: it has no current analysis (run `coactbench analyze`)", markup=False)
        out = output or folder / "report.html"
    written = write_report(paths, out, allow_modified=allow_modified, jobs=n_jobs)
    console.print(
        f"wrote {written.path} ({written.runs} run{'s' if written.runs != 1 else ''}, "
        f"{written.size_bytes / 1e6:.2f} MB)",
        markup=False,
    )
    if written.failed_runs:
        raise LimitFailed(
            f"a limit failed in {', '.join(str(p) for p in written.failed_runs)} "
            f"(the report {written.path} was written)"
        )
