"""Step-response metrics of the USM + driver (paper III.A, Fig. 3).

Each command change is one step; the step lasts until the next change (its "hold").
Per step: delay (first encoder move of at least one count), rise time 10-90 %, time of
first reaching the final value, peak time, overshoot, settling time into ±2 % of the step
or ±1 count (whichever is larger), and the steady-state error, with the final value taken
as the mean of the last 20 % of the hold. All times are measured from the command change.

Crossing times are linearly interpolated between the two samples that bracket them: the
encoder is quantised, but the sample instants need not quantise the times as well.

A reading that jitters (a USM at rest hunts by a count or so) is measured from its noise:
the readings over the last 20 % of the previous hold give the initial value (their mean)
and the noise (their sd). Then the first move is a departure of one count plus 3 sd, and the
peak and the settling are read from the record smoothed over 3 ms (a centred moving average,
which shifts no time), the settling band at least 3 sd of that; the 10 % and 90 % crossings
stay on the readings (smoothing would round the sharp start a zero gives the response). A
noise-free record (every pre-step reading the same) is measured exactly as it stands.
"""

from __future__ import annotations

import math
from dataclasses import dataclass
from statistics import median

import numpy as np

# The final value is the mean of this last fraction of each hold.
FINAL_FRACTION = 0.2
SETTLING_FRACTION = 0.02

# Quantised values compared with a count need a little slack for floating point.
_COUNT_SLACK = 1e-6
# A jittering record is smoothed over this long to read its rise, peak and settling.
SMOOTHING_S = 0.003


@dataclass(frozen=True)
class StepMetrics:
    """One step: times in s from the command change, angles in degrees.

    steady_state_error_deg is how far the response fell short of the commanded step
    (|Δcommand| - response along the step direction); its percent is of |Δcommand|, so it
    equals 100·(1 - DC gain) for a linear plant whatever the starting point.
    placement_error_deg is command - final value (signed), the error in absolute position.
    """

    t_command_s: float
    amplitude_deg: float
    initial_deg: float
    final_deg: float
    response_deg: float
    hold_s: float
    delay_s: float | None
    rise_time_s: float | None
    time_to_final_s: float | None
    peak_time_s: float | None
    overshoot_percent: float | None
    settling_time_s: float | None
    settling_band_deg: float
    steady_state_error_deg: float
    steady_state_error_percent: float
    placement_error_deg: float


@dataclass(frozen=True)
class StepAnalysis:
    """All steps of a record and the medians of their metrics (None where no step has one)."""

    steps: tuple[StepMetrics, ...]
    delay_s: float | None
    rise_time_s: float | None
    time_to_final_s: float | None
    peak_time_s: float | None
    overshoot_percent: float | None
    settling_time_s: float | None
    steady_state_error_deg: float | None
    steady_state_error_percent: float | None
    resolution_deg: float
    warnings: tuple[str, ...]


def _crossing_time(t: np.ndarray, x: np.ndarray, level: float, start: int) -> tuple[float, int] | None:
    """First time from index `start` at which x reaches `level` (x rising), interpolated; and its index."""
    above = np.nonzero(x[start:] >= level)[0]
    if above.size == 0:
        return None
    j = start + int(above[0])
    if j == start or x[j] == x[j - 1]:
        return float(t[j]), j
    fraction = (level - x[j - 1]) / (x[j] - x[j - 1])
    return float(t[j - 1] + fraction * (t[j] - t[j - 1])), j


def find_steps(command_deg: np.ndarray, *, min_step_deg: float = 0.0) -> list[tuple[int, int]]:
    """(first index of the new command, end index exclusive) for each command change."""
    command_deg = np.asarray(command_deg, dtype=float)
    scale = max(1.0, float(np.max(np.abs(command_deg)))) if command_deg.size else 1.0
    change = np.nonzero(np.abs(np.diff(command_deg)) > max(1e-9 * scale, min_step_deg))[0] + 1
    ends = list(change[1:]) + [command_deg.size]
    return [(int(i), int(e)) for i, e in zip(change, ends)]


