"""Time the pieces of coactbench.lti that run in inner loops, against the libraries' own.

Run: python benchmarks/bench_lti.py. Prints µs per call; asserts nothing.

- the matrix exponential of the Van Loan matrices the ZOH pair needs (2-4 states plus the
  input, the sizes the simulator and the identification use): lti.expm (numpy, Higham's
  Padé scaling and squaring, so that a simulated run never imports scipy.linalg) against
  scipy.linalg.expm and the Taylor series the identification used to carry (kept here for
  the comparison);
- one exact ZOH discretisation with a fractional delay (what the identification calls
  thousands of times): lti.discretise_zoh against scipy.signal.cont2discrete (which has no
  delay, so it does less);
- first_reach_s against the 20 001-point scipy.signal.step it replaces.
"""

from __future__ import annotations

import math
import timeit

import numpy as np
from scipy import linalg, signal

from coactbench import lti

PAPER = ((179.2, 41386.0), (1.0, 240.4, 43170.0), 0.007)


def series_expm(m: np.ndarray) -> np.ndarray:
    """The hand-written exponential the identification used before lti: scaling and squaring, Taylor 14."""
    norm = float(np.max(np.sum(np.abs(m), axis=0))) if m.size else 0.0
    squarings = max(0, math.ceil(math.log2(norm / 0.25))) if norm > 0.25 else 0
    x = m / (2.0**squarings)
    eye = np.eye(m.shape[0])
    e = eye.copy()
    for k in range(14, 0, -1):  # Horner: I + X(I + X/2(I + X/3(...)))
        e = eye + (x @ e) / k
    for _ in range(squarings):
        e = e @ e
    return e


def per_call_us(fn, repeat: int = 5, number: int = 200) -> float:
    return min(timeit.repeat(fn, repeat=repeat, number=number)) / number * 1e6


def van_loan(den, t: float) -> np.ndarray:
    c = lti.Companion(den)
    n = c.n
    m = np.zeros((n + 1, n + 1))
    m[:n, :n] = c.a_mat * t * c.w0
    m[:n, n:] = c.b_vec * t * c.w0
    return m


def main() -> None:
    cases = {
        "3x3 (2 states, 1 ms)": van_loan(PAPER[1], 1e-3),
        "5x5 (den², 4 states, 1 ms)": van_loan(np.polymul(PAPER[1], PAPER[1]), 1e-3),
        "4x4 sim link, 1 ms": np.array([[0, 1e-3, 0, 0], [-2.0, -0.5, 0.6, 0], [0, 0, 0, 1e-3], [0, 0, 0, 0]]),
        "3x3 tf2ss plant, 0.1 ms": None,
    }
    a, b, _, _ = signal.tf2ss(*PAPER[:2])
    big = np.zeros((3, 3))
    big[:2, :2], big[:2, 2:] = a * 1e-4, b * 1e-4
    cases["3x3 tf2ss plant, 0.1 ms"] = big
    print(
        "matrix exponential, µs per call (min of 5 x 200); max difference from scipy's, relative to its largest entry"
    )
    for name, m in cases.items():
        ours = per_call_us(lambda m=m: lti.expm(m))
        hand = per_call_us(lambda m=m: series_expm(m))
        ref = per_call_us(lambda m=m: linalg.expm(m))
        exact = linalg.expm(m)
        diff = float(np.max(np.abs(lti.expm(m) - exact)) / np.max(np.abs(exact)))
        print(
            f"  {name:28s} lti.expm {ours:6.1f}   scipy.linalg.expm {ref:6.1f}   Taylor series {hand:6.1f}   "
            f"lti/scipy {ours / ref:4.1f}x   lti.expm differs by {diff:.1e}"
        )
    num, den, delay = PAPER
    print("discretisation, µs per call")
    print(
        f"  lti.discretise_zoh, 1 ms, 7 ms delay     {per_call_us(lambda: lti.discretise_zoh(num, den, delay, 1e-3)):7.1f}"
    )
    print(
        f"  lti.discretise_zoh, 10 ms, 7 ms delay    {per_call_us(lambda: lti.discretise_zoh(num, den, delay, 1e-2)):7.1f}"
    )
    print(
        f"  signal.cont2discrete zoh, 1 ms, no delay {per_call_us(lambda: signal.cont2discrete((num, den), 1e-3)):7.1f}"
    )
    print("step reach time (paper T(s)), µs per call")
    t = np.linspace(0, 1.0, 20001)

    def grid_reach() -> float:
        _, y = signal.step(signal.lti(num, den), T=t)
        return float(t[np.nonzero(y >= num[-1] / den[-1])[0][0]] + delay)

    print(
        f"  lti.first_reach_s                        {per_call_us(lambda: lti.first_reach_s(num, den, delay), 3, 10):9.1f}"
        f"   ({lti.first_reach_s(num, den, delay) * 1e3:.4f} ms)"
    )
    print(
        f"  scipy.signal.step on 20 001 points       {per_call_us(grid_reach, 3, 10):9.1f}"
        f"   ({grid_reach() * 1e3:.4f} ms)"
    )


if __name__ == "__main__":
    main()
