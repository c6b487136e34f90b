"""Odd random-phase multisines and the best linear approximation (BLA) they measure.

The design (Pintelon & Schoukens, *System Identification: A Frequency Domain Approach*, 2nd
ed., ch. 3-4): only odd harmonics of f0 = 1/period are excited, one odd line in each group of
`group_size` consecutive odd lines is left out at random (it detects odd nonlinear
distortion) and the even lines are never excited (they detect even distortion). Every line has
the same amplitude and each realisation draws new phases. The signal is designed on the
command grid (command_hz) and held (ZOH) to the sample rate, as the USM driver holds it.

The estimator is P&S's robust method (ch. 4.3, "Schoukens et al., best linear
approximation"): per realisation m the period-averaged spectra give Ĝ[m] = Ŷ[m]/Û[m] and its
noise variance from the period-to-period scatter; over the M realisations the BLA is the mean
of the Ĝ[m], their sample variance the total variance, and total − noise the variance of the
stochastic nonlinear distortions. A continuous-time T(s) = (b1 s + b0)/(s² + a1 s + a0)·e^(-sτ)
is fitted to the BLA by weighted nonlinear least squares in the frequency domain.

Spectra are X(k) = (1/N)·Σ x[n]·e^(-j2πkn/N), so a line A·cos has |X| = A/2. Arrays in, frozen
dataclasses out, no I/O.
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np

from ..lti import cutoff_hz, dc_gain, frequency_response, natural_frequency_and_damping

# |1 ± ε| = 1 dB: a distortion of relative std ε moves |BLA| by about 1 dB
ONE_DB_RELATIVE = 10 ** (1 / 20) - 1
# family-wise false-alarm probability of the detection tests over all lines of a kind
DETECTION_ALPHA = 0.01


@dataclass(frozen=True)
class MultisineDesign:
    """The lines of an odd random-phase multisine and its phases, per realisation."""

    period_samples: int  # N, at sample_hz
    sample_hz: float
    samples_per_command: int
    excited: np.ndarray  # harmonic numbers k (f = k·f0) of the excited lines
    odd_detection: np.ndarray  # odd lines within the band left out
    even_detection: np.ndarray  # even lines within the band
    phases_rad: np.ndarray  # (realisations, excited lines)

    @property
    def f0_hz(self) -> float:
        return self.sample_hz / self.period_samples

    @property
    def realisations(self) -> int:
        return int(self.phases_rad.shape[0])

    def frequency_hz(self, lines: np.ndarray) -> np.ndarray:
        return np.asarray(lines, dtype=float) * self.f0_hz


def design_multisine(
    *,
    period_s: float,
    command_hz: float,
    sample_hz: float,
    max_frequency_hz: float,
    group_size: int,
    realisations: int,
    seed: int,
) -> MultisineDesign:
    """The lines and phases. Lines stay below command_hz/2: the held command cannot carry more.

    The detection grid is drawn once and kept for every realisation and level (the BLA
    averages a line over realisations, so a line must be excited in all of them).
    """
    n_command = int(round(period_s * command_hz))
    spc = int(round(sample_hz / command_hz))
    k_top = min(int(math.floor(max_frequency_hz * period_s + 1e-9)), (n_command - 1) // 2)
    odd = np.arange(1, k_top + 1, 2)
    rng = np.random.default_rng(seed)
    left_out = [
        int(odd[i + rng.integers(group_size)])
        for i in range(0, odd.size - group_size + 1, group_size)
        if group_size > 1
    ]
    excited = np.setdiff1d(odd, left_out)
    phases = rng.uniform(0.0, 2 * np.pi, size=(realisations, excited.size))
    return MultisineDesign(
        period_samples=n_command * spc,
        sample_hz=float(sample_hz),
        samples_per_command=spc,
        excited=excited,
        odd_detection=np.asarray(left_out, dtype=int),
        even_detection=np.arange(2, k_top + 1, 2),
        phases_rad=phases,
    )


def multisine_periods(design: MultisineDesign, amplitude_deg: float) -> np.ndarray:
    """One period of each realisation at sample_hz, (M, N), the command held between command ticks.

    Every realisation has the same flat amplitude spectrum; the common line amplitude is the
    one that makes the largest peak over all realisations equal to amplitude_deg (so the
    amplitude is a peak bound and every realisation has the same rms).
    """
    n_command = design.period_samples // design.samples_per_command
    n = np.arange(n_command)
    arg = 2 * np.pi * np.outer(n, design.excited) / n_command  # (n_command, lines)
    unit = np.stack([np.cos(arg + phases).sum(axis=1) for phases in design.phases_rad])
    scale = amplitude_deg / float(np.max(np.abs(unit)))
    return np.repeat(scale * unit, design.samples_per_command, axis=1)


def multisine_rms_deg(design: MultisineDesign, amplitude_deg: float) -> float:
    """The rms of every realisation at this level (flat spectrum: the same for all)."""
    return float(np.sqrt(np.mean(multisine_periods(design, amplitude_deg)[0] ** 2)))


# ---- the estimator -----------------------------------------------------------------------------


@dataclass(frozen=True)
class LineSpectra:
    """Per realisation the period-averaged spectra and the variances of those averages."""

    u: np.ndarray  # (M, K) Û[m](k)
    y: np.ndarray  # (M, K) Ŷ[m](k)
    var_u: np.ndarray  # (M, K) variance of Û[m] from the period-to-period scatter
    var_y: np.ndarray  # (M, K) of Ŷ[m], at least the quantisation floor
    cov_yu: np.ndarray  # (M, K) complex covariance of Ŷ[m] and Û[m]
    noise_dof: float  # real degrees of freedom of the pooled noise variance


def line_spectra(u: np.ndarray, y: np.ndarray, resolution_deg: float | None = None) -> LineSpectra:
    """The spectra of (M, P, N) steady-state periods of input and output.

    The encoder's quantisation (step q) is measurement noise of variance q²/12, but on a
    deterministic rig it repeats exactly every period and the period-to-period scatter misses
    it; with resolution_deg its floor q²/(12N) on Ŷ is used where the scatter is smaller.
    """
    m, p, n = u.shape
    if p < 2 or m < 2:
        raise ValueError(f"the BLA needs at least 2 periods and 2 realisations, got {p} and {m}")
    uf, yf = np.fft.rfft(u, axis=-1) / n, np.fft.rfft(y, axis=-1) / n
    um, ym = uf.mean(axis=1), yf.mean(axis=1)
    du, dy = uf - um[:, None, :], yf - ym[:, None, :]
    var_u = (np.abs(du) ** 2).sum(axis=1) / (p * (p - 1))
    var_y = (np.abs(dy) ** 2).sum(axis=1) / (p * (p - 1))
    cov = (dy * np.conj(du)).sum(axis=1) / (p * (p - 1))
    # a noiseless record's scatter is rounding: floor it there so that rounding is not "distortion"
    var_y = np.maximum(var_y, 1e-24 * float(np.max(np.abs(ym) ** 2)))
    if resolution_deg:
        # the floor is known exactly, but its dof is left at the scatter's: a stricter test
        var_y = np.maximum(var_y, resolution_deg**2 / (12.0 * n))
    return LineSpectra(um, ym, var_u, var_y, cov, 2.0 * m * (p - 1))


def hold_response(frequency_hz: np.ndarray, sample_hz: float) -> np.ndarray:
    """(1 − e^(-jωh))/(jωh): a recorded setpoint sample is the value held until the next one, so
    the staircase the plant sees is the recorded samples through this filter."""
    x = 2j * np.pi * np.asarray(frequency_hz, dtype=float) / sample_hz
    return (1 - np.exp(-x)) / x


def sampled_response(
    num: list[float],
    den: list[float],
    delay_s: float,
    frequency_hz: np.ndarray,
    sample_hz: float | None,
    images: int = 50,
) -> np.ndarray:
    """What the BLA of a continuous T(s) is when the output is sampled at sample_hz: the held
    input's images at f + m·fs alias onto f, each weighted by the hold, H(f + m·fs)/H(f) = f/(f + m·fs).
    None: T(j2πf) itself. The images beyond ±`images` add less than 1e-5 here."""
    f = np.asarray(frequency_hz, dtype=float)
    if sample_hz is None:
        return frequency_response(num, den, delay_s, f)
    shifted = f[:, None] + sample_hz * np.arange(-images, images + 1)[None, :]
    return np.sum(frequency_response(num, den, delay_s, shifted) * f[:, None] / shifted, axis=1)


def _f_quantile(q: float, d1: float, d2: float) -> float:
    from scipy import stats

    return float(stats.chi2.ppf(q, d1) / d1) if math.isinf(d2) else float(stats.f.ppf(q, d1, d2))


@dataclass(frozen=True)
class Frf:
    """The BLA at the excited lines and its variances (per realisation and of the mean)."""

    frequency_hz: np.ndarray
    bla: np.ndarray  # complex, the plant's T(j2πf) as the held staircase drives it
    noise_var: np.ndarray  # of one realisation's Ĝ[m] (after averaging P periods)
    total_var: np.ndarray  # of one realisation's Ĝ[m] over realisations (noise + distortion)
    distortion_var: np.ndarray  # σ²_s = total − noise (clipped at 0): the stochastic NL distortions
    distortion_detected: np.ndarray  # total/noise above the F test's threshold
    realisations: int

    @property
    def noise_std_of_bla(self) -> np.ndarray:
        return np.sqrt(self.noise_var / self.realisations)

    @property
    def total_std_of_bla(self) -> np.ndarray:
        return np.sqrt(self.total_var / self.realisations)


def bla_frf(spectra: LineSpectra, design: MultisineDesign) -> Frf:
    """P&S's robust method at the excited lines (ratio of period-averaged spectra, its noise
    variance by first-order propagation, the sample variance over the realisations)."""
    k = design.excited
    u, y = spectra.u[:, k], spectra.y[:, k]
    f_hz = design.frequency_hz(k)
    g = y / u / hold_response(f_hz, design.sample_hz)
    rel = (
        spectra.var_y[:, k] / np.abs(y) ** 2
        + spectra.var_u[:, k] / np.abs(u) ** 2
        - 2 * np.real(spectra.cov_yu[:, k] / (y * np.conj(u)))
    )
    noise = np.mean(np.abs(g) ** 2 * np.maximum(rel, 0.0), axis=0)
    m = g.shape[0]
    bla = g.mean(axis=0)
    total = (np.abs(g - bla) ** 2).sum(axis=0) / (m - 1)
    threshold = _f_quantile(1 - DETECTION_ALPHA / k.size, 2.0 * (m - 1), spectra.noise_dof)
    with np.errstate(divide="ignore", invalid="ignore"):
        detected = np.where(noise > 0, total / noise > threshold, total > 0)
    return Frf(f_hz, bla, noise, total, np.maximum(total - noise, 0.0), detected, m)


@dataclass(frozen=True)
class DetectionLines:
    """The output's level at non-excited lines against the noise there."""

    frequency_hz: np.ndarray
    level: np.ndarray  # mean over realisations of |Ŷ[m]|² (deg²)
    noise: np.ndarray  # mean over realisations of var(Ŷ[m]) (deg²)
    detected: np.ndarray  # level/noise above the F test's threshold

    @property
    def any_detected(self) -> bool:
        return bool(np.any(self.detected))


