"""What the catalog records of a run file or a calibration folder, read from the files themselves.

`run_record` reads a run file's root attributes and rig (not its samples) and, when the
analysis beside it is current (made from exactly its samples), every scalar result with its
unit, 95 % interval and verdict. `calibration_record` reads a campaign folder's
calibration.json: every result's mean with U, k, the limit and the decision. `compare` reads
the same records, so what it compares is what the catalog holds.
"""

from __future__ import annotations

import hashlib
import json
import math
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

import yaml

from ..errors import InputError
from ..storage.files import analysis_path
from ..storage.reader import open_run_file, read_attrs

CALIBRATION_FILE = "calibration.json"
_LOADER = getattr(yaml, "CSafeLoader", yaml.SafeLoader)  # the C parser: a rig file in ~1 ms, not ~10


@dataclass(frozen=True)
class ResultRow:
    name: str
    unit: str
    value: float | None
    kind: str = ""
    protocol: str = ""
    ci_low: float | None = None
    ci_high: float | None = None
    u_expanded: float | None = None
    k: float | None = None
    limit_min: float | None = None
    limit_max: float | None = None
    verdict: str | None = None


@dataclass(frozen=True)
class Record:
    """One catalog entry: its columns (schema.entries, less the bookkeeping) and its results."""

    entry_type: str
    path: Path
    fields: dict[str, Any]
    results: tuple[ResultRow, ...] = ()
    files: tuple[Path, ...] = field(default=())  # what it was read from: the main file first

    @property
    def entry_id(self) -> str:
        return str(self.fields["entry_id"])


def _number(value: Any) -> float | None:
    if isinstance(value, bool) or not isinstance(value, (int, float)) or not math.isfinite(value):
        return None
    return float(value)


def _serials(instruments: Any, devices: Any = None) -> dict[str, str]:
    """Role -> serial, from a rig's instrument register and (a serial run's) device identities."""
    out: dict[str, str] = {}
    for source in (instruments, devices):
        if isinstance(source, dict):
            for role, entry in source.items():
                serial = entry.get("serial") if isinstance(entry, dict) else None
                if serial:
                    out[str(role)] = str(serial)
    return out


def _rig_of(path: Path) -> dict[str, Any]:
    with open_run_file(path) as f:
        text = f["rig"].attrs.get("yaml", "") if "rig" in f else ""
    text = text.decode() if isinstance(text, bytes) else str(text)
    try:
        data = yaml.load(text, Loader=_LOADER) or {}
    except yaml.YAMLError:
        return {}
    return data if isinstance(data, dict) else {}


def _run_results(doc: dict[str, Any], kind: str) -> tuple[ResultRow, ...]:
    rows = []
    verdicts = doc.get("verdicts") or {}
    for name, r in (doc.get("results") or {}).items():
        if not isinstance(r, dict) or isinstance(r.get("value"), (list, dict, str)):
            continue  # structured results (tables, curves, models) are for the report
        ci: list[Any] = r["ci95"] if isinstance(r.get("ci95"), list) and len(r["ci95"]) == 2 else [None, None]
        lo, hi = _number(ci[0]), _number(ci[1])
        verdict: dict[str, Any] = verdicts[name] if isinstance(verdicts.get(name), dict) else {}
        limit: dict[str, Any] = verdict.get("limit") or {}
        rows.append(
            ResultRow(
                name=str(name),
                unit=str(r.get("unit", "")),
                value=_number(r.get("value")),
                kind=kind,
                ci_low=lo,
                ci_high=hi,
                u_expanded=(hi - lo) / 2.0 if lo is not None and hi is not None else None,
                limit_min=_number(limit.get("min")),
                limit_max=_number(limit.get("max")),
                verdict=verdict.get("outcome"),
            )
        )
    return tuple(rows)


def _analysis_of(path: Path, samples_sha256: str) -> tuple[str, dict[str, Any] | None]:
    target = analysis_path(path)
    if not target.exists():
        return "none", None
    try:
        doc = json.loads(target.read_text(encoding="utf-8"))
    except (OSError, ValueError) as exc:
        raise InputError(f"{target}: not a readable analysis file ({exc.__class__.__name__})") from None
    if not isinstance(doc, dict) or doc.get("samples_sha256") != samples_sha256:
        return "stale", None
    return "current", doc


