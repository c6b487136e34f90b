"""Shared fixtures: the example protocols run once per test session on the simulated rig."""

from __future__ import annotations

import os
from pathlib import Path

import pytest

from coactbench.backends import open_devices
from coactbench.protocol import load_protocol
from coactbench.rig import load_rig
from coactbench.runner import run_protocol

REPO = Path(__file__).resolve().parents[1]
PROTOCOLS = REPO / "protocols"
EXAMPLES = ("step", "mls", "free", "sweep", "wall")


@pytest.fixture(scope="session")
def paper_rig():
    """The paper rig without run-to-run scatter: every run is exactly the nominal physics."""
    return load_rig("paper-usm-linear")


@pytest.fixture(scope="session")
def builtin_rig():
    """The built-in rig as users get it, with its seeded run-to-run scatter."""
    return load_rig()


def _runs_of(folder: Path, rig):
    made: dict[str, Path] = {}

    def get(name: str, seed: int = 0) -> Path:
        key = f"{name}-{seed}"
        if key not in made:
            loaded = load_protocol(PROTOCOLS / f"{name}.yaml", rig.config)
            devices = open_devices("sim", rig, loaded.model, seed)
            path = folder / f"{key}.h5"
            run_protocol(loaded, rig, devices, path, seed=seed)
            made[key] = path
        return made[key]

    return get


@pytest.fixture(scope="session")
def example_run(tmp_path_factory, paper_rig):
    """example_run("wall") -> path of a run of protocols/wall.yaml (seed 0) on the linear rig, made once."""
    return _runs_of(tmp_path_factory.mktemp("example_runs"), paper_rig)


@pytest.fixture(scope="session")
def builtin_run(tmp_path_factory, builtin_rig):
    """builtin_run("mls") -> the same on the built-in rig (its nonlinear USM and its scatter), made once."""
    return _runs_of(tmp_path_factory.mktemp("builtin_runs"), builtin_rig)


REALTIME_GROUP = "realtime"
# niceness of an xdist worker once it runs a test that is not real-time (docs/decisions/0018)
CPU_WORKER_NICE = 10


def _is_xdist_worker(config) -> bool:
    return hasattr(config, "workerinput")  # xdist sets it on its workers (and sets numprocesses to None there)


def pytest_collection_modifyitems(config, items):
    """Under pytest-xdist (.ci/run's -n), the real-time tests are one group (`--dist loadgroup`): one worker runs
    them one after the other, mostly waiting on the clock, while the others take the CPU-bound tests
    (docs/decisions/0018). A plain `pytest` keeps the files' order and adds nothing."""
    if not _is_xdist_worker(config):
        return
    for item in items:
        if item.get_closest_marker("realtime") is not None:
            item.add_marker(pytest.mark.xdist_group(REALTIME_GROUP))


_niced = False


def pytest_runtest_setup(item):
    """An xdist worker lowers its priority (and its children's) before its first test that is not real-time, so
    that the real-time runs keep their schedule beside the CPU-bound tests; a worker never raises it again, so
    the real-time group runs first on its worker, and a plain `pytest` is left as it is."""
    global _niced
    if _niced or not _is_xdist_worker(item.config) or item.get_closest_marker("realtime") is not None:
        return
    os.nice(CPU_WORKER_NICE)
    _niced = True
