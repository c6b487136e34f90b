"""Odd random-phase multisines (issue 11, part 3): the USM's best linear approximation (BLA), its
noise and its nonlinear distortions, per amplitude level, and a T(s) with delay fitted to it.

The signal and the estimators are in `analysis/bla.py` (Pintelon & Schoukens, ch. 3-4); this
module holds the protocol, the physics checks (the command rate, the paper's Eq. 1-2 in their
multisine form), the schedule, the analysis of a run and the report's BLA figure. The reasons
are in docs/decisions/0012-multisine-bla.md.
"""

from __future__ import annotations

import functools
import math
from typing import TYPE_CHECKING, Any, Literal

import numpy as np
from pydantic import Field, field_validator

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
    settle_segment,
    whole_commands_problem,
)
from .mls import PAPER_TF, rig_cutoff_hz, rig_settling_time_s

if TYPE_CHECKING:
    from ..analysis.bla import BlaLevel, MultisineDesign
    from ..storage import RunData

_WN = math.sqrt(PAPER_TF["den"][2])


class MultisineProtocol(CommonProtocol):
    kind: Literal["multisine"]
    amplitudes_deg: list[float] = Field(min_length=1, max_length=10)  # peak bounds, one level each
    period_s: float = Field(gt=0, le=60)  # f0 = 1/period_s
    max_frequency_hz: float = Field(gt=0)
    group_size: int = Field(3, ge=2, le=8)  # one odd line left out of each group
    periods: int = Field(ge=2, le=100)  # steady-state periods per realisation
    transient_periods: int = Field(1, ge=1, le=10)  # discarded before them
    realisations: int = Field(ge=2, le=100)
    signal_seed: int = Field(0, ge=0, le=2**32 - 1)  # the phases and the detection lines

    @field_validator("amplitudes_deg")
    @classmethod
    def _positive(cls, values: list[float]) -> list[float]:
        if any(v <= 0 for v in values):
            raise ValueError("every amplitude must be greater than 0 deg (it is the peak of the command)")
        return values

    @property
    def block_periods(self) -> int:
        return self.transient_periods + self.periods


@functools.cache
def _design_of(
    period_s: float, command_hz: float, sample_hz: float, f_max: float, group: int, m: int, seed: int
) -> MultisineDesign:
    from ..analysis.bla import design_multisine

    return design_multisine(
        period_s=period_s,
        command_hz=command_hz,
        sample_hz=sample_hz,
        max_frequency_hz=f_max,
        group_size=group,
        realisations=m,
        seed=seed,
    )


def design(model: MultisineProtocol) -> MultisineDesign:
    """The protocol's lines and phases (the same object for the same protocol)."""
    return _design_of(
        model.period_s,
        model.command_hz,
        model.sample_hz,
        model.max_frequency_hz,
        model.group_size,
        model.realisations,
        model.signal_seed,
    )


def _structured(name: str, description: str) -> ResultSpec:
    return ResultSpec(name, "", description, limitable=False)


def _paper(value: float, text: str) -> PaperValue:
    return PaperValue(value, text, "III.C, Eq. 3", "the paper's T(s) is identified from an MLS, not a multisine")


