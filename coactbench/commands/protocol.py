"""`coactbench protocol validate|new|show`: check protocol files, start one, see its plan.

Thin commands: parse the arguments, call coactbench.protocol, render with rich. Problems
are the library's `file:line: field: what is wrong` lines, printed as they are.
"""

from __future__ import annotations

import json
import sys
from importlib import resources
from pathlib import Path
from typing import Any, Optional

import typer
import yaml
from rich.console import Console
from rich.table import Table

from ..errors import InputError, InputErrors
from ..protocol import (
    KINDS,
    ClearanceSweepProtocol,
    LoadedProtocol,
    MlsProtocol,
    VirtualWallProtocol,
    load_protocol,
    rig_cutoff_hz,
    rig_settling_time_s,
)
from ..protocols import TEMPLATES
from ..rig import Rig, RigConfig, load_rig

protocol_app = typer.Typer(
    name="protocol",
    help="Validate protocol files, write a template for a kind, show a protocol's plan.",
    no_args_is_help=True,
)

out = Console(highlight=False, soft_wrap=True)
err = Console(stderr=True, highlight=False, soft_wrap=True)

RIG_HELP = "Rig file to check against (default: the built-in paper rig)."
SAFETY_KEYS = ("max_force_n", "max_speed_deg_s", "angle_range_deg", "max_following_error_deg")
# keys every kind has; `show` lists the rest as the kind's parameters
_COMMON_KEYS = {"kind", "name", "description", "command_hz", "sample_hz", "settle_s",
                "limits", "safety", "controller", "operator"}


def register(app: typer.Typer) -> None:
    app.add_typer(protocol_app, name="protocol")


# --- validate ------------------------------------------------------------------------------

