"""System identification (the paper's III.B-C, Eq. 1-3, Fig. 4-5): a maximum-length sequence
commanded to the USM, and its continuous-time transfer function T(s) with delay estimated from
the response, validated on held-out data and set against a non-parametric estimate."""

from __future__ import annotations

import functools
import math
from typing import Any, Literal

import numpy as np
from pydantic import Field, model_validator

from ..yamlio import StrictModel
from . import register
from .base import (
    Analyzed,
    CommonProtocol,
    Kind,
    PaperValue,
    Result,
    ResultSpec,
    Schedule,
    Segment,
    jump_problem,
    settle_segment,
)

# T(s) of the paper's Eq. 3: e^(-0.007 s) (179.2 s + 41386) / (s^2 + 240.4 s + 43170)
PAPER_TF: dict[str, Any] = {"num": [179.2, 41386.0], "den": [1.0, 240.4, 43170.0], "delay_s": 0.007}
_WN = math.sqrt(43170.0)


class MlsModel(StrictModel):
    poles: int = Field(2, ge=1, le=6)
    zeros: int = Field(1, ge=0, le=5)
    delay: bool = True

    @model_validator(mode="after")
    def _proper(self) -> MlsModel:
        if self.zeros >= self.poles:
            raise ValueError(f"zeros ({self.zeros}) must be fewer than poles ({self.poles})")
        return self


class MlsProtocol(CommonProtocol):
    kind: Literal["mls"]
    amplitude_deg: float = Field(gt=0)
    shift_period_s: float = Field(gt=0)
    bits: int = Field(ge=2, le=16)
    periods: int = Field(ge=1, le=10000)
    estimation_fraction: float = Field(0.5, gt=0, lt=1)
    model: MlsModel = MlsModel()

    @property
    def length(self) -> int:
        return 2**self.bits - 1


def rig_cutoff_hz(rig) -> float | None:
    """-3 dB frequency of the rig's T(s) (the delay does not change it); None if it never falls 3 dB."""
    from ..lti import cutoff_hz

    tf = rig.usm.transfer_function
    return cutoff_hz(tf.num, tf.den)


def rig_settling_time_s(rig) -> float:
    """The time the rig's T(s) takes to reach its final value on a step (t_s of Eq. 2, delay included)."""
    from ..lti import first_reach_s

    tf = rig.usm.transfer_function
    return first_reach_s(tf.num, tf.den, tf.delay_s)


@functools.cache
def _sequence(bits: int) -> np.ndarray:
    from ..analysis.signals import mls_sequence

    return mls_sequence(bits)


def _structured(name: str, description: str) -> ResultSpec:
    return ResultSpec(name, "", description, limitable=False)


