"""Back-driving force in free space (paper V.B, Fig. 7): its size, and what it is made of.

The force is the configured force-sensor axis at the link tip, in free-space samples (the
caller passes a mask that leaves contacts out). Max, rms and 95th percentile of |F| are
taken on the force smoothed as below (away from the mask's edges): the sensor's white
noise would otherwise set the maximum (+4σ over a minute of samples, 0.04 N on the paper's
sensor, a tenth of the 0.4 N being measured); the raw maximum is reported beside it. A
regression F = f_c·sign(v) + b·v + m·a separates Coulomb friction, viscous damping and the
apparent mass at the tip (the link inertia J/r² if nothing else is moved).

v and a come from the link angle, which is quantised to encoder counts: differentiating it
directly would give mostly noise, so v and a are Savitzky-Golay derivatives, and the force
is smoothed by the same filter so that both sides of the regression see the same kernel.
The acceleration is the weak regressor: slow hand motion accelerates little, and noise in a
regressor biases its coefficient toward zero (errors in variables: the mass comes out low
by the fraction of var(a) that is noise). So the regression's window is chosen on its own:
the shortest of 1, 2, 4 or 8 times the statistics' window in which the quantisation noise
of a (taken at twice its white-noise value, since at low speed the count error is a slow
sawtooth rather than white) is under 15 % of the std of a, which keeps the bias under 2.5 %.

Near a velocity reversal the friction is in stick (anywhere in [-f_c, f_c]) and the smoothed
signals mix both sides of the reversal, so those samples are left out of the regression:
samples slower than a noise floor and samples within half a smoothing window of a reversal.
"""

from __future__ import annotations

import math
from dataclasses import dataclass, field

import numpy as np
from scipy import signal


@dataclass(frozen=True)
class BackdriveAnalysis:
    """Free-space back-driving force at the tip and its friction/inertia decomposition.

    ci95 holds 95 % intervals of the three regression coefficients, computed with an
    effective sample count of one per smoothing window (the smoothed residuals are correlated).
    """

    force_max_n: float
    force_rms_n: float
    force_p95_n: float
    force_max_raw_n: float
    coulomb_friction_n: float | None
    viscous_damping_n_s_per_m: float | None
    apparent_mass_kg: float | None
    ci95: dict[str, tuple[float, float]]
    r_squared: float | None
    n_samples: int
    n_regression_samples: int
    min_speed_m_per_s: float
    smoothing_window_s: float
    regression_window_s: float
    speed_max_m_per_s: float
    warnings: tuple[str, ...]


def tip_kinematics(
    t_s: np.ndarray, link_deg: np.ndarray, link_radius_m: float, *, smoothing_window_s: float = 0.05, polyorder: int = 3
) -> tuple[np.ndarray, np.ndarray, int]:
    """Tip velocity (m/s) and acceleration (m/s²) from the link angle by Savitzky-Golay; and the window in samples."""
    t = np.asarray(t_s, dtype=float)
    dt = float(np.median(np.diff(t)))
    window = _window_samples(smoothing_window_s, dt, polyorder)
    arc_m = np.radians(np.asarray(link_deg, dtype=float)) * link_radius_m
    v = signal.savgol_filter(arc_m, window, polyorder, deriv=1, delta=dt, mode="interp")
    a = signal.savgol_filter(arc_m, window, polyorder, deriv=2, delta=dt, mode="interp")
    return v, a, window


def _window_samples(window_s: float, dt: float, polyorder: int) -> int:
    window = int(round(window_s / dt))
    window += 1 - window % 2  # odd
    return max(window, polyorder + 2 + (polyorder % 2))


