"""This machine's own ceiling for two processes, printed beside a parallel benchmark's speed-up: what
two processes of pure Python arithmetic gain over one, now (a busy machine gains less)."""

from __future__ import annotations

import multiprocessing
import time


def _spin(n: int) -> int:
    total = 0
    for i in range(n):
        total += i * i % 7
    return total


def machine_ceiling(n: int = 10_000_000, tasks: int = 2) -> float:
    """`tasks` spins of n steps in this process, against the same on a pool of two."""
    t0 = time.perf_counter()
    for _ in range(tasks):
        _spin(n)
    one = time.perf_counter() - t0
    # spawn, not the fork server: a fork server started here, without a command's preload and
    # single-threaded BLAS, would be the one the commands' pools then use (it runs until exit)
    with multiprocessing.get_context("spawn").Pool(2) as pool:
        pool.map(_spin, [1, 1])  # the workers up before the clock starts
        t0 = time.perf_counter()
        pool.map(_spin, [n] * tasks, chunksize=1)
        two = time.perf_counter() - t0
    return one / two