class Mls(Kind):
    name = "mls"
    model = MlsProtocol
    template = "mls.yaml"
    summary = "MLS identification of the USM's T(s) with delay (Eq. 1-3, Fig. 4-5)"
    excitation = True
    import_needs = ("t", "command", "constraint")
    results = (
        ResultSpec(
            "model",
            "",
            "the identified T(s): num, den (descending powers of s) and delay_s",
            limitable=False,
            paper=PaperValue(math.nan, "e^(−0.007 s)·(179.2 s + 41386) / (s² + 240.4 s + 43170)", "III.C, Eq. 3"),
        ),
        ResultSpec(
            "fit_percent",
            "%",
            "the model's fit on the validation part (MATLAB's compare)",
            paper=PaperValue(81.94, "81.94 %", "III.C, Eq. 3"),
        ),
        ResultSpec("fit_percent_estimation", "%", "the model's fit on the estimation part"),
        ResultSpec("dc_gain", "", "T(0)", paper=PaperValue(41386.0 / 43170.0, "0.9587 (41386/43170)", "Eq. 3")),
        ResultSpec(
            "natural_frequency_hz",
            "Hz",
            "the undamped natural frequency of the dominant poles",
            paper=PaperValue(_WN / (2 * math.pi), f"{_WN / (2 * math.pi):.2f} Hz (√43170/2π)", "Eq. 3 (derived)"),
        ),
        ResultSpec(
            "damping_ratio",
            "",
            "the damping ratio of the dominant poles",
            paper=PaperValue(240.4 / (2 * _WN), f"{240.4 / (2 * _WN):.4f} (240.4/(2·√43170))", "Eq. 3 (derived)"),
        ),
        ResultSpec(
            "cutoff_hz", "Hz", "the -3 dB frequency of the model", paper=PaperValue(50.0, "≈ 50 Hz", "III.C, Fig. 5")
        ),
        ResultSpec("delay_s", "s", "the model's input delay", paper=PaperValue(0.007, "7 ms", "Eq. 3")),
        ResultSpec("estimation_samples", "samples", "samples used for estimation", limitable=False),
        ResultSpec("excitation_start_s", "s", "when the excitation starts in the record", limitable=False),
        _structured("parameters", "every model parameter with its 95 % interval"),
        _structured("parameter_correlation", "the parameters' correlation matrix"),
        _structured("frequency_response", "the non-parametric (Welch H1) frequency response and coherence"),
        ResultSpec(
            "residual_test",
            "",
            "the residual tests on the validation part (MATLAB's resid, decision 0011): the worst lag's "
            "|correlation| over its bound for 99 % confidence as a whole; at most 1 passes (limit it with max: 1)",
        ),
        ResultSpec(
            "residual_autocorr_worst", "", "the largest |normalised autocorrelation| of the residual, lags 1..25"
        ),
        ResultSpec(
            "residual_crosscorr_worst",
            "",
            "the largest |normalised cross-correlation| of the input and the residual, lags -25..25",
        ),
        _structured("residual_worst_lag", "the residual tests' worst lag: correlation, lag, value, bound, verdict"),
        _structured("residual_autocorrelation", "the residual's autocorrelation per lag, with its bounds"),
        _structured("residual_cross_correlation", "the input-residual cross-correlation per lag, with its bounds"),
        _structured("selected_structure", "poles/zeros of the candidate with the smallest BIC (e.g. 2/1)"),
        _structured("candidate_structures", "the candidate structures' validation fit, AIC and BIC"),
    )

    def physics(self, model: MlsProtocol, rig, at):
        from ..analysis.signals import MLS_BITS_RANGE, eq1_shift_period_advice

        errors, warnings = [], []
        if not MLS_BITS_RANGE[0] <= model.bits <= MLS_BITS_RANGE[1]:
            errors.append(at(("bits",), f"must be within {MLS_BITS_RANGE[0]}..{MLS_BITS_RANGE[1]}"))
        settle_s = rig_settling_time_s(rig)
        period_s = model.length * model.shift_period_s
        if period_s <= settle_s:
            errors.append(
                at(
                    ("bits",),
                    f"Eq. 2 fails: N*shift_period = {model.length}*{model.shift_period_s:g} s = "
                    f"{period_s:g} s must exceed the rig's settling time {settle_s:.3f} s",
                )
            )
        step_s = 1.0 / model.command_hz
        ratio = model.shift_period_s / step_s
        if abs(ratio - round(ratio)) > 1e-6 or round(ratio) < 1:
            errors.append(
                at(
                    ("shift_period_s",),
                    f"{model.shift_period_s:g} s must be a whole number of command periods ({step_s:g} s)",
                )
            )
        band_hz = 1.0 / (3.0 * model.shift_period_s)
        cutoff_hz = rig_cutoff_hz(rig)
        if cutoff_hz is not None and band_hz <= cutoff_hz:
            warnings.append(
                at(
                    ("shift_period_s",),
                    f"Eq. 1 fails: 1/(3*shift_period) = {band_hz:.1f} Hz does not "
                    f"exceed the rig's cut-off {cutoff_hz:.1f} Hz, so the MLS under-excites the top of "
                    f"the band; "
                    + eq1_shift_period_advice(cutoff_hz, model.command_hz, model.sample_hz, rig.usm.command_hz_max),
                )
            )
        if model.amplitude_deg > rig.geometry.link_range_deg:
            errors.append(
                at(
                    ("amplitude_deg",),
                    f"{model.amplitude_deg:g} deg exceeds the link range +/-{rig.geometry.link_range_deg:g} deg",
                )
            )
        jump = jump_problem(model, rig, 2 * model.amplitude_deg, f"switching between +/-{model.amplitude_deg:g} deg")
        if jump:
            errors.append(at(("amplitude_deg",), jump))
        return errors, warnings

    def schedule(self, model: MlsProtocol) -> Schedule:
        segments = settle_segment(model)
        start = model.settle_ticks
        shift = model.ticks(model.shift_period_s)
        n_shifts = model.length * model.periods
        end = start + n_shifts * shift
        segments.append(
            Segment(
                start,
                end,
                f"MLS +/-{model.amplitude_deg:g} deg: {model.periods} periods of "
                f"N = {model.length} x {model.shift_period_s:g} s; first "
                f"{model.estimation_fraction:.0%} for estimation",
            )
        )
        setpoints = np.zeros(end)
        levels = model.amplitude_deg * np.tile(_sequence(model.bits), model.periods)
        setpoints[start:end] = np.repeat(levels, shift)
        return Schedule(model.sample_hz, end, tuple(segments), setpoints)

    def duration_s(self, model: MlsProtocol) -> float:
        return (model.settle_ticks + model.length * model.periods * model.ticks(model.shift_period_s)) / model.sample_hz

    def plan(self, model: MlsProtocol, rig):
        return {
            "length": model.length,
            "period_s": model.length * model.shift_period_s,
            "band_rule_hz": 1.0 / (3.0 * model.shift_period_s),
            "rig_cutoff_hz": rig_cutoff_hz(rig),
            "rig_settling_time_s": rig_settling_time_s(rig),
        }

    def analyze(self, run, model: MlsProtocol, rig) -> Analyzed:
        from ..analysis.sysid import estimate_tf, on_device_clock

        s = run.samples
        ts = 1.0 / float(model.sample_hz)
        span = excitation_span(run)
        u, y = s["command"][span], s["constraint"][span]
        _check_mls_record(u, y, model.estimation_fraction)  # the record as commanded
        clock_notes, clock_warnings = [], []
        board_t = _usm_board_times(run)
        if board_t is not None:
            # the serial rig: each reading placed where the board took it, each setpoint where the
            # board applied it, not at the tick's nominal time (decision 0021)
            try:
                timed = on_device_clock(board_t[span], u, y, ts)
            except ValueError as exc:
                clock_warnings.append(f"the record is analysed at its nominal tick times, not the USM board's: {exc}")
            else:
                u, y = timed.u, timed.y
                clock_notes.append(
                    f"timed by the USM board's clock (rate {timed.rate:.7f} of the run's): its readings came "
                    f"{timed.lag_p50_s * 1e3:.2f} ms (median), {timed.lag_p99_s * 1e3:.2f} ms (p99) and "
                    f"{timed.lag_max_s * 1e3:.2f} ms (at most) after "
                    f"their ticks; the command and the output are resampled onto the board's times"
                    + (f" ({timed.repeated} readings repeated a board cycle)" if timed.repeated else "")
                )
        est = estimate_tf(
            u,
            y,
            ts,
            n_poles=model.model.poles,
            n_zeros=model.model.zeros,
            estimation_fraction=model.estimation_fraction,
            delay_s=None if model.model.delay else 0.0,
            rest_deg=rest_level_deg(s["constraint"], span),
        )
        for name in ("fit_percent", "fit_percent_estimation"):
            if not math.isfinite(getattr(est, name)):  # never a result: a fit of -inf % says nothing
                raise ValueError(
                    f"the model's {name.replace('_', ' ')} is {getattr(est, name)} %: the record cannot be fitted"
                )
        ci = est.ci95
        results = {
            "model": Result({"num": list(est.num), "den": list(est.den), "delay_s": est.delay_s}, ""),
            "fit_percent": Result(est.fit_percent, "%"),
            "fit_percent_estimation": Result(est.fit_percent_estimation, "%"),
            **{
                name: Result(getattr(est, name), unit, ci.get(name))
                for name, unit in (
                    ("dc_gain", ""),
                    ("natural_frequency_hz", "Hz"),
                    ("damping_ratio", ""),
                    ("cutoff_hz", "Hz"),
                    ("delay_s", "s"),
                )
            },
            "estimation_samples": Result(est.n_estimation, "samples"),
            "excitation_start_s": Result(float(s["t"][span.start]), "s"),
            "parameters": Result(
                {
                    name: {"value": v, "ci95": list(ci.get(name, (None, None)))}
                    for name, v in zip(est.parameter_names, est.parameters)
                },
                "",
            ),
            "parameter_correlation": Result(
                {"names": list(est.parameter_names), "matrix": [list(r) for r in est.correlation]}, ""
            ),
            "frequency_response": Result(_nonparametric(u, y, ts, model), ""),
        }
        notes = []
        band_hz = 1.0 / (3.0 * model.shift_period_s)
        if est.cutoff_hz and band_hz <= est.cutoff_hz:
            notes.append(
                f"Eq. 1: 1/(3*shift period) = {band_hz:.1f} Hz does not exceed the identified cut-off "
                f"{est.cutoff_hz:.1f} Hz; the MLS excites the top of the band weakly"
            )
        # the output encoder's count, whose rounding the residual bounds allow for (no rig: unrounded data)
        checked = model_validation(u, y, ts, est, model, rig.usm.encoder_resolution_deg if rig is not None else 0.0)
        results.update(checked.results)
        return Analyzed(
            results, (*clock_warnings, *est.warnings, *checked.warnings), (*clock_notes, *notes, *checked.notes)
        )

    def identified_model(self, runs_results):
        """The mean T(s) of the repeats: mean coefficients (den monic), the numerator scaled so that
        the model's DC gain is the mean of the runs' DC gains, and the mean delay."""
        found = [(r.get("model") or {}).get("value") for r in runs_results]
        gains = [(r.get("dc_gain") or {}).get("value") for r in runs_results]
        models: list[dict[str, Any]] = [m for m in found if isinstance(m, dict) and m.get("num") and m.get("den")]
        if not models or len(models) != len(found) or not all(isinstance(g, (int, float)) for g in gains):
            return None
        if len({(len(m["num"]), len(m["den"])) for m in models}) != 1:
            return None
        dens = np.array([np.asarray(m["den"], dtype=float) / m["den"][0] for m in models])
        nums = np.array([np.asarray(m["num"], dtype=float) / m["den"][0] for m in models])
        den, num = dens.mean(axis=0), nums.mean(axis=0)
        dc_mean = float(np.mean([float(g) for g in gains if g is not None]))
        num = num * (dc_mean / (num[-1] / den[-1]))
        return {
            "num": num.tolist(),
            "den": den.tolist(),
            "delay_s": float(np.mean([float(m.get("delay_s") or 0.0) for m in models])),
            "dc_gain": dc_mean,
            "n": len(models),
        }

    def tables(self, results: dict[str, Any]):
        from ..formatting import fmt_number
        from ..report.plotting import Table

        def value(name: str) -> Any:
            entry = results.get(name)
            return entry.get("value") if isinstance(entry, dict) else None

        tables = []
        params = value("parameters")
        if isinstance(params, dict) and params:
            rows = []
            for pname, p in params.items():
                p = p if isinstance(p, dict) else {"value": p}
                ci = p.get("ci95") or [None, None]
                rows.append(
                    (
                        str(pname),
                        fmt_number(p.get("value"), 6),
                        f"{fmt_number(ci[0], 6)} … {fmt_number(ci[1], 6)}" if None not in ci else "",
                    )
                )
            tables.append(
                Table(
                    "Model parameters (95 % intervals from the Jacobian)",
                    ("parameter", "value", "95 % interval"),
                    tuple(rows),
                )
            )
        corr = value("parameter_correlation")
        if isinstance(corr, dict) and corr.get("names") and corr.get("matrix"):
            names = [str(n) for n in corr["names"]]
            matrix = tuple((names[i], *(f"{float(c):+.3f}" for c in row)) for i, row in enumerate(corr["matrix"]))
            tables.append(Table("Parameter correlation", ("", *names), matrix, collapsed=True))
        candidates = _candidate_table(value("candidate_structures"), value("selected_structure"))
        if candidates is not None:
            tables.append(candidates)
        return tables

    def figures(self, ctx, prefix):
        import matplotlib

        from ..report.plotting import RC

        out = []
        with matplotlib.rc_context(RC):
            out.append(_record_figure(ctx, prefix))
            validation = _validation_figure(ctx, prefix)
            if validation is not None:
                out.append(validation)
            bode = _bode_figure(ctx, prefix)
            if bode is not None:
                out.append(bode)
            residuals = _residual_figure(ctx, prefix)
            if residuals is not None:
                out.append(residuals)
        return out