def backdrive_analysis(
    t_s: np.ndarray,
    link_deg: np.ndarray,
    force_n: np.ndarray,
    link_radius_m: float,
    *,
    free_space: np.ndarray | None = None,
    resolution_deg: float | None = None,
    smoothing_window_s: float = 0.05,
    polyorder: int = 3,
    min_speed_m_per_s: float | None = None,
    regression_window_s: float | None = None,
) -> BackdriveAnalysis:
    """Back-driving force statistics and the friction/inertia regression.

    free_space is a boolean mask of the samples to use (all if None). min_speed_m_per_s
    defaults to 5 mm/s, or five times the velocity noise that one encoder count
    (resolution_deg) leaves after the regression's smoothing, whichever is larger.
    regression_window_s defaults to the choice described in the module docstring (the
    statistics' window when resolution_deg is not given).
    """
    t = np.asarray(t_s, dtype=float)
    link = np.asarray(link_deg, dtype=float)
    force = np.asarray(force_n, dtype=float)
    mask, dt = _checked_mask(t, link, force, link_radius_m, free_space)
    warnings: list[str] = []
    v, a, window = tip_kinematics(t, link, link_radius_m, smoothing_window_s=smoothing_window_s, polyorder=polyorder)
    stats_window, speed_max = window, float(np.max(np.abs(v[mask])))
    force_smooth, clear, magnitude = _force_magnitude(force, mask, window, polyorder, warnings)
    count_m = math.radians(resolution_deg) * link_radius_m if resolution_deg is not None else None
    if regression_window_s is None:
        v, a, window = _regression_kinematics(
            t, link, link_radius_m, clear, count_m, smoothing_window_s, polyorder, (v, a, window)
        )
    elif _window_samples(regression_window_s, dt, polyorder) != window:
        v, a, window = tip_kinematics(
            t, link, link_radius_m, smoothing_window_s=regression_window_s, polyorder=polyorder
        )
    force_fit, clear = (force_smooth, clear) if window == stats_window else _resmoothed(force, mask, window, polyorder)
    if min_speed_m_per_s is None:
        min_speed_m_per_s = _speed_floor(window, polyorder, dt, count_m)
    use = clear & (np.abs(v) >= min_speed_m_per_s) & ~_near_reversals(v, window)
    fit = _friction_regression(v, a, force_fit, use, window, min_speed_m_per_s, warnings)
    raw_max = float(np.max(np.abs(force[mask])))
    n_regression = int(np.count_nonzero(use))
    smoothing_s, regression_s = stats_window * dt, window * dt
    return _analysis(
        magnitude, raw_max, fit, mask, n_regression, min_speed_m_per_s, smoothing_s, regression_s, speed_max, warnings
    )


def _analysis(
    magnitude: np.ndarray,
    raw_max_n: float,
    fit: _FrictionFit,
    mask: np.ndarray,
    n_regression: int,
    min_speed_m_per_s: float,
    smoothing_window_s: float,
    regression_window_s: float,
    speed_max_m_per_s: float,
    warnings: list[str],
) -> BackdriveAnalysis:
    """The result from the smoothed |F| over free space, the friction fit and what they were taken over."""
    return BackdriveAnalysis(
        force_max_n=float(np.max(magnitude)),
        force_rms_n=float(np.sqrt(np.mean(magnitude**2))),
        force_p95_n=float(np.percentile(magnitude, 95)),
        force_max_raw_n=raw_max_n,
        coulomb_friction_n=fit.fc,
        viscous_damping_n_s_per_m=fit.b,
        apparent_mass_kg=fit.m,
        ci95=fit.ci95,
        r_squared=fit.r2,
        n_samples=int(np.count_nonzero(mask)),
        n_regression_samples=n_regression,
        min_speed_m_per_s=float(min_speed_m_per_s),
        smoothing_window_s=smoothing_window_s,
        regression_window_s=regression_window_s,
        speed_max_m_per_s=speed_max_m_per_s,
        warnings=tuple(warnings),
    )


def _checked_mask(
    t: np.ndarray, link: np.ndarray, force: np.ndarray, link_radius_m: float, free_space: np.ndarray | None
) -> tuple[np.ndarray, float]:
    """The free-space mask and the sample period, after checking the inputs."""
    if not (t.shape == link.shape == force.shape) or t.ndim != 1:
        raise ValueError("t_s, link_deg and force_n must be 1-D arrays of the same length")
    if link_radius_m <= 0:
        raise ValueError(f"link_radius_m must be > 0, got {link_radius_m}")
    mask = np.ones(t.size, dtype=bool) if free_space is None else np.asarray(free_space, dtype=bool)
    if mask.shape != t.shape:
        raise ValueError("free_space must have the shape of t_s")
    if not np.any(mask):
        raise ValueError("no free-space samples")
    if t.size < 10:
        raise ValueError("too few samples")
    dt = float(np.median(np.diff(t)))
    if np.any(np.diff(t) <= 0) or np.max(np.abs(np.diff(t) - dt)) > 0.01 * dt:
        raise ValueError("t_s must be uniformly sampled")
    return mask, dt


