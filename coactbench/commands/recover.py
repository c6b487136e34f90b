"""`coactbench recover`: a clean copy of a run file whose writer was killed, which any HDF5 reader opens."""

from __future__ import annotations

from pathlib import Path

import typer
from rich.console import Console

from ..recover import recover_run

console = Console(highlight=False, soft_wrap=True)


def register(app: typer.Typer) -> None:
    app.command("recover")(recover)


def recover(
    run_file: Path = typer.Argument(..., metavar="RUN.h5", help="The killed run file (never modified)."),
    out: Path | None = typer.Option(None, "-o", metavar="FILE.h5", help="The copy (default: RUN.recovered.h5)."),
) -> None:
    """Write RUN.recovered.h5: every sample and event the killed file holds, status interrupted, HDF5 1.8 format."""
    done = recover_run(run_file, out)
    console.print(
        f"{done.samples} samples ({done.duration_s:.3f} s) and {done.events} events; "
        f"samples_sha256 {done.samples_sha256}",
        markup=False,
    )
    console.print(str(done.path), markup=False)