def _check_mls_record(u: np.ndarray, y: np.ndarray, estimation_fraction: float) -> None:
    """Refuse (ValueError, the reason) a record that cannot be an MLS: a command of more than two levels
    (and a rest level), or one the estimation or the validation part holds constant, or an output that
    does not move in the validation part (its fit would be -inf %)."""
    levels = np.unique(u)
    if levels.size > 3:
        shown = ", ".join(f"{v:g}" for v in levels[:6]) + (", ..." if levels.size > 6 else "")
        raise ValueError(
            f"the command takes {levels.size} levels ({shown} deg); an MLS switches between two "
            f"(+/- amplitude_deg, perhaps from a rest level): these data are not an MLS record "
            f"(import them as the kind they are)"
        )
    n_est = int(round(estimation_fraction * u.size))
    for part, what in ((slice(0, n_est), "estimation"), (slice(n_est, None), "validation")):
        if u[part].size and np.ptp(u[part]) == 0:
            raise ValueError(
                f"the command is constant over the {what} part ({u[part].size} samples): an MLS switches "
                f"throughout its record, so these data are not one"
            )
    if y[n_est:].size and np.ptp(y[n_est:]) == 0:
        raise ValueError(
            f"the constraint does not move over the validation part ({y[n_est:].size} samples): "
            f"there is no response to check a model against"
        )