class Multisine(Kind):
    name = "multisine"
    model = MultisineProtocol
    template = "multisine.yaml"
    summary = "odd random-phase multisines: the BLA, its noise and nonlinear distortions, a fitted T(s)"
    excitation = True
    import_needs = ("t", "command", "constraint")
    results = (
        ResultSpec(
            "linear_to_hz",
            "Hz",
            "the lowest over the levels of the highest excited frequency up to which the nonlinear "
            "distortion's std stays under what moves |BLA| by 1 dB (σ_s/|G| < 10^(1/20) − 1)",
        ),
        ResultSpec(
            "odd_distortion_db",
            "dB",
            "the loudest odd detection line relative to the mean excited output line, worst level "
            "(noise included: it bounds the odd distortion from above)",
        ),
        ResultSpec("even_distortion_db", "dB", "the same at the even detection lines"),
        ResultSpec(
            "nonlinear_distortion_db",
            "dB",
            "the largest std of the stochastic nonlinear distortion relative to |BLA| over the excited lines, worst level",
        ),
        ResultSpec(
            "distorted_lines",
            "lines",
            "lines (excited, odd and even detection, all levels) where distortion is significantly above the noise",
        ),
        ResultSpec(
            "dc_gain",
            "",
            "T(0) of the T(s) fitted to the first level's BLA",
            paper=_paper(41386.0 / 43170.0, "0.9587 (41386/43170)"),
        ),
        ResultSpec(
            "natural_frequency_hz",
            "Hz",
            "the fitted T(s)'s undamped natural frequency (first level)",
            paper=_paper(_WN / (2 * math.pi), f"{_WN / (2 * math.pi):.2f} Hz (√43170/2π)"),
        ),
        ResultSpec(
            "damping_ratio",
            "",
            "the fitted T(s)'s damping ratio (first level)",
            paper=_paper(240.4 / (2 * _WN), f"{240.4 / (2 * _WN):.4f} (240.4/(2·√43170))"),
        ),
        ResultSpec("delay_s", "s", "the fitted T(s)'s delay (first level)", paper=_paper(0.007, "7 ms")),
        ResultSpec("cutoff_hz", "Hz", "the fitted T(s)'s -3 dB frequency (first level)"),
        ResultSpec("model", "", "the T(s) fitted to the first level's BLA: num, den, delay_s", limitable=False),
        _structured("verdicts", "one line per level: how far up it is linear to within 1 dB, what was detected"),
        _structured("levels", "per level: amplitude, rms, verdict, distortion levels and the fitted T(s)"),
        _structured("bla", "per level: the BLA at the excited lines with its noise, total and distortion std"),
        _structured("output_lines", "per level: the output at the excited, odd and even detection lines and the noise"),
    )

    def physics(self, model: MultisineProtocol, rig, at):
        errors, warnings = [], []
        problem = whole_commands_problem(model, model.period_s)
        if problem:
            errors.append(at(("period_s",), problem))
        nyquist_hz = model.command_hz / 2
        if model.max_frequency_hz >= nyquist_hz:
            errors.append(
                at(
                    ("max_frequency_hz",),
                    f"{model.max_frequency_hz:g} Hz must be below half the command rate ({nyquist_hz:g} Hz): "
                    f"the command is held at command_hz and cannot carry a line there",
                )
            )
        elif not problem and design(model).excited.size < 3:
            errors.append(
                at(("max_frequency_hz",), f"excites {design(model).excited.size} lines; at least 3 are needed")
            )
        settle_s = rig_settling_time_s(rig)
        if model.period_s <= settle_s:
            errors.append(
                at(
                    ("period_s",),
                    f"Eq. 2 fails: the period {model.period_s:g} s must exceed the rig's settling time {settle_s:.3f} s "
                    f"(the discarded transient period must outlast it)",
                )
            )
        cutoff = rig_cutoff_hz(rig)
        if cutoff is not None and model.max_frequency_hz > cutoff:
            warnings.append(
                at(
                    ("max_frequency_hz",),
                    f"Eq. 1's band: lines above the rig's cut-off {cutoff:.1f} Hz come out attenuated, "
                    f"so the BLA there is noisier",
                )
            )
        for i, a in enumerate(model.amplitudes_deg):
            if a > rig.geometry.link_range_deg:
                errors.append(
                    at(
                        ("amplitudes_deg", i),
                        f"{a:g} deg exceeds the link range +/-{rig.geometry.link_range_deg:g} deg",
                    )
                )
        return errors, warnings

    def schedule(self, model: MultisineProtocol) -> Schedule:
        from ..analysis.bla import multisine_periods

        d = design(model)
        segments = settle_segment(model)
        block = model.block_periods * d.period_samples
        start = model.settle_ticks
        end = start + len(model.amplitudes_deg) * model.realisations * block
        setpoints = np.zeros(end)
        k = start
        for amplitude in model.amplitudes_deg:
            for m, period in enumerate(multisine_periods(d, amplitude)):
                setpoints[k : k + block] = np.tile(period, model.block_periods)
                segments.append(
                    Segment(
                        k,
                        k + block,
                        f"multisine ±{amplitude:g} deg, realisation {m + 1}/{model.realisations}: "
                        f"{model.transient_periods} transient + {model.periods} periods of {model.period_s:g} s",
                    )
                )
                k += block
        return Schedule(model.sample_hz, end, tuple(segments), setpoints)

    def duration_s(self, model: MultisineProtocol) -> float:
        blocks = len(model.amplitudes_deg) * model.realisations * model.block_periods
        return (model.settle_ticks + blocks * model.ticks(model.period_s)) / model.sample_hz

    def plan(self, model: MultisineProtocol, rig):
        from ..analysis.bla import multisine_rms_deg

        d = design(model)
        return {
            "f0_hz": d.f0_hz,
            "excited_lines": int(d.excited.size),
            "highest_line_hz": float(d.frequency_hz(d.excited)[-1]) if d.excited.size else None,
            "odd_detection_lines": int(d.odd_detection.size),
            "even_detection_lines": int(d.even_detection.size),
            "rms_deg": [multisine_rms_deg(d, a) for a in model.amplitudes_deg],
            "rig_cutoff_hz": rig_cutoff_hz(rig),
            "rig_settling_time_s": rig_settling_time_s(rig),
        }

    def analyze(self, run, model: MultisineProtocol, rig) -> Analyzed:
        levels, warnings = analyze_multisine(run, model, rig)
        if not levels:
            from ..errors import InputError

            raise InputError(f"{run.path}: no amplitude level holds 2 complete realisations")
        notes = [f"±{lv.amplitude_deg:g}°: {lv.verdict}" for lv in levels]
        return Analyzed(_results(levels), tuple(warnings), tuple(notes))

    def tables(self, results: dict[str, Any]):
        return _tables(results)

    def figures(self, ctx, prefix):
        import matplotlib

        from ..report.plotting import RC

        levels = ctx.value("bla")
        lines = ctx.value("output_lines")
        if not isinstance(levels, list) or not isinstance(lines, list):
            return []
        with matplotlib.rc_context(RC):
            return [_bla_figure(ctx, f"{prefix}-bla{i + 1}", b, o) for i, (b, o) in enumerate(zip(levels, lines))]