def detection_lines(spectra: LineSpectra, design: MultisineDesign, lines: np.ndarray) -> DetectionLines:
    """Under no distortion, level/noise follows F(2M, noise dof); a line shows distortion when
    it exceeds the (1 − α/lines) quantile (Bonferroni: α over all lines of this kind)."""
    lines = np.asarray(lines, dtype=int)
    level = np.mean(np.abs(spectra.y[:, lines]) ** 2, axis=0)
    noise = np.mean(spectra.var_y[:, lines], axis=0)
    m = spectra.y.shape[0]
    threshold = _f_quantile(1 - DETECTION_ALPHA / max(lines.size, 1), 2.0 * m, spectra.noise_dof)
    with np.errstate(divide="ignore", invalid="ignore"):
        detected = np.where(noise > 0, level / noise > threshold, level > 0)
    return DetectionLines(design.frequency_hz(lines), level, noise, detected)


# ---- the parametric model ----------------------------------------------------------------------


@dataclass(frozen=True)
class TfFit:
    """T(s) = num/den·e^(-s·delay) fitted to the BLA, with 95 % intervals (delta method)."""

    num: tuple[float, ...]
    den: tuple[float, ...]
    delay_s: float
    dc_gain: float
    natural_frequency_hz: float | None
    damping_ratio: float | None
    cutoff_hz: float | None
    ci95: dict[str, tuple[float, float]]
    chi2_per_dof: float  # the weighted residual; ≈ 1 when the model and the weights are right
    max_error_db: float  # the largest |20·log10|model/BLA|| over the lines (model as sampled)
    max_error_deg: float  # the largest phase difference over the lines


