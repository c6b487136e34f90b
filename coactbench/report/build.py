"""Gather analysed runs and render them into one self-contained HTML page.

`load_report_run` pairs a run file with its analysis file and refuses a run whose analysis
is missing or was made from other samples. `render_report` turns a list of them into HTML
(jinja2, autoescaped: operator names, descriptions, event messages and reasons are text,
never markup); only the SVG figures, which this package draws, are inserted as markup.
`write_report` does both and writes the file.

Everything on the page is a function of the run and analysis files except the creation time,
so the same inputs give the same page byte for byte apart from that one line.
"""

from __future__ import annotations

import time
from dataclasses import dataclass, field
from datetime import UTC, datetime
from pathlib import Path
from typing import Any

import yaml
from jinja2 import Environment, PackageLoader, StrictUndefined
from markupsafe import Markup

from .. import __version__, kinds
from ..analyze import analysis_is_current, overall_outcome, read_analysis_file, verify_samples
from ..errors import InputError
from ..formatting import fmt_number, model_text
from ..kinds.base import PaperValue
from ..storage import RunData, analysis_path, read_run, run_files_in, timing_stats, write_text_atomic
from .plotting import FigureContext, FigureSvg, Table

MAX_EVENTS = 200
COMPLETE = "complete"
OUTCOMES = ("pass", "marginal", "incomplete", "fail")


@dataclass
class ReportRun:
    """A run file and its current analysis."""

    path: Path
    run: RunData
    analysis: dict[str, Any]
    integrity: str = "verified: the samples match the SHA-256 their writer recorded"

    @property
    def failed(self) -> bool:
        return any(v.get("outcome") == "fail" for v in self.verdicts.values())

    @property
    def verdicts(self) -> dict[str, dict[str, Any]]:
        verdicts = self.analysis.get("verdicts")
        return verdicts if isinstance(verdicts, dict) else {}


@dataclass(frozen=True)
class ReportWritten:
    path: Path
    size_bytes: int
    seconds: float
    runs: int
    failed_runs: tuple[Path, ...] = field(default_factory=tuple)


# ----------------------------------------------------------------------------- loading


def load_report_run(run_path: Path | str, allow_modified: bool = False) -> ReportRun:
    """A run with its current analysis, its samples verified (analyze.verify_samples); InputError (one
    line) when the analysis is missing or stale, or the samples are not the ones recorded."""
    run_path = Path(run_path)
    run = read_run(run_path, with_truth=False)
    integrity = verify_samples(run, allow_modified)
    doc = read_analysis_file(run_path)
    if doc is None:
        raise InputError(f"{run_path}: the run has no analysis yet; run `coactbench analyze {run_path}` first")
    if doc.get("samples_sha256") != run.samples_sha256:
        raise InputError(
            f"{run_path}: its analysis file {analysis_path(run_path).name} was made from other samples "
            f"(samples_sha256 differs); run `coactbench analyze {run_path}` first"
        )
    return ReportRun(run_path, run, doc, *([f"not verified: {integrity}"] if integrity else []))


def analyzed_runs_in(folder: Path) -> tuple[list[Path], list[Path]]:
    """The runs in folder with a current analysis, and those without (missing, stale or unreadable)."""
    good: list[Path] = []
    other: list[Path] = []
    for path in run_files_in(folder):
        try:
            current = analysis_is_current(read_run(path, with_truth=False))
        except InputError:  # an unreadable run file
            current = False
        (good if current else other).append(path)
    return good, other


# ----------------------------------------------------------------------------- formatting


def limit_text(limit: dict[str, Any] | None) -> str:
    if not isinstance(limit, dict):
        return ""
    lo, hi, band = limit.get("min"), limit.get("max"), limit.get("marginal")
    if lo is not None and hi is not None:
        text = f"{fmt_number(lo)} … {fmt_number(hi)}"
    elif lo is not None:
        text = f"≥ {fmt_number(lo)}"
    elif hi is not None:
        text = f"≤ {fmt_number(hi)}"
    else:
        text = ""
    if band:
        text += f" (marginal within {fmt_number(band)})"
    return text


def _structured_text(name: str, value: Any) -> str:
    if name == "model" and isinstance(value, dict):
        return model_text(value)
    if isinstance(value, list):
        return f"{len(value)} rows (table below)"
    if isinstance(value, dict):
        if name == "frequency_response":
            return f"{len(value.get('freq_hz') or [])} frequencies (Bode diagram below)"
        return "(below)"
    return str(value)


@dataclass(frozen=True)
class ResultRow:
    name: str
    value: str
    unit: str
    ci95: str
    limit: str
    outcome: str  # "" when no limit
    why: str
    paper: str
    paper_where: str
    paper_note: str
    structured: bool


