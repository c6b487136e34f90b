"""`coactbench show [RUN.h5 | FOLDER]`: one run file in detail, or a folder's runs one line each.

A run file: metadata, status, channels, events, timing and size. A folder (default ./runs):
every run file in it with its kind, status, start, duration and analysis (current, with its
verdict, stale, or none), so a technician sees at a glance what is left to analyse or redo; a
sweep's folder first says how the sweep ended and shows its results as `run` ended with them, a
calibration's its decision and files (or how to finish it), and what killed writers left is named.
"""

from __future__ import annotations

import json
from pathlib import Path

import typer
from rich.console import Console
from rich.table import Table
from rich.text import Text

from ..errors import InputError
from ..storage import read_run, timing_stats
from ._render import OUTCOME_STYLE, print_sweep_results

console = Console(highlight=False)

STATUS_STYLE = {"complete": "green", "aborted": "red", "failed": "red", "interrupted": "yellow", "running": "yellow"}


def register(app: typer.Typer) -> None:
    app.command("show")(show)


def show(
    run_file: Path = typer.Argument(
        Path("runs"), metavar="RUN.h5|FOLDER", help="A run file, or a folder of them (default: runs)."
    ),
    as_json: bool = typer.Option(False, "--json", help="Print one JSON object and nothing else."),
) -> None:
    """Show a run file's metadata, status and reason, channels, events and timing; or list a folder's runs."""
    if run_file.is_dir() or run_file == Path("runs"):  # the default: a missing runs/ says so
        _show_folder(run_file, as_json)
        return
    run = read_run(run_file)
    s = run.samples
    duration = float(s["t"][-1] - s["t"][0] + 1.0 / float(run.attrs.get("sample_hz", 1000))) if run.n else 0.0
    timing = timing_stats(s["tick_late"])
    size = Path(run_file).stat().st_size
    if as_json:
        out = {
            "path": str(run_file),
            "status": run.status,
            "attrs": dict(run.attrs),
            "samples": run.n,
            "duration_s": duration,
            "file_bytes": size,
            "channels": {
                k: {"shape": list(v.shape), "dtype": str(v.dtype), "units": run.units[k]} for k, v in s.items()
            },
            "truth": sorted(run.truth),
            "left_open": run.left_open,
            "unwritten_rows": run.unwritten_rows,
            "recorder_fault": _recorder_fault(run, duration),
            "timing": timing,
            "events": [
                {"t": e.t, "level": e.level, "code": e.code, "message": e.message, "values": e.values}
                for e in run.events
            ],
        }
        print(json.dumps(out, indent=2, default=str))
        return
    a = run.attrs
    meta = Table(title=Text(str(run_file)), show_header=False, title_justify="left")
    meta.add_column("key", no_wrap=True)
    meta.add_column("value", overflow="fold")  # hashes in full, folded, rather than cut
    style = STATUS_STYLE.get(run.status, "")
    if run.interrupted:
        note = (
            " (the writer never closed the file: it was killed or is still running; "
            f"`coactbench recover {run_file}` writes a copy any HDF5 reader opens)"
        )
    elif run.left_open:
        note = (
            " (the writer recorded this end but could not close the file; "
            f"`coactbench recover {run_file}` writes a copy any HDF5 reader opens)"
        )
    else:
        note = ""
    meta.add_row("status", Text(run.status + note, style=style))
    if a.get("status_reason"):
        meta.add_row("reason", Text(str(a["status_reason"])))
    fault = _recorder_fault(run, duration)
    if fault:
        meta.add_row("recorder fault", Text(fault, style="red"))
    for key in (
        "kind",
        "name",
        "run_id",
        "device",
        "loop_scheduling",
        "rig_id",
        "operator",
        "seed",
        "started_utc",
        "ended_utc",
        "software_version",
        "python_version",
        "host",
        "protocol_sha256",
        "samples_sha256",
        "source_file",
        "source_sha256",
    ):
        if key in a:
            meta.add_row(key, Text(str(a[key])))  # what users typed (an operator's name) is never markup
    from ..analyze import rig_state, run_rig

    try:
        rig = run_rig(run)
    except InputError:
        rig = None  # a run whose /rig no longer reads: the rest is still shown
    if rig is not None:
        state = rig_state(rig)
        model, cal = state["rig_model"], state["rig_calibration"]
        meta.add_row("model used", Text(f"{model['text']} ({model['source']})"))
        meta.add_row(
            "rig calibration",
            Text(
                f"{cal['date'] or 'never recorded'}"
                + (f" by {cal['by']}" if cal["by"] else "")
                + f"; force zero {', '.join(f'{z:+.4f}' for z in cal['force_tare_n'])} N"
            ),
        )
    if "tare_mean_n" in a:
        axis = rig.force_sensor.axis_index if rig is not None else 2
        meta.add_row(
            "tare",
            f"F{'xyz'[axis]} {a['tare_mean_n'][axis]:+.4f} N (sd {a['tare_sd_n'][axis]:.4f} N, "
            f"{a['tare_samples']} frames)"
            + (f"; drift over the run {a['tare_drift_n']:+.4f} N" if "tare_drift_n" in a else ""),
        )
    meta.add_row("samples", f"{run.n} ({duration:.3f} s at {a.get('sample_hz', '?')} Hz)")
    meta.add_row("file size", f"{size / 1e6:.2f} MB")
    meta.add_row(
        "tick lateness", f"p50 {timing['p50_ms']:.3f} ms, p99 {timing['p99_ms']:.3f} ms, max {timing['max_ms']:.3f} ms"
    )
    for key in sorted(k for k in a if k.startswith("link_")):
        meta.add_row(key, Text(str(a[key])))
    console.print(meta)
    channels = Table(title="channels", title_justify="left")
    for col in ("name", "unit", "shape", "dtype", "min", "max"):
        channels.add_column(col, justify="right" if col in ("min", "max") else "left")
    for name, values in s.items():
        channels.add_row(f"/samples/{name}", run.units[name], str(values.shape), str(values.dtype), *_range(values))
    for name, values in run.truth.items():
        channels.add_row(
            f"/truth/{name}", run.units.get("truth/" + name, ""), str(values.shape), str(values.dtype), *_range(values)
        )
    console.print(channels)
    events = Table(title=f"events ({len(run.events)})", title_justify="left")
    for col in ("t (s)", "level", "code", "message"):
        events.add_column(col)
    for e in run.events:
        lvl = {"error": "red", "warning": "yellow"}.get(e.level, "")
        events.add_row(f"{e.t:.3f}", Text(e.level, style=lvl), e.code, Text(e.message))
    console.print(events)