def run_record(path: Path, *, calibration_id: str | None = None) -> Record:
    """A run file as the catalog records it; an unreadable file is an InputError naming it."""
    path = Path(path)
    attrs = read_attrs(path)
    rig = _rig_of(path)
    samples = str(attrs.get("samples_sha256") or "")
    state, doc = _analysis_of(path, samples) if samples else ("none", None)
    kind = str(attrs.get("kind", ""))
    results = _run_results(doc, kind) if doc is not None else ()
    outcomes = {r.verdict for r in results if r.verdict}
    decision = next((o for o in ("fail", "marginal", "pass") if o in outcomes), "none")
    status = str(attrs.get("status", ""))
    fields = {
        "entry_id": str(attrs.get("run_id", "")),
        "analysis": state,
        "kind": kind,
        "name": str(attrs.get("name", "")),
        "rig_id": str(attrs.get("rig_id", "")),
        "instruments": json.dumps(_serials(rig.get("instruments"), rig.get("devices")), sort_keys=True),
        "status": "interrupted" if status == "running" else status,
        "status_reason": str(attrs.get("status_reason", "")),
        "device": str(attrs.get("device", "")),
        "operator": str(attrs.get("operator", "")),
        "started_utc": str(attrs.get("started_utc", "")),
        "ended_utc": str(attrs.get("ended_utc", "")),
        "protocol_sha256": str(attrs.get("protocol_sha256", "")),
        "samples_sha256": samples,
        "seed": int(attrs["seed"]) if isinstance(attrs.get("seed"), int) else None,
        "software_version": str(attrs.get("software_version", "")),
        "calibration_id": calibration_id,
        "decision": decision if doc is not None else None,
    }
    files = (path, analysis_path(path)) if doc is not None else (path,)
    return Record("run", path, fields, results, files)


def calibration_id_of(doc: dict[str, Any]) -> str:
    """A calibration's id: a hash of its runs' ids (unique, and the same wherever the folder is copied)."""
    ids = sorted(str(r.get("run_id")) for r in doc.get("runs") or [])
    return "cal-" + hashlib.sha256("\n".join(ids).encode()).hexdigest()[:24]


def read_calibration(folder: Path) -> dict[str, Any]:
    target = Path(folder) / CALIBRATION_FILE
    try:
        doc = json.loads(target.read_text(encoding="utf-8"))
    except (OSError, ValueError) as exc:
        raise InputError(f"{target}: not a readable calibration file ({exc.__class__.__name__})") from None
    if not isinstance(doc, dict) or doc.get("format") != "coactbench.calibration":
        raise InputError(f"{target}: not a coactbench calibration file (format {doc.get('format')!r})")
    return doc


def calibration_record(folder: Path) -> Record:
    """A campaign folder (its calibration.json) as the catalog records it."""
    folder = Path(folder)
    doc = read_calibration(folder)
    campaign, rig = doc.get("campaign") or {}, doc.get("rig") or {}
    runs = doc.get("runs") or []
    rows = []
    for r in doc.get("results") or []:
        limit = r.get("limit") or {}
        rows.append(
            ResultRow(
                name=str(r.get("name")),
                unit=str(r.get("unit", "")),
                value=_number(r.get("mean")),
                kind=str(r.get("kind", "")),
                protocol=str(r.get("protocol", "")),
                u_expanded=_number(r.get("U")),
                k=_number(r.get("k")),
                limit_min=_number(limit.get("min")),
                limit_max=_number(limit.get("max")),
                verdict=r.get("decision") if r.get("decision") in ("pass", "fail") else None,
            )
        )
    fields = {
        "entry_id": calibration_id_of(doc),
        "analysis": None,
        "kind": "calibration",
        "name": str(campaign.get("name", "")),
        "rig_id": str(rig.get("rig_id", "")),
        "instruments": json.dumps(_serials(rig.get("instruments")), sort_keys=True),
        "status": "complete" if all(r.get("status") == "complete" for r in runs) else "incomplete",
        "status_reason": "",
        "device": str(doc.get("device", "")),
        "operator": str(doc.get("operator", "")),
        "started_utc": str(doc.get("started_utc", "")),
        "ended_utc": str(doc.get("ended_utc", "")),
        "protocol_sha256": str(campaign.get("sha256", "")),
        "samples_sha256": None,
        "seed": campaign.get("seed") if isinstance(campaign.get("seed"), int) else None,
        "software_version": str(doc.get("software_version", "")),
        "calibration_id": None,
        "decision": str(doc.get("decision", "")),
    }
    return Record("calibration", folder, fields, tuple(rows), (folder / CALIBRATION_FILE,))


def record_of(path: Path) -> Record:
    """A run file, a campaign folder, or a calibration.json, whichever `path` is."""
    path = Path(path)
    if path.name == CALIBRATION_FILE:
        return calibration_record(path.parent)
    if path.is_dir():
        if not (path / CALIBRATION_FILE).exists():
            raise InputError(f"{path}: a folder without {CALIBRATION_FILE}; give a run file or a campaign's folder")
        return calibration_record(path)
    return run_record(path)
