"""The wall clock (time.perf_counter): the real rig runs on it, and the paced simulation follows it.

A tick's deadline is met by sleeping until shortly before it and spinning on perf_counter for
the rest (issue 14): the kernel wakes a sleeper 50-100 us late at best and a few ms late on a
busy machine, while a spin ends within a microsecond of the deadline. The spin's share is
SPIN_S of every tick (0.3 ms of a 1 ms tick at 1 kHz: the price of p99 lateness under 0.3 ms);
`spin_s=0` gives the plain sleep.

`realtime_scheduling` puts the thread that runs a wall-clock loop under the kernel's real-time
policy (SCHED_FIFO) where the system permits it: a normal thread on a busy 2-core machine is
woken milliseconds late whenever another process holds its core; a real-time one preempts it.
"""

from __future__ import annotations

import os
import time
from collections.abc import Iterator
from contextlib import contextmanager
from dataclasses import dataclass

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


# SCHED_FIFO's priorities (Linux: 1-99); the default sits below the kernel's own real-time threads (50)
RT_PRIORITY = 20
RT_PRIORITY_MAX = 99


def rt_priority_problems(priority: int) -> list[str]:
    """What is wrong with a --rt-priority value (one sentence each; none when it is fine)."""
    if 0 <= priority <= RT_PRIORITY_MAX:
        return []
    return [f"--rt-priority: {priority} is not 0 (normal priority) or a SCHED_FIFO priority 1-{RT_PRIORITY_MAX}"]


@dataclass(frozen=True)
class Scheduling:
    """How the loop's thread was scheduled: SCHED_FIFO at a priority, or normal (and why)."""

    policy: str  # "SCHED_FIFO" or "normal"
    priority: int  # the real-time priority (0 for normal)
    note: str = ""  # why normal: not asked, or not permitted here

    def __str__(self) -> str:
        if self.policy == "normal":
            return f"normal ({self.note})" if self.note else "normal"
        return f"{self.policy} {self.priority}"


def current_scheduling() -> Scheduling:
    """How the calling thread is scheduled now (what a run file records of its loop)."""
    try:
        policy = os.sched_getscheduler(0) & ~os.SCHED_RESET_ON_FORK
        priority = os.sched_getparam(0).sched_priority
    except (AttributeError, OSError):
        return Scheduling("normal", 0, "unknown on this system")
    if policy == os.SCHED_FIFO:
        return Scheduling("SCHED_FIFO", priority)
    return Scheduling("normal", 0) if policy == os.SCHED_OTHER else Scheduling(f"policy {policy}", priority)


@contextmanager
def realtime_scheduling(priority: int) -> Iterator[Scheduling]:
    """The calling thread under SCHED_FIFO at `priority` while the block runs, then as it was before.

    priority 0 asks for nothing. Where the policy is not permitted (no CAP_SYS_NICE or RLIMIT_RTPRIO,
    not Linux) the block runs at normal priority and the Scheduling says why. Processes forked inside
    the block start at normal priority (SCHED_RESET_ON_FORK): only this loop is raised. The loop
    sleeps every tick, so it cannot starve the machine (and the kernel keeps 5 % for others anyway).
    """
    if priority <= 0:
        yield Scheduling("normal", 0, "real-time priority not asked")
        return
    try:
        before = os.sched_getscheduler(0), os.sched_getparam(0)
        os.sched_setscheduler(0, os.SCHED_FIFO | os.SCHED_RESET_ON_FORK, os.sched_param(priority))
    except (AttributeError, OSError) as exc:  # AttributeError: a system without these calls
        reason = exc.strerror if isinstance(exc, OSError) and exc.strerror else str(exc)
        yield Scheduling("normal", 0, f"SCHED_FIFO {priority} not permitted here: {reason}")
        return
    try:
        yield Scheduling("SCHED_FIFO", priority)
    finally:
        os.sched_setscheduler(0, *before)