def _usm_board_times(run) -> np.ndarray | None:
    """The USM board's time of each sample (/samples/usm_board_t), or None for a run without it
    (the simulated rig, whose readings are taken at their ticks exactly; an import; an older file)."""
    try:
        return np.asarray(run.samples["usm_board_t"], dtype=float)
    except KeyError:
        return None


def excitation_span(run) -> slice:
    """The samples of the excitation (mode 2)."""
    from ..errors import InputError
    from ..storage import MODE_EXCITATION

    idx = np.nonzero(run.samples["mode"] == MODE_EXCITATION)[0]
    if idx.size == 0:
        raise InputError(f"{run.path}: no excitation samples (mode 2) in the run")
    return slice(int(idx[0]), int(idx[-1]) + 1)


REST_SAMPLES = 100


def rest_level_deg(constraint: np.ndarray, span: slice) -> float | None:
    """Where the constraint stood before the excitation: the mean of the last REST_SAMPLES of the
    settle (at least 10), or None (then estimate_tf takes the first sample). One sample is off by
    its noise and quantisation, and that offset would bias the model (decision 0011)."""
    start = span.start or 0
    if start < 10:
        return None
    return float(np.mean(constraint[max(0, start - REST_SAMPLES) : start]))


def _nonparametric(u: np.ndarray, y: np.ndarray, ts: float, model: MlsProtocol) -> dict[str, Any]:
    from ..analysis.sysid import frequency_response

    period = int(round(model.length * model.shift_period_s / ts))
    fr = frequency_response(u - u[0], y - y[0], ts, nperseg=min(u.size, period))
    keep = (fr.frequency_hz > 0) & (fr.frequency_hz <= min(0.5 / ts, 200.0))
    return {
        "freq_hz": fr.frequency_hz[keep],
        "magnitude_db": fr.magnitude_db[keep],
        "phase_deg": fr.phase_deg[keep],
        "coherence": fr.coherence[keep],
    }


# ---- model validation (decision 0011) --------------------------------------------------------

RESIDUAL_MAX_LAG = 25
RESIDUAL_CONFIDENCE = 0.99


def model_validation(
    u: np.ndarray, y: np.ndarray, ts: float, est, model: MlsProtocol, resolution_deg: float
) -> Analyzed:
    """The residual tests of the identified model on the validation part (resolution_deg: the output
    encoder's count, whose rounding the bounds allow for), and the candidate structures."""
    results, warnings, notes = _residual_results(u, y, est, model, resolution_deg)
    selection, selection_notes = _structure_results(u, y, ts, est, model)
    results.update(selection)
    return Analyzed(results, tuple(warnings), (*notes, *selection_notes))


def _curve(c) -> dict[str, Any]:
    worst = int(np.argmax(np.abs(c.values)))
    return {
        "lag": c.lags,
        "value": c.values,
        "bound_per_lag": c.bound_per_lag,
        "bound_whole_test": c.bound_whole_test,
        "worst": {"lag": int(c.lags[worst]), "value": float(c.values[worst])},
    }