def _tf_of(x: np.ndarray, w_ref: float) -> tuple[list[float], list[float], float]:
    """Parameters (b1, b0, a1, a0 in s/w_ref; delay in ms) -> num, den, delay_s."""
    b1, b0, a1, a0, delay_ms = x
    return [b1 * w_ref, b0 * w_ref**2], [1.0, a1 * w_ref, a0 * w_ref**2], delay_ms * 1e-3


def _levy(s: np.ndarray, g: np.ndarray, weight: np.ndarray) -> np.ndarray:
    """(b1, b0, a1, a0) of g ≈ (b1 s + b0)/(s² + a1 s + a0) by Sanathanan-Koerner iterations."""
    x = np.array([0.0, 1.0, 1.0, 1.0])
    scale = weight.copy()
    for _ in range(4):
        a = np.stack([s, np.ones_like(s), -g * s, -g], axis=1) * scale[:, None]
        b = g * s**2 * scale
        x = np.linalg.lstsq(np.vstack([a.real, a.imag]), np.concatenate([b.real, b.imag]), rcond=None)[0]
        scale = weight / np.maximum(np.abs(s**2 + x[2] * s + x[3]), 1e-9)
    return x


def fit_tf(
    frequency_hz: np.ndarray,
    bla: np.ndarray,
    std: np.ndarray,
    sample_hz: float | None = None,
    max_delay_s: float = 0.02,
) -> TfFit:
    """Weighted nonlinear least squares of the complex error (T − BLA)/σ over 2 poles, 1 zero and
    a delay (scipy least_squares), started from Levy/SK fits over a grid of delays. With
    sample_hz the model is T as the sampled output sees it (sampled_response), so the fitted
    T(s) is the continuous plant's."""
    from scipy.optimize import least_squares

    w_ref = 2 * np.pi * float(np.max(frequency_hz))
    s = 2j * np.pi * frequency_hz / w_ref
    sigma = np.maximum(std, 1e-6 * np.abs(bla))

    def residual(x: np.ndarray) -> np.ndarray:
        num, den, delay_s = _tf_of(x, w_ref)
        e = (sampled_response(num, den, delay_s, frequency_hz, sample_hz) - bla) / sigma
        return np.concatenate([e.real, e.imag])

    starts = []
    for delay_ms in np.arange(0.0, max_delay_s * 1e3 + 1e-9, 0.5):
        rational = _levy(s, bla * np.exp(2j * np.pi * frequency_hz * delay_ms * 1e-3), 1 / sigma)
        x0 = np.append(rational, delay_ms)
        starts.append((float(np.sum(residual(x0) ** 2)), x0))
    starts.sort(key=lambda c: c[0])
    fits = [least_squares(residual, x0, method="lm", x_scale="jac") for _, x0 in starts[:3]]
    best = min(fits, key=lambda r: r.cost)
    return _tf_fit(best.x, best.jac, 2 * best.cost, frequency_hz, bla, w_ref, sample_hz)


