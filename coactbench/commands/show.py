"""`coactbench show RUN.h5`: metadata, status, channels, events, timing and sizes of a run file."""

from __future__ import annotations

import json
from pathlib import Path

import numpy as np
import typer
from rich.console import Console
from rich.table import Table

from ..storage import read_run

console = Console(highlight=False)

STATUS_STYLE = {"complete": "green", "aborted": "red", "failed": "red", "interrupted": "yellow", "running": "yellow"}


def register(app: typer.Typer) -> None:
    app.command("show")(show)


def timing_stats(tick_late_s: np.ndarray) -> dict[str, float]:
    """Tick lateness p50, p99 and max, in ms."""
    if tick_late_s.size == 0:
        return {"p50_ms": 0.0, "p99_ms": 0.0, "max_ms": 0.0}
    ms = tick_late_s * 1000.0
    return {"p50_ms": float(np.percentile(ms, 50)), "p99_ms": float(np.percentile(ms, 99)), "max_ms": float(ms.max())}


def show(
    run_file: Path = typer.Argument(..., metavar="RUN.h5"),
    as_json: bool = typer.Option(False, "--json", help="Print one JSON object and nothing else."),
) -> None:
    """Show a run file's metadata, status and reason, channels, events and timing."""
    run = read_run(run_file)
    s = run.samples
    duration = float(s["t"][-1] - s["t"][0] + 1.0 / float(run.attrs.get("sample_hz", 1000))) if run.n else 0.0
    timing = timing_stats(s["tick_late"])
    size = Path(run_file).stat().st_size
    if as_json:
        out = {
            "path": str(run_file), "status": run.status, "attrs": {k: v for k, v in run.attrs.items()},
            "samples": run.n, "duration_s": duration, "file_bytes": size,
            "channels": {k: {"shape": list(v.shape), "dtype": str(v.dtype), "units": run.units[k]} for k, v in s.items()},
            "truth": sorted(run.truth), "timing": timing,
            "events": [{"t": e.t, "level": e.level, "message": e.message} for e in run.events],
        }
        print(json.dumps(out, indent=2, default=str))
        return
    a = run.attrs
    meta = Table(title=str(run_file), show_header=False, title_justify="left")
    style = STATUS_STYLE.get(run.status, "")
    status = run.status + (" (the writer never closed the file: it was killed or is still running)" if run.interrupted else "")
    meta.add_row("status", f"[{style}]{status}[/]")
    if a.get("status_reason"):
        meta.add_row("reason", str(a["status_reason"]))
    for key in ("kind", "name", "run_id", "device", "rig_id", "operator", "seed", "started_utc", "ended_utc",
                "software_version", "python_version", "host", "protocol_sha256", "samples_sha256"):
        if key in a:
            meta.add_row(key, str(a[key]))
    meta.add_row("samples", f"{run.n} ({duration:.3f} s at {a.get('sample_hz', '?')} Hz)")
    meta.add_row("file size", f"{size / 1e6:.2f} MB")
    meta.add_row("tick lateness", f"p50 {timing['p50_ms']:.3f} ms, p99 {timing['p99_ms']:.3f} ms, max {timing['max_ms']:.3f} ms")
    for key in sorted(k for k in a if k.startswith("link_")):
        meta.add_row(key, str(a[key]))
    console.print(meta)
    channels = Table(title="channels", title_justify="left")
    for col in ("name", "unit", "shape", "dtype", "min", "max"):
        channels.add_column(col, justify="right" if col in ("min", "max") else "left")
    for name, values in s.items():
        channels.add_row(f"/samples/{name}", run.units[name], str(values.shape), str(values.dtype), *_range(values))
    for name, values in run.truth.items():
        channels.add_row(f"/truth/{name}", run.units.get("truth/" + name, ""), str(values.shape), str(values.dtype),
                         *_range(values))
    console.print(channels)
    events = Table(title=f"events ({len(run.events)})", title_justify="left")
    for col in ("t (s)", "level", "message"):
        events.add_column(col)
    for e in run.events:
        lvl = {"error": "red", "warning": "yellow"}.get(e.level, "")
        events.add_row(f"{e.t:.3f}", f"[{lvl}]{e.level}[/]" if lvl else e.level, e.message.replace("[", r"\["))
    console.print(events)


def _range(values) -> tuple[str, str]:
    """A channel's min and max to 4 digits ("" for an empty channel; never "-0")."""
    if not values.size:
        return "", ""
    # + 0.0 turns a negative zero (a force that was -0.0 before contact) into 0
    return f"{values.min() + 0.0:.4g}", f"{values.max() + 0.0:.4g}"
