"""What several commands share (not a command itself): plans and verdicts rendered with rich, the operator's prompt."""

from __future__ import annotations

import sys
from pathlib import Path
from typing import Any

import typer
from rich.console import Console
from rich.table import Table
from rich.text import Text

from ..errors import InputError
from ..formatting import fmt_number

OUTCOME_STYLE = {"pass": "green", "fail": "bold red", "marginal": "yellow", "incomplete": "bold magenta"}


def _fmt(value: Any) -> str:
    if isinstance(value, list):
        return ", ".join(_fmt(v) for v in value)
    if isinstance(value, dict):
        return ", ".join(f"{k} {_fmt(v)}" for k, v in value.items())
    return fmt_number(value, 6, unicode=False)


def _kv_table(title: str, rows: list[tuple[str, Any]]) -> Table:
    table = Table(title=Text(title), title_justify="left", show_header=False, box=None, padding=(0, 2, 0, 0))
    table.add_column(style="bold")
    table.add_column(overflow="fold")
    for key, value in rows:
        table.add_row(key, Text(_fmt(value)))  # a protocol's own text (its name, instructions) is never markup
    return table


def _duration(p: dict[str, Any]) -> str:
    """The run's length; a sweep's (its kind's derived `points`) per point and in all."""
    points = (p.get("derived") or {}).get("points")
    if isinstance(points, int) and points > 1:
        return f"{p['duration_s']:.6g} s a point, {points} points: {points * p['duration_s']:.6g} s of runs"
    return f"{p['duration_s']:.6g} s"


def render_plan(out: Console, p: dict[str, Any], *, segments: bool = False) -> None:
    """A plan (planning.plan) as tables; with `segments`, its schedule too."""
    out.print(
        _kv_table(
            "Protocol",
            [
                ("file", p["file"]),
                ("rig", p["rig"]),
                ("kind", p["kind"]),
                ("name", p["name"]),
                ("description", p["description"] or "-"),
                ("duration", _duration(p)),
                ("command rate", f"{p['command_hz']:g} Hz"),
                ("sample rate", f"{p['sample_hz']:g} Hz ({p['samples_per_command']} samples per command)"),
                ("settle", f"{p['settle_s']:g} s"),
            ],
        )
    )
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
        out.print(f"warning: {warning}", markup=False, style="yellow", soft_wrap=True)  # one line each
    if segments:
        table = Table(title="Segments", title_justify="left")
        for col in ("from (s)", "to (s)", "what"):
            table.add_column(col, justify="left" if col == "what" else "right")
        for seg in p["segments"]:
            table.add_row(f"{seg['start_s']:.3f}", f"{seg['end_s']:.3f}", Text(seg["what"]))
        out.print(table)


def wait_for_enter(err: Console, prompt: str) -> bool:
    """Show the prompt and wait for Enter (True) or Ctrl-C, SIGTERM or the end of input (False).

    Ctrl-C is taken as a request, not as a KeyboardInterrupt: one that lands inside a callback
    of the interpreter's would be swallowed, and the prompt would wait for ever.
    """
    import select

    from ..interrupts import StopRequests

    with StopRequests() as stops:  # before the prompt: a Ctrl-C as soon as it shows is a request too
        err.print(prompt, end="", markup=False)
        while stops.reason is None:
            if select.select([sys.stdin], [], [], 0.1)[0]:
                return sys.stdin.readline() != ""
    return False


def jobs_option(help_text: str) -> Any:
    """`--jobs N` / `-j N`: how many processes a command spreads its files over (default: one per core)."""
    return typer.Option(None, "--jobs", "-j", min=1, metavar="N", help=help_text)


def folder_or_files(run_files: list[Path] | None) -> tuple[list[Path] | None, Path]:
    """(the named run files, or None for a folder's runs; that folder): a command's RUN.h5 arguments, of
    which one folder named alone is read as runs/ is without names."""
    if not run_files:
        return None, Path("runs")
    folders = [p for p in run_files if p.is_dir()]
    if not folders:
        return run_files, Path("runs")
    if len(run_files) > 1:
        raise InputError(f"{folders[0]}: a folder among the names; give run files, or one folder alone")
    return None, folders[0]


def runs_given(named: list[Path] | None, folder: Path, at_most: int) -> int:
    """How many runs a command is given, up to at_most, without reading one: the names, or the run files
    (*.h5) in the folder. What it decides on (whether to start a pool's fork server) is a guess at worst."""
    if named:
        return min(len(named), at_most)
    return sum(1 for _ in zip(range(at_most), folder.glob("*.h5"))) if folder.is_dir() else 0


def print_sweep_results(console: Console, results: dict) -> None:
    """A Z-width sweep's results as `run` ends with them: the boundary rows, and the oscillation well outside."""
    rows = (results.get("boundary") or {}).get("value") or []
    table = Table(title="Z-width boundary: min stable K (N/mm)")
    for col in ("grip", "B (N·s/m)", "measured", "predicted", "agreement", "f measured (Hz)", "f poles (Hz)"):
        table.add_column(col)
    # the oscillation well outside: the rig's, the model's limit cycle, and the poles' (while the contact holds)
    outside = Table(title="Well outside the boundary (each row's softest K): the oscillation (Hz)")
    for col in ("grip", "B (N·s/m)", "K (N/mm)", "measured", "model's limit cycle", "agreement", "poles"):
        outside.add_column(col)

    def num(v, fmt="{:.3g}"):
        return "-" if v is None else fmt.format(v)

    for r in rows:
        table.add_row(
            r["grip"],
            num(r["damping_n_s_per_m"]),
            num(r["measured_boundary_k_n_per_mm"]),
            num(r["predicted_min_stable_k_n_per_mm"]),
            num(r["agreement_percent"], "{:+.1f} %"),
            num(r["measured_frequency_hz"]),
            num(r["predicted_frequency_hz"]),
        )
        outside.add_row(
            r["grip"],
            num(r["damping_n_s_per_m"]),
            num(r.get("outside_k_n_per_mm")),
            num(r.get("outside_measured_frequency_hz")),
            num(r.get("outside_predicted_frequency_hz")),
            num(r.get("outside_frequency_agreement_percent"), "{:+.1f} %"),
            num(r.get("outside_poles_frequency_hz")),
        )
    console.print(table)
    console.print(outside)
