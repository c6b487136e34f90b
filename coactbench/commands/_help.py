"""How every command's `--help` reads: an example on each, clean usage lines, reflowed text.

cli.py calls `tidy(app)` after registering the command modules: each command is then built
with `HelpedCommand`, whose epilog is its example from EXAMPLES (a test checks every command
has one). typer's own help shows a type beside each parameter (`<bool>` on a flag, `<path>`
beside an argument that has a metavar, `{PROTOCOL.yaml}` for a required argument); the
parameter classes here show a flag bare, a metavar alone, and usage lines as click writes
them (`PROTOCOL.yaml`, `[RUN.h5]...`).
"""

from __future__ import annotations

import re
from typing import Any

import typer
from typer.core import TyperArgument, TyperCommand, TyperGroup, TyperOption

# command path -> example command lines (the first is the one a user most likely wants)
EXAMPLES: dict[str, tuple[str, ...]] = {
    "run": (
        "coactbench run protocols/wall.yaml",
        "coactbench run protocols/step.yaml --rig my-rig.yaml --device serial",
    ),
    "show": ("coactbench show runs/20261216T101500Z_step-10deg.h5", "coactbench show RUN.h5 --json"),
    "analyze": ("coactbench analyze", "coactbench analyze runs/20261216T101500Z_step-10deg.h5 --json"),
    "report": ("coactbench report", "coactbench report runs/*.h5 -o report.html"),
    "import": ("coactbench import log.csv --kind step --protocol protocols/step.yaml -o runs/imported-step.h5",),
    "calibrate": ("coactbench calibrate calibrations/paper-usm.yaml", "coactbench calibrate --resume runs/FOLDER"),
    "export": ("coactbench export RUN.h5 --format csv", "coactbench export RUN.h5 --format nexus -o run.nxs"),
    "recover": ("coactbench recover runs/20261216T101500Z_wall-10deg.h5",),
    "history": ("coactbench history dc_gain --rig paper-usm-prototype", "coactbench history delay_s --fail-on-drift"),
    "compare": ("coactbench compare RUN_A.h5 RUN_B.h5 -o compare.html",),
    "protocol validate": ("coactbench protocol validate protocols/*.yaml --rig my-rig.yaml",),
    "protocol new": ("coactbench protocol new step -o my-step.yaml",),
    "protocol show": (
        "coactbench protocol show protocols/mls.yaml",
        "coactbench protocol show protocols/mls.yaml --json",
    ),
    "protocol schema": (
        "coactbench protocol schema > coactbench-protocol.schema.json",
        "coactbench protocol schema wall",
    ),
    "model clearance": ("coactbench model clearance",),
    "model inertia": ("coactbench model inertia --rig my-rig.yaml",),
    "model mls": ("coactbench model mls --bits 9 --shift-period 0.01 --amplitude 1.1",),
    "sim serve": (
        "coactbench sim serve --write-rig sim-rig.yaml",
        "coactbench sim serve --latency-ms 5 --drop-rate 0.01",
    ),
    "rig check": ("coactbench rig check --rig my-rig.yaml",),
    "rig tare": ("coactbench rig tare --rig my-rig.yaml --device serial",),
    "catalog index": ("coactbench catalog index runs/",),
    "catalog find": ("coactbench catalog find --kind step --since 2026-01-01",),
}


def _reflow(text: str | None) -> str | None:
    """A docstring's paragraphs as single lines: typer's rich help keeps every hard line break
    and then wraps again, which leaves ragged half-lines."""
    if not text:
        return text
    paragraphs = re.split(r"\n\s*\n", text.strip())
    return "\n\n".join(" ".join(line.strip() for line in p.splitlines()) for p in paragraphs)


def _epilog(path: str) -> str | None:
    examples = EXAMPLES.get(path)
    if not examples:
        return None
    label = "Example" if len(examples) == 1 else "Examples"
    return f"{label}:\n\n" + "\n\n".join(f"  $ {line}" for line in examples)


class HelpedArgument(TyperArgument):
    """An argument named by its metavar alone, in help and in the usage line."""

    def display_type_rich(self, ctx: Any) -> str | None:
        return None if self.metavar else super().display_type_rich(ctx)

    def _usage_display_name(self) -> str:
        name = self.display_name_raw
        if not self.required:
            name = f"[{name}]"
        return name + ("..." if self.nargs != 1 else "")


class HelpedOption(TyperOption):
    """An on/off flag shown bare: it takes no value (`--realtime`, not `--realtime <bool>`)."""

    def display_type_rich(self, ctx: Any) -> str | None:
        return None if self.is_flag else super().display_type_rich(ctx)


def _helped(param: Any) -> Any:
    # same layout, other display methods: the parameter objects typer built are kept
    if type(param) is TyperArgument:
        param.__class__ = HelpedArgument
    elif type(param) is TyperOption:
        param.__class__ = HelpedOption
    return param


class _Helped:
    """What a command and a group share: the help reflowed, the parameters shown as above."""

    def __init__(self, *args: Any, **kwargs: Any) -> None:
        kwargs["help"] = _reflow(kwargs.get("help"))
        super().__init__(*args, **kwargs)

    def get_params(self, ctx: Any) -> list[Any]:
        # here, not in __init__: typer adds --install-completion and click --help afterwards
        return [_helped(p) for p in super().get_params(ctx)]  # type: ignore[misc]


class HelpedCommand(_Helped, TyperCommand):
    """A command whose help is reflowed and whose parameters read as above."""


class HelpedGroup(_Helped, TyperGroup):
    """A command group (the root, `protocol`, `model`, ...) whose options read as above."""


def tidy(app: typer.Typer, prefix: str = "") -> None:
    """Give every command registered so far HelpedCommand and its example (idempotent)."""
    app.info.cls = HelpedGroup
    for info in app.registered_commands:
        name = info.name or (info.callback.__name__ if info.callback else "")
        info.cls = HelpedCommand
        info.epilog = info.epilog or _epilog(f"{prefix}{name}")
    for group in app.registered_groups:
        if group.typer_instance is not None:
            tidy(group.typer_instance, f"{prefix}{group.name} ")