# ---- the analysis of a run ---------------------------------------------------------------------


def level_periods(run: RunData, model: MultisineProtocol, level: int) -> tuple[np.ndarray, np.ndarray] | None:
    """(M', P, N) steady-state periods of command and constraint of one level from the run's
    complete realisations (where the schedule put them), or None if fewer than 2 are complete."""
    d = design(model)
    n = d.period_samples
    block = model.block_periods * n
    first = model.settle_ticks + level * model.realisations * block
    s = run.samples
    u_all, y_all = s["command"], s["constraint"]
    blocks = [first + m * block for m in range(model.realisations) if first + (m + 1) * block <= run.n]
    if len(blocks) < 2:
        return None
    steady = [slice(b + model.transient_periods * n, b + block) for b in blocks]
    u = np.stack([u_all[sl].reshape(model.periods, n) for sl in steady])
    y = np.stack([y_all[sl].reshape(model.periods, n) for sl in steady])
    return u, y


def analyze_multisine(run: RunData, model: MultisineProtocol, rig) -> tuple[tuple[BlaLevel, ...], list[str]]:
    """The BLA of every level the run holds (the first level's T(s) fitted), and warnings."""
    from ..analysis.bla import analyze_level

    d = design(model)
    levels, warnings = [], []
    for i, amplitude in enumerate(model.amplitudes_deg):
        periods = level_periods(run, model, i)
        if periods is None:
            warnings.append(f"±{amplitude:g}°: fewer than 2 complete realisations recorded; level left out")
            continue
        u, y = periods
        if u.shape[0] < model.realisations:
            warnings.append(f"±{amplitude:g}°: only {u.shape[0]} of {model.realisations} realisations complete")
        levels.append(analyze_level(u, y, d, amplitude, resolution_deg=rig.usm.encoder_resolution_deg))
    return tuple(levels), warnings


