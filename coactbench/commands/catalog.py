"""`coactbench catalog`: index run files and calibration folders into the lab's catalog, and find entries in it."""

from __future__ import annotations

import json
import time
from pathlib import Path

import typer
from rich.console import Console
from rich.table import Table

from ..errors import InputError
from ..formatting import fmt_number
from ._render import jobs_option

console = Console(highlight=False, soft_wrap=True)
err = Console(stderr=True, highlight=False, soft_wrap=True)

catalog_app = typer.Typer(
    help="The lab's catalog of runs and calibrations (SQLite in runs/catalog.sqlite, or PostgreSQL).",
    no_args_is_help=True,
)
DB_HELP = "Database URL or SQLite file (default: $COACTBENCH_DB, else runs/catalog.sqlite)."


def register(app: typer.Typer) -> None:
    app.add_typer(catalog_app, name="catalog")


@catalog_app.command("index")
def index(
    folders: list[Path] = typer.Argument(None, metavar="FOLDER", help="Folders or files (default: runs)."),
    db: str | None = typer.Option(None, "--db", metavar="URL", help=DB_HELP),
    as_json: bool = typer.Option(False, "--json", help="Print one JSON object and nothing else."),
    jobs: int | None = jobs_option(
        "Read the changed files on N processes when there is much to read (default: one per core; 1: here). "
        "The database is written by this process alone, and is the same whatever N."
    ),
) -> None:
    """Record every run file and calibration folder under FOLDER; files indexed before and unchanged are skipped."""
    from ..catalog import describe, index_paths, open_catalog
    from ..pool import default_jobs

    paths = list(folders or [Path("runs")])
    for path in paths:
        if not path.exists():
            raise InputError(f"{path}: no such file or folder")
    engine = open_catalog(db)
    start = time.perf_counter()
    report = index_paths(engine, paths, jobs=default_jobs() if jobs is None else jobs)
    took_s = time.perf_counter() - start
    summary = {
        "catalog": describe(str(engine.url)),
        "added": len(report.added),
        "updated": len(report.updated),
        "skipped": report.skipped,
        "problems": [{"path": p, "reason": r} for p, r in report.problems],
        "seconds": took_s,
    }
    if as_json:
        print(json.dumps(summary, indent=2))
        return
    for bad, reason in report.problems:
        err.print(f"warning: {bad}: not indexed: {reason}", markup=False)
    console.print(
        f"{summary['catalog']}: {summary['added']} added, {summary['updated']} updated, "
        f"{summary['skipped']} unchanged, {len(report.problems)} unreadable ({took_s:.2f} s)",
        markup=False,
    )


@catalog_app.command("find")
def find(
    rig: str | None = typer.Option(None, "--rig", metavar="ID", help="The rig's rig_id."),
    kind: str | None = typer.Option(None, "--kind", help="A run's kind (a calibration matches when it has one)."),
    entry_type: str | None = typer.Option(
        None, "--type", metavar="run|calibration", help="Only runs or only calibrations."
    ),
    status: str | None = typer.Option(None, "--status", help="complete, aborted, failed, interrupted, ..."),
    operator: str | None = typer.Option(None, "--operator", metavar="NAME", help="Who ran it, as recorded."),
    since: str | None = typer.Option(None, "--since", metavar="DATE", help="Started on or after (UTC, ISO 8601)."),
    until: str | None = typer.Option(None, "--until", metavar="DATE", help="Started before; a date includes its day."),
    result: str | None = typer.Option(
        None, "--result", metavar="NAME", help="Entries with this result (one row each)."
    ),
    result_min: float | None = typer.Option(None, "--min", help="With --result: its value at least this."),
    result_max: float | None = typer.Option(None, "--max", help="With --result: its value at most this."),
    db: str | None = typer.Option(None, "--db", metavar="URL", help=DB_HELP),
    as_json: bool = typer.Option(False, "--json", help='Print {"entries": [...]} and nothing else.'),
) -> None:
    """List the catalog's runs and calibrations that match every filter given, oldest first."""
    from ..catalog import Filters, open_catalog
    from ..catalog import find as find_entries
    from ..catalog.query import ENTRY_TYPES

    if entry_type is not None and entry_type not in ENTRY_TYPES:
        raise InputError(f"--type: {entry_type!r} is not an entry type; use run or calibration")
    if (result_min is not None or result_max is not None) and not result:
        raise InputError("--min/--max: give the result they bound with --result NAME")
    for name, value in (("--since", since), ("--until", until)):
        if value is not None and not _iso(value):
            raise InputError(f"{name}: {value!r} is not a date; use YYYY-MM-DD or YYYY-MM-DDTHH:MM:SS")
    filters = Filters(rig, kind, status, operator, since, until, entry_type, result, result_min, result_max)
    rows = find_entries(open_catalog(db, create=False), filters)
    if as_json:
        print(json.dumps({"entries": rows}, indent=2, default=str))
        return
    _render(rows, result)


def _iso(value: str) -> bool:
    from datetime import datetime

    try:
        datetime.fromisoformat(value.removesuffix("Z"))
    except ValueError:
        return False
    return True


def _render(rows: list[dict], result: str | None) -> None:
    table = Table(title=f"{len(rows)} entr{'y' if len(rows) == 1 else 'ies'}", title_justify="left")
    columns = ["started (UTC)", "type", "kind", "name", "rig", "status", "operator", "decision"]
    if result:
        columns += [result, "± U", "unit", "verdict"]
    for col in (*columns, "path"):
        table.add_column(col, overflow="fold")
    for row in rows:
        cells = [
            (row["started_utc"] or "")[:19],
            row["entry_type"],
            row["kind"] or "",
            row["name"] or "",
            row["rig_id"] or "",
            row["status"] or "",
            row["operator"] or "",
            row["decision"] or "",
        ]
        if result:
            u = row["result_u_expanded"]
            cells += [
                fmt_number(row["result_value"], 6, unicode=False),
                "" if u is None else fmt_number(u, 2, unicode=False),
                row["result_unit"],
                row["result_verdict"] or "",
            ]
        table.add_row(*cells, row["path"])
    console.print(table)
