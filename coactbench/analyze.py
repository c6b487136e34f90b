"""Analysis of a run file: the run's kind analyses it (kinds/), this module judges the named
results against the protocol's limits and makes the analysis file's document.

Analysing reads nothing and writes nothing itself: it takes a RunData and returns a
RunAnalysis; commands/analyze.py does the files. `read_analysis_file` and `current_analysis`
are the one reader of analysis files, for analyze, show and the report.
"""

from __future__ import annotations

import json
import math
from dataclasses import dataclass, field
from datetime import UTC, datetime
from pathlib import Path
from typing import Any

import numpy as np

from . import __version__, kinds
from .errors import InputError
from .kinds.base import Result
from .protocol import protocol_from_text
from .rig import RigConfig, rig_from_text
from .storage import RunData, analysis_path
from .yamlio import safe_dump_for_parsing, safe_load

ANALYSIS_FORMAT = "coactbench.analysis"
ANALYSIS_FORMAT_VERSION = 1


@dataclass(frozen=True)
class Verdict:
    limit: dict[str, float | None]
    outcome: str  # pass | fail | marginal | incomplete
    why: str = ""
    statistic: str = ""  # what was judged: "the value", or "each of the 10 values it summarises (...)"


# the worst first: a run that did not finish is judged no better than incomplete, never pass
OUTCOME_ORDER = ("fail", "incomplete", "marginal", "pass")


@dataclass(frozen=True)
class RunAnalysis:
    kind: str
    results: dict[str, Result]
    verdicts: dict[str, Verdict] = field(default_factory=dict)
    warnings: tuple[str, ...] = ()
    notes: tuple[str, ...] = ()
    rig_state: dict[str, Any] = field(default_factory=dict)  # the model and calibration it used (rig_state)
    complete: bool = True  # the run's status was complete

    @property
    def failed(self) -> bool:
        return any(v.outcome == "fail" for v in self.verdicts.values())

    @property
    def incomplete(self) -> bool:
        """Not failed, but the run did not finish: its verdict is never a pass."""
        return not self.complete and not self.failed


def run_rig(run: RunData) -> RigConfig:
    """The rig the run was recorded on, from its /rig (device identities set aside)."""
    data = safe_load(run.rig_yaml) or {}
    data.pop("devices", None)
    data.pop("simulated", None)
    return rig_from_text(safe_dump_for_parsing(data), f"{run.path}:/rig").config


def run_protocol_model(run: RunData, rig: RigConfig):
    return protocol_from_text(run.protocol_yaml, rig, f"{run.path}:/protocol").model


def _outcome(value: Any, limit) -> str:
    """fail outside [min, max] (or no number); marginal within `marginal` of a bound; else pass."""
    if not isinstance(value, (int, float)) or isinstance(value, bool) or not math.isfinite(value):
        return "fail"
    lo, hi, band = limit.min, limit.max, limit.marginal or 0.0
    if (lo is not None and value < lo) or (hi is not None and value > hi):
        return "fail"
    if band and ((lo is not None and value < lo + band) or (hi is not None and value > hi - band)):
        return "marginal"
    return "pass"


def _judge_each(result: Result, limit, bounds: dict) -> Verdict:
    """A summary's limit judged on every item it summarises; the worst item named."""
    items = list(result.each or ())

    def beyond(v: Any) -> float:
        """How far past (positive) or inside (negative) its nearest bound a value lies."""
        if not isinstance(v, (int, float)) or not math.isfinite(v):
            return math.inf
        return max(
            v - limit.max if limit.max is not None else -math.inf, limit.min - v if limit.min is not None else -math.inf
        )

    # the worst outcome, and among those the value furthest past (or nearest to) its bound
    rank, _, label, value = min((OUTCOME_ORDER.index(_outcome(v, limit)), -beyond(v), lab, v) for lab, v in items)
    statistic = f"each of the {len(items)} values it summarises" + (
        f" ({result.statistic})" if result.statistic else ""
    )
    shown = "no value" if not isinstance(value, (int, float)) else f"{value:.4g} {result.unit}".strip()
    outcome = OUTCOME_ORDER[rank]
    why = "" if outcome == "pass" else f"{label}: {shown}"
    return Verdict(bounds, outcome, why, statistic)


