"""coactbench.pool: which protocols start a sweep's fork server early, how `run`'s command line is read for it, and
the server deaf to Ctrl-C (a press during its start held for the caller)."""

from __future__ import annotations

from pathlib import Path

import pytest

from coactbench import cli, kinds, pool
from coactbench.kinds.base import Kind

REPO = Path(__file__).resolve().parents[1]


def test_the_sweep_kinds_are_the_kinds_that_expand_into_points():
    expanding = {name for name, kind in kinds.all_kinds().items() if type(kind).points is not Kind.points}
    assert expanding == set(pool.SWEEP_KINDS)


@pytest.mark.parametrize("example", sorted((REPO / "protocols").glob("*.yaml")), ids=lambda p: p.stem)
def test_every_examples_kind_is_read_from_its_text(example):
    from coactbench.protocol import load_protocol
    from coactbench.rig import load_rig

    loaded = load_protocol(example, load_rig().config)
    assert pool.protocol_kind(str(example)) == loaded.model.kind


@pytest.mark.parametrize(
    ("text", "kind"),
    [
        ("kind: z_width\nname: a\n", "z_width"),
        ("# a comment\nname: a\nkind: 'z_width'  # the grid\n", "z_width"),
        ('kind: "step"\n', "step"),
        ("name: a\noperator:\n  kind: z_width\n", None),  # not at the top level
        ("name: a\n", None),
        ("kind:\n", None),
    ],
)
def test_the_kind_is_the_top_level_key(tmp_path, text, kind):
    path = tmp_path / "p.yaml"
    path.write_text(text, encoding="utf-8")
    assert pool.protocol_kind(str(path)) == kind


def test_an_unreadable_protocol_names_no_kind(tmp_path):
    assert pool.protocol_kind(str(tmp_path / "missing.yaml")) is None
    binary = tmp_path / "b.yaml"
    binary.write_bytes(b"kind: \xff\xfe\n")
    assert pool.protocol_kind(str(binary)) is None
    assert pool.warm_up_for_sweep(str(tmp_path / "missing.yaml")) is False


@pytest.mark.parametrize(
    ("args", "protocol"),
    [
        (["run", "zw.yaml"], "zw.yaml"),
        (["--debug", "run", "--rig", "r.yaml", "zw.yaml", "-q"], "zw.yaml"),
        (["run", "--seed", "3", "-o", "out", "zw.yaml"], "zw.yaml"),
        (["run", "--out=runs", "--workers", "2", "zw.yaml"], "zw.yaml"),
        (["run", "zw.yaml", "--workers", "1"], None),
        (["run", "zw.yaml", "--workers=1"], None),
        (["run", "zw.yaml", "--scheduler", "tcp://h:8786"], None),
        (["run", "zw.yaml", "--device", "serial"], None),
        (["run", "zw.yaml", "--dry-run"], None),
        (["run", "--help"], None),
        (["run"], None),
    ],
)
def test_run_starts_a_sweeps_fork_server_only_where_the_sweep_would_use_one(monkeypatch, args, protocol):
    seen: list[str] = []
    monkeypatch.setattr(pool, "warm_up_for_sweep", lambda path: seen.append(path) or True)
    cli._warm_up_a_sweeps_pool(args)
    assert seen == ([protocol] if protocol else [])


def _python(code: str) -> list[str]:
    import subprocess
    import sys

    done = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True, timeout=120)
    assert done.returncode == 0, done.stderr
    return done.stdout.split()


def test_the_fork_server_is_deaf_to_ctrl_c_and_this_process_is_as_it_was():
    """A terminal's Ctrl-C reaches the whole process group: the server (and so an idle worker) ignores it,
    this process keeps its handler and its signal mask."""
    seen = _python(
        "import signal\n"
        "from multiprocessing import forkserver\n"
        "from coactbench import pool\n"
        "pool.warm_up(())\n"
        "pid = forkserver._forkserver._forkserver_pid\n"
        "status = dict(line.split(':\\t') for line in open(f'/proc/{pid}/status').read().splitlines() if ':\\t' in line)\n"
        "bit = 1 << (signal.SIGINT - 1)\n"
        "print(bool(int(status['SigIgn'], 16) & bit), signal.getsignal(signal.SIGINT) is signal.default_int_handler,\n"
        "      signal.SIGINT in signal.pthread_sigmask(signal.SIG_BLOCK, set()))\n"
    )
    assert seen == ["True", "True", "False"]


def test_a_ctrl_c_while_the_server_starts_reaches_this_process_after():
    seen = _python(
        "import os, signal\n"
        "from multiprocessing import forkserver\n"
        "from coactbench import pool\n"
        "before = os.environ.get('OPENBLAS_NUM_THREADS')\n"
        "forkserver.ensure_running = lambda: os.kill(os.getpid(), signal.SIGINT)  # pressed during the start\n"
        "try:\n"
        "    pool.start_fork_server_single_threaded()\n"
        "    print('lost')\n"
        "except KeyboardInterrupt:\n"
        "    print('interrupted')\n"
        "print(signal.getsignal(signal.SIGINT) is signal.default_int_handler, os.environ.get('OPENBLAS_NUM_THREADS') == before)\n"
    )
    assert seen == ["interrupted", "True", "True"]  # and the environment as it was
