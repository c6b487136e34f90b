"""Analysis of a run file: dispatch on the run's kind to the pure functions of analysis/,
collect named results with units (DESIGN 3.4), judge them against the protocol's limits.

This module reads nothing and writes nothing itself: it takes a RunData and returns a
RunAnalysis; commands/analyze.py does the files.
"""

from __future__ import annotations

import json
import math
from dataclasses import dataclass, field
from datetime import datetime, timezone
from pathlib import Path
from typing import Any

import numpy as np
import yaml

from . import __version__
from .errors import InputError
from .protocol import protocol_from_text
from .rig import RigConfig, rig_from_text
from .storage import MODE_EXCITATION, RunData, analysis_path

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


def overall_outcome(verdicts: dict[str, Any]) -> str:
    """The worst outcome of an analysis file's verdicts: fail, marginal, pass, or none (no limits)."""
    outcomes = {v.get("outcome") for v in verdicts.values() if isinstance(v, dict)}
    for outcome in ("fail", "marginal", "pass"):
        if outcome in outcomes:
            return outcome
    return "none"


def read_analysis_file(run_path: Path | str) -> dict[str, Any] | None:
    """The analysis file beside the run, parsed; None when there is none. A broken one is an InputError."""
    target = analysis_path(run_path)
    if not target.exists():
        return None
    try:
        doc = json.loads(target.read_text(encoding="utf-8"))
    except (OSError, UnicodeDecodeError, ValueError) as exc:
        raise InputError(f"{target}: not a readable analysis file ({exc}); run `coactbench analyze {run_path}` again")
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
    """The analysis file's content (DESIGN 3.4)."""
    return {
        "format": ANALYSIS_FORMAT,
        "format_version": ANALYSIS_FORMAT_VERSION,
        "run_id": run.attrs.get("run_id", ""),
        "run_file": run.path.name,
        "samples_sha256": run.samples_sha256,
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


def _analyse_step(run: RunData, protocol, rig: RigConfig):
    from .analysis.step import step_metrics

    s = run.samples
    a = step_metrics(s["t"], s["command"], s["constraint"], rig.usm.encoder_resolution_deg)
    rows = [{"t_s": m.t_command_s, "amplitude_deg": m.amplitude_deg, "delay_s": m.delay_s,
             "rise_time_s": m.rise_time_s, "time_to_final_s": m.time_to_final_s, "peak_time_s": m.peak_time_s,
             "settling_time_s": m.settling_time_s, "overshoot_percent": m.overshoot_percent,
             "steady_state_error_percent": m.steady_state_error_percent,
             "steady_state_error_deg": m.steady_state_error_deg} for m in a.steps]
    results = {
        "delay_s": Result(a.delay_s, "s"),
        "rise_time_s": Result(a.rise_time_s, "s"),
        "time_to_final_s": Result(a.time_to_final_s, "s"),
        "peak_time_s": Result(a.peak_time_s, "s"),
        "settling_time_s": Result(a.settling_time_s, "s"),
        "overshoot_percent": Result(a.overshoot_percent, "%"),
        "steady_state_error_percent": Result(a.steady_state_error_percent, "%"),
        "steady_state_error_deg": Result(a.steady_state_error_deg, "deg"),
        "steps": Result(rows, ""),
    }
    return results, list(a.warnings), []


def _contacts_from_encoders(run: RunData, rig: RigConfig) -> int | None:
    """Contacts as the runner counts them: |link - constraint| reaching the max clearance less a count."""
    from .importer import ABSENT_EVENT_PREFIXES

    if any(e.message.startswith(ABSENT_EVENT_PREFIXES) and "constraint" in e.message for e in run.events):
        return None
    gap = np.abs(run.samples["link"] - run.samples["constraint"])
    on = gap >= rig.geometry.max_clearance_deg - rig.link_encoder.resolution_deg - 1e-9
    return int(np.count_nonzero(on[1:] & ~on[:-1]) + (1 if on.size and on[0] else 0))


def _analyse_free_space(run: RunData, protocol, rig: RigConfig):
    from .analysis.backdrive import backdrive_analysis

    s = run.samples
    force = s["force"][:, rig.force_sensor.axis_index]
    a = backdrive_analysis(s["t"], s["link"], force, rig.geometry.link_radius_m,
                           free_space=s["mode"] == 0, resolution_deg=rig.link_encoder.resolution_deg)
    ci = a.ci95 or {}
    contacts = _contacts_from_encoders(run, rig)
    results = {
        "back_driving_force_max_n": Result(a.force_max_n, "N"),
        "back_driving_force_rms_n": Result(a.force_rms_n, "N"),
        "back_driving_force_p95_n": Result(a.force_p95_n, "N"),
        "coulomb_friction_n": Result(a.coulomb_friction_n, "N", ci.get("coulomb_friction_n")),
        "viscous_damping_n_s_per_m": Result(a.viscous_damping_n_s_per_m, "N*s/m", ci.get("viscous_damping_n_s_per_m")),
        "apparent_mass_kg": Result(a.apparent_mass_kg, "kg", ci.get("apparent_mass_kg")),
        "friction_fit_r_squared": Result(a.r_squared, ""),
        "friction_fit_window_s": Result(a.regression_window_s, "s"),
        "peak_tip_speed_m_per_s": Result(a.speed_max_m_per_s, "m/s"),
        "contacts": Result(contacts, "count"),
    }
    from .analysis.inertia import apparent_mass_kg

    notes = [f"the link's own inertia ({rig.inertia.link_kg_mm2:g} kg*mm^2) is "
             f"{apparent_mass_kg(rig.inertia.link_kg_mm2, rig.geometry.link_radius_m):.4f} kg at the tip; "
             f"the regression separates it from friction",
             f"back-driving force statistics on the force smoothed over {a.smoothing_window_s * 1e3:.0f} ms; the friction "
             f"regression on kinematics smoothed over {a.regression_window_s * 1e3:.0f} ms (friction_fit_window_s), "
             f"where the acceleration's quantisation noise is small enough not to bias the mass"]
    warnings = list(a.warnings)
    if contacts:
        warnings.append(f"the link touched the constraint {contacts} time(s): those forces are not back-driving force")
    return results, warnings, notes


def _analyse_clearance_sweep(run: RunData, protocol, rig: RigConfig):
    from .analysis.clearance import clearance_coefficient, clearance_sweep_fit

    s = run.samples
    tf = rig.usm.transfer_function
    f_hz = protocol.frequency_hz
    model = clearance_coefficient(tf.num, tf.den, tf.delay_s, f_hz, command_hz=protocol.command_hz, transient=False)
    paper = clearance_coefficient(tf.num, tf.den, tf.delay_s, f_hz, command_hz=None, transient=False)
    fit = clearance_sweep_fit(s["t"], s["link"], s["constraint"], rig.geometry.max_clearance_deg,
                              resolution_deg=rig.link_encoder.resolution_deg, model_slope=model)
    results = {
        "clearance_slope": Result(fit.slope, "deg/deg"),
        "clearance_intercept_deg": Result(fit.intercept_deg, "deg"),
        "r_squared": Result(fit.r_squared, ""),
        "model_slope": Result(model, "deg/deg"),
        "model_slope_paper": Result(paper, "deg/deg"),
        "slope_error_percent": Result(fit.slope_error_percent, "%"),
        "collision_amplitude_deg": Result(fit.collision_amplitude_deg, "deg"),
        "predicted_collision_amplitude_deg": Result(fit.predicted_collision_amplitude_deg, "deg"),
        "half_cycles": Result([{"t_s": t, "amplitude_deg": a, "clearance_deg": c} for t, a, c in
                               zip(fit.half_cycle_start_s, fit.amplitudes_deg, fit.clearances_deg)], ""),
    }
    first = next((e for e in run.events if e.message.startswith("contact")), None)
    if first is not None:
        results["first_contact_t_s"] = Result(first.t, "s")
    notes = [f"at {f_hz:g} Hz the paper's model (Eq. 5-9 on T(s)) needs {paper:.4f} deg/deg; the {protocol.command_hz:g} Hz "
             f"command loop's sample-and-hold lifts it to {model:.4f}"]
    return results, list(fit.warnings), notes


def _analyse_virtual_wall(run: RunData, protocol, rig: RigConfig):
    from .analysis.stiffness import virtual_wall_analysis

    s = run.samples
    direction = int(protocol.sign)
    force = s["force"][:, rig.force_sensor.axis_index]
    a = virtual_wall_analysis(s["t"], s["link"], force, resolution_deg=rig.link_encoder.resolution_deg,
                              link_radius_m=rig.geometry.link_radius_m, direction=direction)
    first = a.contacts[0] if a.contacts else None
    slip = next((e for e in run.events if e.message.startswith("slip")), None)
    results = {
        "zero_penetration_force_n": Result(a.zero_penetration_force_n, "N"),
        "stiffness_resolution_bound_n_per_mm": Result(a.stiffness_resolution_bound_n_per_mm, "N/mm"),
        "stiffness_regression_n_per_mm": Result(a.stiffness_regression_n_per_mm, "N/mm"),
        "breakthrough_force_n": Result(a.breakthrough_force_n, "N"),
        "max_penetration_mm": Result(a.max_penetration_mm, "mm"),
        "tip_resolution_mm": Result(a.tip_resolution_mm, "mm"),
        "contact_t_s": Result(first.start_s if first else None, "s"),
        "contact_link_deg": Result(first.contact_deg if first else None, "deg"),
        "placement_error_deg": Result(first.contact_deg - protocol.wall_deg if first else None, "deg"),
        "slip_t_s": Result(slip.t if slip else None, "s"),
        "contacts": Result(len(a.contacts), "count"),
    }
    warnings = list(a.warnings)
    if not a.contacts:
        warnings.append("no push against the wall was found in the force record")
    return results, warnings, list(a.notes)


_ANALYSERS = {
    "step": _analyse_step,
    "mls": _analyse_mls,
    "free_space": _analyse_free_space,
    "clearance_sweep": _analyse_clearance_sweep,
    "virtual_wall": _analyse_virtual_wall,
}