def _force_magnitude(
    force: np.ndarray, mask: np.ndarray, window: int, polyorder: int, warnings: list[str]
) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """The smoothed force, the samples clear of the mask's edges, and |F| there for the statistics."""
    force_smooth = signal.savgol_filter(force, window, polyorder, mode="interp")
    clear = _clear_of_edges(mask, window)
    if np.count_nonzero(clear) >= window:
        return force_smooth, clear, np.abs(force_smooth[clear])
    warnings.append("the free-space segments are shorter than the smoothing window: statistics of the raw force")
    return force_smooth, mask, np.abs(force[mask])


def _resmoothed(force: np.ndarray, mask: np.ndarray, window: int, polyorder: int) -> tuple[np.ndarray, np.ndarray]:
    """The force smoothed by the regression's own window, and the samples clear of the mask's edges by it."""
    force_fit = signal.savgol_filter(force, window, polyorder, mode="interp")
    regression_clear = _clear_of_edges(mask, window)
    return force_fit, regression_clear if np.count_nonzero(regression_clear) >= window else mask


def _speed_floor(window: int, polyorder: int, dt: float, count_m: float | None) -> float:
    """5 mm/s, or five times the velocity noise one encoder count leaves through the derivative kernel."""
    floor = 0.005
    if count_m is not None:
        kernel = signal.savgol_coeffs(window, polyorder, deriv=1, delta=dt)
        # quantisation noise: uniform over one count, std count/√12, through the derivative kernel
        floor = max(floor, 5.0 * count_m / math.sqrt(12.0) * float(np.linalg.norm(kernel)))
    return floor


def _near_reversals(v: np.ndarray, window: int) -> np.ndarray:
    """Samples within half a window of a velocity reversal (friction in stick), and the filter's edges."""
    half = window // 2
    reversal = np.nonzero(np.diff(np.sign(v)) != 0)[0]
    near = np.zeros(v.size, dtype=bool)
    for i in reversal:
        near[max(0, i - half) : i + half + 2] = True
    # the filter's edges are extrapolated, not smoothed
    near[:half] = True
    near[-half:] = True
    return near


@dataclass(frozen=True)
class _FrictionFit:
    fc: float | None = None
    b: float | None = None
    m: float | None = None
    r2: float | None = None
    ci95: dict[str, tuple[float, float]] = field(default_factory=dict)


def _friction_regression(
    v: np.ndarray,
    a: np.ndarray,
    force_fit: np.ndarray,
    use: np.ndarray,
    window: int,
    min_speed_m_per_s: float,
    warnings: list[str],
) -> _FrictionFit:
    """F = f_c·sign(v) + b·v + m·a by least squares on the `use` samples, with 95 % intervals."""
    n_use = int(np.count_nonzero(use))
    if not _enough_to_regress(n_use, window, min_speed_m_per_s, warnings):
        return _FrictionFit()
    regressors = np.column_stack((np.sign(v[use]), v[use], a[use]))
    target = force_fit[use]
    theta, *_ = np.linalg.lstsq(regressors, target, rcond=None)
    residual = target - regressors @ theta
    spread = float(np.sum((target - target.mean()) ** 2))
    accel = a[use]
    rss = float(residual @ residual)
    xtx = regressors.T @ regressors
    return _friction_fit(theta, rss, spread, xtx, n_use, window, float(np.ptp(accel)), float(np.std(accel)), warnings)


_N_COEFFICIENTS = 3  # f_c, b, m


def _enough_to_regress(n_use: int, window: int, min_speed_m_per_s: float, warnings: list[str]) -> bool:
    if n_use >= 10 * window and n_use > _N_COEFFICIENTS:
        return True
    warnings.append(
        f"only {n_use} samples move faster than {min_speed_m_per_s * 1e3:.1f} mm/s away from reversals: "
        f"no friction regression"
    )
    return False