@protocol_app.command("validate")
def validate(
    files: list[Path] = typer.Argument(..., metavar="FILE", help="Protocol files to validate."),
    rig_path: Optional[Path] = typer.Option(None, "--rig", metavar="RIG.yaml", help=RIG_HELP),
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
        for warning in loaded.warnings:
            out.print(f"warning: {warning}", markup=False)
    if failed:
        raise typer.Exit(code=InputError.exit_code)


# --- new -----------------------------------------------------------------------------------

def template_text(kind: str) -> str:
    """The commented template of a kind: the shipped example plus the optional common keys."""
    if kind not in TEMPLATES:
        raise InputError(f"unknown kind {kind!r}; expected one of {', '.join(KINDS)}")
    text = resources.files("coactbench.protocols").joinpath(TEMPLATES[kind]).read_text(encoding="utf-8")
    present = set(yaml.safe_load(text))
    return text.rstrip("\n") + "\n" + _optional_keys_block(load_rig().config, present)


def _optional_keys_block(rig: RigConfig, present: set[str]) -> str:
    """The optional keys the example does not set, commented, with their defaults."""
    from ..protocol import ControllerConfig, StepProtocol

    settle = StepProtocol.model_fields["settle_s"].default
    ctrl = ControllerConfig()
    s = rig.safety
    blocks = {
        "settle_s": [f"# settle_s: {settle:g}                 # s at rest before the first motion"],
        "controller": ["# controller:",
                       f"#   compensation: {ctrl.compensation}           # none | integral",
                       f"#   integral_gain_per_s: {ctrl.integral_gain_per_s:g}"],
        "safety": [f"# safety:                       # may only tighten the rig's limits ({rig.rig_id}'s shown)",
                   f"#   max_force_n: {s.max_force_n:g}",
                   f"#   max_speed_deg_s: {s.max_speed_deg_s:g}",
                   f"#   angle_range_deg: {s.angle_range_deg:g}",
                   f"#   max_following_error_deg: {s.max_following_error_deg:g}"],
    }
    lines = [line for key, block in blocks.items() if key not in present for line in block]
    return "\n# Optional keys of every kind, with their defaults; uncomment to change.\n" + "\n".join(lines) + "\n"


@protocol_app.command("new")
def new(
    kind: str = typer.Argument(..., metavar="KIND", help=f"One of: {', '.join(KINDS)}."),
    output: Optional[Path] = typer.Option(None, "-o", "--output", metavar="FILE", help="Write the template here instead of printing it."),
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


# --- show ----------------------------------------------------------------------------------

def plan(loaded: LoadedProtocol, rig: Rig) -> dict[str, Any]:
    """The plan of a validated protocol on a rig, as plain JSON-able data."""
    m = loaded.model
    dumped = m.model_dump(mode="json")
    params = {k: v for k, v in dumped.items() if k not in _COMMON_KEYS and k != "duration_s"}
    derived: dict[str, Any] = {}
    if isinstance(m, MlsProtocol):
        derived = {
            "length": m.length,
            "period_s": m.length * m.shift_period_s,
            "band_rule_hz": 1.0 / (3.0 * m.shift_period_s),
            "rig_cutoff_hz": rig_cutoff_hz(rig.config),
            "rig_settling_time_s": rig_settling_time_s(rig.config),
        }
    elif isinstance(m, ClearanceSweepProtocol):
        amps = m.amplitude_list_deg
        derived = {"amplitude_list_deg": amps, "peak_speed_deg_s": 2 * 3.141592653589793 * m.frequency_hz * max(amps)}
    elif isinstance(m, VirtualWallProtocol):
        derived = {"rigid": m.virtual_stiffness_n_per_mm is None, "approach_s": m.approach_s, "push_s": m.push_s}
    elif hasattr(m, "amplitudes_deg"):
        derived = {"steps": len(m.amplitudes_deg)}
    from ..runner import EffectiveSafety  # what the run's supervisor will enforce

    effective = EffectiveSafety.of(rig, m)
    safety = {key: {"rig": getattr(rig.config.safety, key), "protocol": getattr(m.safety, key),
                    "effective": getattr(effective, key)} for key in SAFETY_KEYS}
    return {
        "file": loaded.source,
        "sha256": loaded.sha256,
        "rig": rig.config.rig_id,
        "kind": m.kind,
        "name": m.name,
        "description": m.description,
        "duration_s": m.duration_s,
        "command_hz": m.command_hz,
        "sample_hz": m.sample_hz,
        "samples_per_command": m.samples_per_command,
        "settle_s": m.settle_s,
        "parameters": params,
        "derived": derived,
        "operator": dumped["operator"],
        "controller": dumped["controller"],
        "limits": dumped["limits"],
        "safety": safety,
        "warnings": list(loaded.warnings),
    }


def _fmt(value: Any) -> str:
    if value is None:
        return "-"
    if isinstance(value, bool):
        return "yes" if value else "no"
    if isinstance(value, float):
        return f"{value:.6g}"
    if isinstance(value, list):
        return ", ".join(_fmt(v) for v in value)
    if isinstance(value, dict):
        return ", ".join(f"{k} {_fmt(v)}" for k, v in value.items())
    return str(value)


def _kv_table(title: str, rows: list[tuple[str, Any]]) -> Table:
    table = Table(title=title, title_justify="left", show_header=False, box=None, padding=(0, 2, 0, 0))
    table.add_column(style="bold")
    table.add_column(overflow="fold")
    for key, value in rows:
        table.add_row(key, _fmt(value))
    return table


def render_plan(p: dict[str, Any]) -> None:
    out.print(_kv_table("Protocol", [
        ("file", p["file"]), ("rig", p["rig"]), ("kind", p["kind"]), ("name", p["name"]),
        ("description", p["description"] or "-"),
        ("duration", f"{p['duration_s']:.6g} s"),
        ("command rate", f"{p['command_hz']:g} Hz"),
        ("sample rate", f"{p['sample_hz']:g} Hz ({p['samples_per_command']} samples per command)"),
        ("settle", f"{p['settle_s']:g} s"),
    ]))
    out.print()
    rows = [(k, v) for k, v in p["parameters"].items()]
    rows += [(f"operator.{k}", v) for k, v in p["operator"].items() if k != "instructions"]
    rows += [(f"controller.{k}", v) for k, v in p["controller"].items()]
    out.print(_kv_table(f"Parameters ({p['kind']})", rows))
    if p["operator"].get("instructions"):
        out.print(f"operator: {p['operator']['instructions']}", markup=False)
    out.print()
    if p["derived"]:
        out.print(_kv_table("Derived", list(p["derived"].items())))
        out.print()

    limits = Table(title="Limits", title_justify="left")
    for col in ("result", "min", "max", "marginal"):
        limits.add_column(col, justify="left" if col == "result" else "right")
    for name, lim in p["limits"].items():
        limits.add_row(name, _fmt(lim["min"]), _fmt(lim["max"]), _fmt(lim["marginal"]))
    if p["limits"]:
        out.print(limits)
    else:
        out.print("Limits: none (every result is reported without pass/fail)")
    out.print()

    safety = Table(title="Safety limits (the protocol may only tighten the rig's)", title_justify="left")
    for col in ("limit", "rig", "protocol", "effective"):
        safety.add_column(col, justify="left" if col == "limit" else "right")
    for key, s in p["safety"].items():
        safety.add_row(key, _fmt(s["rig"]), _fmt(s["protocol"]), _fmt(s["effective"]))
    out.print(safety)
    for warning in p["warnings"]:
        out.print(f"warning: {warning}", markup=False, style="yellow")


@protocol_app.command("show")
def show(
    file: Path = typer.Argument(..., metavar="FILE", help="Protocol file."),
    rig_path: Optional[Path] = typer.Option(None, "--rig", metavar="RIG.yaml", help=RIG_HELP),
    as_json: bool = typer.Option(False, "--json", help="Print one JSON object on stdout and nothing else there."),
) -> None:
    """Validate a protocol, then print its plan: timing, parameters, limits, safety, warnings."""
    rig = load_rig(rig_path)
    loaded = load_protocol(file, rig.config)
    p = plan(loaded, rig)
    if as_json:
        sys.stdout.write(json.dumps(p, indent=2) + "\n")
        return
    render_plan(p)
