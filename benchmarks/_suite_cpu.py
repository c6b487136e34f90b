"""A pytest plugin for benchmarks/bench_suite.py: each test's wall time and the CPU its worker spent on it.

Written per worker to $COACTBENCH_SUITE_CPU_DIR/<worker>.txt, a line per test: wall s, the worker's
own CPU s, the CPU s of the processes it started and waited for, the test's node id.
"""

from __future__ import annotations

import os
import resource
import time

import pytest


def _cpu() -> tuple[float, float]:
    own, kids = resource.getrusage(resource.RUSAGE_SELF), resource.getrusage(resource.RUSAGE_CHILDREN)
    return own.ru_utime + own.ru_stime, kids.ru_utime + kids.ru_stime


@pytest.hookimpl(hookwrapper=True)
def pytest_runtest_protocol(item, nextitem):
    """Around a test where it runs (a worker), not where its reports arrive (xdist's controller)."""
    folder = os.environ.get("COACTBENCH_SUITE_CPU_DIR")
    t0, (own0, kids0) = time.perf_counter(), _cpu()
    yield
    if folder is None:
        return
    own1, kids1 = _cpu()
    worker = os.environ.get("PYTEST_XDIST_WORKER", "main")
    with open(os.path.join(folder, f"{worker}.txt"), "a", encoding="utf-8") as f:
        f.write(f"{time.perf_counter() - t0:.3f} {own1 - own0:.3f} {kids1 - kids0:.3f} {item.nodeid}\n")
