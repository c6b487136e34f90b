"""Excitation signals: maximal length sequences (MLS) and their design checks (paper III.B)."""

from __future__ import annotations

import numpy as np

# Feedback taps of maximal-length Fibonacci LFSRs (bit numbers, 1-based), one per register length.
_MLS_TAPS: dict[int, tuple[int, ...]] = {
    2: (2, 1), 3: (3, 2), 4: (4, 3), 5: (5, 3), 6: (6, 5), 7: (7, 6), 8: (8, 6, 5, 4),
    9: (9, 5), 10: (10, 7), 11: (11, 9), 12: (12, 11, 10, 4), 13: (13, 12, 11, 8),
    14: (14, 13, 12, 2), 15: (15, 14), 16: (16, 15, 13, 4),
}
MLS_BITS_RANGE = (min(_MLS_TAPS), max(_MLS_TAPS))


def mls_sequence(bits: int) -> np.ndarray:
    """One period of an MLS of length N = 2**bits - 1, as values in {-1, +1}."""
    if bits not in _MLS_TAPS:
        raise ValueError(f"bits must be in {MLS_BITS_RANGE[0]}..{MLS_BITS_RANGE[1]}, got {bits}")
    taps = _MLS_TAPS[bits]
    state = [1] * bits
    out = np.empty(2**bits - 1)
    for i in range(out.size):
        out[i] = 1.0 if state[-1] else -1.0
        feedback = 0
        for tap in taps:
            feedback ^= state[tap - 1]
        state = [feedback] + state[:-1]
    return out
