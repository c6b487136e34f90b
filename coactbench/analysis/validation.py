"""Validation of an identified model (MATLAB's `resid`, and the choice of its structure).

Residual tests: on held-out data the residual e = y − ŷ of an adequate model is white and
independent of the input. This module computes the normalised residual autocorrelation for
lags 1..M and the input–residual cross-correlation for lags −M..M, as `resid` does, with its
per-lag 99 % bound ±2.576/√N; the *verdict*, though, is one test at 99 % confidence as a
whole: each of the 3M + 1 correlations is held against the Bonferroni bound
±z(1 − α/(2(3M + 1)))/√N (decision 0011). 76 lags each against its own 99 % bound would fail
a white residual about half the time (0.99⁷⁶ ≈ 0.47).

Under H0 with e white and independent of u every normalised correlation has variance at most
1/N, whatever the colour of the input: Var(Σₜ u(t)e(t+k)) = σ²Σₜu(t)². The input's colour
(the MLS is held for 20 samples) only correlates neighbouring lags with one another, which the
Bonferroni bound allows for without modelling it (it is then conservative). A *fitted*
model's validation residual is not quite that e, though: it also holds the estimate's own
error seen through the output sensitivities, which is correlated with the input and widens
the cross-correlation's spread by up to √(1 + N/N_estimation); `model_residual_test` adds
that variance per lag (the autocorrelation's share is second order).

An encoder's rounding is part of every residual, and it is not white when the output is
held: a pure quantiser's error is constant over each flat part. Given the resolution q, the
bounds allow for the most it can contribute: with e = m + ε, var ε = q²/12 and s = var ε/var e,
rounding alone moves the autocorrelation by at most s and the cross-correlation by at most
√s (ε perfectly correlated with itself or the input). Both are added to the bounds, and
reported with them. When the residual is far above the rounding (s ≈ 0) nothing changes; a
residual that is all rounding (s ≈ 1) cannot fail: no test on it can tell the model from the
encoder.

Structure selection: candidate numbers of poles and zeros are fitted by `sysid.estimate_tf`
on the same estimation part and compared by validation fit, AIC and BIC (output error with
Gaussian residuals: AIC = N·ln σ̂² + 2d, BIC = N·ln σ̂² + d·ln N, σ̂² the mean squared
residual on the estimation part, d the parameters with the delay, which each candidate
refines from the main model's); the smallest BIC wins.
"""

from __future__ import annotations

import math
from dataclasses import dataclass
from statistics import NormalDist

import numpy as np

from ..lti import simulate
from .sysid import TfEstimate, estimate_tf, parameter_covariance

__all__ = [
    "CANDIDATE_STRUCTURES",
    "Candidate",
    "ResidualCorrelation",
    "ResidualTest",
    "StructureSelection",
    "WorstLag",
    "autocorrelation",
    "compare_structures",
    "cross_correlation",
    "information_criteria",
    "model_residual_test",
    "output_sensitivities",
    "residual_test",
    "rounding_share",
    "validation_residual",
    "whole_test_z",
]

# (poles, zeros): the structures compared with the protocol's model
CANDIDATE_STRUCTURES: tuple[tuple[int, int], ...] = ((1, 0), (2, 0), (2, 1), (3, 1), (3, 2))

AUTOCORRELATION = "autocorrelation"
CROSS_CORRELATION = "cross-correlation"


# ----------------------------------------------------------------------------- correlations


def autocorrelation(e: np.ndarray, max_lag: int) -> np.ndarray:
    """r_e(k) = Σₜ e(t)e(t+k) / Σₜ e(t)², k = 1..max_lag, of the demeaned e (the biased estimate `resid` uses)."""
    e = np.asarray(e, dtype=float) - np.mean(e)
    energy = float(np.dot(e, e))
    if energy == 0.0:
        return np.zeros(max_lag)
    return np.array([np.dot(e[: e.size - k], e[k:]) / energy for k in range(1, max_lag + 1)])


def cross_correlation(u: np.ndarray, e: np.ndarray, max_lag: int) -> np.ndarray:
    """r_ue(k) = Σₜ u(t)e(t+k) / √(Σu²·Σe²), k = −max_lag..max_lag, both demeaned.

    A positive lag is a residual k samples *after* the input (dynamics the model misses); a
    negative one a residual before it (feedback, or a delay too long).
    """
    u = np.asarray(u, dtype=float) - np.mean(u)
    e = np.asarray(e, dtype=float) - np.mean(e)
    scale = math.sqrt(float(np.dot(u, u)) * float(np.dot(e, e)))
    if scale == 0.0:
        return np.zeros(2 * max_lag + 1)
    n = e.size
    values = [
        (np.dot(u[: n - k], e[k:]) if k >= 0 else np.dot(u[-k:], e[: n + k])) / scale
        for k in range(-max_lag, max_lag + 1)
    ]
    return np.array(values)