def judge(results: dict[str, Result], limits: dict, complete: bool = True) -> dict[str, Verdict]:
    """Each limit against its result: fail outside [min, max]; marginal within `marginal` of a bound.

    A result that summarises items (Result.each: a median of steps) is judged on every item, and
    the verdict names the worst. A run that is not complete is judged no better than
    `incomplete`: a pass on part of a run is not a pass.
    """
    verdicts = {}
    for name, limit in limits.items():
        bounds = {"min": limit.min, "max": limit.max, "marginal": limit.marginal}
        result = results.get(name)
        if result is not None and result.each:
            verdict = _judge_each(result, limit, bounds)
        else:
            value = result.value if result is not None else None
            outcome = _outcome(value, limit)
            no_value = not isinstance(value, (int, float)) or isinstance(value, bool)
            verdict = Verdict(bounds, outcome, "no value to judge" if no_value else "", "the value")
        if not complete and verdict.outcome in ("pass", "marginal"):
            verdict = Verdict(bounds, "incomplete", "the run did not finish: judged on part of it", verdict.statistic)
        verdicts[name] = verdict
    return verdicts


# the channels an analysis reads: a sample that is not a finite number in any is never analysed
ANALYSED_CHANNELS = ("t", "command", "constraint", "link", "force")


def verify_samples(run: RunData, allow_modified: bool = False) -> str | None:
    """Check the samples against the SHA-256 their writer recorded, and that every one is a number.

    A mismatch is an InputError unless allow_modified (then a warning, returned). A file whose
    writer never recorded a hash (it was killed) has nothing to check against: a warning. Samples
    that are not finite are refused whatever allow_modified says: no sensor reads NaN.
    """
    for name in ANALYSED_CHANNELS:
        bad = run.nonfinite(name)  # counted while the file was read, for a run read a block at a time
        if bad:
            raise InputError(
                f"{run.path}: {bad} samples of {name} are not finite numbers (NaN or infinite): no sensor "
                f"records them, so the file was edited or damaged; it is not analysed"
            )
    recorded = str(run.attrs.get("samples_sha256") or "")
    if not recorded:
        return "its writer never recorded the samples' SHA-256 (it was stopped before closing): they cannot be verified"
    if run.computed_samples_sha256() == recorded:
        return None
    if not allow_modified:
        raise InputError(
            f"{run.path}: its samples are not the ones recorded (their SHA-256 differs from samples_sha256): "
            f"the file was modified or damaged; give --allow-modified to analyse it anyway"
        )
    return "its samples are not the ones recorded (their SHA-256 differs from samples_sha256): analysed as modified"


@dataclass(frozen=True)
class Verified:
    """What verify_samples found of a file's samples (its warning, or None), in a check its caller made of the
    very same bytes (e.g. `analyze FILE...`, which checks every file before analysing any)."""

    warning: str | None


