"""Analysis of a run file: dispatch on the run's kind to the pure functions of analysis/,
collect named results with units (DESIGN 3.4), judge them against the protocol's limits.

This module reads nothing and writes nothing itself: it takes a RunData and returns a
RunAnalysis; commands/analyze.py does the files.
"""

from __future__ import annotations

import math
from dataclasses import dataclass, field
from datetime import datetime, timezone
from typing import Any

import numpy as np
import yaml

from . import __version__
from .errors import InputError
from .protocol import protocol_from_text
from .rig import RigConfig, rig_from_text
from .storage import MODE_EXCITATION, RunData

ANALYSIS_FORMAT = "coactbench.analysis"
ANALYSIS_FORMAT_VERSION = 1


@dataclass(frozen=True)
class Result:
    """One named result: a value (number, or structured data with unit ""), its unit, a 95 % interval."""

    value: Any
    unit: str
    ci95: tuple[float, float] | None = None

    def as_json(self) -> dict[str, Any]:
        out: dict[str, Any] = {"value": _jsonable(self.value), "unit": self.unit}
        if self.ci95 is not None:
            out["ci95"] = [_jsonable(self.ci95[0]), _jsonable(self.ci95[1])]
        return out


@dataclass(frozen=True)
class Verdict:
    limit: dict[str, float | None]
    outcome: str  # pass | fail | marginal
    why: str = ""


@dataclass(frozen=True)
class RunAnalysis:
    kind: str
    results: dict[str, Result]
    verdicts: dict[str, Verdict] = field(default_factory=dict)
    warnings: tuple[str, ...] = ()
    notes: tuple[str, ...] = ()

    @property
    def failed(self) -> bool:
        return any(v.outcome == "fail" for v in self.verdicts.values())


def _jsonable(value: Any) -> Any:
    if isinstance(value, dict):
        return {str(k): _jsonable(v) for k, v in value.items()}
    if isinstance(value, (list, tuple)):
        return [_jsonable(v) for v in value]
    if isinstance(value, np.ndarray):
        return [_jsonable(v) for v in value.tolist()]
    if isinstance(value, (np.floating, float)):
        v = float(value)
        return v if math.isfinite(v) else None
    if isinstance(value, np.integer):
        return int(value)
    return value


def run_rig(run: RunData) -> RigConfig:
    """The rig the run was recorded on, from its /rig (device identities set aside)."""
    data = yaml.safe_load(run.rig_yaml) or {}
    data.pop("devices", None)
    return rig_from_text(yaml.safe_dump(data, sort_keys=False), f"{run.path}:/rig").config


def run_protocol_model(run: RunData, rig: RigConfig):
    return protocol_from_text(run.protocol_yaml, rig, f"{run.path}:/protocol").model


def judge(results: dict[str, Result], limits: dict) -> dict[str, Verdict]:
    """Each limit against its result: fail outside [min, max]; marginal within `marginal` of a bound."""
    verdicts = {}
    for name, limit in limits.items():
        bounds = {"min": limit.min, "max": limit.max, "marginal": limit.marginal}
        result = results.get(name)
        value = result.value if result is not None else None
        if not isinstance(value, (int, float)) or isinstance(value, bool) or not math.isfinite(value):
            verdicts[name] = Verdict(bounds, "fail", "no value to judge")
            continue
        lo, hi, band = limit.min, limit.max, limit.marginal or 0.0
        if (lo is not None and value < lo) or (hi is not None and value > hi):
            verdicts[name] = Verdict(bounds, "fail")
        elif band and ((lo is not None and value < lo + band) or (hi is not None and value > hi - band)):
            verdicts[name] = Verdict(bounds, "marginal")
        else:
            verdicts[name] = Verdict(bounds, "pass")
    return verdicts


def analyze_run(run: RunData) -> RunAnalysis:
    """Analyse a run according to its kind."""
    if run.n < 10:
        raise InputError(f"{run.path}: the run holds {run.n} samples, too few to analyse")
    rig = run_rig(run)
    protocol = run_protocol_model(run, rig)
    kind = protocol.kind
    analyser = _ANALYSERS.get(kind)
    if analyser is None:
        raise InputError(f"{run.path}: no analysis for kind {kind!r}")
    results, warnings, notes = analyser(run, protocol, rig)
    if run.status != "complete":
        reason = run.attrs.get("status_reason", "")
        warnings = [f"the run's status is {run.status}" + (f" ({reason})" if reason else "")
                    + ": results cover only the samples it recorded"] + list(warnings)
    return RunAnalysis(kind, results, judge(results, protocol.limits), tuple(warnings), tuple(notes))


