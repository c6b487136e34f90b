"""Command modules, one per command group; each has `register(app)`.

Commands are thin: parse the arguments, call the library, render the result with rich.
"""

from __future__ import annotations

import importlib

import typer

# module names under coactbench.commands (cli registers them once per process)
MODULES = (
    "run",
    "show",
    "protocol",
    "analyze",
    "report",
    "model",
    "importer",
    "sim",
    "rig",
    "calibrate",
    "export",
    "recover",
    "catalog",
    "history",
    "compare",
)


def register(app: typer.Typer, name: str) -> None:
    """Register one command module's commands (it is imported only now)."""
    importlib.import_module(f"{__name__}.{name}").register(app)
