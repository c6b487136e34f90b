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

import math
import time
from dataclasses import dataclass, field
from datetime import UTC, datetime
from pathlib import Path
from typing import Any

import numpy as np
import yaml
from jinja2 import Environment, PackageLoader, StrictUndefined
from markupsafe import Markup

from .. import __version__, kinds
from ..analyze import analysis_is_current, overall_outcome, read_analysis_file, verify_samples
from ..errors import InputError
from ..formatting import fmt_number, model_text
from ..kinds.base import PaperValue
from ..storage import (
    RunData,
    analysis_path,
    os_error_reason,
    read_run,
    run_files_in,
    timing_stats,
    write_text_atomic,
)
from ..storage.reader import Samples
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
    # hashed and checked a block at a time; the figures read the channels they draw, when they draw them
    run = read_run(run_path, with_truth=False, channels=())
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
            current = analysis_is_current(read_run(path, with_truth=False, channels=()))
        except InputError:  # an unreadable run file
            current = False
        (good if current else other).append(path)
    return good, other


# ----------------------------------------------------------------------------- formatting


def limit_text(limit: dict[str, Any] | None, scale: float = 1.0) -> str:
    if not isinstance(limit, dict):
        return ""
    lo, hi, band = (
        None if v is None else (v * scale if isinstance(v, (int, float)) and not isinstance(v, bool) else v)
        for v in (limit.get("min"), limit.get("max"), limit.get("marginal"))
    )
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
    statistic: str  # what a verdict judged (e.g. each step a median summarises)
    paper: str
    paper_where: str
    paper_note: str
    structured: bool


def _is_number(value: Any) -> bool:
    return isinstance(value, (int, float)) and not isinstance(value, bool) and math.isfinite(value)


def _scaled(value: Any, scale: float) -> Any:
    return float(value) * scale if _is_number(value) else value


def display_unit(name: str, unit: str, value: Any) -> tuple[str, float]:
    """The unit a result is shown in and the factor from its own: durations under a second (a delay,
    a rise or settling time, a smoothing window) in ms, as the paper gives them; instants (`*_t_s`,
    `*_start_s`) and longer times stay in s."""
    if unit == "s" and _is_number(value) and abs(value) < 1.0 and not name.endswith(("_t_s", "start_s")):
        return "ms", 1000.0
    return unit, 1.0


def _with_unit(limit: str, unit: str) -> str:
    """A limit's text with the result's unit after its bounds (before a marginal band's note)."""
    if not limit or not unit or unit == "count":
        return limit
    bounds, sep, band = limit.partition(" (marginal")
    return f"{bounds} {unit}{sep}{band}"


