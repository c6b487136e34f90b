"""`coactbench compare`: runs or calibrations side by side, differences and their normalised errors E_n."""

from __future__ import annotations

import json
from pathlib import Path

import typer
from rich.console import Console
from rich.table import Table

from ..formatting import fmt_number

console = Console(highlight=False, soft_wrap=True)
err = Console(stderr=True, highlight=False, soft_wrap=True)


def register(app: typer.Typer) -> None:
    app.command("compare")(compare)


def compare(
    entries: list[Path] = typer.Argument(
        ...,
        metavar="RUN_OR_CALIBRATION",
        help="Run files (analysed) or campaign folders; the first is the reference.",
    ),
    out: Path = typer.Option(Path("compare.html"), "-o", metavar="FILE.html", help="The figures, overlaid by kind."),
    as_json: bool = typer.Option(False, "--json", help="Print one JSON object on stdout and nothing else."),
) -> None:
    """Each shared result side by side with its difference from the first and E_n = |a-b|/sqrt(Ua²+Ub²), flagged above 1."""
    from ..compare import compare_html, compare_records, load_entries
    from ..errors import InputError
    from ..storage import write_text_atomic

    if not out.parent.is_dir():
        raise InputError(f"{out}: no such folder {out.parent}")
    records = load_entries(list(entries))
    rows = compare_records(records)
    write_text_atomic(out, compare_html(rows, records))
    significant = [(r, i) for r in rows for i, c in enumerate(r.cells) if c is not None and c.significant]
    if as_json:
        doc = {
            "entries": [str(r.path) for r in records],
            "results": [
                {
                    "kind": r.kind,
                    "name": r.name,
                    "unit": r.unit,
                    "cells": [None if c is None else {**vars(c), "significant": c.significant} for c in r.cells],
                }
                for r in rows
            ],
            "figures": str(out),
        }
        print(json.dumps(doc, indent=2))
    else:
        _render(rows, records)
        console.print(str(out), markup=False)
    for row, i in significant:
        err.print(
            f"warning: {row.kind} {row.name}: {records[i].path} differs from {records[0].path} "
            f"(E_n {row.cells[i].en:.2f} > 1)",  # type: ignore[union-attr]  # significant cells are not None
            markup=False,
        )


def _num(value, digits: int = 6) -> str:
    return "" if value is None else fmt_number(value, digits, unicode=False)


def _render(rows, records) -> None:
    kinds = {row.kind for row in rows}
    one_kind = len(kinds) == 1  # then named once, in the title, and the results by name alone
    title = (f"{next(iter(kinds))}: " if one_kind else "") + "compared with 1: " + str(records[0].path)
    table = Table(title=title, title_justify="left")
    table.add_column("result", no_wrap=True)
    for i in range(len(records)):  # a number too wide for its column wraps, never cut short
        table.add_column(f"{i + 1}: value ± U", justify="right", overflow="fold")
        if i:
            table.add_column(f"{i + 1} − 1", justify="right", overflow="fold")
            table.add_column("E_n", justify="right", overflow="fold")
    for row in rows:
        cells = [row.name if one_kind else f"{row.kind} {row.name}"]
        unit = f" {row.unit}" if row.unit else ""  # with each number: one column less, so the names stay whole
        for i, c in enumerate(row.cells):
            text = "" if c is None else _num(c.value) + ("" if c.u is None else f" ± {_num(c.u, 2)}") + unit
            cells.append(text)
            if i:
                en = "" if c is None or c.en is None else f"{c.en:.2f}"
                cells += [
                    "" if c is None else _num(c.difference, 3) + unit,
                    f"[bold red]{en}[/]" if c and c.significant else en,
                ]
        table.add_row(*cells)
    console.print(table)