def _residual_results(u: np.ndarray, y: np.ndarray, est, model: MlsProtocol, resolution_deg: float):
    from ..analysis.validation import model_residual_test

    n_validation = u.size - est.n_estimation
    names = (
        "residual_test",
        "residual_autocorr_worst",
        "residual_crosscorr_worst",
        "residual_worst_lag",
        "residual_autocorrelation",
        "residual_cross_correlation",
    )
    if n_validation < 4 * RESIDUAL_MAX_LAG:
        why = f"the validation part has {n_validation} samples, too few for the residual tests (lags up to 25)"
        return {name: Result(None, "") for name in names}, [], [why]
    rt = model_residual_test(u, y, est, RESIDUAL_MAX_LAG, RESIDUAL_CONFIDENCE, resolution_deg)
    worst = rt.worst
    results = {
        "residual_test": Result(rt.statistic, ""),
        "residual_autocorr_worst": Result(abs(rt.worst_autocorrelation.value), ""),
        "residual_crosscorr_worst": Result(abs(rt.worst_cross_correlation.value), ""),
        "residual_worst_lag": Result(
            {
                "correlation": worst.correlation,
                "lag": worst.lag,
                "value": worst.value,
                "bound": worst.bound,
                "passed": rt.passed,
                "confidence": rt.confidence,
                "samples": rt.n_samples,
                "lags_tested": 3 * rt.max_lag + 1,
                "rounding_share": rt.rounding_share,
            },
            "",
        ),
        "residual_autocorrelation": Result(_curve(rt.autocorrelation), ""),
        "residual_cross_correlation": Result(_curve(rt.cross_correlation), ""),
    }
    structure = f"{model.model.poles}/{model.model.zeros}"
    lags = f"{3 * rt.max_lag + 1} lags, {rt.n_samples} validation samples"
    if rt.passed:
        note = f"the residual tests pass at 99 % as a whole ({lags}); the worst lag is the {worst.describe()}"
        if rt.rounding_share > 0.25:
            note += (
                f". The encoder's rounding ({resolution_deg:g}° counts) is {100 * rt.rounding_share:.0f} % of the "
                "residual's variance and the bounds allow for what it can correlate: the model's error is below "
                "what this encoder can show"
            )
        return results, [], [note]
    failing = [w for w in (rt.worst_autocorrelation, rt.worst_cross_correlation) if w.ratio > 1.0]
    verdict = (
        f"the residual tests fail at 99 % as a whole ({lags}): "
        + "; ".join(f"{w.describe()} ({w.ratio:.2f} times the bound)" for w in failing)
        + f". The linear model {structure} is not adequate for these data, and the parameters' 95 % "
        "intervals assume white residuals: they are likely too narrow (nothing here widens them)"
    )
    return results, [verdict], []


def _structure_results(u: np.ndarray, y: np.ndarray, ts: float, est, model: MlsProtocol):
    from ..analysis.validation import CANDIDATE_STRUCTURES, compare_structures

    own = (model.model.poles, model.model.zeros)
    structures = CANDIDATE_STRUCTURES + (() if own in CANDIDATE_STRUCTURES else (own,))
    selection = compare_structures(
        u,
        y,
        ts,
        delay_s=est.delay_s,
        delay_estimated=not est.delay_fixed,
        estimation_fraction=model.estimation_fraction,
        rest_deg=est.offset_deg,
        structures=structures,
    )
    chosen = selection.selected
    rows = [
        {
            "structure": c.structure,
            "poles": c.n_poles,
            "zeros": c.n_zeros,
            "parameters": c.n_parameters,
            "fit_percent": c.fit_percent,
            "aic": c.aic,
            "bic": c.bic,
            "residual_sd_deg": c.residual_sd_deg,
            "delay_s": c.delay_s,
            "selected": chosen is not None and c.structure == chosen.structure,
            "protocol_model": (c.n_poles, c.n_zeros) == own,
            "failure": c.failure,
        }
        for c in selection.candidates
    ]
    results = {
        "selected_structure": Result(None if chosen is None else chosen.structure, ""),
        "candidate_structures": Result(
            {"delay_s": selection.delay_s, "delay_refined": not est.delay_fixed, "rows": rows}, ""
        ),
    }
    notes = []
    if chosen is None:
        notes.append("no candidate structure could be fitted, so none is selected")
    elif chosen.structure != f"{own[0]}/{own[1]}":
        notes.append(
            f"BIC selects {chosen.structure} poles/zeros among {', '.join(c.structure for c in selection.candidates)} "
            f"(see the candidate table); the protocol's model {own[0]}/{own[1]} is the one reported and used"
        )
    return results, notes


def _candidate_table(candidates: Any, selected: Any):
    """The candidate structures as a report table (None when the analysis has none)."""
    from ..formatting import fmt_number
    from ..report.plotting import Table

    if not isinstance(candidates, dict) or not isinstance(candidates.get("rows"), list):
        return None
    rows = [r for r in candidates["rows"] if isinstance(r, dict)]
    bics = [float(r["bic"]) for r in rows if isinstance(r.get("bic"), (int, float))]
    best = min(bics) if bics else None

    def remark(r: dict[str, Any]) -> str:
        marks = ["selected (smallest BIC)"] if r.get("selected") else []
        marks += ["the protocol's model"] if r.get("protocol_model") else []
        marks += [f"failed: {r['failure']}"] if r.get("failure") else []
        return "; ".join(marks)

    body = tuple(
        (
            str(r.get("structure", "")),
            fmt_number(r.get("parameters")),
            fmt_number(r.get("fit_percent"), 5),
            fmt_number(r.get("aic"), 6),
            fmt_number(r.get("bic"), 6),
            fmt_number(None if best is None or r.get("bic") is None else float(r["bic"]) - best, 3),
            fmt_number(r.get("residual_sd_deg"), 3),
            fmt_number(r["delay_s"] * 1e3 if isinstance(r.get("delay_s"), (int, float)) else None, 4),
            remark(r),
        )
        for r in rows
    )
    title = (
        f"Candidate structures (poles/zeros, d parameters with the delay; BIC selects {selected or 'none'}), "
        "fitted on the estimation part"
    )
    delay = candidates.get("delay_s")
    if candidates.get("delay_refined"):
        title += ", each delay refined from the model's"
    elif isinstance(delay, (int, float)):
        title += f" at the fixed delay {delay * 1e3:.3g} ms"
    columns = ("structure", "d", "validation fit %", "AIC", "BIC", "ΔBIC", "residual sd (deg)", "delay (ms)", "")
    return Table(title, columns, body)