def analyze_run(run: RunData, allow_modified: bool = False, *, verified: Verified | None = None) -> RunAnalysis:
    """Analyse a run according to its kind, once its samples are verified (verify_samples; `verified`: that
    check's outcome, when the caller has made it, so that the samples are not read and hashed twice)."""
    if run.n < 10:
        raise InputError(f"{run.path}: the run holds {run.n} samples, too few to analyse")
    integrity = verified.warning if verified is not None else verify_samples(run, allow_modified)
    rig = run_rig(run)
    protocol = run_protocol_model(run, rig)
    kind = kinds.kind_of(protocol)
    analyzed = kind.analyze(run, protocol, rig)
    warnings = ([integrity] if integrity else []) + list(analyzed.warnings)
    if kind.excitation:
        pushed = _link_pushed(run, rig)
        if pushed:
            warnings.append(pushed)
    drift = run.attrs.get("tare_drift_n")
    if isinstance(drift, (int, float)) and abs(drift) > rig.calibration.tare_drift_limit_n:
        warnings.append(
            f"the force zero drifted {drift:+.3f} N over the run (more than the rig's "
            f"{rig.calibration.tare_drift_limit_n:g} N): forces late in the run are off by up to that"
        )
    if run.status != "complete":
        reason = run.attrs.get("status_reason", "")
        warnings = [
            f"the run's status is {run.status}"
            + (f" ({reason})" if reason else "")
            + ": results cover only the samples it recorded"
        ] + list(warnings)
    return RunAnalysis(
        protocol.kind,
        analyzed.results,
        judge(analyzed.results, protocol.limits, complete=run.status == "complete"),
        tuple(warnings),
        analyzed.notes,
        rig_state(rig),
        complete=run.status == "complete",
    )


_GAP_BLOCK_ROWS = 1 << 20  # link and constraint read a block at a time: a long run is never read whole for this
LINK_STILL_COUNTS = 3  # an excitation run's link this many of its encoder's counts from where it started has moved


def _link_pushed(run: RunData, rig: RigConfig) -> str | None:
    """A warning when something moved the link into the constraint during a run whose kind drives the constraint
    on its own (step, MLS, multisine: the operator takes the link off, or holds it clear). Then the response is
    not the USM's alone. A link taken off stays where it was while the constraint moves past it, which is no
    contact; a contact counts where the link is also away from its start. None when there is none, or no link
    was recorded (an imported log: NaN, which is never a contact)."""
    from .analysis.contact import contact_intervals_in_blocks

    try:
        link, constraint = run.column("link"), run.column("constraint")
    except KeyError:
        return None
    start = float(link[0])  # analyze_run has refused a run of fewer than 10 samples
    still_deg = LINK_STILL_COUNTS * rig.link_encoder.resolution_deg

    def gaps():
        for a in range(0, run.n, _GAP_BLOCK_ROWS):
            here = np.asarray(link[a : a + _GAP_BLOCK_ROWS], dtype=float)
            gap = here - np.asarray(constraint[a : a + _GAP_BLOCK_ROWS], dtype=float)
            yield np.where(np.abs(here - start) > still_deg, gap, 0.0)

    pushed = contact_intervals_in_blocks(gaps(), rig.geometry.max_clearance_deg, rig.link_encoder.resolution_deg)
    if not pushed:
        return None
    first_s = float(run.column("t")[pushed[0][0]])
    return (
        f"the link was moved into the constraint {len(pushed)} time(s) during the run (first at {first_s:.3f} s): "
        f"this kind drives the constraint with the link off the hand or held clear, so there the response is not "
        f"the USM's alone"
    )


def overall_outcome(verdicts: dict[str, Any], status: str = "complete") -> str:
    """The worst outcome of an analysis file's verdicts: fail, incomplete, marginal, pass, or none (no
    limits). A run that is not complete is incomplete unless something failed, limits or none."""
    outcomes = {v.get("outcome") for v in verdicts.values() if isinstance(v, dict)}
    worst = next((o for o in OUTCOME_ORDER if o in outcomes), "none")
    if status != "complete" and worst != "fail":
        return "incomplete"
    return worst


def read_analysis_file(run_path: Path | str) -> dict[str, Any] | None:
    """The analysis file beside the run, parsed; None when there is none. A broken one is an InputError."""
    target = analysis_path(run_path)
    if not target.exists():
        return None
    try:
        doc = json.loads(target.read_text(encoding="utf-8"))
    except (OSError, UnicodeDecodeError, ValueError) as exc:
        raise InputError(
            f"{target}: not a readable analysis file ({exc}); run `coactbench analyze {run_path}` again"
        ) from exc
    if not isinstance(doc, dict) or doc.get("format") != ANALYSIS_FORMAT or not isinstance(doc.get("results"), dict):
        raise InputError(f"{target}: not a coactbench analysis file; run `coactbench analyze {run_path}` again")
    return doc


