"""Command modules, one per command group; each has `register(app)`.

Commands are thin: parse the arguments, call the library, render the result with rich.
"""

from __future__ import annotations

import importlib

import typer

# module name under coactbench.commands; a module missing here is simply not registered yet
MODULES = ("run", "show", "protocol", "analyze", "report", "model", "importer", "sim", "rig")


def register_all(app: typer.Typer) -> None:
    for name in MODULES:
        try:
            module = importlib.import_module(f"{__name__}.{name}")
        except ModuleNotFoundError as exc:
            if exc.name == f"{__name__}.{name}":
                continue
            raise
        module.register(app)