def bla_levels(run: RunData) -> tuple[BlaLevel, ...]:
    """The per-level BLA of a multisine run file, with the rig and protocol it recorded (for
    tests and scripts: `level.frf.frequency_hz`, `level.frf.bla`, `level.fit`, ...)."""
    from ..analyze import run_protocol_model, run_rig

    rig = run_rig(run)
    model = run_protocol_model(run, rig)
    if not isinstance(model, MultisineProtocol):
        raise TypeError(f"{run.path} is a {model.kind} run, not a multisine one")
    return analyze_multisine(run, model, rig)[0]


def _db(x: np.ndarray) -> list[float]:
    with np.errstate(divide="ignore"):
        return [float(v) for v in 20 * np.log10(np.asarray(x, dtype=float))]


def _line_db(power: np.ndarray) -> list[float]:
    """A line's mean power |Ŷ|² as the amplitude of a cosine (2|Ŷ|), in dB re 1 deg."""
    with np.errstate(divide="ignore"):
        return [float(v) for v in 10 * np.log10(4 * np.asarray(power, dtype=float))]


def _model_dict(lv: BlaLevel) -> dict[str, Any] | None:
    f = lv.fit
    if f is None:
        return None
    return {
        "num": list(f.num),
        "den": list(f.den),
        "delay_s": f.delay_s,
        "dc_gain": f.dc_gain,
        "natural_frequency_hz": f.natural_frequency_hz,
        "damping_ratio": f.damping_ratio,
        "cutoff_hz": f.cutoff_hz,
        "ci95": {k: list(v) for k, v in f.ci95.items()},
        "chi2_per_dof": f.chi2_per_dof,
        "max_error_db": f.max_error_db,
        "max_error_deg": f.max_error_deg,
    }


def _level_dict(lv: BlaLevel) -> dict[str, Any]:
    frf = lv.frf
    return {
        "amplitude_deg": lv.amplitude_deg,
        "rms_deg": lv.rms_deg,
        "verdict": lv.verdict,
        "linear_to_hz": lv.linear_to_hz,
        "odd_distortion_db": lv.odd_distortion_db,
        "even_distortion_db": lv.even_distortion_db,
        "nonlinear_distortion_db": _worst_distortion_db(lv),
        "excited_lines_distorted": int(np.count_nonzero(frf.distortion_detected)),
        "odd_lines_distorted": int(np.count_nonzero(lv.odd.detected)),
        "even_lines_distorted": int(np.count_nonzero(lv.even.detected)),
        "model": _model_dict(lv),
    }


def _worst_distortion_db(lv: BlaLevel) -> float:
    rel = np.sqrt(lv.frf.distortion_var) / np.abs(lv.frf.bla)
    return float(20 * np.log10(np.max(rel))) if np.max(rel) > 0 else -math.inf


def _bla_dict(lv: BlaLevel) -> dict[str, Any]:
    frf = lv.frf
    return {
        "amplitude_deg": lv.amplitude_deg,
        "freq_hz": frf.frequency_hz,
        "magnitude_db": _db(np.abs(frf.bla)),
        "phase_deg": np.degrees(np.unwrap(np.angle(frf.bla))),
        "noise_std_db": _db(frf.noise_std_of_bla),
        "total_std_db": _db(frf.total_std_of_bla),
        "distortion_std_db": _db(np.sqrt(frf.distortion_var)),
        "distortion_detected": [bool(v) for v in frf.distortion_detected],
    }


