"""Continuous-time transfer-function estimation with an input delay (paper III.C).

The paper identified the USM + driver with MATLAB's toolbox; no Python library estimates a
continuous-time model with a delay, so this module does it as an output-error problem:

1. the delay is searched on a grid (steps of at most 1 ms, sub-sample at low sample
   rates) over a bounded window of the record: at each delay SRIVC (simplified refined
   instrumental variables, Young & Jakeman), started from the poles of a discrete ARX fit,
   gives a continuous-time model, scored by its *simulated* output;
2. the best few local minima of that profile are refined by output-error least squares
   (scipy.optimize.least_squares) in all parameters and the sub-sample delay, simulating
   each candidate with its exact ZOH discretisation; the Jacobian is exact too, because
   every sensitivity is itself a transfer function driven by the delayed held input;
3. the winner is refined once more on the whole estimation part.

The parameter covariance comes from that Jacobian (white output noise assumed), giving 95 %
intervals and a correlation matrix; at low sample rates the zero and the delay are nearly
collinear, which is reported rather than hidden.

Conventions: u is the held command (piecewise constant between samples, in degrees), y the
sampled output, both on the same sample grid; the record starts at rest, so the initial
output y[0] is removed from both (the reference is where the motor stood).

What a model *is* (its discretisation with a fractional delay, simulation, DC gain,
natural frequency, cut-off) lives in coactbench.lti; the names `simulate_tf`,
`zoh_delay_discretise`, `foh_discretise`, `cutoff_hz`, `dc_gain` and
`natural_frequency_and_damping` are re-exported here for the callers that import them.
"""

from __future__ import annotations

import math
from dataclasses import dataclass
from typing import cast

import numpy as np
from scipy import interpolate, optimize, signal

from ..lti import (
    WHOLE_SAMPLE_TOL,
    HeldFilter,
    cutoff_hz,
    dc_gain,
    natural_frequency_and_damping,
    split_delay,
)
from ..lti import discretise_foh as foh_discretise
from ..lti import discretise_zoh as zoh_delay_discretise
from ..lti import simulate as simulate_tf

__all__ = [
    "HIGH_CORRELATION",
    "DeviceClockRecord",
    "FrequencyResponse",
    "TfEstimate",
    "cutoff_hz",
    "dc_gain",
    "estimate_tf",
    "fit_percent",
    "foh_discretise",
    "frequency_response",
    "natural_frequency_and_damping",
    "on_device_clock",
    "parameter_covariance",
    "simulate_tf",
    "zoh_delay_discretise",
]

# |corr| above this between two parameters earns a warning: the data hardly tell them apart.
HIGH_CORRELATION = 0.99

# The delay grid is searched on at most this many samples (10 s at 1 kHz), then the whole
# estimation part is refined; and this many local minima of the delay profile are refined.
_SEARCH_SAMPLES = 10_000
_REFINED_MINIMA = 3
_GRID_STEP_MAX_S = 1e-3
_GRID_POINTS_MAX = 101


# ----------------------------------------------------------------------------- the device's clock


@dataclass(frozen=True)
class DeviceClockRecord:
    """A record moved from its nominal ticks onto the device's own clock (`on_device_clock`)."""

    u: np.ndarray  # the held command's mean over each grid period, from its grid time (deg)
    y: np.ndarray  # the output at each grid time, interpolated between the device's readings (deg)
    rate: float  # device seconds per run second, from the schedule's envelope
    offset_s: float  # the device's time at the record's first tick (the envelope's)
    grid_shift_s: float  # the grid's shift from the envelope: the median lag of the commands' readings
    lag_p50_s: float  # how long after its tick (on the envelope) a reading was taken: median
    lag_p99_s: float  # and 99th percentile
    lag_max_s: float  # and at most (a tick the host started late, or one the device served late)
    repeated: int  # readings the device timed at the same instant as the one before


def _held_means(times: np.ndarray, values: np.ndarray, edges: np.ndarray) -> np.ndarray:
    """The mean over each [edges[i], edges[i + 1]) of the signal that holds values[j] from times[j] on
    (and values[0] before times[0]): a held input whose switches fall between the grid's edges."""
    held = np.concatenate(([0.0], np.cumsum(np.diff(times) * values[:-1])))  # its integral up to times[j]
    j = np.clip(np.searchsorted(times, edges, side="right") - 1, 0, times.size - 1)
    integral = held[j] + (edges - times[j]) * values[j]
    return np.diff(integral) / np.diff(edges)