def _tf_fit(
    x: np.ndarray,
    jac: np.ndarray,
    chi2: float,
    frequency_hz: np.ndarray,
    bla: np.ndarray,
    w_ref: float,
    sample_hz: float | None,
) -> TfFit:
    dof = max(jac.shape[0] - x.size, 1)
    try:
        cov = np.linalg.inv(jac.T @ jac) * max(chi2 / dof, 1.0)
    except np.linalg.LinAlgError:
        cov = np.full((x.size, x.size), np.nan)

    def derived(xx: np.ndarray) -> dict[str, float]:
        num, den, delay_s = _tf_of(xx, w_ref)
        wn, zeta = natural_frequency_and_damping(den)
        return {
            "dc_gain": dc_gain(num, den),
            "natural_frequency_hz": wn if wn is not None else math.nan,
            "damping_ratio": zeta if zeta is not None else math.nan,
            "delay_s": delay_s,
        }

    centre = derived(x)
    ci95 = {}
    for name, value in centre.items():
        grad = np.array([(derived(x + h)[name] - derived(x - h)[name]) / (2 * h[i]) for i, h in _steps(x)])
        half = 1.96 * math.sqrt(max(float(grad @ cov @ grad), 0.0))
        if math.isfinite(value) and math.isfinite(half):
            ci95[name] = (value - half, value + half)
    num, den, delay_s = _tf_of(x, w_ref)
    ratio = sampled_response(num, den, delay_s, frequency_hz, sample_hz) / bla
    wn, zeta = natural_frequency_and_damping(den)
    return TfFit(
        tuple(num),
        tuple(den),
        delay_s,
        centre["dc_gain"],
        wn,
        zeta,
        cutoff_hz(num, den),
        ci95,
        chi2 / dof,
        float(np.max(np.abs(20 * np.log10(np.abs(ratio))))),
        float(np.max(np.abs(np.degrees(np.angle(ratio))))),
    )


