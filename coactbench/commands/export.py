"""`coactbench export`: a run file as CSV (which `import` reads back), MATLAB .mat or NeXus/HDF5."""

from __future__ import annotations

from pathlib import Path

import typer
from rich.console import Console

from ..export import FORMATS, export_run, sidecars

console = Console(highlight=False, soft_wrap=True)


def register(app: typer.Typer) -> None:
    app.command("export")(export)


def export(
    run_file: Path = typer.Argument(..., metavar="RUN.h5", help="The run file to export (only read)."),
    fmt: str = typer.Option(..., "--format", metavar="|".join(FORMATS), help="csv, mat (MATLAB v5) or nexus."),
    out: Path | None = typer.Option(
        None, "-o", metavar="FILE", help="The file to write (default: RUN.csv, RUN.mat or RUN.nxs beside the run)."
    ),
) -> None:
    """Export RUN.h5 for other tools; csv also writes the protocol and rig files `import` takes back."""
    written = export_run(run_file, fmt, out)
    for path in written:
        console.print(str(path), markup=False)
    if fmt == "csv":
        protocol, rig = sidecars(written[0])
        kind = _kind_of(run_file)
        console.print(
            f"read back with: coactbench import {written[0]} --kind {kind} --protocol {protocol} --rig {rig} -o RUN.h5",
            markup=False,
        )


def _kind_of(run_file: Path) -> str:
    from ..storage.reader import read_attrs

    return str(read_attrs(run_file).get("kind", "KIND"))