def _lines_dict(lv: BlaLevel) -> dict[str, Any]:
    out: dict[str, Any] = {
        "amplitude_deg": lv.amplitude_deg,
        "excited_hz": lv.frf.frequency_hz,
        "excited_db": _line_db(lv.excited_level),
        "excited_noise_db": _line_db(lv.excited_noise),
    }
    for name, lines in (("odd", lv.odd), ("even", lv.even)):
        out[f"{name}_hz"] = lines.frequency_hz
        out[f"{name}_db"] = _line_db(lines.level)
        out[f"{name}_noise_db"] = _line_db(lines.noise)
        out[f"{name}_detected"] = [bool(v) for v in lines.detected]
    return out


def _results(levels: tuple[BlaLevel, ...]) -> dict[str, Result]:
    first = levels[0].fit
    distorted = sum(
        int(np.count_nonzero(lv.frf.distortion_detected))
        + int(np.count_nonzero(lv.odd.detected))
        + int(np.count_nonzero(lv.even.detected))
        for lv in levels
    )
    results = {
        "linear_to_hz": Result(min(lv.linear_to_hz for lv in levels), "Hz"),
        "odd_distortion_db": Result(max(lv.odd_distortion_db for lv in levels), "dB"),
        "even_distortion_db": Result(max(lv.even_distortion_db for lv in levels), "dB"),
        "nonlinear_distortion_db": Result(max(_worst_distortion_db(lv) for lv in levels), "dB"),
        "distorted_lines": Result(distorted, "lines"),
    }
    for name, unit in (("dc_gain", ""), ("natural_frequency_hz", "Hz"), ("damping_ratio", ""), ("delay_s", "s")):
        value = getattr(first, name) if first is not None else None
        results[name] = Result(value, unit, first.ci95.get(name) if first is not None else None)
    results["cutoff_hz"] = Result(first.cutoff_hz if first is not None else None, "Hz")
    results["model"] = Result(
        {"num": list(first.num), "den": list(first.den), "delay_s": first.delay_s} if first is not None else None, ""
    )
    results["verdicts"] = Result([lv.verdict for lv in levels], "")
    results["levels"] = Result([_level_dict(lv) for lv in levels], "")
    results["bla"] = Result([_bla_dict(lv) for lv in levels], "")
    results["output_lines"] = Result([_lines_dict(lv) for lv in levels], "")
    return results


# ---- the report ---------------------------------------------------------------------------------


def _tables(results: dict[str, Any]):
    from ..formatting import fmt_number
    from ..report.plotting import Table

    entry = results.get("levels")
    levels = entry.get("value") if isinstance(entry, dict) else None
    if not isinstance(levels, list) or not levels:
        return []
    rows = []
    for lv in levels:
        m = lv.get("model") or {}
        rows.append(
            (
                f"±{fmt_number(lv.get('amplitude_deg'), 3)}",
                fmt_number(lv.get("rms_deg"), 3),
                fmt_number(lv.get("linear_to_hz"), 3),
                fmt_number(lv.get("nonlinear_distortion_db"), 3),
                fmt_number(lv.get("odd_distortion_db"), 3),
                fmt_number(lv.get("even_distortion_db"), 3),
                f"{lv.get('excited_lines_distorted')}/{lv.get('odd_lines_distorted')}/{lv.get('even_lines_distorted')}",
                fmt_number(m.get("dc_gain"), 4),
                fmt_number(m.get("natural_frequency_hz"), 4),
                fmt_number(m.get("damping_ratio"), 3),
                fmt_number(1e3 * m["delay_s"] if isinstance(m.get("delay_s"), (int, float)) else None, 3),
                str(lv.get("verdict", "")),
            )
        )
    columns = (
        "peak (deg)",
        "rms (deg)",
        "linear to (Hz)",
        "σ_s/|G| worst (dB)",
        "odd (dB)",
        "even (dB)",
        "distorted lines exc/odd/even",
        "T(0)",
        "f_n (Hz)",
        "ζ",
        "delay (ms)",
        "verdict",
    )
    return [Table("Multisine levels: BLA, distortion and the fitted T(s)", columns, tuple(rows))]