def result_rows(kind: str, results: dict[str, Any], verdicts: dict[str, Any]) -> list[ResultRow]:
    rows = []
    names = list(results) + [n for n in verdicts if n not in results]
    for name in names:
        entry: dict[str, Any] = results[name] if isinstance(results.get(name), dict) else {}
        value = entry.get("value")
        structured = isinstance(value, (list, dict))
        unit, scale = display_unit(name, str(entry.get("unit", "")), value)
        ci = entry.get("ci95")
        ci_text = (
            f"{fmt_number(ci[0] * scale)} … {fmt_number(ci[1] * scale)}"
            if isinstance(ci, (list, tuple)) and len(ci) == 2 and all(_is_number(c) for c in ci)
            else ""
        )
        verdict: dict[str, Any] = verdicts[name] if isinstance(verdicts.get(name), dict) else {}
        outcome = str(verdict.get("outcome", "")) if verdict else ""
        pv = paper_value(kind, name)
        paper_text, where, note = (pv.text, pv.where, pv.note) if pv else ("", "", "")
        rows.append(
            ResultRow(
                name=name,
                value=_structured_text(name, value) if structured else fmt_number(_scaled(value, scale)),
                unit=unit,
                ci95=ci_text,
                limit=_with_unit(limit_text(verdict.get("limit"), scale), unit),
                outcome=outcome if outcome in OUTCOMES else ("" if not outcome else outcome),
                why=str(verdict.get("why", "")),
                statistic=str(verdict.get("statistic", "")) if verdict else "",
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


# ----------------------------------------------------------------------------- device, rig, references

# the run file's `device` root attribute: what recorded the samples
DEVICES = {
    "sim": ("simulated", "sim", "the simulator (devices/sim): its results describe the simulated rig, not hardware"),
    "serial": ("real rig", "real", "the rig's hardware over its serial links"),
    "import": ("imported log", "import", "a CSV or MATLAB log recorded elsewhere, imported (decision 0007)"),
}


def device_info(device: Any) -> dict[str, str]:
    """How a run's device is shown: label, css class, what it means."""
    text = _text(device)
    label, css, meaning = DEVICES.get(text, (text or "unknown", "unknown", "the run file does not say"))
    return {"code": text or "?", "label": label, "css": css, "meaning": meaning}


# The reference paper, as far as its text available to the project gives it (docs/architecture.md):
# no authors, venue, year or DOI; and its reference [7], which it builds on.
REFERENCES = (
    {
        "key": "1",
        "text": "Improvement in Stiffness Performance of Force Feedback Devices with Ultrasonic Motors.",
        "note": "The authors, venue, year and DOI are not given in the paper's text available to this "
        "project, so they are not cited here. Its authors describe [2] as their own previous work. "
        "Sections, equations, figures and values in this report (III.A, Eq. 3, Fig. 5 ...) are this "
        "paper's.",
    },
    {
        "key": "2",
        "text": "J. Song, Y. Zhang, H. Zhang and D. Wang, “Co-actuation: achieve high stiffness and low inertia "
        "in force feedback device”, in Proceedings of EuroHaptics, London, UK, 2016, pp. 229–239.",
        "note": "Reference [7] of [1], as [1] cites it; [1] gives no DOI for it.",
    },
)


def _fmt_tf(tf: Any) -> str:
    if not isinstance(tf, dict) or not tf.get("num") or not tf.get("den"):
        return ""
    try:
        return model_text({"num": tf["num"], "den": tf["den"], "delay_s": tf.get("delay_s") or 0.0})
    except (TypeError, ValueError):
        return ""


def _num(value: Any, unit: str = "") -> str:
    if value is None or value == "":
        return "—"
    text = fmt_number(value) if isinstance(value, (int, float)) and not isinstance(value, bool) else _text(value)
    return f"{text} {unit}".strip()


def rig_rows(rig: dict[str, Any], device: str) -> list[tuple[str, str]]:
    """The rig's parameters as the run recorded them (/rig), as (what, value) rows."""
    g = rig.get("geometry") or {}
    usm = rig.get("usm") or {}
    enc = rig.get("link_encoder") or {}
    fs = rig.get("force_sensor") or {}
    inertia = rig.get("inertia") or {}
    safety = rig.get("safety") or {}
    rows = [
        ("rig", _text(rig.get("rig_id")) + (f": {_text(rig.get('description'))}" if rig.get("description") else "")),
        (
            "geometry",
            f"link radius {_num(g.get('link_radius_m'), 'm')}, max clearance ±{_num(g.get('max_clearance_deg'), '°')}, "
            f"link range ±{_num(g.get('link_range_deg'), '°')}",
        ),
        (
            "USM",
            f"{_text(usm.get('model')) or '—'}: rated {_num(usm.get('rated_torque_n_m'), 'N·m')}, holding "
            f"{_num(usm.get('holding_torque_n_m'), 'N·m')}, {_num(usm.get('rated_speed_rpm'), 'rpm')}; commands up "
            f"to {_num(usm.get('command_hz_max'), 'Hz')}; encoder {_num(usm.get('encoder_resolution_deg'), '°')}",
        ),
        ("USM model T(s)", _fmt_tf(usm.get("transfer_function")) or "—"),
        ("link encoder", f"{_num(enc.get('resolution_deg'), '°')} per count"),
        (
            "force sensor",
            f"{_text(fs.get('model')) or '—'}: range {_num(fs.get('range_n'), 'N')}, axis {_text(fs.get('axis')) or '—'}, "
            f"accuracy {_num(fs.get('accuracy_n'), 'N')} + {_num(fs.get('accuracy_percent_reading'), '%')} of the "
            f"reading, noise {_num(fs.get('noise_n'), 'N')} sd",
        ),
        (
            "inertia (Table I)",
            f"link {_num(inertia.get('link_kg_mm2'), 'kg·mm²')}, motor {_num(inertia.get('motor_kg_mm2'), 'kg·mm²')}, "
            f"gear {_num(inertia.get('gear_kg_mm2'), 'kg·mm²')}, ratio {_num(inertia.get('gear_ratio'))}",
        ),
        (
            "safety limits",
            f"|F| ≤ {_num(safety.get('max_force_n'), 'N')}, speed ≤ {_num(safety.get('max_speed_deg_s'), '°/s')}, "
            f"angle ≤ ±{_num(safety.get('angle_range_deg'), '°')}, following error ≤ "
            f"{_num(safety.get('max_following_error_deg'), '°')}",
        ),
    ]
    connection = rig.get("connection") or {}
    if device == "serial" and isinstance(connection, dict):
        links = [
            f"{name} {_text((c or {}).get('port'))} at {_num((c or {}).get('baud'))} baud ({_text((c or {}).get('protocol'))})"
            for name, c in connection.items()
            if isinstance(c, dict)
        ]
        rows.append(("serial links", "; ".join(links) or "—"))
    sim = rig.get("sim") or {}
    if device == "sim" and isinstance(sim, dict):
        usm_physics = sim.get("usm")
        variation = sim.get("variation")
        rows.append(
            (
                "simulated plant",
                (_fmt_tf(sim.get("plant")) or "—")
                + ("; linear USM" if usm_physics in (None, "linear") else "; nonlinear USM (decision 0010)")
                + (
                    "; no run-to-run scatter"
                    if variation in (None, "none")
                    else "; run-to-run scatter drawn from the seed"
                )
                + f"; physics at {_num(sim.get('physics_hz'), 'Hz')}",
            )
        )
    return rows


def calibration_rows(rig: dict[str, Any], doc: dict[str, Any], started_utc: str) -> list[tuple[str, str, str]]:
    """The rig's calibration state at the run, as (what, text, css class: ok, warn or '') rows."""
    rows: list[tuple[str, str, str]] = []
    cal = rig.get("calibration") or {}
    date, by = cal.get("date"), cal.get("by")
    rows.append(
        (
            "rig calibration",
            (f"{_text(date)}" + (f" by {_text(by)}" if by else "")) if date else "never recorded in the rig file",
            "ok" if date else "warn",
        )
    )
    tf = (rig.get("usm") or {}).get("transfer_function") or {}
    prov = tf.get("provenance") if isinstance(tf, dict) else None
    used: dict[str, Any] = doc["rig_model"] if isinstance(doc.get("rig_model"), dict) else {}
    if isinstance(prov, dict):
        text = f"{_text(prov.get('source'))}" + (f", {_text(prov.get('date'))}" if prov.get("date") else "")
        if prov.get("runs"):
            text += f", from {len(prov['runs'])} runs"
        rows.append(("model T(s) from", text, "ok"))
    else:
        rows.append(
            (
                "model T(s) from",
                _text(used.get("source")) or "the rig file (no calibration recorded for it)",
                "warn",
            )
        )
    tare = cal.get("force_tare_n")
    if isinstance(tare, (list, tuple)):
        rows.append(("force zero recorded", " / ".join(f"{fmt_number(v)}" for v in tare) + " N (x / y / z)", ""))
    day = started_utc[:10]
    for name, inst in (rig.get("instruments") or {}).items():
        if not isinstance(inst, dict):
            continue
        due = inst.get("calibration_due")
        what = f"serial {_text(inst.get('serial')) or '—'}, certificate {_text(inst.get('certificate')) or '—'}"
        if not due:
            rows.append((name.replace("_", " "), f"{what}; no calibration due date recorded", "warn"))
        elif day and _text(due) < day:
            rows.append(
                (name.replace("_", " "), f"{what}; calibration was due {_text(due)}: overdue at the run", "bad")
            )
        else:
            rows.append((name.replace("_", " "), f"{what}; calibration due {_text(due)}", "ok"))
    return rows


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
    if isinstance(run.samples, Samples):
        run.samples.clear()  # channels the figures read whole are read again if asked for: not kept for every run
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
        "device": device_info(a.get("device")),
        "rig_id": _text(a.get("rig_id") or rig.get("rig_id")),
        "rig_rows": rig_rows(rig, _text(a.get("device"))),
        "calibration_rows": calibration_rows(rig, doc, _text(a.get("started_utc"))),
        "devices": _devices(rig),
        "warnings": [str(w) for w in doc.get("warnings") or []],
        "notes": [str(n) for n in doc.get("notes") or []],
        "events": events,
        "events_left_out": max(0, len(run.events) - MAX_EVENTS),
        "protocol_yaml": run.protocol_yaml,
    }


# a section's cost against the others' (1): the identification kinds simulate their model and draw four figures
# (0.8 s against 0.3 s measured), so that the pool starts them first and this process draws the cheap ones
SECTION_COST = {"mls": 2.5, "multisine": 2.5}


def _section(job: tuple[int, str, dict[str, Any], str]) -> dict[str, Any]:
    """run_context in a worker: the run (already checked by the caller, its integrity line given) read again here."""
    index, path, analysis, integrity = job
    run = read_run(Path(path), with_truth=False, channels=())
    return run_context(index, ReportRun(Path(path), run, analysis, integrity))


def provenance(item: ReportRun, kind: str, rig: dict[str, Any], protocol: dict[str, Any]) -> list[tuple[str, str]]:
    """Where a run and its analysis came from, as (what, text) rows."""
    run, doc, a = item.run, item.analysis, item.run.attrs
    timing = timing_stats(np.asarray(run.column("tick_late")))  # read for this, not kept
    sample_hz = a.get("sample_hz") or protocol.get("sample_hz")
    t = run.column("t")
    duration = float(t[-1] - t[0]) + (1.0 / float(sample_hz) if sample_hz else 0.0) if run.n else 0.0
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
    # the rig's calibration and where its model came from are the calibration section's rows
    used = doc.get("rig_model") if isinstance(doc.get("rig_model"), dict) else None
    if used:
        rows.append(("model used", _text(used.get("text"))))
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


def render_report(runs: list[ReportRun], *, created_utc: str | None = None, jobs: int = 1) -> str:
    """The HTML page for these runs, in the order given; each run's section (its figures, most of the
    work) drawn on up to `jobs` processes, the page the same whatever their number."""
    created = created_utc or datetime.now(UTC).strftime("%Y-%m-%dT%H:%M:%SZ")
    if jobs > 1 and len(runs) > 1:
        from ..pool import SECTION_PRELOAD, map_in_order

        sections = [(i, str(r.path), r.analysis, r.integrity) for i, r in enumerate(runs)]
        costs = [SECTION_COST.get(str(r.analysis.get("kind")), 1.0) for r in runs]
        contexts = list(map_in_order(_section, sections, jobs=jobs, preload=SECTION_PRELOAD, costs=costs))
    else:
        contexts = [run_context(i, item) for i, item in enumerate(runs)]
    template = _environment().get_template("report.html")
    return template.render(
        runs=contexts,
        created_utc=created,
        software_version=__version__,
        any_fail=any(c["outcome"] == "fail" for c in contexts),
        any_incomplete=any(not c["status_ok"] for c in contexts),
        simulated=sum(1 for c in contexts if c["device"]["css"] == "sim"),
        references=REFERENCES,
    )


def write_report(
    run_paths: list[Path],
    out_path: Path,
    *,
    created_utc: str | None = None,
    allow_modified: bool = False,
    jobs: int | None = 1,
) -> ReportWritten:
    """Load every run (all checked before anything is written), render, write out_path atomically.

    jobs: the processes that draw the runs' sections (render_report); None: one per core from
    pool.SECTIONS_POOL_FROM runs on, else one."""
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
    from ..pool import section_jobs

    html = render_report(runs, created_utc=created_utc, jobs=section_jobs(jobs, len(runs)))
    try:
        write_text_atomic(out_path, html)  # a temporary file beside it, renamed over it: all or nothing
    except OSError as exc:
        raise InputError(f"{out_path}: cannot write the report ({os_error_reason(exc)}); nothing was written") from None
    return ReportWritten(
        out_path,
        out_path.stat().st_size,
        time.perf_counter() - start,
        len(runs),
        tuple(r.path for r in runs if r.failed),
    )