def on_device_clock(device_t_s: np.ndarray, u: np.ndarray, y: np.ndarray, sample_period_s: float) -> DeviceClockRecord:
    """u and y on a uniform grid of the device's clock, so that read-time jitter does not bias a fit.

    Over a serial link each tick's request reaches the board some time after its tick, and
    that time varies (the host's wake-up, the link, the board's own cycle). The board says
    when it read its encoders (`device_t_s`, one per sample), and a setpoint sent with a
    reading took effect then. So the output is known at the device's times, and the command
    switched at them; on the nominal ticks both are misplaced by the jitter, which shortened
    the MLS delay over serial by 0.1-0.8 ms (decision 0021).

    The device's clock is mapped to the schedule by its envelope: readings are never taken
    before their ticks, so the earliest device time less the tick's nominal time, near the
    start and near the end, gives the offset and the rate (device seconds per run second).
    The grid is a tick apart on that clock, shifted from the envelope by the median lag of the
    readings that brought a new command, so that the grid falls where the commands took
    effect. u on the grid is the held command's mean over each grid period: a switch the board
    made between two grid times (a late tick's setpoint) becomes the mixed value whose held
    output matches the switch to first order in the period (its area and so its centroid in time
    are kept; the nearest grid time instead moved it by up to half a period, 2.5 ms at 200 Hz),
    and a switch on a grid time, as on a board whose cycle is the tick, is exact; y is
    interpolated between the readings (Akima's cubic). A reading
    timed at the same instant as the one before (the same board cycle) is dropped but for the
    last, whose command is the one in effect. A device time that goes back, or is not a
    number, is a ValueError.
    """
    d = np.asarray(device_t_s, dtype=float)
    u = np.asarray(u, dtype=float)
    y = np.asarray(y, dtype=float)
    n = d.size
    if u.size != n or y.size != n:
        raise ValueError("the device's times, the command and the output differ in length")
    if n < 20:
        raise ValueError(f"{n} samples are too few to map the device's clock")
    if not np.all(np.isfinite(d)):
        raise ValueError(f"the device's clock is missing at {int(n - np.count_nonzero(np.isfinite(d)))} samples")
    step = np.diff(d)
    if np.any(step < 0):
        raise ValueError(f"the device's clock goes back at sample {int(np.argmax(step < 0)) + 1}")
    ts = float(sample_period_s)
    k = np.arange(n, dtype=float)
    lead = d - k * ts
    w = max(n // 10, 10)
    k0 = int(np.argmin(lead[:w]))
    k1 = n - w + int(np.argmin(lead[n - w :]))
    rate = 1.0 + (lead[k1] - lead[k0]) / ((k1 - k0) * ts) if k1 > k0 else 1.0
    offset = float(lead[k0] - (rate - 1.0) * k0 * ts)
    lag = d - (offset + k * ts * rate)  # how long after its tick each reading was taken
    switches = np.nonzero(np.diff(u) != 0)[0] + 1
    shift = float(np.median(lag[switches])) if switches.size else 0.0
    period = ts * rate
    grid = offset + shift + k * period
    keep = np.append(step > 0, True)  # the last reading of each instant
    d_kept, u_kept, y_kept = d[keep], u[keep], y[keep]
    u_grid = _held_means(d_kept, u_kept, np.append(grid, grid[-1] + period))
    # Akima's piecewise cubic: the output is smooth between readings, and where a late tick left a
    # gap of a few ms a straight line cuts the corner of a transient (on a synthetic record with
    # 3 % of the ticks 1-3 ms late it left 0.03 ms of the delay's bias; Akima's, 0.005 ms)
    y_grid = interpolate.Akima1DInterpolator(d_kept, y_kept)(np.clip(grid, d_kept[0], d_kept[-1]))
    return DeviceClockRecord(
        u=u_grid,
        y=y_grid,
        rate=float(rate),
        offset_s=offset,
        grid_shift_s=shift,
        lag_p50_s=float(np.percentile(lag, 50)),
        lag_p99_s=float(np.percentile(lag, 99)),
        lag_max_s=float(lag.max()),
        repeated=int(n - np.count_nonzero(keep)),
    )


# ----------------------------------------------------------------------------- fit measures


def fit_percent(y: np.ndarray, y_model: np.ndarray) -> float:
    """MATLAB `compare` NRMSE fit: 100·(1 - ‖y - ŷ‖/‖y - mean(y)‖), ŷ the simulated output."""
    y = np.asarray(y, dtype=float)
    y_model = np.asarray(y_model, dtype=float)
    spread = np.linalg.norm(y - y.mean())
    error = np.linalg.norm(y - y_model)
    if spread == 0.0:
        return 100.0 if error == 0.0 else -math.inf
    return float(100.0 * (1.0 - error / spread))


# ----------------------------------------------------------------------------- non-parametric


@dataclass(frozen=True, eq=False)
class FrequencyResponse:
    """Welch H1 estimate Pᵤᵧ/Pᵤᵤ with coherence; trust it only where the coherence is high."""

    frequency_hz: np.ndarray
    magnitude: np.ndarray
    magnitude_db: np.ndarray
    phase_deg: np.ndarray
    coherence: np.ndarray
    nperseg: int


def frequency_response(
    u: np.ndarray, y: np.ndarray, sample_period_s: float, nperseg: int | None = None
) -> FrequencyResponse:
    """Non-parametric frequency response from command u to output y (H1 estimator, Welch averaging)."""
    u = np.asarray(u, dtype=float)
    y = np.asarray(y, dtype=float)
    if u.shape != y.shape or u.ndim != 1:
        raise ValueError("u and y must be 1-D arrays of the same length")
    if nperseg is None:
        nperseg = int(min(u.size, max(256, 2 ** int(math.floor(math.log2(max(u.size // 8, 1)))))))
    nperseg = int(min(nperseg, u.size))
    fs = 1.0 / sample_period_s
    freq, p_uu = signal.welch(u, fs=fs, nperseg=nperseg)
    _, p_uy = signal.csd(u, y, fs=fs, nperseg=nperseg)
    _, p_yy = signal.welch(y, fs=fs, nperseg=nperseg)
    with np.errstate(divide="ignore", invalid="ignore"):
        h = p_uy / p_uu
        coherence = np.abs(p_uy) ** 2 / (p_uu * p_yy)
        magnitude = np.abs(h)
        magnitude_db = 20 * np.log10(magnitude)
    phase_deg = np.degrees(np.unwrap(np.angle(np.nan_to_num(h))))
    return FrequencyResponse(freq, magnitude, magnitude_db, phase_deg, np.nan_to_num(coherence), nperseg)


# ----------------------------------------------------------------------------- estimation


@dataclass(frozen=True)
class TfEstimate:
    """An estimated e^(-delay_s·s)·num(s)/den(s), descending powers, den monic.

    fit_percent is on the validation part (the model simulated over the whole record from
    rest, scored after the split); ci95 holds 95 % intervals for each parameter (names in
    parameter_names, e.g. "den[1]", "num[0]", "delay_s") and for dc_gain,
    natural_frequency_hz, damping_ratio and cutoff_hz (delta method).
    """

    num: tuple[float, ...]
    den: tuple[float, ...]
    delay_s: float
    fit_percent: float
    fit_percent_estimation: float
    dc_gain: float
    natural_frequency_hz: float | None
    damping_ratio: float | None
    cutoff_hz: float | None
    parameter_names: tuple[str, ...]
    parameters: tuple[float, ...]
    ci95: dict[str, tuple[float, float]]
    correlation: tuple[tuple[float, ...], ...]
    warnings: tuple[str, ...]
    sample_period_s: float
    n_poles: int
    n_zeros: int
    n_estimation: int
    n_validation: int
    offset_deg: float
    residual_rms_deg: float
    delay_fixed: bool

    def simulate(self, u: np.ndarray) -> np.ndarray:
        """The model's output for the held command u (offset-free, from rest)."""
        return simulate_tf(self.num, self.den, self.delay_s, u, self.sample_period_s)


class _Problem:
    """The estimation data and the model structure, shared by the fitting stages."""

    def __init__(self, u: np.ndarray, y: np.ndarray, ts: float, n_poles: int, n_zeros: int):
        self.u = u
        self.y = y
        self.ts = ts
        self.n = n_poles
        self.m = n_zeros

    def oe_cost(self, num: np.ndarray, den: np.ndarray, delay_s: float) -> float:
        if not _is_stable(den):
            return math.inf
        with np.errstate(all="ignore"):
            r = simulate_tf(num, den, delay_s, self.u, self.ts) - self.y
            cost = float(np.dot(r, r))
        return cost if math.isfinite(cost) else math.inf


def _power(k: int) -> np.ndarray:
    """The polynomial s^k, descending powers."""
    p = np.zeros(k + 1)
    p[0] = 1.0
    return p


def _is_stable(den: np.ndarray) -> bool:
    return bool(np.all(np.real(np.roots(den)) < 0))


def _stabilise(den: np.ndarray) -> np.ndarray:
    """Reflect right-half-plane poles (the usual SRIVC safeguard: the prefilter must be stable)."""
    roots = np.roots(den)
    if np.all(np.real(roots) < 0):
        return den
    roots = np.where(np.real(roots) >= 0, -np.abs(np.real(roots)) - 1e-6 + 1j * np.imag(roots), roots)
    return np.real(np.poly(roots)) * den[0]


def _arx_screen(problem: _Problem, delays: range) -> tuple[int, np.ndarray | None]:
    """Best whole-sample delay among `delays` by discrete ARX fits scored on their simulated output."""
    u, y, n = problem.u, problem.y, problem.n
    first_lag = 0 if problem.m >= problem.n else 1
    lags = np.arange(first_lag, n + 2)  # n+1 (or n+2) input taps cover a sub-sample delay
    start = max(delays) + lags[-1] + n
    if start >= y.size - 10:
        raise ValueError("the record is too short for the delay search")
    target = y[start:]
    rows = np.arange(start, y.size)
    y_cols = np.column_stack([-y[rows - i] for i in range(1, n + 1)])
    best: tuple[float, int, np.ndarray | None] = (math.inf, delays[0], None)
    for d in delays:
        u_cols = np.column_stack([u[rows - d - j] for j in lags])
        reg = np.hstack([y_cols, u_cols])
        theta, *_ = np.linalg.lstsq(reg, target, rcond=None)
        a = np.concatenate(([1.0], theta[:n]))
        if np.any(np.abs(np.roots(a)) >= 1.0):
            continue
        b = np.zeros(d + lags[-1] + 1)
        b[d + lags] = theta[n:]
        with np.errstate(all="ignore"):
            r = signal.lfilter(b, a, u) - y
            cost = float(np.dot(r, r))
        if math.isfinite(cost) and cost < best[0]:
            best = (cost, d, a)
    return best[1], best[2]


def _initial_den(arx_den: np.ndarray | None, n: int, ts: float) -> np.ndarray:
    """A stable continuous denominator from the ARX poles (s = ln z / Ts), or a neutral guess."""
    fallback = np.real(np.poly(np.full(n, -1.0 / (20.0 * ts))))
    if arx_den is None:
        return fallback
    z = np.roots(arx_den)
    if np.any(np.abs(z) >= 1.0) or np.any(np.abs(z) < 1e-6):
        return fallback
    s = np.log(z.astype(complex)) / ts
    # a negative real z has no real continuous counterpart: such a pole is at Nyquist anyway
    den = np.real(np.poly(s))
    if not np.all(np.isfinite(den)) or not _is_stable(den):
        return fallback
    return den


def _srivc(
    problem: _Problem, delay_s: float, den0: np.ndarray, iterations: int = 6
) -> tuple[np.ndarray, np.ndarray] | None:
    """SRIVC at a fixed delay: continuous num, den (monic), or None if it breaks down."""
    n, m, ts = problem.n, problem.m, problem.ts
    u, y = problem.u, problem.y
    den = den0
    num: np.ndarray | None = None
    previous = None
    for _ in range(iterations):
        # prefiltered derivatives p^i/A(p) of y (smooth: FOH) and of the delayed held u (exact ZOH)
        y_filter = HeldFilter(den, ts, 0.0, "foh")
        u_filter = HeldFilter(den, ts, delay_s, "zoh")
        y_f = [y_filter.apply(_power(i), y) for i in range(n + 1)]
        u_f = [u_filter.apply(_power(j), u) for j in range(m + 1)]
        if num is None:
            x_f = y_f  # first pass: least squares (the instruments are the regressors)
        else:
            # instruments: p^i/A of the model output B/A·u(t-τ), i.e. p^i·B/A² of the held input, exactly
            x_filter = HeldFilter(np.polymul(den, den), ts, delay_s, "zoh")
            x_f = [x_filter.apply(np.polymul(_power(i), num), u) for i in range(n)]
        regressors = np.column_stack([-y_f[i] for i in range(n - 1, -1, -1)] + [u_f[j] for j in range(m, -1, -1)])
        instruments = np.column_stack([-x_f[i] for i in range(n - 1, -1, -1)] + [u_f[j] for j in range(m, -1, -1)])
        lhs = instruments.T @ regressors
        rhs = instruments.T @ y_f[n]
        try:
            theta = np.linalg.solve(lhs, rhs)
        except np.linalg.LinAlgError:
            return None
        if not np.all(np.isfinite(theta)):
            return None
        den = _stabilise(np.concatenate(([1.0], theta[:n])))
        num = theta[n:]
        current = np.concatenate((den, num))
        # starting values only: the output-error stage polishes them
        if previous is not None and np.allclose(current, previous, rtol=1e-5, atol=0):
            break
        previous = current
    if num is None:  # no iteration ran
        return None
    return num, den


def _oe_refine(
    problem: _Problem, num0: np.ndarray, den0: np.ndarray, delay0_s: float, delay_bounds_s: tuple[float, float] | None
) -> tuple[np.ndarray, float, np.ndarray, np.ndarray]:
    """Output-error least squares; returns (θ, delay, residuals, Jacobian) at the optimum."""
    n, m, ts = problem.n, problem.m, problem.ts
    fit_delay = delay_bounds_s is not None
    u, y = problem.u, problem.y
    scale_y = max(float(np.std(y)), 1e-12)

    def unpack(x: np.ndarray) -> tuple[np.ndarray, np.ndarray, float]:
        den = np.concatenate(([1.0], x[:n]))
        num = x[n : n + m + 1]
        delay = float(x[-1]) if fit_delay else delay0_s
        return num, den, delay

    def residuals(x: np.ndarray) -> np.ndarray:
        num, den, delay = unpack(x)
        if not _is_stable(den):
            # an unstable candidate would overflow the simulation: a large constant is rejected
            return np.full(y.size, 1e3 * scale_y)
        with np.errstate(all="ignore"):
            r = simulate_tf(num, den, delay, u, ts) - y
        return np.nan_to_num(r, nan=1e3 * scale_y, posinf=1e3 * scale_y, neginf=-1e3 * scale_y)

    def jacobian(x: np.ndarray) -> np.ndarray:
        # every sensitivity is a transfer function of the delayed held input: exact, not differenced
        num, den, delay = unpack(x)
        cols = []
        over_a = HeldFilter(den, ts, delay, "zoh")
        over_a2 = HeldFilter(np.polymul(den, den), ts, delay, "zoh")
        for i in range(1, n + 1):  # ∂ŷ/∂a_i = -p^(n-i)·B/A² u(t-τ)
            cols.append(-over_a2.apply(np.polymul(_power(n - i), num), u))
        for j in range(m + 1):  # ∂ŷ/∂b_j = p^(m-j)/A u(t-τ)
            cols.append(over_a.apply(_power(m - j), u))
        if fit_delay:
            if m < n:  # ∂ŷ/∂τ = -p·B/A u(t-τ), proper when there are fewer zeros than poles
                cols.append(-over_a.apply(np.polymul([1.0, 0.0], num), u))
            else:
                h = ts * 1e-3
                up = simulate_tf(num, den, delay + h, u, ts)
                down = simulate_tf(num, den, max(delay - h, 0.0), u, ts)
                cols.append((up - down) / (delay + h - max(delay - h, 0.0)))
        return np.nan_to_num(np.column_stack(cols))

    x0 = np.concatenate((den0[1:], num0))
    lower = np.concatenate((np.zeros(n), np.full(m + 1, -np.inf)))
    upper = np.full(n + m + 1, np.inf)
    if delay_bounds_s is not None:  # fit_delay
        x0 = np.append(x0, np.clip(delay0_s, *delay_bounds_s))
        lower = np.append(lower, delay_bounds_s[0])
        upper = np.append(upper, delay_bounds_s[1])
    x0 = np.clip(x0, lower, upper)
    result = optimize.least_squares(
        residuals,
        x0,
        jac=jacobian,
        bounds=(lower, upper),
        method="trf",
        x_scale="jac",
        ftol=1e-12,
        xtol=1e-12,
        gtol=1e-12,
        max_nfev=200,
    )
    x = result.x
    delay = float(x[-1]) if fit_delay else delay0_s
    return x[: n + m + 1], delay, residuals(x), jacobian(x)


def _check_record(
    u: np.ndarray, y: np.ndarray, ts: float, estimation_fraction: float, n_poles: int, n_zeros: int
) -> None:
    if u.ndim != 1 or u.shape != y.shape:
        raise ValueError("u and y must be 1-D arrays of the same length")
    if not (np.all(np.isfinite(u)) and np.all(np.isfinite(y))):
        raise ValueError("u and y must be finite")
    if ts <= 0:
        raise ValueError(f"sample_period_s must be > 0, got {ts}")
    if not 0 < estimation_fraction <= 1:
        raise ValueError(f"estimation_fraction must be in (0, 1], got {estimation_fraction}")
    if n_poles < 1 or not 0 <= n_zeros <= n_poles:
        raise ValueError(f"need n_poles >= 1 and 0 <= n_zeros <= n_poles, got {n_poles}, {n_zeros}")


def _check_estimation_part(u0_est: np.ndarray, n_parameters: int, delay_s: float | None, delay_max_s: float) -> None:
    n_est = u0_est.size
    if n_est < 10 * n_parameters:
        raise ValueError(f"the estimation part has {n_est} samples: too few for {n_parameters} parameters")
    if np.ptp(u0_est) == 0:
        raise ValueError("the command is constant over the estimation part: nothing to identify")
    if delay_s is not None and delay_s < 0:
        raise ValueError(f"delay_s must be >= 0, got {delay_s}")
    if delay_max_s < 0:
        raise ValueError(f"delay_max_s must be >= 0, got {delay_max_s}")


def _check_starts(rest_deg: float | None, delay_start_s: float | None, delay_max_s: float) -> None:
    if rest_deg is not None and not math.isfinite(rest_deg):
        raise ValueError(f"rest_deg must be finite, got {rest_deg}")
    if delay_start_s is not None and not 0.0 <= delay_start_s <= delay_max_s:
        raise ValueError(f"delay_start_s must be within [0, {delay_max_s:g}] s, got {delay_start_s}")


def _delay_profile(
    search: _Problem, delay_s: float | None, delay_max_s: float
) -> list[tuple[float, float, tuple[np.ndarray, np.ndarray] | None]]:
    """Step 1: (delay, OE cost of the SRIVC model at that delay, (num, den)) over the delay grid."""
    ts, n_poles = search.ts, search.n
    if delay_s is None:
        # at coarse sampling the zero and the delay trade against each other and the cost has
        # minima between samples (at 100 Hz a 10 ms grid misses the paper's 7 ms): search on
        # a grid of at most 1 ms, sub-sample where needed, but no more than 101 points
        max_delay_samples = int(math.floor(delay_max_s / ts + WHOLE_SAMPLE_TOL))
        step = min(ts, _GRID_STEP_MAX_S)
        if delay_max_s / step > _GRID_POINTS_MAX - 1:
            step = delay_max_s / (_GRID_POINTS_MAX - 1)
        grid = [k * step for k in range(int(math.floor(delay_max_s / step + WHOLE_SAMPLE_TOL)) + 1)]
        _, arx_den = _arx_screen(search, range(max_delay_samples + 1))
    else:
        grid = [delay_s]
        d_fixed = split_delay(delay_s, ts)[0]
        _, arx_den = _arx_screen(search, range(d_fixed, d_fixed + 1))
    den_init = _initial_den(arx_den, n_poles, ts)
    profile = []
    for tau in grid:
        fit = _srivc(search, tau, den_init)
        cost = math.inf if fit is None else search.oe_cost(fit[0], fit[1], tau)
        profile.append((tau, cost, fit))
    return profile


def _refine_best(
    search: _Problem, problem: _Problem, profile: list, bounds: tuple[float, float] | None
) -> tuple[np.ndarray, float, np.ndarray, np.ndarray]:
    """Steps 2 and 3: output-error refinement of the profile's best local minima, then of the winner
    on the whole estimation part; (θ, delay, residuals, Jacobian)."""
    costs = np.array([p[1] for p in profile])
    if not np.any(np.isfinite(costs)):
        raise RuntimeError("no stable starting model was found; check that the command excites the output")
    # the cost over the delay is not convex (the zero trades against the delay): refine the
    # best few local minima of the profile and keep the best
    minima = [
        i
        for i in range(len(costs))
        if np.isfinite(costs[i])
        and (i == 0 or costs[i] <= costs[i - 1])
        and (i == len(costs) - 1 or costs[i] <= costs[i + 1])
    ]
    minima = sorted(minima, key=lambda i: costs[i])[:_REFINED_MINIMA]
    best = None
    for i in minima:
        tau, _, (num_i, den_i) = profile[i]
        theta_i, delay_i, resid_i, jac_i = _oe_refine(search, num_i, den_i, tau, bounds)
        cost_i = float(np.dot(resid_i, resid_i))
        if best is None or cost_i < best[0]:
            best = (cost_i, theta_i, delay_i, resid_i, jac_i)
    if best is None:
        raise RuntimeError(
            "no local minimum of the delay profile could be refined; check that the command excites the output"
        )
    _, theta, delay, resid, jac = best
    if search is not problem:
        n_poles = problem.n
        theta, delay, resid, jac = _oe_refine(
            problem, theta[n_poles:], np.concatenate(([1.0], theta[:n_poles])), delay, bounds
        )
    return theta, delay, resid, jac


@dataclass(frozen=True, eq=False)
class _Uncertainty:
    """The parameters' covariance from the Jacobian at the optimum, their 95 % intervals and correlation."""

    names: list[str]
    values: np.ndarray
    cov: np.ndarray
    t95: float
    ci95: dict[str, tuple[float, float]]
    corr: np.ndarray


def parameter_covariance(jacobian: np.ndarray, residual: np.ndarray, dof: int) -> np.ndarray:
    """σ²(JᵀJ)⁻¹ of an output-error fit with white residuals, σ² = |residual|²/dof."""
    sigma2 = float(np.dot(residual, residual)) / dof
    # the columns differ by many orders of magnitude (∂/∂τ vs ∂/∂num[1]): invert JᵀJ with unit columns
    col_norms = np.linalg.norm(jacobian, axis=0)
    col_norms[col_norms == 0] = 1.0
    unit = jacobian / col_norms
    return sigma2 * np.linalg.pinv(unit.T @ unit) / np.outer(col_norms, col_norms)


def _uncertainty(names: list[str], values: np.ndarray, resid: np.ndarray, jac: np.ndarray, n_est: int) -> _Uncertainty:
    dof = max(n_est - len(values), 1)
    cov = parameter_covariance(jac, resid, dof)
    std = np.sqrt(np.clip(np.diag(cov), 0.0, None))
    from scipy import stats  # only here: scipy.stats is slow to import

    t95 = float(stats.t.ppf(0.975, dof))
    ci95 = {name: (float(v - t95 * s), float(v + t95 * s)) for name, v, s in zip(names, values, std)}
    with np.errstate(invalid="ignore", divide="ignore"):
        corr = cov / np.outer(std, std)
    # a near-singular covariance can give |r| past 1 (up to inf where a variance rounds to 0): a correlation is
    # within [-1, 1], so such a pair is as correlated as it can be, never +1.8e308
    return _Uncertainty(names, values, cov, t95, ci95, np.clip(np.nan_to_num(corr), -1.0, 1.0))


def _correlation_warnings(names: list[str], corr: np.ndarray, n_poles: int, n_zeros: int) -> list[str]:
    warnings = []
    for i in range(len(names)):
        for j in range(i + 1, len(names)):
            if abs(corr[i, j]) > HIGH_CORRELATION:
                pair = {names[i], names[j]}
                if "delay_s" in pair:
                    advice = "sample faster (>= 1 kHz) or fix the delay from the step test"
                elif pair == {f"den[{n_poles}]", f"num[{n_zeros}]"}:
                    advice = "their ratio, the DC gain, is the well-determined quantity (see its interval)"
                else:
                    advice = "excite the dynamics more (a shorter shift period) or fit fewer parameters"
                warnings.append(
                    f"parameters {names[i]} and {names[j]} are strongly correlated ({corr[i, j]:+.3f}): "
                    f"the data fix a combination of them better than either; {advice}"
                )
    return warnings


def _model_properties(vector: np.ndarray, n_poles: int, n_zeros: int) -> dict[str, float | None]:
    den_v = np.concatenate(([1.0], vector[:n_poles]))
    num_v = vector[n_poles : n_poles + n_zeros + 1]
    wn_hz, zeta = natural_frequency_and_damping(den_v)
    return {
        "dc_gain": dc_gain(num_v, den_v),
        "natural_frequency_hz": wn_hz,
        "damping_ratio": zeta,
        "cutoff_hz": cutoff_hz(num_v, den_v),
    }


def _properties_with_intervals(unc: _Uncertainty, n_poles: int, n_zeros: int) -> dict[str, float | None]:
    """DC gain, ω_n, ζ and cut-off of the estimate; their 95 % intervals (delta method) go into unc.ci95."""
    values = unc.values
    props = _model_properties(values, n_poles, n_zeros)
    for key, value in props.items():
        if value is None or not math.isfinite(value):
            continue
        grad = np.zeros(len(values))
        for k in range(n_poles + n_zeros + 1):
            h = 1e-6 * max(abs(values[k]), 1e-6)
            bumped = values.copy()
            bumped[k] += h
            other = _model_properties(bumped, n_poles, n_zeros)[key]
            grad[k] = 0.0 if other is None else (other - value) / h
        s = math.sqrt(max(float(grad @ unc.cov @ grad), 0.0))
        unc.ci95[key] = (value - unc.t95 * s, value + unc.t95 * s)
    return props


def estimate_tf(
    u: np.ndarray,
    y: np.ndarray,
    sample_period_s: float,
    *,
    n_poles: int = 2,
    n_zeros: int = 1,
    estimation_fraction: float = 0.5,
    delay_max_s: float = 0.05,
    delay_s: float | None = None,
    rest_deg: float | None = None,
    delay_start_s: float | None = None,
) -> TfEstimate:
    """Estimate e^(-τs)·num/den from the held command u (deg) and the output y (deg).

    The first estimation_fraction of the record is fitted, the rest validates. The delay is
    searched over [0, delay_max_s] unless delay_s fixes it (e.g. from the step test), or
    delay_start_s skips the search: the fit starts there and refines the delay within the
    same bounds (quick, when a nearby delay is known, as for the candidate structures).
    rest_deg is where the output stood before the record (the reference removed from u and
    y), by default y[0]; a mean over samples at rest is better: one noisy sample offsets every
    output, and a model with a slow pole-zero pair then fits that offset (decision 0011).
    """
    u = np.asarray(u, dtype=float)
    y = np.asarray(y, dtype=float)
    _check_record(u, y, sample_period_s, estimation_fraction, n_poles, n_zeros)
    _check_starts(rest_deg, delay_start_s, delay_max_s)
    ts = sample_period_s
    offset = float(y[0]) if rest_deg is None else float(rest_deg)
    u0 = u - offset
    y0 = y - offset
    n_est = int(round(estimation_fraction * u.size))
    _check_estimation_part(u0[:n_est], n_poles + n_zeros + 1 + (delay_s is None), delay_s, delay_max_s)
    problem = _Problem(u0[:n_est], y0[:n_est], ts, n_poles, n_zeros)
    # The grid stage only has to find the right basin, so a bounded window of the record does.
    search = (
        problem
        if n_est <= _SEARCH_SAMPLES
        else _Problem(u0[:_SEARCH_SAMPLES], y0[:_SEARCH_SAMPLES], ts, n_poles, n_zeros)
    )
    profile = _delay_profile(search, delay_start_s if delay_s is None else delay_s, delay_max_s)
    bounds = None if delay_s is not None else (0.0, delay_max_s)
    theta, delay, resid, jac = _refine_best(search, problem, profile, bounds)
    den, num = np.concatenate(([1.0], theta[:n_poles])), theta[n_poles:]

    names = [f"den[{i}]" for i in range(1, n_poles + 1)] + [f"num[{j}]" for j in range(n_zeros + 1)]
    values = list(theta) + ([delay] if delay_s is None else [])
    names += ["delay_s"] if delay_s is None else []
    unc = _uncertainty(names, np.array(values), resid, jac, n_est)
    warnings = _correlation_warnings(names, unc.corr, n_poles, n_zeros)
    props = _properties_with_intervals(unc, n_poles, n_zeros)
    fit_est, fit_val, rms = _validation(y0, simulate_tf(num, den, delay, u0, ts), n_est, warnings)
    if delay_s is None and delay >= delay_max_s - 0.5 * ts:
        warnings.append(
            f"the delay {delay * 1e3:.2f} ms is at the search limit {delay_max_s * 1e3:.1f} ms: raise delay_max_s"
        )
    warnings += _model_warnings(den, fit_val)
    return TfEstimate(
        num=tuple(float(v) for v in num),
        den=tuple(float(v) for v in den),
        delay_s=float(delay),
        fit_percent=fit_val,
        fit_percent_estimation=fit_est,
        dc_gain=float(cast(float, props["dc_gain"])),  # a DC gain always exists, unlike ω_n and ζ
        natural_frequency_hz=props["natural_frequency_hz"],
        damping_ratio=props["damping_ratio"],
        cutoff_hz=props["cutoff_hz"],
        parameter_names=tuple(names),
        parameters=tuple(float(v) for v in unc.values),
        ci95=unc.ci95,
        correlation=tuple(tuple(float(c) for c in row) for row in unc.corr),
        warnings=tuple(warnings),
        sample_period_s=ts,
        n_poles=n_poles,
        n_zeros=n_zeros,
        n_estimation=n_est,
        n_validation=u.size - n_est,
        offset_deg=offset,
        residual_rms_deg=rms,
        delay_fixed=delay_s is not None,
    )


def _model_warnings(den: np.ndarray, fit_val: float) -> list[str]:
    warnings = []
    if not _is_stable(den):
        warnings.append("the estimated model is not stable")
    if fit_val < 50.0:
        warnings.append(f"the validation fit is only {fit_val:.1f} %: the model explains the data poorly")
    return warnings


def _validation(y0: np.ndarray, y_model: np.ndarray, n_est: int, warnings: list[str]) -> tuple[float, float, float]:
    """Fit on the estimation part, fit and residual RMS on the validation part (the whole record if none)."""
    fit_est = fit_percent(y0[:n_est], y_model[:n_est])
    if n_est < y0.size:
        fit_val = fit_percent(y0[n_est:], y_model[n_est:])
        rms = float(np.sqrt(np.mean((y0[n_est:] - y_model[n_est:]) ** 2)))
    else:
        fit_val = fit_est
        rms = float(np.sqrt(np.mean((y0 - y_model) ** 2)))
        warnings.append("no validation part (estimation_fraction = 1): fit_percent is the estimation fit")
    return fit_est, fit_val, rms