def _bla_figure(ctx, figure_id: str, bla: dict[str, Any], lines: dict[str, Any]):
    from matplotlib.ticker import ScalarFormatter

    from ..lti import frequency_response
    from ..report.plotting import C_MODEL, C_OUT, C_PAPER, finish, legend_below, new_figure

    def arr(d: dict[str, Any], key: str) -> np.ndarray:
        return np.asarray([np.nan if v is None else v for v in d.get(key) or []], dtype=float)

    f = arr(bla, "freq_hz")
    fig = new_figure(6.6)
    ax_m, ax_p, ax_o = fig.subplots(3, 1, sharex=True, height_ratios=[3, 1.6, 2.6])
    ax_m.semilogx(f, arr(bla, "magnitude_db"), "o-", ms=3, color=C_OUT, label="|G_BLA|")
    ax_m.semilogx(f, arr(bla, "total_std_db"), "s", ms=3, color=C_MODEL, label="total std of the BLA (noise + NL)")
    ax_m.semilogx(f, arr(bla, "noise_std_db"), "^", ms=3, color="#2a9d3c", label="noise std of the BLA")
    ax_p.semilogx(f, arr(bla, "phase_deg"), "o-", ms=3, color=C_OUT)
    model = _level_model(ctx, bla.get("amplitude_deg"))
    if isinstance(model, dict) and model.get("num") and f.size:
        grid = np.geomspace(f.min(), f.max(), 300)
        h = frequency_response(model["num"], model["den"], float(model.get("delay_s") or 0.0), grid)
        ax_m.semilogx(grid, 20 * np.log10(np.abs(h)), color=C_PAPER, ls="--", lw=1.0, label="fitted T(s)")
        ax_p.semilogx(grid, np.degrees(np.unwrap(np.angle(h))), color=C_PAPER, ls="--", lw=1.0)
    for key, marker, colour, label in (
        ("excited", "o", C_OUT, "excited lines"),
        ("odd", "v", C_MODEL, "odd detection lines"),
        ("even", "D", "#7b3fa0", "even detection lines"),
    ):
        ax_o.semilogx(
            arr(lines, f"{key}_hz"), arr(lines, f"{key}_db"), marker, ms=3, ls="none", color=colour, label=label
        )
    noise_f = np.concatenate([arr(lines, f"{k}_hz") for k in ("excited", "odd", "even")])
    noise_db = np.concatenate([arr(lines, f"{k}_noise_db") for k in ("excited", "odd", "even")])
    order = np.argsort(noise_f)
    ax_o.semilogx(noise_f[order], noise_db[order], color="#7f7f7f", lw=0.8, label="noise level")
    ax_m.set_ylabel("dB")
    ax_p.set_ylabel("phase (deg)")
    ax_o.set_ylabel("output line (dB re 1°)")
    ax_o.set_xlabel("frequency (Hz)")
    ax_o.xaxis.set_major_formatter(ScalarFormatter())
    legend_below(fig, ncols=2)
    amplitude = bla.get("amplitude_deg")
    ax_m.set_title(f"Best linear approximation at ±{amplitude:g}° (peak)" if amplitude else "Best linear approximation")
    return finish(
        fig,
        figure_id,
        "The BLA from command to constraint with its noise std and its total std (noise plus stochastic "
        "nonlinear distortion) over the realisations; below, the output at the excited lines and at the "
        "non-excited odd and even lines against the noise level: lines standing above the noise are "
        "nonlinear distortion.",
    )


def _level_model(ctx, amplitude: Any) -> dict[str, Any] | None:
    for lv in ctx.value("levels") or []:
        if isinstance(lv, dict) and lv.get("amplitude_deg") == amplitude and isinstance(lv.get("model"), dict):
            return lv["model"]
    return None


KIND = register(Multisine())
