"""The evaluation of a finished campaign: every result's uncertainty and decision, the identified
model for the calibrated rig file, and calibration.json."""

from __future__ import annotations

import json
import math
from dataclasses import dataclass
from datetime import UTC, datetime
from typing import Any

from .. import __version__
from ..analyze import read_analysis_file
from ..errors import InputError
from ..storage.files import file_sha256
from ..storage.reader import read_attrs
from .run import CampaignState, finished
from .sources import Evidence, sources_for
from .uncertainty import Decision, Uncertainty, decide, evaluate

CALIBRATION_FORMAT = "coactbench.calibration"


@dataclass(frozen=True)
class EvaluatedResult:
    entry: int
    protocol: str
    kind: str
    uncertainty: Uncertainty
    values: tuple[float, ...]
    limit: dict[str, float | None] | None
    decision: Decision | None

    def as_json(self) -> dict[str, Any]:
        out = {"protocol": self.protocol, "kind": self.kind, **self.uncertainty.as_json(), "values": list(self.values)}
        if self.limit is not None and self.decision is not None:
            out.update(limit=self.limit, rule=self.decision.rule, decision=self.decision.outcome, why=self.decision.why)
        else:  # reported with its uncertainty, judged against nothing
            out.update(limit=None, rule=None, decision="none", why="the campaign sets no limit on it")
        return out


@dataclass(frozen=True)
class Evaluation:
    results: tuple[EvaluatedResult, ...]
    skipped: tuple[str, ...]
    runs: tuple[dict[str, Any], ...]
    model: dict[str, Any] | None  # the identified T(s), its uncertainty and its provenance
    force_zero_n: tuple[float, float, float] | None

    @property
    def failed(self) -> bool:
        return any(r.decision is not None and r.decision.outcome == "fail" for r in self.results)


def run_records(state: CampaignState) -> list[dict[str, Any]]:
    """The runs a campaign rests on: file, seed, ids, hashes, status and the tares they measured."""

    records = []
    for planned in state.planned:
        path = state.folder / planned.file
        attrs = read_attrs(path)
        records.append(
            {
                "file": planned.file,
                "entry": planned.entry,
                "repeat": planned.repeat,
                "seed": planned.seed,
                "run_id": attrs.get("run_id"),
                "kind": attrs.get("kind"),
                "status": attrs.get("status"),
                "started_utc": attrs.get("started_utc"),
                "samples_sha256": attrs.get("samples_sha256"),
                "file_sha256": file_sha256(path),
                "tare_n": attrs.get("tare_mean_n"),
                "tare_after_n": attrs.get("tare_after_mean_n"),
                "tare_drift_n": attrs.get("tare_drift_n"),
            }
        )
    return records


def evaluate_campaign(state: CampaignState) -> Evaluation:
    runs = run_records(state)
    docs = {p.file: read_analysis_file(state.folder / p.file) for p in state.planned}
    results: list[EvaluatedResult] = []
    skipped: list[str] = []
    for i, (entry, loaded) in enumerate(zip(state.campaign.model.protocols, state.campaign.protocols)):
        files = [p.file for p in state.planned if p.entry == i]
        drifts = tuple(abs(float(r["tare_drift_n"])) for r in runs if r["entry"] == i and r["tare_drift_n"] is not None)
        for spec in loaded.kind.results:
            if not spec.limitable:
                continue
            got = _entry_result(state, i, entry, loaded, spec, [docs[f] for f in files], drifts)
            if isinstance(got, str):
                skipped.append(got)
            else:
                results.append(got)
    return Evaluation(
        tuple(results), tuple(skipped), tuple(runs), _identified_model(state, docs, runs), _force_zero(runs)
    )


def _entry_result(state, i, entry, loaded, spec, docs, drifts) -> EvaluatedResult | str:
    name = loaded.model.name
    entries = [(d or {}).get("results", {}).get(spec.name) or {} for d in docs]
    values = [e.get("value") for e in entries]
    if not all(isinstance(v, (int, float)) and not isinstance(v, bool) and math.isfinite(v) for v in values):
        return f"{name}: {spec.name}: not evaluated (a run has no value for it)"
    ci = tuple(tuple(e["ci95"]) if isinstance(e.get("ci95"), list) and None not in e["ci95"] else None for e in entries)
    numbers = tuple(float(v) for v in values if v is not None)
    ev = Evidence(state.rig.config, loaded.model, spec.name, spec.unit, numbers, ci, drifts)
    u = evaluate(spec.name, spec.unit, ev.values, sources_for(loaded.kind, ev))
    limit = entry.limits.get(spec.name)
    decision = None if limit is None else decide(u, limit.min, limit.max, state.campaign.rule(i, spec.name))
    bounds = None if limit is None else {"min": limit.min, "max": limit.max}
    return EvaluatedResult(i, name, loaded.kind.name, u, ev.values, bounds, decision)


def _identified_model(state: CampaignState, docs: dict, runs: list[dict]) -> dict[str, Any] | None:
    """The first entry whose kind identifies T(s): its mean model over the repeats."""
    for i, loaded in enumerate(state.campaign.protocols):
        files = [p.file for p in state.planned if p.entry == i]
        model = loaded.kind.identified_model([(docs[f] or {}).get("results", {}) for f in files])
        if model is not None:
            model["runs"] = [r["run_id"] for r in runs if r["entry"] == i]
            model["protocol"] = loaded.model.name
            return model
    return None


