"""Individuals and moving-range (I-MR) control charts and the Western Electric / Nelson rules.

The centre line and the limits come from a stated baseline, the first `baseline` points: the
centre is their mean, sigma is their average moving range over d2 = 1.128 (the expected range
of two normal values in sigma), the individuals' limits are centre ± 3 sigma and the moving
range's upper limit is D4 = 3.267 times its average (its lower limit is 0). Every point, the
baseline's included, is then tested against Nelson's eight rules (the first four are Western
Electric's zone rules and the trend rules in Nelson's numbering):

1. one point beyond 3 sigma;
2. nine points in a row on the same side of the centre line;
3. six points in a row steadily increasing or decreasing;
4. fourteen points in a row alternating up and down;
5. two of three points in a row beyond 2 sigma on the same side;
6. four of five points in a row beyond 1 sigma on the same side;
7. fifteen points in a row within 1 sigma of the centre line;
8. eight points in a row beyond 1 sigma, on either side.

A rule fires on the point that completes its pattern (a run of ten on one side fires rule 2 on
its ninth and tenth points). `PER_POINT_FALSE_ALARM` gives, for each rule, the probability
that it fires on a given point of an in-control process (independent normal values at the
centre with that sigma) once enough points precede it: what the rules promise, against which
the tests measure this module.
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np
from numpy.lib.stride_tricks import sliding_window_view

D2 = 1.128  # E[range of 2 normal values] / sigma
D4 = 3.267  # the moving range's upper limit over its mean, for ranges of 2

RULES: dict[int, str] = {
    1: "one point beyond 3 sigma",
    2: "nine points in a row on one side of the centre line",
    3: "six points in a row steadily increasing or decreasing",
    4: "fourteen points in a row alternating up and down",
    5: "two of three points in a row beyond 2 sigma on one side",
    6: "four of five points in a row beyond 1 sigma on one side",
    7: "fifteen points in a row within 1 sigma",
    8: "eight points in a row beyond 1 sigma on either side",
}
WINDOW = {1: 1, 2: 9, 3: 6, 4: 14, 5: 3, 6: 5, 7: 15, 8: 8}  # the points a rule looks at, ending at the one it flags


def _tail(z: float) -> float:
    """P(Z > z) for a standard normal Z."""
    return 0.5 * math.erfc(z / math.sqrt(2.0))


def _at_least(k: int, n: int, p: float) -> float:
    return sum(math.comb(n, j) * p**j * (1 - p) ** (n - j) for j in range(k, n + 1))


# Euler's zigzag number E_14: the alternating permutations of 14 values, each way
_ZIGZAG_14 = 199_360_981
PER_POINT_FALSE_ALARM: dict[int, float] = {
    1: 2 * _tail(3.0),
    2: 2 * 0.5**9,
    3: 2 / math.factorial(6),
    4: 2 * _ZIGZAG_14 / math.factorial(14),
    5: 2 * _at_least(2, 3, _tail(2.0)),
    6: 2 * _at_least(4, 5, _tail(1.0)),
    7: (1 - 2 * _tail(1.0)) ** 15,
    8: (2 * _tail(1.0)) ** 8,
}


@dataclass(frozen=True)
class Signal:
    rule: int  # 1-8 as above; 0 for the moving range above its limit
    index: int  # the point it fires on (0-based)

    @property
    def text(self) -> str:
        return RULES[self.rule] if self.rule else "moving range above its upper limit"


@dataclass(frozen=True)
class ControlChart:
    values: tuple[float, ...]
    baseline: int  # the first `baseline` points set the centre and sigma
    centre: float
    sigma: float
    moving_ranges: tuple[float, ...]  # len(values) - 1
    mr_centre: float
    signals: tuple[Signal, ...]

    @property
    def ucl(self) -> float:
        return self.centre + 3.0 * self.sigma

    @property
    def lcl(self) -> float:
        return self.centre - 3.0 * self.sigma

    @property
    def mr_ucl(self) -> float:
        return D4 * self.mr_centre

    @property
    def first(self) -> Signal | None:
        """The earliest signal of the individuals' rules (ties: the lower rule number)."""
        found = [s for s in self.signals if s.rule]
        return min(found, key=lambda s: (s.index, s.rule)) if found else None

    def rules_at(self, index: int) -> tuple[int, ...]:
        return tuple(sorted({s.rule for s in self.signals if s.index == index}))


def rule_hits(values: np.ndarray, centre: float, sigma: float) -> dict[int, np.ndarray]:
    """For each rule, a boolean per point: does it fire there (the pattern ends on that point)?"""
    x = np.asarray(values, dtype=float)
    n = x.size
    z = (x - centre) / sigma if sigma > 0 else np.where(x > centre, np.inf, np.where(x < centre, -np.inf, 0.0))
    hits = {rule: np.zeros(n, dtype=bool) for rule in RULES}
    hits[1] = np.abs(z) > 3.0

    def windows(a: np.ndarray, w: int, offset: int) -> np.ndarray | None:
        """Sliding windows of length w; window j ends at point j + offset."""
        return sliding_window_view(a, w) if a.size >= w else None

    def mark(rule: int, flags: np.ndarray | None, offset: int) -> None:
        if flags is not None and flags.size:
            hits[rule][offset : offset + flags.size] = flags

    side = np.sign(z)
    if (w := windows(side, 9, 8)) is not None:
        mark(2, (np.abs(w.sum(axis=1)) == 9), 8)
    step = np.sign(np.diff(x))
    if (w := windows(step, 5, 5)) is not None:
        mark(3, np.abs(w.sum(axis=1)) == 5, 5)
    if (w := windows(step, 13, 13)) is not None:
        mark(4, np.all(w[:, 1:] * w[:, :-1] < 0, axis=1), 13)
    for rule, width, need, level in ((5, 3, 2, 2.0), (6, 5, 4, 1.0)):
        if (w := windows(z, width, width - 1)) is not None:
            mark(rule, ((w > level).sum(axis=1) >= need) | ((w < -level).sum(axis=1) >= need), width - 1)
    if (w := windows(np.abs(z), 15, 14)) is not None:
        mark(7, np.all(w < 1.0, axis=1), 14)
    if (w := windows(np.abs(z), 8, 7)) is not None:
        mark(8, np.all(w > 1.0, axis=1), 7)
    return hits


def control_chart(values, baseline: int | None = None) -> ControlChart:
    """The I-MR chart of `values` (in time order) with limits from the first `baseline` points (default: all)."""
    x = np.asarray(values, dtype=float)
    if x.ndim != 1 or x.size < 2 or not np.all(np.isfinite(x)):
        raise ValueError(f"a control chart needs at least 2 finite values in order, got {x.size}")
    b = x.size if baseline is None else int(baseline)
    if not 2 <= b <= x.size:
        raise ValueError(f"the baseline must be 2 to {x.size} points, got {b}")
    mr = np.abs(np.diff(x))
    centre = float(np.mean(x[:b]))
    mr_centre = float(np.mean(mr[: b - 1]))
    sigma = mr_centre / D2
    hits = rule_hits(x, centre, sigma)
    signals = [Signal(rule, int(i)) for rule, flags in hits.items() for i in np.nonzero(flags)[0]]
    signals += [Signal(0, int(i) + 1) for i in np.nonzero(mr > D4 * mr_centre)[0]] if mr_centre > 0 else []
    signals.sort(key=lambda s: (s.index, s.rule))
    return ControlChart(tuple(x.tolist()), b, centre, sigma, tuple(mr.tolist()), mr_centre, tuple(signals))