def whole_test_z(n_lags: int, confidence: float) -> float:
    """The Bonferroni quantile: n_lags two-sided tests at (1 − confidence)/n_lags each, together at `confidence`."""
    return NormalDist().inv_cdf(1.0 - (1.0 - confidence) / (2.0 * n_lags))


# ----------------------------------------------------------------------------- the test


def validation_residual(u: np.ndarray, y: np.ndarray, model: TfEstimate) -> np.ndarray:
    """e = y − ŷ on the validation part, ŷ the model simulated from rest over the whole record
    (as estimate_tf scores it, so that the estimation part's end is no fresh start)."""
    u = np.asarray(u, dtype=float)
    y = np.asarray(y, dtype=float)
    offset = model.offset_deg
    return (y - offset - model.simulate(u - offset))[model.n_estimation :]


@dataclass(frozen=True, eq=False)
class ResidualCorrelation:
    """One correlation curve: lags (samples), values, `resid`'s per-lag bound and the whole test's
    bound at each lag (the cross-correlation's grows where the fitted parameters' error shows)."""

    name: str
    lags: np.ndarray
    values: np.ndarray
    bound_per_lag: float
    bound_whole_test: np.ndarray


@dataclass(frozen=True)
class WorstLag:
    """The lag furthest outside (or nearest to) the whole test's bound; ratio = |value|/bound."""

    correlation: str
    lag: int
    value: float
    bound: float

    @property
    def ratio(self) -> float:
        return abs(self.value) / self.bound

    def describe(self) -> str:
        return f"{self.correlation} at lag {self.lag:+d}: {self.value:+.4f} against the bound ±{self.bound:.4f}"


@dataclass(frozen=True, eq=False)
class ResidualTest:
    """Whiteness and independence of a residual at `confidence` as a whole.

    statistic is the worst lag's |value|/bound over both curves: the test passes when it is
    at most 1.
    """

    n_samples: int
    max_lag: int
    confidence: float
    per_lag_z: float
    whole_test_z: float
    autocorrelation: ResidualCorrelation
    cross_correlation: ResidualCorrelation
    worst_autocorrelation: WorstLag
    worst_cross_correlation: WorstLag
    rounding_share: float = 0.0  # q²/12 over the residual's variance: what the bounds allow the encoder

    @property
    def worst(self) -> WorstLag:
        return max((self.worst_autocorrelation, self.worst_cross_correlation), key=lambda w: w.ratio)

    @property
    def statistic(self) -> float:
        return self.worst.ratio

    @property
    def passed(self) -> bool:
        return self.statistic <= 1.0


def _worst(curve: ResidualCorrelation) -> WorstLag:
    i = int(np.argmax(np.abs(curve.values) / curve.bound_whole_test))
    return WorstLag(curve.name, int(curve.lags[i]), float(curve.values[i]), float(curve.bound_whole_test[i]))


def residual_test(
    u: np.ndarray,
    e: np.ndarray,
    max_lag: int = 25,
    confidence: float = 0.99,
    cross_variance_added: np.ndarray | None = None,
    resolution_deg: float = 0.0,
) -> ResidualTest:
    """`resid`'s correlations of the residual e (validation part) and the input u over the same samples.

    Under H0 each normalised correlation has variance 1/N; cross_variance_added (per lag
    −max_lag..max_lag) is what the fitted parameters' own error adds to the cross-correlation's
    (model_residual_test computes it). resolution_deg, the output encoder's count, adds the
    most its rounding can correlate (the module's docstring); 0 for data that are not rounded.
    """
    u = np.asarray(u, dtype=float)
    e = np.asarray(e, dtype=float)
    if u.shape != e.shape or u.ndim != 1:
        raise ValueError("u and e must be 1-D arrays of the same length")
    if max_lag < 1 or e.size < 4 * max_lag:
        raise ValueError(f"{e.size} samples are too few for lags up to {max_lag}")
    if not 0.0 < confidence < 1.0:
        raise ValueError(f"confidence must be in (0, 1), got {confidence}")
    n = e.size
    added = np.zeros(2 * max_lag + 1) if cross_variance_added is None else np.asarray(cross_variance_added, float)
    if added.shape != (2 * max_lag + 1,) or np.any(added < 0):
        raise ValueError(f"cross_variance_added must hold {2 * max_lag + 1} values >= 0")
    if resolution_deg < 0:
        raise ValueError(f"resolution_deg must be >= 0, got {resolution_deg}")
    per_lag_z = NormalDist().inv_cdf(0.5 + confidence / 2.0)
    z = whole_test_z(3 * max_lag + 1, confidence)
    share = rounding_share(e, resolution_deg)
    auto = ResidualCorrelation(
        AUTOCORRELATION,
        np.arange(1, max_lag + 1),
        autocorrelation(e, max_lag),
        per_lag_z / n**0.5,
        np.full(max_lag, z / n**0.5 + share),
    )
    cross = ResidualCorrelation(
        CROSS_CORRELATION,
        np.arange(-max_lag, max_lag + 1),
        cross_correlation(u, e, max_lag),
        per_lag_z / n**0.5,
        z * np.sqrt(1.0 / n + added) + share**0.5,
    )
    return ResidualTest(n, max_lag, confidence, per_lag_z, z, auto, cross, _worst(auto), _worst(cross), share)


