"""`coactbench history`: a result over time from the catalog, as a table and as an I-MR control chart in HTML."""

from __future__ import annotations

import json
from pathlib import Path

import typer
from rich.console import Console
from rich.table import Table

from ..errors import InputError, LimitFailed

console = Console(highlight=False, soft_wrap=True)
err = Console(stderr=True, highlight=False, soft_wrap=True)


def register(app: typer.Typer) -> None:
    app.command("history")(history)


def history(
    result: str = typer.Argument(..., metavar="RESULT", help="A result's name, e.g. dc_gain."),
    rig: str | None = typer.Option(None, "--rig", metavar="ID", help="Only this rig_id."),
    kind: str | None = typer.Option(None, "--kind", help="Only results of this kind (e.g. mls)."),
    entry_type: str | None = typer.Option(
        None, "--type", metavar="run|calibration", help="Default: calibrations when any match, else runs."
    ),
    baseline: int | None = typer.Option(
        None, "--baseline", min=2, metavar="N", help="The first N points set the centre and limits (default 10)."
    ),
    out: Path | None = typer.Option(None, "-o", metavar="FILE.html", help="The chart (default history-RESULT.html)."),
    fail_on_drift: bool = typer.Option(False, "--fail-on-drift", help="Exit 3 when a rule fires."),
    db: str | None = typer.Option(
        None, "--db", metavar="URL", help="Catalog (default: $COACTBENCH_DB, else runs/catalog.sqlite)."
    ),
    as_json: bool = typer.Option(False, "--json", help="Print one JSON object on stdout and nothing else."),
) -> None:
    """The result over time: centre line and 3-sigma limits from a baseline, the Nelson rules flagged where they fire."""
    from ..catalog import Filters, open_catalog
    from ..catalog.query import ENTRY_TYPES
    from ..history import COLUMNS, history_html, history_json, result_history, signal_lines, table_rows
    from ..storage import write_text_atomic

    if entry_type is not None and entry_type not in ENTRY_TYPES:
        raise InputError(f"--type: {entry_type!r} is not an entry type; use run or calibration")
    target = out or Path(f"history-{result}.html")
    if not target.parent.is_dir():
        raise InputError(f"{target}: no such folder {target.parent}")
    h = result_history(
        open_catalog(db, create=False), result, Filters(rig=rig, kind=kind, entry_type=entry_type), baseline
    )
    write_text_atomic(target, history_html(h))
    lines = signal_lines(h)
    if as_json:
        doc = history_json(h, str(target))
        print(json.dumps(doc, indent=2))
    else:
        _render(h, table_rows(h), COLUMNS)
        console.print(str(target), markup=False)
    for line in lines:
        err.print(f"warning: {result}: {line}", markup=False)
    if fail_on_drift and lines:
        raise LimitFailed(f"{result}: {len(lines)} control-chart signal(s); see {target}")


def _render(h, rows, columns) -> None:
    c = h.chart
    table = Table(
        title=f"{h.result} ({h.unit or 'no unit'}), {len(rows)} {h.source}s: centre {c.centre:.6g}, "
        f"limits {c.lcl:.6g} .. {c.ucl:.6g} (baseline 1-{c.baseline})",
        title_justify="left",
    )
    for col in columns:
        table.add_column(col, justify="right" if col in ("#", "value", "U") else "left")
    for row in rows:
        table.add_row(*row[:-1], f"[bold red]{row[-1]}[/]" if row[-1] else "")
    console.print(table)