def _recorder_fault(run, duration_s: float) -> str:
    """What a failed write cost the file, in words ("" when nothing was lost): the rows kept and those left out."""
    reason = str(run.attrs.get("status_reason", ""))
    if not run.unwritten_rows and not reason.startswith("recorder fault"):
        return ""
    text = f"the file holds the {run.n} samples ({duration_s:.3f} s) written before the fault"
    if run.unwritten_rows:
        text += f"; {run.unwritten_rows} rows after them never reached the disk and are left out"
    return text


def _range(values) -> tuple[str, str]:
    """A channel's min and max to 4 digits ("" for an empty channel; never "-0")."""
    if not values.size:
        return "", ""
    # + 0.0 turns a negative zero (a force that was -0.0 before contact) into 0
    return f"{values.min() + 0.0:.4g}", f"{values.max() + 0.0:.4g}"


ANALYSIS_STYLE = {**OUTCOME_STYLE, "no limits": "", "stale": "yellow", "not analysed": "dim"}


def _sweep_of(folder: Path) -> tuple[dict | None, str | None]:
    """A sweep folder's summary as `show` tells it (None for a plain folder), or why it cannot be read."""
    from ..sweep import SUMMARY, read_summary

    if not (folder / SUMMARY).is_file():
        return None, None
    try:
        doc = read_summary(folder)
    except InputError as exc:
        return None, str(exc)
    points = doc.get("points") or []
    results = {k: v for k, v in (doc.get("results") or {}).items() if k != "points"}  # the runs are listed below
    return {
        **{
            k: doc.get(k) for k in ("kind", "name", "status", "reason", "seed", "runner", "started_utc", "finished_utc")
        },
        "points": len(points),
        "points_complete": sum(1 for p in points if p.get("status") == "complete"),
        "results": results,
    }, None