def analysis_document(run: RunData, analysis: RunAnalysis) -> dict[str, Any]:
    """The analysis file's content (DESIGN 3.4)."""
    return {
        "format": ANALYSIS_FORMAT,
        "format_version": ANALYSIS_FORMAT_VERSION,
        "run_id": run.attrs.get("run_id", ""),
        "run_file": run.path.name,
        "samples_sha256": run.attrs.get("samples_sha256") or run.computed_samples_sha256(),
        "kind": analysis.kind,
        "status": run.status,
        "software_version": __version__,
        "created_utc": datetime.now(timezone.utc).strftime("%Y-%m-%dT%H:%M:%SZ"),
        "results": {name: r.as_json() for name, r in analysis.results.items()},
        "verdicts": {name: {"limit": v.limit, "outcome": v.outcome, **({"why": v.why} if v.why else {})}
                     for name, v in analysis.verdicts.items()},
        "warnings": list(analysis.warnings),
        "notes": list(analysis.notes),
    }


# ---- per kind ---------------------------------------------------------------------------------

def _excitation_span(run: RunData) -> slice:
    mode = run.samples["mode"]
    idx = np.nonzero(mode == MODE_EXCITATION)[0]
    if idx.size == 0:
        raise InputError(f"{run.path}: no excitation samples (mode 2) in the run")
    return slice(int(idx[0]), int(idx[-1]) + 1)


def _analyse_mls(run: RunData, protocol, rig: RigConfig):
    from .analysis.sysid import estimate_tf, frequency_response

    s = run.samples
    ts = 1.0 / float(protocol.sample_hz)
    span = _excitation_span(run)
    u, y = s["command"][span], s["constraint"][span]
    model = protocol.model
    est = estimate_tf(u, y, ts, n_poles=model.poles, n_zeros=model.zeros,
                      estimation_fraction=protocol.estimation_fraction,
                      delay_s=None if model.delay else 0.0)
    fr = frequency_response(u - u[0], y - y[0], ts, nperseg=min(u.size, int(round(protocol.length * protocol.shift_period_s / ts))))
    keep = (fr.frequency_hz > 0) & (fr.frequency_hz <= min(0.5 / ts, 200.0))
    ci = est.ci95
    results = {
        "model": Result({"num": list(est.num), "den": list(est.den), "delay_s": est.delay_s}, ""),
        "fit_percent": Result(est.fit_percent, "%"),
        "fit_percent_estimation": Result(est.fit_percent_estimation, "%"),
        "dc_gain": Result(est.dc_gain, "", ci.get("dc_gain")),
        "natural_frequency_hz": Result(est.natural_frequency_hz, "Hz", ci.get("natural_frequency_hz")),
        "damping_ratio": Result(est.damping_ratio, "", ci.get("damping_ratio")),
        "cutoff_hz": Result(est.cutoff_hz, "Hz", ci.get("cutoff_hz")),
        "delay_s": Result(est.delay_s, "s", ci.get("delay_s")),
        "estimation_samples": Result(est.n_estimation, "samples"),
        "excitation_start_s": Result(float(s["t"][span.start]), "s"),
        "parameters": Result({name: {"value": v, "ci95": list(ci.get(name, (None, None)))}
                              for name, v in zip(est.parameter_names, est.parameters)}, ""),
        "parameter_correlation": Result({"names": list(est.parameter_names),
                                         "matrix": [list(r) for r in est.correlation]}, ""),
        "frequency_response": Result({
            "freq_hz": fr.frequency_hz[keep], "magnitude_db": fr.magnitude_db[keep],
            "phase_deg": fr.phase_deg[keep], "coherence": fr.coherence[keep]}, ""),
    }
    notes = []
    band_hz = 1.0 / (3.0 * protocol.shift_period_s)
    if est.cutoff_hz and band_hz <= est.cutoff_hz:
        notes.append(f"Eq. 1: 1/(3*shift period) = {band_hz:.1f} Hz does not exceed the identified cut-off "
                     f"{est.cutoff_hz:.1f} Hz; the MLS excites the top of the band weakly")
    return results, list(est.warnings), notes


_ANALYSERS = {"mls": _analyse_mls}
