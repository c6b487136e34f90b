"""`coactbench protocol validate|new|show`: check protocol files, start one, see its plan.

Thin commands: parse the arguments, call coactbench.protocol, render with rich. Problems
are the library's `file:line: field: what is wrong` lines, printed as they are.
"""

from __future__ import annotations

import json
import sys
from pathlib import Path

import typer
from rich.console import Console

from .. import kinds
from ..errors import InputError, InputErrors
from ..kinds.base import jsonable
from ..planning import plan, real_rig_warnings, template_text
from ..protocol import load_protocol
from ..rig import load_rig
from ._render import render_plan

protocol_app = typer.Typer(
    name="protocol",
    help="Validate protocol files, write a template for a kind, show a protocol's plan.",
    no_args_is_help=True,
)

out = Console(highlight=False, soft_wrap=True)
err = Console(stderr=True, highlight=False, soft_wrap=True)

RIG_HELP = "Rig file to check against (default: the built-in paper rig)."


def register(app: typer.Typer) -> None:
    app.add_typer(protocol_app, name="protocol")


# --- validate ------------------------------------------------------------------------------


@protocol_app.command("validate")
def validate(
    files: list[Path] = typer.Argument(..., metavar="FILE", help="Protocol files to validate."),
    rig_path: Path | None = typer.Option(None, "--rig", metavar="RIG.yaml", help=RIG_HELP),
) -> None:
    """Validate protocol files against a rig: `FILE: ok`, or every problem as file:line: field."""
    rig = load_rig(rig_path)
    failed = 0
    for path in files:
        try:
            loaded = load_protocol(path, rig.config)
        except InputErrors as exc:
            failed += 1
            for line in exc.problems:
                err.print(line, markup=False)
            continue
        out.print(f"{path}: ok", markup=False)
        for warning in (*loaded.warnings, *real_rig_warnings(loaded, rig)):
            out.print(f"warning: {warning}", markup=False)
    if failed:
        raise typer.Exit(code=InputError.exit_code)


# --- new -----------------------------------------------------------------------------------


@protocol_app.command("new")
def new(
    kind: str = typer.Argument(..., metavar="KIND", help=f"One of: {', '.join(kinds.names())}."),
    output: Path | None = typer.Option(
        None, "-o", "--output", metavar="FILE", help="Write the template here instead of printing it."
    ),
    force: bool = typer.Option(False, "--force", help="Overwrite FILE if it exists."),
) -> None:
    """Print (or write) a complete, commented template of a protocol kind."""
    text = template_text(kind)
    if output is None:
        sys.stdout.write(text)
        return
    if output.exists() and not force:
        raise InputError(f"{output}: already exists; use --force to overwrite it")
    try:
        output.write_text(text, encoding="utf-8")
    except OSError as exc:
        raise InputError(f"{output}: cannot write it ({exc.strerror or exc.__class__.__name__})") from None
    out.print(f"wrote {output}", markup=False)


# --- schema -------------------------------------------------------------------------------


@protocol_app.command("schema")
def schema(
    name: str | None = typer.Argument(
        None,
        metavar="KIND|rig|campaign",
        help="A kind (default: a protocol of any kind), or rig, or campaign for those files.",
    ),
) -> None:
    """Print the JSON Schema of protocol files (or of one kind's, of rig or of campaign files).

    Point an editor's YAML support at it: yaml-language-server reads a first line
    `# yaml-language-server: $schema=PATH` (the example files carry one), or a glob in its settings.
    """
    from ..schema import schema_for

    sys.stdout.write(json.dumps(schema_for(name), indent=2) + "\n")


# --- show ---------------------------------------------------------------------------------


@protocol_app.command("show")
def show(
    file: Path = typer.Argument(..., metavar="FILE", help="Protocol file."),
    rig_path: Path | None = typer.Option(None, "--rig", metavar="RIG.yaml", help=RIG_HELP),
    as_json: bool = typer.Option(False, "--json", help="Print one JSON object on stdout and nothing else there."),
) -> None:
    """Validate a protocol, then print its plan: timing, parameters, limits, safety, warnings."""
    rig = load_rig(rig_path)
    loaded = load_protocol(file, rig.config)
    p = plan(loaded, rig)
    if as_json:
        # strict JSON: a non-finite figure is null, never NaN or Infinity
        sys.stdout.write(json.dumps(jsonable(p), indent=2, allow_nan=False) + "\n")
        return
    render_plan(out, p)