def _calibration_of(folder: Path) -> dict | None:
    """A calibration campaign's folder as `show` tells it (None for any other): its decision and where its
    certificate is, or that it is unfinished and how to finish it."""
    from ..calibration import STATE_FILE
    from ..catalog.records import CALIBRATION_FILE, read_calibration

    if not (folder / CALIBRATION_FILE).is_file():
        if not (folder / STATE_FILE).is_file():
            return None
        return {"finished": False, "resume": f"coactbench calibrate --resume {folder}"}
    try:
        doc = read_calibration(folder)
    except InputError as exc:
        return {"finished": False, "unreadable": str(exc)}
    decisions: dict[str, int] = {}
    for r in doc.get("results") or []:
        decision = "no limit" if r.get("decision") in (None, "none") else str(r["decision"])  # reported, not judged
        decisions[decision] = decisions.get(decision, 0) + 1
    return {
        "finished": True,
        "name": (doc.get("campaign") or {}).get("name"),
        "decision": doc.get("decision"),
        "results": decisions,
        "rig_id": (doc.get("rig") or {}).get("rig_id"),
        "operator": doc.get("operator"),
        "ended_utc": doc.get("ended_utc"),
        "certificate": str(folder / "certificate.html"),
        "calibrated_rig": str(folder / "rig.calibrated.yaml"),
    }


# what a writer killed at the wrong moment leaves beside the runs (storage/writer.py): hidden, never a run
_LEFTOVERS = (
    (".creating", "a run file being made when its writer was killed: it holds no samples of a run"),
    (".closing", "the unfinished compressed copy of {run}, whose writer was killed while closing it"),
)


def _leftovers(folder: Path) -> list[tuple[Path, int, str]]:
    """The leftovers of killed writers in a folder: (path, bytes, what it is); any of them may be deleted."""
    found = []
    for suffix, what in _LEFTOVERS:
        for path in sorted(folder.glob(f".*.h5{suffix}")):
            run = path.with_name(path.name[1 : -len(suffix)])
            told = what.format(run=run.name) + ("" if suffix == ".creating" or run.exists() else " (no longer here)")
            try:
                found.append((path, path.stat().st_size, told))
            except OSError:
                continue
    return found


def _calibration_line(c: dict) -> str:
    if "unreadable" in c:
        return f"note: {c['unreadable']}"
    if not c["finished"]:
        return f"an unfinished calibration campaign: `{c['resume']}` runs what is left and evaluates it"
    counts = ", ".join(f"{n} {d}" for d, n in sorted(c["results"].items()))
    return (
        f"calibration {c['name']} of {c['rig_id']}: {str(c['decision']).upper()} ({counts}), operator "
        f"{c['operator'] or '-'}, ended {c['ended_utc']}; certificate {c['certificate']}, "
        f"calibrated rig file {c['calibrated_rig']}"
    )


def _subfolders(folder: Path) -> list[dict]:
    """The sweeps and calibration campaigns in a folder's own sub-folders (as `run` and `calibrate` make
    them in runs/), one short account each: a listing of runs/ would not show them otherwise."""
    from ..sweep import SUMMARY

    found: list[dict] = []
    for sub in sorted(p for p in folder.iterdir() if p.is_dir() and not p.name.startswith(".")):
        if (sub / SUMMARY).is_file():
            sweep, unreadable = _sweep_of(sub)
            if sweep:
                found.append(
                    {
                        "folder": str(sub),
                        "what": "sweep",
                        "status": sweep["status"],
                        "points": sweep["points"],
                        "points_complete": sweep["points_complete"],
                    }
                )
            else:
                found.append({"folder": str(sub), "what": "sweep", "status": "unreadable", "reason": unreadable})
        else:
            calibration = _calibration_of(sub)
            if calibration:
                found.append({"folder": str(sub), "what": "calibration", **calibration})
    return found