def _steps(x: np.ndarray):
    for i in range(x.size):
        h = np.zeros_like(x)
        h[i] = 1e-6 * max(abs(x[i]), 1e-3)
        yield i, h


# ---- one amplitude level -----------------------------------------------------------------------


@dataclass(frozen=True)
class BlaLevel:
    """Everything measured at one amplitude level."""

    amplitude_deg: float  # the peak bound of the command
    rms_deg: float
    frf: Frf
    excited_level: np.ndarray  # mean over realisations of |Ŷ[m]|² at the excited lines (deg²)
    excited_noise: np.ndarray  # mean over realisations of var(Ŷ[m]) there (deg²)
    odd: DetectionLines
    even: DetectionLines
    fit: TfFit | None
    linear_to_hz: float  # see linear_to_hz()
    odd_distortion_db: float  # the loudest odd detection line re the mean excited output line
    even_distortion_db: float
    verdict: str


def linear_to_hz(frf: Frf) -> float:
    """The highest excited frequency up to which every line's stochastic distortion stays below
    what moves |BLA| by 1 dB: σ_s/|G| < 10^(1/20) − 1; 0 when the lowest line fails already."""
    ok = np.sqrt(frf.distortion_var) < ONE_DB_RELATIVE * np.abs(frf.bla)
    bad = np.nonzero(~ok)[0]
    last = frf.frequency_hz.size if bad.size == 0 else int(bad[0])
    return float(frf.frequency_hz[last - 1]) if last > 0 else 0.0


def _relative_db(lines: DetectionLines, excited_level: np.ndarray) -> float:
    if lines.level.size == 0:
        return math.nan
    return float(10 * np.log10(np.max(lines.level) / np.mean(excited_level)))


def verdict_text(
    amplitude_deg: float, f_top_hz: float, linear_hz: float, odd: DetectionLines, even: DetectionLines
) -> str:
    """One line: how far up the rig is linear to within 1 dB at this level, and what was detected."""
    if linear_hz <= 0:
        head = f"not linear to within 1 dB even at the lowest line at ±{amplitude_deg:g}°"
    elif linear_hz >= f_top_hz:
        head = f"linear to within 1 dB up to {linear_hz:.3g} Hz (the whole band) at ±{amplitude_deg:g}°"
    else:
        head = f"linear to within 1 dB up to {linear_hz:.3g} Hz at ±{amplitude_deg:g}°"
    parts = []
    for name, lines in (("odd", odd), ("even", even)):
        found = int(np.count_nonzero(lines.detected))
        parts.append(
            f"{name} distortion above noise at {found}/{lines.detected.size} lines"
            if found
            else f"no {name} distortion above noise"
        )
    return f"{head}; {', '.join(parts)}"


def analyze_level(
    u: np.ndarray,
    y: np.ndarray,
    design: MultisineDesign,
    amplitude_deg: float,
    *,
    resolution_deg: float | None = None,
    fit: bool = True,
) -> BlaLevel:
    """The BLA, its noise and distortion, the detection lines and the fitted T(s) at one level,
    from (M, P, N) steady-state periods of command u and output y (degrees)."""
    spectra = line_spectra(u, y, resolution_deg)
    frf = bla_frf(spectra, design)
    odd = detection_lines(spectra, design, design.odd_detection)
    even = detection_lines(spectra, design, design.even_detection)
    k = design.excited
    excited_level = np.mean(np.abs(spectra.y[:, k]) ** 2, axis=0)
    model = fit_tf(frf.frequency_hz, frf.bla, frf.total_std_of_bla, design.sample_hz) if fit else None
    linear_hz = linear_to_hz(frf)
    return BlaLevel(
        amplitude_deg=amplitude_deg,
        rms_deg=float(np.sqrt(np.mean(u**2))),
        frf=frf,
        excited_level=excited_level,
        excited_noise=np.mean(spectra.var_y[:, k], axis=0),
        odd=odd,
        even=even,
        fit=model,
        linear_to_hz=linear_hz,
        odd_distortion_db=_relative_db(odd, excited_level),
        even_distortion_db=_relative_db(even, excited_level),
        verdict=verdict_text(amplitude_deg, float(frf.frequency_hz[-1]), linear_hz, odd, even),
    )