def rounding_share(e: np.ndarray, resolution_deg: float) -> float:
    """The share of the residual's variance that rounding to resolution_deg accounts for, q²/12 / var e (≤ 1)."""
    var = float(np.var(e))
    if resolution_deg == 0.0:
        return 0.0
    return 1.0 if var <= 0.0 else min(1.0, resolution_deg**2 / 12.0 / var)


# ----------------------------------------------------------------------------- a fitted model's residual


def output_sensitivities(u: np.ndarray, model: TfEstimate) -> np.ndarray:
    """∂ŷ/∂θ over the whole record (samples × parameters, in model.parameter_names' order:
    den[1..n], num[0..m], delay_s unless fixed), by central differences of the simulation."""
    u0 = np.asarray(u, dtype=float) - model.offset_deg
    ts = model.sample_period_s
    num, den, delay = np.array(model.num), np.array(model.den), model.delay_s
    columns = []
    for which, index in [("den", i) for i in range(1, den.size)] + [("num", j) for j in range(num.size)]:
        base = den if which == "den" else num
        h = 1e-6 * max(abs(float(base[index])), 1.0)
        up, down = base.copy(), base.copy()
        up[index] += h
        down[index] -= h
        pair = [(up, den) if which == "num" else (num, up), (down, den) if which == "num" else (num, down)]
        columns.append((simulate(*pair[0], delay, u0, ts) - simulate(*pair[1], delay, u0, ts)) / (2 * h))
    if not model.delay_fixed:
        h = 1e-3 * ts
        low = max(delay - h, 0.0)
        columns.append((simulate(num, den, delay + h, u0, ts) - simulate(num, den, low, u0, ts)) / (delay + h - low))
    return np.column_stack(columns)


def model_residual_test(
    u: np.ndarray,
    y: np.ndarray,
    model: TfEstimate,
    max_lag: int = 25,
    confidence: float = 0.99,
    resolution_deg: float = 0.0,
) -> ResidualTest:
    """The residual tests of a model fitted on the estimation part, on the validation part.

    The validation residual is v − ψᵀδθ: the noise, plus the fitted parameters' error δθ
    (covariance P from the estimation part) seen through the sensitivities ψ. To first order
    that error leaves the autocorrelation alone (its part is O(d/N)) but adds gₖᵀPgₖ/(Σu²Σe²) to
    the cross-correlation's variance, gₖ = Σₜu(t)ψ(t+k): up to 1/N_estimation at lags where
    u is well explained by ψ. Without it a correct model would fail about 4 % of the time.
    """
    u = np.asarray(u, dtype=float)
    y = np.asarray(y, dtype=float)
    n_est = model.n_estimation
    y0 = y - model.offset_deg
    psi = output_sensitivities(u, model)
    residual = y0 - model.simulate(u - model.offset_deg)
    # σ² of the demeaned residual, as the correlations are: a misfit's offset is no noise
    estimation = residual[:n_est] - np.mean(residual[:n_est])
    cov = parameter_covariance(psi[:n_est], estimation, max(estimation.size - psi.shape[1], 1))
    u_val = u[n_est:] - np.mean(u[n_est:])
    e_val = residual[n_est:] - np.mean(residual[n_est:])
    psi_val = psi[n_est:] - psi[n_est:].mean(axis=0)
    n = e_val.size
    g = np.array(
        [
            u_val[: n - k] @ psi_val[k:] if k >= 0 else u_val[-k:] @ psi_val[: n + k]
            for k in range(-max_lag, max_lag + 1)
        ]
    )
    scale = float(np.dot(u_val, u_val)) * float(np.dot(e_val, e_val))
    added = np.einsum("ki,ij,kj->k", g, cov, g) / scale if scale > 0 else np.zeros(2 * max_lag + 1)
    added = np.clip(added, 0.0, None)
    return residual_test(u[n_est:], residual[n_est:], max_lag, confidence, added, resolution_deg)


