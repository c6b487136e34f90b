"""`coactbench import`: a CSV log or a MATLAB .mat file from another tool, as a run file every analysis can read."""

from __future__ import annotations

from pathlib import Path

import typer
from rich.console import Console

from .. import kinds
from ..importer import CANONICAL, import_csv, parse_mapping
from ..rig import load_rig

console = Console(highlight=False, soft_wrap=True)  # a path is never broken across lines


def register(app: typer.Typer) -> None:
    app.command("import")(import_command)


def import_command(
    csv_file: Path = typer.Argument(
        ..., metavar="DATA.csv|DATA.mat", help="CSV with a header row, or a MATLAB .mat file (v4 to v7.3) of vectors."
    ),
    kind: str = typer.Option(..., "--kind", help=f"The kind the data are: {' | '.join(kinds.names())}."),
    mapping: list[str] = typer.Option(
        [],
        "--map",
        metavar="SRC=DST",
        help=f"Rename a column (or .mat variable; struct fields as s.field) to one of: {', '.join(CANONICAL)}.",
    ),
    rig_file: Path | None = typer.Option(None, "--rig", metavar="RIG.yaml", help="The rig the data come from."),
    protocol_file: Path | None = typer.Option(
        None,
        "--protocol",
        metavar="PROTOCOL.yaml",
        help="The protocol the data were taken with (default: the kind's template).",
    ),
    operator: str = typer.Option("", "--operator", metavar="NAME", help="Who took the data (recorded)."),
    out: Path = typer.Option(..., "-o", metavar="RUN.h5", help="The run file to write."),
) -> None:
    """Import DATA.csv or DATA.mat as a run file (device=import) so that `analyze` and `report` work on it."""
    rig = load_rig(rig_file)
    path = import_csv(
        csv_file, kind, out, rig, mapping=parse_mapping(mapping), protocol_path=protocol_file, operator=operator
    )
    console.print(str(path), markup=False)