def _force_zero(runs: list[dict]) -> tuple[float, float, float] | None:
    """The force zero measured last (the tare after the campaign's last run), N per axis."""
    for r in reversed(runs):
        zero = r.get("tare_after_n") or r.get("tare_n")
        if zero is not None and len(zero) == 3:
            return (float(zero[0]), float(zero[1]), float(zero[2]))
    return None


def calibration_document(state: CampaignState, ev: Evaluation, *, ended_utc: str | None = None) -> dict[str, Any]:
    """calibration.json: the campaign, the rig and its instruments, the runs, every result with its budget."""
    c, cfg = state.campaign, state.rig.config
    return {
        "format": CALIBRATION_FORMAT,
        "format_version": 1,
        "software_version": __version__,
        "campaign": {
            "name": c.model.name,
            "description": c.model.description,
            "sha256": c.sha256,
            "decision_rule": c.model.decision_rule,
            "seed": c.model.seed,
            "environment": c.model.environment,
        },
        "rig": {
            "rig_id": cfg.rig_id,
            "source": state.rig.source,
            "instruments": cfg.instruments.model_dump(mode="json"),
            "model_used": cfg.usm.transfer_function.model_dump(mode="json"),
        },
        "device": state.device,
        "operator": state.operator,
        "allow_overdue": state.allow_overdue,
        "started_utc": state.started_utc,
        "ended_utc": ended_utc or datetime.now(UTC).strftime("%Y-%m-%dT%H:%M:%SZ"),
        "decision": "fail" if ev.failed else "pass",
        "results": [r.as_json() for r in ev.results],
        "not_evaluated": list(ev.skipped),
        "identified_model": ev.model,
        "force_zero_n": list(ev.force_zero_n) if ev.force_zero_n is not None else None,
        "runs": list(ev.runs),
    }


@dataclass(frozen=True)
class Finished:
    document: dict[str, Any]
    calibration_path: Any
    certificate_path: Any
    rig_path: Any | None

    @property
    def failed(self) -> bool:
        return self.document["decision"] == "fail"


def finish_campaign(state: CampaignState, *, overdue: list[str] | None = None) -> Finished:
    """Evaluate a campaign whose runs are all done; write calibration.json, certificate.html and
    rig.calibrated.yaml (when it identified a model) into its folder."""
    from ..lti import format_tf
    from ..storage import write_json_atomic, write_text_atomic
    from .certificate import render_certificate
    from .rigfile import calibrated_rig_text

    ev = evaluate_campaign(state)
    doc = calibration_document(state, ev)
    doc["overdue"] = list(overdue or [])
    folder = state.folder
    write_json_atomic(folder / "calibration.json", doc)
    write_text_atomic(folder / "certificate.html", render_certificate(doc))
    rig_path = None
    if ev.model is not None:
        expanded = {
            r.uncertainty.name: r.uncertainty.expanded for r in ev.results if r.entry == _model_entry(state, ev)
        }
        provenance = {
            "source": f"calibration {state.campaign.model.name} ({folder.name})",
            "date": doc["ended_utc"],
            "operator": state.operator or None,
            "runs": ev.model["runs"],
            "expanded_uncertainty": {
                k: v
                for k, v in expanded.items()
                if k in ("dc_gain", "natural_frequency_hz", "damping_ratio", "delay_s", "cutoff_hz")
            },
            "model_text": format_tf(ev.model["num"], ev.model["den"], ev.model["delay_s"]),
        }
        text = calibrated_rig_text(
            state.rig, ev.model, provenance, ev.force_zero_n, doc["ended_utc"][:10], state.operator
        )
        rig_path = folder / "rig.calibrated.yaml"
        write_text_atomic(rig_path, text)
    return Finished(doc, folder / "calibration.json", folder / "certificate.html", rig_path)


def completed_campaign(state: CampaignState) -> Finished | None:
    """The campaign's outputs when it is already complete, else None (there is something left to run or write).

    Complete: every planned run is finished (complete, with a current analysis), `calibration.json` was made
    from exactly those runs (the same files, the same samples' SHA-256), and the certificate (and, when the
    calibration identified a model, `rig.calibrated.yaml`) are beside it. Nothing is written.
    """
    folder = state.folder
    paths = (folder / "calibration.json", folder / "certificate.html", folder / "rig.calibrated.yaml")
    if not all(finished(folder, planned) for planned in state.planned) or not paths[1].is_file():
        return None
    try:
        doc = json.loads(paths[0].read_text(encoding="utf-8"))
    except (OSError, ValueError):
        return None
    if (
        not isinstance(doc, dict)
        or doc.get("format") != CALIBRATION_FORMAT
        or doc.get("decision") not in ("pass", "fail")
    ):
        return None
    try:
        recorded = {(str(r["file"]), str(r["samples_sha256"])) for r in doc.get("runs") or []}
        current = {(p.file, str(read_attrs(folder / p.file)["samples_sha256"])) for p in state.planned}
    except (KeyError, TypeError, InputError):
        return None
    if recorded != current:
        return None
    rig_path = paths[2] if doc.get("identified_model") is not None else None
    if rig_path is not None and not rig_path.is_file():
        return None
    return Finished(doc, paths[0], paths[1], rig_path)


def _model_entry(state: CampaignState, ev: Evaluation) -> int:
    protocol = (ev.model or {}).get("protocol")
    return next((i for i, p in enumerate(state.campaign.protocols) if p.model.name == protocol), -1)