def _peak(times: np.ndarray, along: np.ndarray) -> tuple[float, float]:
    """Time and value of the largest progress along the step (after the pre-step sample).

    A quantised peak is a plateau: its middle is the best estimate of the true peak.
    """
    k_peak = int(np.argmax(along[1:])) + 1
    peak_value = float(along[k_peak])
    k_last = k_peak
    while k_last + 1 < along.size and along[k_last + 1] == peak_value:
        k_last += 1
    return 0.5 * (float(times[k_peak]) + float(times[k_last])), peak_value


def _settling_time(t: np.ndarray, hold: np.ndarray, final: float, band: float) -> float | None:
    """When the hold enters ±band of its final value for good, interpolated; None if it never does."""
    outside = np.nonzero(np.abs(hold - final) > band * (1.0 + _COUNT_SLACK))[0]
    if outside.size == 0:
        return float(t[0])
    if outside[-1] + 1 >= hold.size:
        return None
    last = int(outside[-1])
    e_out = abs(hold[last] - final)
    e_in = abs(hold[last + 1] - final)
    fraction = (e_out - band) / (e_out - e_in) if e_out != e_in else 1.0
    return float(t[last] + fraction * (t[last + 1] - t[last]))


def _smoothed(x: np.ndarray, width: int) -> np.ndarray:
    """Centred moving average over `width` samples (odd); the ends average what they have."""
    if width <= 1:
        return x
    kernel = np.ones(width)
    return np.convolve(x, kernel, mode="same") / np.convolve(np.ones_like(x), kernel, mode="same")


def _pre_step(t: np.ndarray, output: np.ndarray, pre_start: int, i0: int) -> tuple[float, float, int]:
    """The initial value, the reading noise (sd) and the smoothing width before the step at i0."""
    n = max(1, int(math.ceil(FINAL_FRACTION * (i0 - pre_start))))
    pre = output[max(pre_start, i0 - n) : i0]
    if pre.size < 3 or np.ptp(pre) == 0.0:
        return float(output[i0 - 1]), 0.0, 1  # noise-free: the last reading before the command changed
    period = float(t[i0] - t[i0 - 1])
    half = int(round(SMOOTHING_S / period / 2.0)) if period > 0 else 0
    return float(np.mean(pre)), float(np.std(pre)), 2 * half + 1


def _one_step(
    t: np.ndarray, command: np.ndarray, output: np.ndarray, resolution: float, i0: int, end: int, pre_start: int = 0
) -> StepMetrics:
    t0 = float(t[i0])
    step_cmd = float(command[i0] - command[i0 - 1])
    direction = 1.0 if step_cmd > 0 else -1.0
    initial, noise, width = _pre_step(t, output, pre_start, i0)
    hold = output[i0:end]
    n_final = max(1, int(math.ceil(FINAL_FRACTION * hold.size)))
    final = float(np.mean(hold[-n_final:]))
    response = final - initial
    times = t[i0 - 1 : end]
    count = resolution * (1.0 - _COUNT_SLACK) + 3.0 * noise

    moved = _crossing_time(times, np.abs(output[i0 - 1 : end] - initial), count, 1)
    delay = None if moved is None else moved[0] - t0

    along = direction * (output[i0 - 1 : end] - initial)  # progress along the step, from the last pre-step sample
    smooth = _smoothed(output[max(pre_start, i0 - width) : end], width)[-(end - i0 + 1) :]
    size = direction * response  # > 0 when the response went the commanded way
    rise = to_final = peak_time = overshoot = settling = None
    band = max(SETTLING_FRACTION * abs(response), resolution, 3.0 * noise / math.sqrt(width))
    if size >= resolution * (1.0 - _COUNT_SLACK):
        c10 = _crossing_time(times, along, 0.1 * size, 1)
        c90 = _crossing_time(times, along, 0.9 * size, 1)
        if c10 is not None and c90 is not None:
            rise = c90[0] - c10[0]
        reached = _crossing_time(times, along, size, 1)
        if reached is not None:
            to_final = reached[0] - t0
        peak_t, peak_value = _peak(times, direction * (smooth - initial))
        peak_time = peak_t - t0
        overshoot = max(0.0, 100.0 * (peak_value - size) / size)
        settled = _settling_time(t[i0:end], smooth[1:], final, band)
        settling = None if settled is None else settled - t0

    shortfall = abs(step_cmd) - size
    return StepMetrics(
        t_command_s=t0,
        amplitude_deg=step_cmd,
        initial_deg=initial,
        final_deg=final,
        response_deg=response,
        hold_s=float(t[end - 1] - t0),
        delay_s=delay,
        rise_time_s=rise,
        time_to_final_s=to_final,
        peak_time_s=peak_time,
        overshoot_percent=overshoot,
        settling_time_s=settling,
        settling_band_deg=band,
        steady_state_error_deg=shortfall,
        steady_state_error_percent=100.0 * shortfall / abs(step_cmd),
        placement_error_deg=float(command[i0] - final),
    )


