"""A pytest plugin for benchmarks/bench_suite.py: each test's wall time and the CPU its worker spent on it.

Written per worker to $COACTBENCH_SUITE_CPU_DIR/<worker>.txt, a line per test: wall s, the worker's
own CPU s, the CPU s of the processes it started and waited for, the test's node id. Also, in
<worker>.runs, a line per simulated or recorded run made in the worker's own process (runner.run_protocol,
not the `coactbench run` processes a test starts): its CPU s and what it ran (the protocol, the rig, the
seed, the devices), so that the benchmark can tell how much of the suite a faster simulator could save.
"""

from __future__ import annotations

import hashlib
import os
import resource
import sys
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


def pytest_configure(config):
    folder = os.environ.get("COACTBENCH_SUITE_CPU_DIR")
    if folder is None:
        return
    import coactbench.runner as runner

    original = runner.run_protocol
    path = os.path.join(folder, f"{os.environ.get('PYTEST_XDIST_WORKER', 'main')}.runs")

    def run_protocol(loaded, rig, devices, out, *args, **kwargs):
        start = time.process_time()
        try:
            return original(loaded, rig, devices, out, *args, **kwargs)
        finally:
            what = hashlib.sha256(
                "\0".join(
                    (
                        loaded.model.model_dump_json(),
                        getattr(rig, "text", ""),
                        str(kwargs.get("seed")),
                        type(devices).__name__,
                    )
                ).encode()
            ).hexdigest()[:16]
            with open(path, "a", encoding="utf-8") as f:
                f.write(f"{time.process_time() - start:.4f} {what} {loaded.model.kind}\n")

    runner.run_protocol = run_protocol
    for module in list(sys.modules.values()):  # those that imported the name already
        if getattr(module, "run_protocol", None) is original:
            module.run_protocol = run_protocol