def _friction_fit(
    theta: np.ndarray,
    rss: float,
    spread: float,
    xtx: np.ndarray,
    n_use: int,
    window: int,
    accel_range: float,
    accel_std: float,
    warnings: list[str],
) -> _FrictionFit:
    """The fit from the least-squares solution θ, its residual sum of squares, the target's spread about its
    mean and XᵀX: R², the 95 % intervals (the samples of one smoothing window count as one), the warnings."""
    r2 = 1.0 - rss / spread if spread > 0 else None
    n_effective = max(n_use / window, _N_COEFFICIENTS + 1.0)
    sigma2 = rss / max(n_use - _N_COEFFICIENTS, 1)
    cov = sigma2 * np.linalg.pinv(xtx) * (n_use / n_effective)
    from scipy import stats  # only here: scipy.stats is slow to import

    t95 = float(stats.t.ppf(0.975, n_effective - _N_COEFFICIENTS))
    ci95 = {}
    names = ("coulomb_friction_n", "viscous_damping_n_s_per_m", "apparent_mass_kg")
    for name, value, var in zip(names, theta, np.diag(cov)):
        half_width = t95 * math.sqrt(max(float(var), 0.0))
        ci95[name] = (float(value - half_width), float(value + half_width))
    fc, b, m = (float(x) for x in theta)
    if fc < 0:
        warnings.append(
            f"the Coulomb term came out negative ({fc:.3f} N): the force sign or the angle sign is probably reversed"
        )
    if accel_range == 0 or accel_std * abs(m) < 0.1 * math.sqrt(sigma2):
        warnings.append("the motion hardly accelerates: the apparent mass is poorly determined")
    return _FrictionFit(fc, b, m, r2, ci95)


def _clear_of_edges(mask: np.ndarray, window: int) -> np.ndarray:
    """The mask less half a window at its edges: the smoothing reaches that far (into a contact)."""
    half = window // 2
    outside = np.convolve((~mask).astype(float), np.ones(2 * half + 1), mode="same") > 0
    return mask & ~outside


def _regression_kinematics(
    t: np.ndarray,
    link_deg: np.ndarray,
    link_radius_m: float,
    use: np.ndarray,
    count_m: float | None,
    base_s: float,
    polyorder: int,
    base: tuple[np.ndarray, np.ndarray, int],
) -> tuple[np.ndarray, np.ndarray, int]:
    """v, a and window of the shortest window (1, 2, 4, 8 × base_s) in which a's quantisation noise is
    < 15 % of its std; `base` is tip_kinematics at base_s, already computed."""
    if count_m is None or not np.any(use):
        return base
    dt = float(np.median(np.diff(t)))
    chosen = base
    for factor in (1, 2, 4, 8):
        if factor > 1:
            if _window_samples(base_s * factor, dt, polyorder) >= t.size:
                break  # the record is too short for this window: keep the last that fits
            chosen = tip_kinematics(t, link_deg, link_radius_m, smoothing_window_s=base_s * factor, polyorder=polyorder)
        _, a, window = chosen
        kernel = signal.savgol_coeffs(window, polyorder, deriv=2, delta=dt)
        noise = 2.0 * count_m / math.sqrt(12.0) * float(np.linalg.norm(kernel))
        if noise <= 0.15 * float(np.std(a[use])):
            break
    return chosen


# ---- the same analysis a block at a time (issue 14: a 60-minute run in bounded memory) ----------------------

# rows a block-wise analysis takes at a time (each block read with an overlap on both sides)
BLOCK_ROWS = 1 << 16


def _block_spans(n: int, block_rows: int, overlap: int):
    """(a, b, lo, hi) per block: rows a..b are its own, lo..hi what it reads (overlap either side, within 0..n)."""
    for a in range(0, n, block_rows):
        b = min(a + block_rows, n)
        yield a, b, max(a - overlap, 0), min(b + overlap, n)


def _clear_in_blocks(mask: np.ndarray, window: int, block_rows: int) -> np.ndarray:
    """`_clear_of_edges(mask, window)`, computed a block at a time (the float convolution of a whole run is big)."""
    half = window // 2
    clear = np.empty(mask.size, dtype=bool)
    for a, b, lo, hi in _block_spans(mask.size, block_rows, half + 1):
        outside = np.convolve((~mask[lo:hi]).astype(float), np.ones(2 * half + 1), mode="same") > 0
        clear[a:b] = (mask[lo:hi] & ~outside)[a - lo : b - lo]
    return clear


