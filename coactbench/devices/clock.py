"""The wall clock (time.perf_counter): the real rig runs on it, and the paced simulation follows it.

A tick's deadline is met by sleeping until shortly before it and spinning on perf_counter for
the rest (issue 14): the kernel wakes a sleeper 50-100 us late at best and a few ms late on a
busy machine, while a spin ends within a microsecond of the deadline. The spin's share is
SPIN_S of every tick (0.3 ms of a 1 ms tick at 1 kHz: the price of p99 lateness under 0.3 ms);
`spin_s=0` gives the plain sleep.
"""

from __future__ import annotations

import time

# the last part of a wait that is spun rather than slept (s); a wake-up later than this is late
SPIN_S = 0.0003


class WallClock:
    """Real time since start(); wait_until waits for the deadline and says how late it was met (implements Clock)."""

    def __init__(self, spin_s: float | None = None) -> None:
        self.t0 = time.perf_counter()
        self.spin_s = SPIN_S if spin_s is None else spin_s

    def start(self) -> None:
        self.t0 = time.perf_counter()

    def wait_until(self, t_s: float) -> float:
        deadline = self.t0 + t_s
        now = time.perf_counter()
        if now < deadline - self.spin_s:
            time.sleep(deadline - self.spin_s - now)
            now = time.perf_counter()
        while now < deadline:  # the spin: never returns before the deadline
            now = time.perf_counter()
        return now - deadline

    def now_s(self) -> float:
        return time.perf_counter() - self.t0