# ---- figures (Fig. 4, 5) ---------------------------------------------------------------------


def _span(ctx) -> slice:
    from ..storage import MODE_EXCITATION

    s = ctx.run.samples
    idx = np.nonzero(s["mode"] == MODE_EXCITATION)[0]
    if idx.size:
        return slice(int(idx[0]), int(idx[-1]) + 1)
    start = ctx.number("excitation_start_s")
    i0 = int(np.searchsorted(s["t"], start - ctx.sample_period_s / 2)) if start is not None else 0
    return slice(i0, s["t"].size)


def _estimation_samples(ctx, n: int) -> int:
    n_est = ctx.value("estimation_samples")
    return int(n_est) if isinstance(n_est, (int, float)) and 0 < n_est < n else n // 2


def mls_model_output(ctx) -> tuple[slice, np.ndarray] | None:
    """The identified model's simulated output over the excitation span (absolute degrees), as estimate_tf scores it."""
    from ..analysis.sysid import simulate_tf

    model = ctx.value("model")
    if not isinstance(model, dict) or not model.get("num") or not model.get("den"):
        return None
    span = _span(ctx)
    u = ctx.run.samples["command"][span]
    y = ctx.run.samples["constraint"][span]
    if u.size < 2:
        return None
    # the record starts at rest: the reference is where the motor stood, as the analysis took it
    rest = rest_level_deg(ctx.run.samples["constraint"], span)
    offset = float(y[0]) if rest is None else rest
    y_model = (
        simulate_tf(model["num"], model["den"], float(model.get("delay_s") or 0.0), u - offset, ctx.sample_period_s)
        + offset
    )
    return span, y_model