def result_rows(kind: str, results: dict[str, Any], verdicts: dict[str, Any]) -> list[ResultRow]:
    rows = []
    names = list(results) + [n for n in verdicts if n not in results]
    for name in names:
        entry: dict[str, Any] = results[name] if isinstance(results.get(name), dict) else {}
        value = entry.get("value")
        structured = isinstance(value, (list, dict))
        ci = entry.get("ci95")
        ci_text = (
            f"{fmt_number(ci[0])} … {fmt_number(ci[1])}"
            if isinstance(ci, (list, tuple)) and len(ci) == 2 and None not in ci
            else ""
        )
        verdict: dict[str, Any] = verdicts[name] if isinstance(verdicts.get(name), dict) else {}
        outcome = str(verdict.get("outcome", "")) if verdict else ""
        pv = paper_value(kind, name)
        paper_text, where, note = (pv.text, pv.where, pv.note) if pv else ("", "", "")
        rows.append(
            ResultRow(
                name=name,
                value=_structured_text(name, value) if structured else fmt_number(value),
                unit=str(entry.get("unit", "")),
                ci95=ci_text,
                limit=limit_text(verdict.get("limit")),
                outcome=outcome if outcome in OUTCOMES else ("" if not outcome else outcome),
                why=str(verdict.get("why", "")),
                paper=paper_text,
                paper_where=where,
                paper_note=note,
                structured=structured,
            )
        )
    return rows


def paper_value(kind: str, name: str) -> PaperValue | None:
    """What the paper reports for a kind's result, if anything."""
    spec = kinds.get(kind)
    result = spec.result_spec(name) if spec is not None else None
    return result.paper if result is not None else None


def structured_tables(kind: str, results: dict[str, Any]) -> list[Table]:
    spec = kinds.get(kind)
    return spec.tables(results) if spec is not None else []


def _text(value: Any) -> str:
    return "" if value is None else str(value)


def _devices(rig: dict[str, Any]) -> list[dict[str, str]]:
    out = []
    for device in rig.get("devices") or []:
        if isinstance(device, dict):
            out.append({k: _text(device.get(k)) for k in ("role", "model", "serial", "firmware")})
    return out


def _safe_yaml(text: str) -> dict[str, Any]:
    try:
        data = yaml.safe_load(text) if text else {}
    except yaml.YAMLError:
        return {}
    return data if isinstance(data, dict) else {}


def run_context(index: int, item: ReportRun) -> dict[str, Any]:
    run, doc = item.run, item.analysis
    a = run.attrs
    rig = _safe_yaml(run.rig_yaml)
    protocol = _safe_yaml(run.protocol_yaml)
    kind = str(doc.get("kind") or a.get("kind") or protocol.get("kind") or "")
    results: dict[str, Any] = doc["results"] if isinstance(doc.get("results"), dict) else {}
    verdicts = item.verdicts
    anchor = f"run{index + 1}"
    ctx = FigureContext(run=run, results=results, rig=rig, protocol=protocol)
    spec = kinds.get(kind)
    figures: list[FigureSvg] = spec.figures(ctx, anchor) if spec is not None else []
    status = run.status
    events = [{"t": f"{e.t:.3f}", "level": e.level, "message": e.message} for e in run.events[:MAX_EVENTS]]
    return {
        "anchor": anchor,
        "file": item.path.name,
        "kind": kind,
        "name": _text(a.get("name") or protocol.get("name")),
        "status": status,
        "status_ok": status == COMPLETE,
        "reason": _text(a.get("status_reason")),
        "outcome": overall_outcome(verdicts, status),
        "counts": {
            o: sum(1 for v in verdicts.values() if isinstance(v, dict) and v.get("outcome") == o) for o in OUTCOMES
        },
        "rows": result_rows(kind, results, verdicts),
        "tables": structured_tables(kind, results),
        "figures": [{"id": f.figure_id, "caption": f.caption, "svg": Markup(f.svg)} for f in figures],
        "provenance": provenance(item, kind, rig, protocol),
        "devices": _devices(rig),
        "warnings": [str(w) for w in doc.get("warnings") or []],
        "notes": [str(n) for n in doc.get("notes") or []],
        "events": events,
        "events_left_out": max(0, len(run.events) - MAX_EVENTS),
        "protocol_yaml": run.protocol_yaml,
    }