def _sample_period(t_s, n: int, block_rows: int, *, check: bool = True) -> float:
    """median(diff(t)), t read a block at a time (only its steps are held whole); with check, as `_checked_mask`
    refuses it, a record whose steps are not all positive and within 1 % of that."""
    steps = np.empty(max(n - 1, 0))
    last = None
    for a in range(0, n, block_rows):
        block = np.asarray(t_s[a : min(a + block_rows, n)], dtype=float)
        joined = block if last is None else np.concatenate(([last], block))
        steps[max(a - 1, 0) : a - 1 + block.size] = np.diff(joined)
        last = block[-1]
    # the whole record's own median, partitioned in place (the checks below do not care about order)
    dt = float(np.median(steps, overwrite_input=True))
    if check and (np.any(steps <= 0) or np.max(np.abs(steps - dt)) > 0.01 * dt):
        raise ValueError("t_s must be uniformly sampled")
    return dt


@dataclass
class _Moments:
    """Count, mean and sum of squared deviations of values met a block at a time (Chan et al.'s merge), and extremes."""

    n: int = 0
    mean: float = 0.0
    m2: float = 0.0
    lo: float = math.inf
    hi: float = -math.inf

    def add(self, x: np.ndarray) -> None:
        if x.size == 0:
            return
        n_b, mean_b = x.size, float(np.mean(x))
        m2_b = float(np.sum((x - mean_b) ** 2))
        total = self.n + n_b
        delta = mean_b - self.mean
        self.mean += delta * n_b / total
        self.m2 += m2_b + delta * delta * self.n * n_b / total
        self.n = total
        self.lo, self.hi = min(self.lo, float(np.min(x))), max(self.hi, float(np.max(x)))

    @property
    def std(self) -> float:
        return math.sqrt(self.m2 / self.n) if self.n else math.nan