# ----------------------------------------------------------------------------- structures


@dataclass(frozen=True)
class Candidate:
    """One structure fitted on the estimation part; failure says why it has no numbers."""

    n_poles: int
    n_zeros: int
    n_parameters: int
    fit_percent: float | None = None
    aic: float | None = None
    bic: float | None = None
    residual_sd_deg: float | None = None
    delay_s: float | None = None
    num: tuple[float, ...] = ()
    den: tuple[float, ...] = ()
    failure: str | None = None

    @property
    def structure(self) -> str:
        return f"{self.n_poles}/{self.n_zeros}"


@dataclass(frozen=True)
class StructureSelection:
    """The candidates in the order given, and the one with the smallest BIC (None if all failed)."""

    candidates: tuple[Candidate, ...]
    delay_s: float
    n_estimation: int

    @property
    def selected(self) -> Candidate | None:
        fitted = [c for c in self.candidates if c.bic is not None]
        return min(fitted, key=lambda c: c.bic or 0.0) if fitted else None


def information_criteria(sse: float, n: int, n_parameters: int) -> tuple[float, float]:
    """(AIC, BIC) of an output-error fit with Gaussian residuals: N·ln(SSE/N) + 2d, N·ln(SSE/N) + d·ln N."""
    log_sigma2 = math.log(max(sse / n, np.finfo(float).tiny))
    return n * log_sigma2 + 2 * n_parameters, n * log_sigma2 + n_parameters * math.log(n)


@dataclass(frozen=True)
class _Setting:
    """What every candidate shares: the record's sampling, split, delay and rest level."""

    ts: float
    fraction: float
    delay_s: float  # where each candidate's delay starts (counted), or the fixed delay
    rest_deg: float | None
    counted: int  # 1: each candidate estimates its delay (a parameter); 0: the delay is fixed


def _candidate(u: np.ndarray, y: np.ndarray, structure: tuple[int, int], at: _Setting) -> Candidate:
    n_poles, n_zeros = structure
    d = n_poles + n_zeros + 1 + at.counted
    try:
        with np.errstate(all="ignore"):
            est = estimate_tf(
                u,
                y,
                at.ts,
                n_poles=n_poles,
                n_zeros=n_zeros,
                estimation_fraction=at.fraction,
                delay_s=None if at.counted else at.delay_s,
                delay_start_s=at.delay_s if at.counted else None,
                rest_deg=at.rest_deg,
            )
    except (ValueError, RuntimeError, np.linalg.LinAlgError) as exc:  # a fit that does not converge
        return Candidate(n_poles, n_zeros, d, failure=f"no fit: {exc}")
    if not np.all(np.real(np.roots(est.den)) < 0):  # before simulating: an unstable model overflows
        return Candidate(n_poles, n_zeros, d, failure="the fitted model is not stable")
    with np.errstate(all="ignore"):
        r = (y - est.offset_deg - est.simulate(u - est.offset_deg))[: est.n_estimation]
    sse = float(np.dot(r, r))
    if not (math.isfinite(sse) and math.isfinite(est.fit_percent)):
        return Candidate(n_poles, n_zeros, d, failure="the simulated output is not finite")
    aic, bic = information_criteria(sse, est.n_estimation, d)
    sd = math.sqrt(sse / est.n_estimation)
    return Candidate(n_poles, n_zeros, d, est.fit_percent, aic, bic, sd, est.delay_s, est.num, est.den)


def compare_structures(
    u: np.ndarray,
    y: np.ndarray,
    sample_period_s: float,
    *,
    delay_s: float,
    delay_estimated: bool = True,
    estimation_fraction: float = 0.5,
    rest_deg: float | None = None,
    structures: tuple[tuple[int, int], ...] = CANDIDATE_STRUCTURES,
) -> StructureSelection:
    """Fit each (poles, zeros) on the estimation part and score it.

    With delay_estimated each candidate refines its own delay from delay_s (the main model's:
    a fresh delay search per candidate would cost seconds, and a lower order wants another
    delay, e.g. 2/0 about 5 ms where 2/1 has 7 ms) and the delay counts in d; otherwise the
    delay is fixed at delay_s and not counted. rest_deg is estimate_tf's: give the main
    model's reference."""
    u = np.asarray(u, dtype=float)
    y = np.asarray(y, dtype=float)
    setting = _Setting(sample_period_s, estimation_fraction, delay_s, rest_deg, 1 if delay_estimated else 0)
    candidates = tuple(_candidate(u, y, s, setting) for s in structures)
    return StructureSelection(candidates, delay_s, int(round(estimation_fraction * u.size)))