def _median(values: list[float | None]) -> float | None:
    present = [v for v in values if v is not None]
    return float(median(present)) if present else None


def step_metrics(
    t_s: np.ndarray, command_deg: np.ndarray, output_deg: np.ndarray, resolution_deg: float
) -> StepAnalysis:
    """Metrics of every command step in the record, and their medians.

    resolution_deg is one encoder count of the output (the rig's 0.022°).
    """
    t = np.asarray(t_s, dtype=float)
    command = np.asarray(command_deg, dtype=float)
    output = np.asarray(output_deg, dtype=float)
    if not (t.shape == command.shape == output.shape) or t.ndim != 1:
        raise ValueError("t_s, command_deg and output_deg must be 1-D arrays of the same length")
    if resolution_deg <= 0:
        raise ValueError(f"resolution_deg must be > 0, got {resolution_deg}")
    if t.size > 1 and np.any(np.diff(t) <= 0):
        raise ValueError("t_s must increase")
    steps = []
    warnings: list[str] = []
    pre_start = 0
    for i0, end in find_steps(command):
        if end - i0 < 2:
            warnings.append(f"the command at {t[i0]:.3f} s is held for a single sample: skipped")
            continue
        metrics = _one_step(t, command, output, resolution_deg, i0, end, pre_start)
        pre_start = i0
        steps.append(metrics)
        if metrics.settling_time_s is None:
            warnings.append(
                f"the step at {metrics.t_command_s:.3f} s does not settle within its {metrics.hold_s:.3f} s hold: "
                f"its final value and error are taken before the response has settled"
            )
        if abs(metrics.amplitude_deg) < 10 * resolution_deg:
            warnings.append(
                f"the step at {metrics.t_command_s:.3f} s is {abs(metrics.amplitude_deg) / resolution_deg:.1f} counts: "
                f"its percentages are coarse"
            )
    if not steps:
        warnings.append("the command never changes: no steps")
    rise_s = _median([s.rise_time_s for s in steps])
    period_s = float(np.median(np.diff(t))) if t.size > 1 else 0.0
    if rise_s is not None and period_s > rise_s / 3:
        # interpolating a crossing between samples this far apart guesses rather than measures
        warnings.append(
            f"one sample every {period_s * 1e3:.3g} ms against a rise time of {rise_s * 1e3:.3g} ms: the delay and "
            f"the rise are resolved only to about a sample; sample at 1 kHz or more, as the paper's step plots do"
        )
    return StepAnalysis(
        steps=tuple(steps),
        delay_s=_median([s.delay_s for s in steps]),
        rise_time_s=_median([s.rise_time_s for s in steps]),
        time_to_final_s=_median([s.time_to_final_s for s in steps]),
        peak_time_s=_median([s.peak_time_s for s in steps]),
        overshoot_percent=_median([s.overshoot_percent for s in steps]),
        settling_time_s=_median([s.settling_time_s for s in steps]),
        steady_state_error_deg=_median([s.steady_state_error_deg for s in steps]),
        steady_state_error_percent=_median([s.steady_state_error_percent for s in steps]),
        resolution_deg=resolution_deg,
        warnings=tuple(warnings),
    )