def backdrive_analysis_in_blocks(
    t_s,
    link_deg,
    force_n,
    link_radius_m: float,
    *,
    free_space: np.ndarray | None = None,
    resolution_deg: float | None = None,
    smoothing_window_s: float = 0.05,
    polyorder: int = 3,
    min_speed_m_per_s: float | None = None,
    regression_window_s: float | None = None,
    block_rows: int | None = None,
) -> BackdriveAnalysis:
    """`backdrive_analysis` of a long record, reading link_deg and force_n block_rows rows at a time.

    t_s, link_deg and force_n are anything sliced by rows (arrays, or the reader's file-backed
    columns). Held whole: t while the sample period is found, the free-space mask and the
    smoothed |F| the statistics are taken on. Every filter is the whole record's: a block is
    filtered with an overlap of the longest window on both sides and keeps its own rows, which
    are then exactly those of the whole filter (the Savitzky-Golay filter is local, and the
    record's own ends fall in its first and last blocks). So the force statistics, the windows,
    the counts and the peak speed equal `backdrive_analysis`'s exactly; the regression is solved
    from the QR factors of its blocks, and std(a) merged over blocks, which agree with the whole
    record's least squares to rounding (1e-9 relative, tests/analysis/test_backdrive.py).
    """
    n = len(t_s)
    if not (len(link_deg) == n == len(force_n)):
        raise ValueError("t_s, link_deg and force_n must be 1-D arrays of the same length")
    block_rows = max(int(block_rows or BLOCK_ROWS), 1)  # the module's, when called: a test may set it smaller
    if link_radius_m <= 0:
        raise ValueError(f"link_radius_m must be > 0, got {link_radius_m}")
    mask = np.ones(n, dtype=bool) if free_space is None else np.asarray(free_space, dtype=bool)
    if mask.shape != (n,):
        raise ValueError("free_space must have the shape of t_s")
    if not np.any(mask):
        raise ValueError("no free-space samples")
    if n < 10:
        raise ValueError("too few samples")
    dt = _sample_period(t_s, n, block_rows)
    warnings: list[str] = []
    count_m = math.radians(resolution_deg) * link_radius_m if resolution_deg is not None else None
    stats_window = _window_samples(smoothing_window_s, dt, polyorder)
    longest = max(stats_window, _window_samples(smoothing_window_s * 8, dt, polyorder))
    if regression_window_s is not None:
        longest = max(longest, _window_samples(regression_window_s, dt, polyorder))
    overlap = longest + 4  # a filter's rows near a block's edge, and a reversal half a window away, are exact
    if n < longest + 2 * overlap:
        block_rows = n  # a record this short is one block: the whole analysis on it

    def rows(column, lo: int, hi: int) -> np.ndarray:
        return np.asarray(column[lo:hi], dtype=float)

    def kinematics(link: np.ndarray, window: int, deriv: int) -> np.ndarray:
        arc_m = np.radians(link) * link_radius_m
        return signal.savgol_filter(arc_m, window, polyorder, deriv=deriv, delta=dt, mode="interp")

    def smooth(force: np.ndarray, window: int) -> np.ndarray:
        return signal.savgol_filter(force, window, polyorder, mode="interp")

    # pass 1: the statistics' window: peak speed, |F| smoothed (or raw, if too little is clear), raw max
    stats_clear = _clear_in_blocks(mask, stats_window, block_rows)
    enough_clear = np.count_nonzero(stats_clear) >= stats_window
    if not enough_clear:
        warnings.append("the free-space segments are shorter than the smoothing window: statistics of the raw force")
        stats_clear = mask
    magnitude = np.empty(int(np.count_nonzero(stats_clear)))
    filled, speed_max, raw_max = 0, -math.inf, -math.inf
    for a, b, lo, hi in _block_spans(n, block_rows, overlap):
        own = slice(a - lo, b - lo)
        link, force = rows(link_deg, lo, hi), rows(force_n, lo, hi)
        v = kinematics(link, stats_window, 1)[own]
        m = mask[a:b]
        if np.any(m):
            speed_max = max(speed_max, float(np.max(np.abs(v[m]))))
            raw_max = max(raw_max, float(np.max(np.abs(force[own][m]))))
        c = stats_clear[a:b]
        picked = np.abs((smooth(force, stats_window)[own] if enough_clear else force[own])[c])
        magnitude[filled : filled + picked.size] = picked
        filled += picked.size

    # pass 2..: the regression's window, as `_regression_kinematics` chooses it (std of a on the clear samples)
    def accel_moments(window: int) -> _Moments:
        moments = _Moments()
        for a, b, lo, hi in _block_spans(n, block_rows, overlap):
            moments.add(kinematics(rows(link_deg, lo, hi), window, 2)[a - lo : b - lo][stats_clear[a:b]])
        return moments

    if regression_window_s is not None:
        window = _window_samples(regression_window_s, dt, polyorder)
    else:
        window = stats_window
        if count_m is not None and np.any(stats_clear):
            for factor in (1, 2, 4, 8):
                candidate = _window_samples(smoothing_window_s * factor, dt, polyorder)
                if factor > 1 and candidate >= n:
                    break  # the record is too short for this window: keep the last that fits
                window = candidate
                kernel = signal.savgol_coeffs(window, polyorder, deriv=2, delta=dt)
                noise = 2.0 * count_m / math.sqrt(12.0) * float(np.linalg.norm(kernel))
                if noise <= 0.15 * accel_moments(window).std:
                    break
    if window == stats_window:
        fit_clear = stats_clear
    else:
        fit_clear = _clear_in_blocks(mask, window, block_rows)
        if np.count_nonzero(fit_clear) < window:
            fit_clear = mask
    if min_speed_m_per_s is None:
        min_speed_m_per_s = _speed_floor(window, polyorder, dt, count_m)

    # the last pass: the regression's normal form, accumulated as the R factor of [sign v, v, a | F]
    half = window // 2
    r_factor = np.zeros((0, 4))
    target, accel = _Moments(), _Moments()
    for a, b, lo, hi in _block_spans(n, block_rows, overlap):
        own = slice(a - lo, b - lo)
        link = rows(link_deg, lo, hi)
        v_ext = kinematics(link, window, 1)
        # `_near_reversals` of the whole record, for this block's rows: a reversal marks half a window either
        # side (also across the block's edges, which the overlap covers), and the record's own ends are edges
        near = np.zeros(v_ext.size, dtype=bool)
        for i in np.nonzero(np.diff(np.sign(v_ext)) != 0)[0]:
            near[max(0, i - half) : i + half + 2] = True
        if lo == 0:
            near[:half] = True
        if hi == n:
            near[-half:] = True
        v = v_ext[own]
        use = fit_clear[a:b] & (np.abs(v) >= min_speed_m_per_s) & ~near[own]
        if not np.any(use):
            continue
        acc = kinematics(link, window, 2)[own][use]
        f = (smooth(rows(force_n, lo, hi), window)[own])[use]
        block = np.column_stack((np.sign(v[use]), v[use], acc, f))
        r_factor = np.asarray(np.linalg.qr(np.vstack((r_factor, block)), mode="r"))
        target.add(f)
        accel.add(acc)
    fit = _friction_from_r(r_factor, target, accel, window, min_speed_m_per_s, warnings)
    return _analysis(
        magnitude, raw_max, fit, mask, target.n, min_speed_m_per_s, stats_window * dt, window * dt, speed_max, warnings
    )