def _record_figure(ctx, prefix: str):
    from ..report.plotting import C_EST, C_VAL, MAX_LINE_POINTS, finish, legend_below, new_figure, thin

    s = ctx.run.samples
    span = _span(ctx)
    t, u, y = s["t"][span], s["command"][span], s["constraint"][span]
    n_est = _estimation_samples(ctx, t.size)
    fig = new_figure(4.6)
    ax_y, ax_u = fig.subplots(2, 1, sharex=True)
    for ax, series, name in ((ax_y, y, "output (deg)"), (ax_u, u, "MLS input (deg)")):
        for part, colour, label in (
            (slice(0, n_est + 1), C_EST, "estimation"),
            (slice(n_est, t.size), C_VAL, "validation"),
        ):
            tt, ss = thin(t[part], series[part], max_points=MAX_LINE_POINTS // 2)
            if ax is ax_u:
                ax.step(tt, ss, where="post", color=colour, lw=0.9, label=label)
            else:
                ax.plot(tt, ss, color=colour, lw=0.9, label=label)
        ax.set_ylabel(name)
        ax.axvline(t[n_est], color="#333333", lw=0.8, ls="--")
    legend_below(fig, axes=[ax_y], ncols=2)
    ax_y.set_title(f"MLS record: {n_est} samples for estimation, {t.size - n_est} for validation")
    ax_u.set_xlabel("time (s)")
    return finish(
        fig,
        f"{prefix}-record",
        "Fig. 4: the measured output (top) and the MLS input (bottom); green "
        "is used for estimation, red for validation.",
    )


def _validation_figure(ctx, prefix: str):
    from ..analysis.sysid import fit_percent
    from ..report.plotting import C_CMD, C_MODEL, C_OUT, finish, fmt, legend_below, new_figure, thin

    simulated = mls_model_output(ctx)
    if simulated is None:
        return None
    _, y_model = simulated
    s = ctx.run.samples
    span = _span(ctx)
    t, u, y = s["t"][span], s["command"][span], s["constraint"][span]
    n_est = _estimation_samples(ctx, t.size)
    val = slice(n_est, t.size)
    recomputed = fit_percent(y[val] - y[0], y_model[val] - y[0]) if t.size - n_est > 1 else None
    fig = new_figure(6.0)
    grid = fig.add_gridspec(3, 1, height_ratios=[3, 2.4, 1.3])
    ax, ax_z = fig.add_subplot(grid[0]), fig.add_subplot(grid[1])
    ax_r = fig.add_subplot(grid[2], sharex=ax)
    tt, ym, yy = thin(t[val], y_model[val], y[val])
    ax.plot(tt, yy, color=C_OUT, lw=1.0, label="measured")
    ax.plot(tt, ym, color=C_MODEL, lw=1.0, ls="--", label="model (simulated from the command)")
    ax.set_ylabel("constraint (deg)")
    title = f"Validation: fit {fmt(ctx.number('fit_percent'), 4)} %"
    if recomputed is not None:
        title += f" (recomputed here: {recomputed:.4g} %)"
    ax.set_title(title)
    # a close look at the first half second, where the two curves can be told apart
    z_end = int(np.searchsorted(t, t[n_est] + 0.5))
    zoom = slice(n_est, max(z_end, n_est + 2))
    ax_z.step(t[zoom], u[zoom], where="post", color=C_CMD, lw=0.8, label="command")
    ax_z.plot(t[zoom], y[zoom], color=C_OUT, lw=1.1, marker=".", ms=2, label="measured")
    ax_z.plot(t[zoom], y_model[zoom], color=C_MODEL, lw=1.1, ls="--", label="model (simulated from the command)")
    ax_z.set_ylabel("zoom (deg)")
    ax_z.set_title("the first 0.5 s of the validation part (shaded above)")
    legend_below(fig, axes=[ax_z, ax], ncols=3)
    ax.axvspan(t[zoom.start], t[zoom.stop - 1], color="#9a9a9a", alpha=0.2, lw=0)
    tr, rr = thin(t[val], y[val] - y_model[val])
    ax_r.plot(tr, rr, color="#444444", lw=0.7)
    ax_r.set_ylabel("residual (deg)")
    ax_r.set_xlabel("time (s)")
    return finish(
        fig,
        f"{prefix}-validation",
        "The measured output against the identified model's simulated "
        "output on the validation part (not used for fitting); "
        "fit = 100·(1 − ‖y − ŷ‖/‖y − ȳ‖).",
    )


def held_sample_correction(freq_hz: np.ndarray, sample_period_s: float) -> np.ndarray:
    """What sampling a held (staircase) input adds to a measured u[k] -> y[k] response, e^(-jωTs/2)·sinc(f·Ts).

    The recorded command is constant over each sample period, so compared with the smooth signal
    through the same samples it lags by half a sample and is filtered by the hold's sinc. A Welch
    estimate from the recorded samples therefore shows T(jω) times this factor (to within
    aliasing), not T(jω): dividing by it puts the measurement on the model's footing (decision
    0016).
    """
    f = np.asarray(freq_hz, dtype=float)
    return np.exp(-1j * np.pi * f * sample_period_s) * np.sinc(f * sample_period_s)


def _bode_figure(ctx, prefix: str):
    from matplotlib.ticker import ScalarFormatter

    from ..lti import frequency_response
    from ..report.plotting import C_LIMIT, C_MODEL, C_OUT, C_PAPER, finish, legend_below, new_figure, vline

    model = ctx.value("model")
    fr = ctx.value("frequency_response")
    if not isinstance(model, dict) and not isinstance(fr, dict):
        return None
    fr = fr if isinstance(fr, dict) else {}
    ts = ctx.sample_period_s
    command_hz = float(ctx.run.attrs.get("command_hz") or ctx.protocol.get("command_hz") or 0.5 / ts)
    nyquist = command_hz / 2
    f_all = np.asarray(fr.get("freq_hz") or [], dtype=float)
    # commands change at most at command_hz: the axis ends at that rate, and above its Nyquist
    # frequency the input's only content is the hold's images (shaded)
    hi = min(command_hz, 0.5 / ts)
    keep = (f_all > 0) & (f_all <= hi * (1 + 1e-9))
    f_np = f_all[keep]
    lo = max(0.1, float(f_np.min()) / 1.5) if f_np.size else 0.5
    grid = np.geomspace(lo, hi, 600)
    fig = new_figure(6.0)
    ax_m, ax_p, ax_c = fig.subplots(3, 1, sharex=True, height_ratios=[3, 2.2, 1.3])
    paper = frequency_response(PAPER_TF["num"], PAPER_TF["den"], PAPER_TF["delay_s"], grid)
    ax_m.semilogx(grid, 20 * np.log10(np.abs(paper)), color=C_PAPER, ls=":", lw=1.4, label="paper, Eq. 3")
    ax_p.semilogx(grid, np.degrees(np.unwrap(np.angle(paper))), color=C_PAPER, ls=":", lw=1.4)
    h_model = None
    if isinstance(model, dict) and model.get("num") and model.get("den"):
        h = frequency_response(model["num"], model["den"], float(model.get("delay_s") or 0.0), grid)
        ax_m.semilogx(grid, 20 * np.log10(np.abs(h)), color=C_MODEL, label="identified model T(jω)")
        ax_p.semilogx(grid, np.degrees(np.unwrap(np.angle(h))), color=C_MODEL)
        h_model = frequency_response(model["num"], model["den"], float(model.get("delay_s") or 0.0), f_np)
        dc = abs(float(np.polyval(model["num"], 0.0) / np.polyval(model["den"], 0.0)))
        if dc > 0:
            ax_m.axhline(20 * np.log10(dc) - 3.0103, color=C_LIMIT, lw=0.6, ls="--")
    lag_text = ""
    if f_np.size:
        hold = held_sample_correction(f_np, ts)
        mag = np.asarray(fr.get("magnitude_db") or [], dtype=float)
        phase = np.asarray(fr.get("phase_deg") or [], dtype=float)
        coh = np.asarray(fr.get("coherence") or [], dtype=float)
        label = f"measured (Welch H1), the sampled hold's {ts * 500:.3g} ms removed"
        if mag.size == f_all.size:
            ax_m.semilogx(
                f_np, mag[keep] - 20 * np.log10(np.abs(hold)), ls="none", marker="o", ms=3.5, color=C_OUT, label=label
            )
        if phase.size == f_all.size:
            corrected = phase[keep] - np.degrees(np.angle(hold))
            ax_p.semilogx(f_np, corrected, ls="none", marker="o", ms=3.5, color=C_OUT)
            if h_model is not None and coh.size == f_all.size:
                good = (coh[keep] > 0.9) & (f_np <= nyquist)
                if np.any(good):
                    diff = np.angle(np.exp(1j * np.radians(corrected[good])) / h_model[good])
                    lag_ms = float(np.median(-diff / (2 * np.pi * f_np[good]) * 1000.0))
                    lag_text = (
                        f" After that correction the measured phase {'lags' if lag_ms >= 0 else 'leads'} the model "
                        f"by {abs(lag_ms):.2g} ms (median over the {int(good.sum())} coherent frequencies up to "
                        f"{nyquist:g} Hz); on the noise-free simulator the estimator alone (the Hann window's "
                        "leakage between the MLS's lines) leads by about 0.14 ms."
                    )
        if coh.size == f_all.size:
            ax_c.semilogx(f_np, coh[keep], marker="o", ms=3, lw=0.8, color=C_OUT)
    cutoff = ctx.number("cutoff_hz")
    for ax in (ax_m, ax_p, ax_c):
        vline(ax, cutoff, None, color=C_LIMIT, lw=1.0)
        if nyquist < hi:
            above = f"above the command Nyquist ({nyquist:g} Hz)" if ax is ax_m else None
            ax.axvspan(nyquist, hi, color="#9a9a9a", alpha=0.18, lw=0, label=above)
    if cutoff is not None:
        ax_m.annotate(
            f"cut-off {cutoff:.3g} Hz",
            xy=(cutoff, 0.04),
            xycoords=("data", "axes fraction"),
            xytext=(-4, 0),
            textcoords="offset points",
            ha="right",
            color=C_LIMIT,
            fontsize=9,
        )
    ax_m.set_ylabel("magnitude (dB)")
    ax_p.set_ylabel("phase (deg)")
    ax_c.set_ylabel("coherence")
    ax_c.set_ylim(0, 1.05)
    ax_c.set_xlabel("frequency (Hz)")
    ax_c.xaxis.set_major_formatter(ScalarFormatter())
    ax_m.set_xlim(lo, hi)
    ax_m.set_title("Bode diagram: the identified model over the non-parametric estimate")
    legend_below(fig, ncols=2)
    return finish(
        fig,
        f"{prefix}-bode",
        "Fig. 5: the identified T(s) (with its delay) over the measured frequency response; trust the "
        "measurement where the coherence is near 1. The red line marks the −3 dB cut-off. The axis ends "
        f"at the command rate ({command_hz:g} Hz); above the command Nyquist frequency (shaded) the input's "
        "content is the command hold's images. The measured points are estimated from the recorded "
        "samples, in which the command is a staircase: that lags the smooth signal through its samples by "
        f"half a sample ({ts * 500:.3g} ms at {1 / ts:g} Hz) and weighs it by sinc(f·Ts), which has been "
        "divided out so the points compare with T(jω) (decision 0016)." + lag_text,
    )


def _residual_stems(ax, curve: dict[str, Any], colour: str, label: str) -> bool:
    from ..report.plotting import C_LIMIT

    lags = np.asarray(curve.get("lag") or [], dtype=float)
    values = np.asarray(curve.get("value") or [], dtype=float)
    per_lag = curve.get("bound_per_lag")
    whole = np.asarray(curve.get("bound_whole_test") or [], dtype=float)
    if lags.size == 0 or lags.size != values.size or whole.size != lags.size:
        return False
    if isinstance(per_lag, (int, float)):
        ax.axhspan(-per_lag, per_lag, color="#9a9a9a", alpha=0.25, lw=0, label="99 % per lag (resid)")
    ax.plot(lags, whole, color=C_LIMIT, lw=0.9, ls="--", label="99 % as a whole (the test)")
    ax.plot(lags, -whole, color=C_LIMIT, lw=0.9, ls="--")
    outside = np.abs(values) > whole
    ax.vlines(lags, 0.0, values, color=colour, lw=1.0)
    ax.plot(lags[~outside], values[~outside], ls="none", marker="o", ms=3, color=colour, label=label)
    if np.any(outside):
        ax.plot(
            lags[outside], values[outside], ls="none", marker="o", ms=4, color=C_LIMIT, label="outside the test's bound"
        )
    ax.axhline(0.0, color="#333333", lw=0.6)
    reach = max(1.25 * float(np.max(whole)), 1.1 * float(np.max(np.abs(values))))
    ax.set_ylim(-reach, reach)
    return True


def _residual_figure(ctx, prefix: str):
    from ..report.plotting import C_OUT, finish, new_figure

    auto, cross = ctx.value("residual_autocorrelation"), ctx.value("residual_cross_correlation")
    if not isinstance(auto, dict) or not isinstance(cross, dict):
        return None
    worst = ctx.value("residual_worst_lag")
    fig = new_figure(4.6)
    ax_a, ax_c = fig.subplots(2, 1)
    if not (_residual_stems(ax_a, auto, C_OUT, "correlation") and _residual_stems(ax_c, cross, C_OUT, "correlation")):
        return None
    # one legend for both panels, below them, where no stem can be hidden by it
    labelled: dict[str, Any] = {}
    for ax in (ax_a, ax_c):
        for handle, label in zip(*ax.get_legend_handles_labels()):
            labelled.setdefault(label, handle)
    fig.legend(list(labelled.values()), list(labelled), loc="outside lower center", ncols=len(labelled))
    ax_a.set_ylabel("autocorrelation")
    ax_c.set_ylabel("cross-correlation")
    ax_c.set_xlabel("lag (samples); a positive lag is a residual after the input")
    title = "Residual tests on the validation part"
    if isinstance(worst, dict) and "passed" in worst:
        title += ": " + ("pass" if worst["passed"] else "fail") + " at 99 % as a whole"
    ax_a.set_title(title)
    return finish(
        fig,
        f"{prefix}-residuals",
        "MATLAB resid's residual tests: the normalised autocorrelation of the residual e = y − ŷ (top) and its "
        "cross-correlation with the input (bottom). Grey: resid's per-lag 99 % band ±2.576/√N; dashed red: "
        "the Bonferroni bound that makes the 76 lags one test at 99 % (decision 0011); the cross-correlation's "
        "widens where the fitted parameters' own error shows.",
    )


KIND = register(Mls())