def _subfolder_line(f: dict) -> str:
    if f["what"] == "sweep":
        if f["status"] == "unreadable":
            return f"{f['folder']}/: a sweep whose summary cannot be read ({f['reason']})"
        return f"{f['folder']}/: a sweep, {f['status']}, {f['points_complete']} of {f['points']} points complete"
    if not f["finished"]:
        return f"{f['folder']}/: a calibration, " + (
            "unreadable" if "unreadable" in f else f"unfinished (`{f['resume']}` finishes it)"
        )
    return f"{f['folder']}/: a calibration, {str(f['decision']).upper()}"


def _show_folder(folder: Path, as_json: bool) -> None:
    from ..analyze import folder_listing

    rows = folder_listing(folder)  # a folder that is not one (the default runs/, missing) is refused here
    sweep, unreadable = _sweep_of(folder)
    leftovers = _leftovers(folder)
    calibration = _calibration_of(folder)
    subfolders = _subfolders(folder)
    if as_json:
        doc = {
            "folder": str(folder),
            **({"sweep": sweep} if sweep else {}),
            **({"calibration": calibration} if calibration else {}),
            "runs": rows,
            **({"folders": subfolders} if subfolders else {}),
            **({"leftovers": [{"file": p.name, "bytes": n, "what": w} for p, n, w in leftovers]} if leftovers else {}),
        }
        print(json.dumps(doc, indent=2, default=str))
        return
    if unreadable:
        console.print(f"note: {unreadable}", markup=False, soft_wrap=True)  # a path is never broken
    if sweep:
        ended = sweep["status"] + (f" ({sweep['reason']})" if sweep.get("reason") else "")
        console.print(
            f"sweep {sweep['name']} ({sweep['kind']}): {ended}; {sweep['points_complete']} of {sweep['points']} "
            f"points complete; seed {sweep['seed']}, {sweep['runner']}, started {sweep['started_utc']}",
            markup=False,
            soft_wrap=True,
        )
        if (sweep["results"].get("boundary") or {}).get("value"):
            print_sweep_results(console, sweep["results"])
    if calibration:
        console.print(_calibration_line(calibration), markup=False, soft_wrap=True)
    table = Table(title=Text(f"{folder}: {len(rows)} run file(s)"), title_justify="left")
    # in a narrow terminal the kind goes first (the file name carries the protocol's name),
    # then the file name gives way (…); never the status or the verdict
    with_kind = console.width >= 100
    table.add_column(
        "file", no_wrap=True, overflow="ellipsis", max_width=max(16, console.width - (60 if with_kind else 43))
    )
    if with_kind:
        table.add_column("kind", no_wrap=True)
    table.add_column("status", no_wrap=True)
    table.add_column("s", justify="right", no_wrap=True)
    table.add_column("analysis", min_width=12)
    for r in rows:
        cells: list[Text]
        if "error" in r:
            cells = [Text(r["file"]), Text("unreadable", style="red"), Text(""), Text(r["error"].split(" (")[0])]
        else:
            shown = r["analysis"].upper() if r["analysis"] in ("pass", "marginal", "fail") else r["analysis"]
            cells = [
                Text(r["file"]),
                Text(r["status"], style=STATUS_STYLE.get(r["status"], "")),
                Text(f"{r['duration_s']:.1f}"),
                Text(shown, style=ANALYSIS_STYLE[r["analysis"]]),
            ]
        if with_kind:
            cells.insert(1, Text(r.get("kind", "")))
        table.add_row(*cells)
    console.print(table)
    for sub in subfolders:
        console.print(_subfolder_line(sub), markup=False, soft_wrap=True)
    for path, size, what in leftovers:
        console.print(f"note: {path} ({size / 1e6:.2g} MB): {what}; it may be deleted", markup=False, soft_wrap=True)
    waiting = sum(r.get("analysis") in ("stale", "not analysed") for r in rows)
    if waiting:
        console.print(f"{waiting} run(s) without a current analysis: `coactbench analyze` analyses them", markup=False)
