"""Synthetic rig data made with independent code (scipy.signal.lsim on a fine grid), for the analysis tests."""

from __future__ import annotations

import numpy as np
from scipy import signal

PAPER_NUM = (179.2, 41386.0)
PAPER_DEN = (1.0, 240.4, 43170.0)
PAPER_DELAY_S = 0.007
COUNT_DEG = 0.022


def quantise(x: np.ndarray, resolution: float = COUNT_DEG) -> np.ndarray:
    return np.round(np.asarray(x) / resolution) * resolution


def lsim_held(num, den, delay_s: float, u_fine: np.ndarray, dt_fine: float) -> np.ndarray:
    """T(s) with delay driven by a held input given on a fine grid: ZOH lsim, delay by shifting.

    Exact when the input is piecewise constant on the fine grid and the delay a whole number of fine steps.
    """
    shift = int(round(delay_s / dt_fine))
    assert abs(shift * dt_fine - delay_s) < 1e-12, "the delay must be a whole number of fine steps"
    t = np.arange(u_fine.size) * dt_fine
    _, y, _ = signal.lsim((list(num), list(den)), u_fine, t, interp=False)
    return np.concatenate((np.zeros(shift), y[: y.size - shift])) if shift else y


def mls_record(
    num=PAPER_NUM,
    den=PAPER_DEN,
    delay_s: float = PAPER_DELAY_S,
    *,
    bits: int = 4,
    shift_period_s: float = 0.02,
    amplitude_deg: float = 2.2,
    periods: int = 20,
    sample_hz: float = 1000.0,
    fine: int = 10,
    noise_deg: float = 0.0,
    seed: int = 0,
    resolution_deg: float = COUNT_DEG,
) -> tuple[np.ndarray, np.ndarray]:
    """(u, y) at sample_hz: a held MLS through T(s), simulated at fine·sample_hz, quantised."""
    # an LFSR written out here (taps 4,3 / 7,6 / 10,7), not the package's generator
    taps = {4: (4, 3), 7: (7, 6), 10: (10, 7)}[bits]
    state = [1] * bits
    seq = []
    for _ in range(2**bits - 1):
        seq.append(1.0 if state[-1] else -1.0)
        fb = 0
        for tap in taps:
            fb ^= state[tap - 1]
        state = [fb] + state[:-1]
    dt_fine = 1.0 / (sample_hz * fine)
    per_value = int(round(shift_period_s / dt_fine))
    u_fine = np.repeat(np.tile(amplitude_deg * np.array(seq), periods), per_value)
    y_fine = lsim_held(num, den, delay_s, u_fine, dt_fine)
    u = u_fine[::fine]
    y = y_fine[::fine]
    if noise_deg:
        y = y + noise_deg * np.random.default_rng(seed).standard_normal(y.size)
    return u, quantise(y, resolution_deg)