def current_analysis(run: RunData) -> dict[str, Any] | None:
    """The run's analysis if it was made from exactly its samples; None if missing, broken or stale."""
    try:
        doc = read_analysis_file(run.path)
    except InputError:
        return None
    return doc if doc is not None and doc.get("samples_sha256") == run.samples_sha256 else None


def analysis_is_current(run: RunData) -> bool:
    """Whether the run has an analysis file made from exactly its samples."""
    return current_analysis(run) is not None


def analysis_document(run: RunData, analysis: RunAnalysis) -> dict[str, Any]:
    """The analysis file's content: the run it was made from (its samples' hash), results, verdicts, remarks."""
    return {
        "format": ANALYSIS_FORMAT,
        "format_version": ANALYSIS_FORMAT_VERSION,
        "run_id": run.attrs.get("run_id", ""),
        "run_file": run.path.name,
        "samples_sha256": run.samples_sha256,
        "kind": analysis.kind,
        "status": run.status,
        "software_version": __version__,
        "created_utc": datetime.now(UTC).strftime("%Y-%m-%dT%H:%M:%SZ"),
        "results": {name: r.as_json() for name, r in analysis.results.items()},
        "verdicts": {
            name: {
                "limit": v.limit,
                "outcome": v.outcome,
                **({"why": v.why} if v.why else {}),
                **({"statistic": v.statistic} if v.statistic else {}),
            }
            for name, v in analysis.verdicts.items()
        },
        "warnings": list(analysis.warnings),
        "notes": list(analysis.notes),
        **analysis.rig_state,
    }


def rig_state(rig: RigConfig) -> dict[str, Any]:
    """The model an analysis uses (the rig's usm.transfer_function, with where it came from) and the rig's
    calibration, as a run's /rig recorded them."""
    from .lti import format_tf

    tf, cal = rig.usm.transfer_function, rig.calibration
    source = tf.provenance.source if tf.provenance else "the rig file (no calibration recorded for it)"
    return {
        "rig_model": {
            "text": format_tf(tf.num, tf.den, tf.delay_s),
            "source": source,
            "date": tf.provenance.date if tf.provenance else None,
        },
        "rig_calibration": {
            "rig_id": rig.rig_id,
            "date": cal.date,
            "by": cal.by,
            "force_tare_n": list(cal.force_tare_n),
        },
    }


def folder_listing(folder: Path) -> list[dict]:
    """One entry per run file in `folder` (sorted by name, that is by start time); unreadable ones say why.

    `analysis` is the current analysis's verdict (pass, marginal, fail, or "no limits"),
    "stale" when the analysis file was made from other samples, or "not analysed".
    """
    from .storage import read_run, run_files_in

    rows: list[dict[str, Any]] = []
    for path in run_files_in(folder, give="a run file"):
        try:
            run = read_run(path, with_truth=False)
        except InputError as exc:
            rows.append({"file": path.name, "error": str(exc).removeprefix(f"{path}: ")})
            continue
        a = run.attrs
        doc = current_analysis(run)
        if doc is not None:
            analysis = overall_outcome(doc.get("verdicts", {}), run.status).replace("none", "no limits")
        else:
            analysis = "stale" if analysis_path(path).exists() else "not analysed"
        rows.append(
            {
                "file": path.name,
                "kind": a.get("kind", ""),
                "name": a.get("name", ""),
                "status": run.status,
                "reason": a.get("status_reason", ""),
                "device": a.get("device", ""),
                "started_utc": a.get("started_utc", ""),
                "duration_s": run.n / float(a.get("sample_hz") or 1000),
                "samples": run.n,
                "analysis": analysis,
            }
        )
    return rows