def provenance(item: ReportRun, kind: str, rig: dict[str, Any], protocol: dict[str, Any]) -> list[tuple[str, str]]:
    """Where a run and its analysis came from, as (what, text) rows."""
    run, doc, a = item.run, item.analysis, item.run.attrs
    timing = timing_stats(run.samples["tick_late"])
    sample_hz = a.get("sample_hz") or protocol.get("sample_hz")
    duration = (
        float(run.samples["t"][-1] - run.samples["t"][0]) + (1.0 / float(sample_hz) if sample_hz else 0.0)
        if run.n
        else 0.0
    )
    rows = [
        ("run file", item.path.name),
        ("run id", _text(a.get("run_id"))),
        ("protocol", f"{_text(a.get('name') or protocol.get('name'))} ({kind})"),
        ("description", _text(protocol.get("description"))),
        ("operator", _text(a.get("operator")) or "—"),
        ("device", _text(a.get("device"))),
        ("rig", _text(a.get("rig_id") or rig.get("rig_id"))),
        ("seed", _text(a.get("seed"))),
        ("started (UTC)", _text(a.get("started_utc"))),
        ("ended (UTC)", _text(a.get("ended_utc"))),
        (
            "samples",
            f"{run.n} ({duration:.3f} s at {fmt_number(sample_hz)} Hz; commands at "
            f"{fmt_number(a.get('command_hz') or protocol.get('command_hz'))} Hz)",
        ),
        (
            "tick lateness",
            f"p50 {timing['p50_ms']:.3f} ms, p99 {timing['p99_ms']:.3f} ms, max {timing['max_ms']:.3f} ms",
        ),
        (
            "software (run)",
            f"coactbench {_text(a.get('software_version'))}, Python {_text(a.get('python_version'))}"
            f" on {_text(a.get('host'))}",
        ),
        ("software (analysis)", f"coactbench {_text(doc.get('software_version'))}, {_text(doc.get('created_utc'))}"),
        ("protocol sha256", _text(a.get("protocol_sha256"))),
        ("samples sha256", run.samples_sha256),
        ("samples", item.integrity),
    ]
    used = doc.get("rig_model") if isinstance(doc.get("rig_model"), dict) else None
    if used:
        rows.append(("model used", f"{_text(used.get('text'))} ({_text(used.get('source'))})"))
    cal = doc.get("rig_calibration") if isinstance(doc.get("rig_calibration"), dict) else None
    if cal:
        rows.append(
            (
                "rig calibration",
                f"{_text(cal.get('date')) or 'never recorded'}"
                + (f" by {_text(cal.get('by'))}" if cal.get("by") else ""),
            )
        )
    if isinstance(a.get("tare_drift_n"), (int, float)):
        rows.append(("force zero drift", f"{fmt_number(a['tare_drift_n'])} N over the run"))
    if a.get("source_file"):  # an imported run: the data file it came from, as it was
        rows.insert(1, ("imported from", f"{_text(a['source_file'])} (sha256 {_text(a.get('source_sha256'))})"))
    return rows


def _environment() -> Environment:
    return Environment(
        loader=PackageLoader("coactbench.report", "templates"),
        autoescape=True,
        undefined=StrictUndefined,
        trim_blocks=True,
        lstrip_blocks=True,
        keep_trailing_newline=True,
    )


def render_report(runs: list[ReportRun], *, created_utc: str | None = None) -> str:
    """The HTML page for these runs, in the order given."""
    created = created_utc or datetime.now(UTC).strftime("%Y-%m-%dT%H:%M:%SZ")
    contexts = [run_context(i, item) for i, item in enumerate(runs)]
    template = _environment().get_template("report.html")
    return template.render(
        runs=contexts,
        created_utc=created,
        software_version=__version__,
        any_fail=any(c["outcome"] == "fail" for c in contexts),
        any_incomplete=any(not c["status_ok"] for c in contexts),
    )


def write_report(
    run_paths: list[Path], out_path: Path, *, created_utc: str | None = None, allow_modified: bool = False
) -> ReportWritten:
    """Load every run (all checked before anything is written), render, write out_path atomically."""
    start = time.perf_counter()
    out_path = Path(out_path)
    if out_path.is_dir():
        raise InputError(f"{out_path}: is a folder; give the report's file name, e.g. {out_path / 'report.html'}")
    if out_path.parent and not out_path.parent.exists():
        raise InputError(f"{out_path}: the folder {out_path.parent} does not exist")
    unique: list[Path] = []
    for p in run_paths:
        if Path(p).resolve() not in [u.resolve() for u in unique]:
            unique.append(Path(p))
    runs = [load_report_run(p, allow_modified) for p in unique]
    html = render_report(runs, created_utc=created_utc)
    write_text_atomic(out_path, html)
    return ReportWritten(
        out_path,
        out_path.stat().st_size,
        time.perf_counter() - start,
        len(runs),
        tuple(r.path for r in runs if r.failed),
    )
