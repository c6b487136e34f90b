"""The wall clock (time.perf_counter): the real rig runs on it, and the paced simulation follows it."""

from __future__ import annotations

import time


class WallClock:
    """Real time since start(); wait_until sleeps to the deadline and says how late it woke (implements Clock)."""

    def __init__(self) -> None:
        self.t0 = time.perf_counter()

    def start(self) -> None:
        self.t0 = time.perf_counter()

    def wait_until(self, t_s: float) -> float:
        deadline = self.t0 + t_s
        now = time.perf_counter()
        if now < deadline:
            time.sleep(deadline - now)
            now = time.perf_counter()
        return max(0.0, now - deadline)

    def now_s(self) -> float:
        return time.perf_counter() - self.t0