def _friction_from_r(
    r_factor: np.ndarray,
    target: _Moments,
    accel: _Moments,
    window: int,
    min_speed_m_per_s: float,
    warnings: list[str],
) -> _FrictionFit:
    """`_friction_regression` from the R factor of [sign v, v, a | F] and the moments of F and a.

    X = QR gives the least-squares solution of R θ = Qᵀy, the residual ‖R_aug·(−θ, 1)‖ and
    XᵀX = RᵀR, without X itself.
    """
    n_use = target.n
    if not _enough_to_regress(n_use, window, min_speed_m_per_s, warnings):
        return _FrictionFit()
    r_x, r_y = r_factor[:, :3], r_factor[:, 3]
    theta, *_ = np.linalg.lstsq(r_x, r_y, rcond=None)
    rss = float(np.sum((r_factor @ np.concatenate((-theta, [1.0]))) ** 2))
    return _friction_fit(theta, rss, target.m2, r_x.T @ r_x, n_use, window, accel.hi - accel.lo, accel.std, warnings)


def tip_kinematics_at(
    t_s,
    link_deg,
    force_n,
    idx: np.ndarray,
    link_radius_m: float,
    *,
    smoothing_window_s: float = 0.05,
    polyorder: int = 3,
    block_rows: int | None = None,
) -> tuple[np.ndarray, np.ndarray, np.ndarray, int]:
    """`tip_kinematics`' v and a, and the force smoothed by the same kernel, at the sorted sample indices idx.

    Computed a block at a time with an overlap of the window on both sides, so each value is the
    whole record's (see `backdrive_analysis_in_blocks`); a record no longer than the window keeps
    its raw force, as a figure of the whole record does. Only t is held whole (for the period).
    """
    n = len(t_s)
    block_rows = max(int(block_rows or BLOCK_ROWS), 1)
    dt = _sample_period(t_s, n, block_rows, check=False)
    window = _window_samples(smoothing_window_s, dt, polyorder)
    idx = np.asarray(idx, dtype=int)
    v_at, a_at, f_at = np.empty(idx.size), np.empty(idx.size), np.empty(idx.size)
    overlap = window + 4
    if n < window + 2 * overlap:
        block_rows = max(n, 1)
    for a, b, lo, hi in _block_spans(n, block_rows, overlap):
        first, last = np.searchsorted(idx, [a, b])
        if last == first:
            continue
        at = idx[first:last] - lo
        arc_m = np.radians(np.asarray(link_deg[lo:hi], dtype=float)) * link_radius_m
        v_at[first:last] = signal.savgol_filter(arc_m, window, polyorder, deriv=1, delta=dt, mode="interp")[at]
        a_at[first:last] = signal.savgol_filter(arc_m, window, polyorder, deriv=2, delta=dt, mode="interp")[at]
        force = np.asarray(force_n[lo:hi], dtype=float)
        f_at[first:last] = (signal.savgol_filter(force, window, polyorder, mode="interp") if n > window else force)[at]
    return v_at, a_at, f_at, window
