"""The recorder's durable record (decision 0015): the reader trusts its committed counts over the datasets'
extents, and takes the final state from the slot its pointer names. Each case is a writer in a child
process that stops dead (os._exit, as a kill would) at a chosen point."""

from __future__ import annotations

import subprocess
import sys
from pathlib import Path

import numpy as np
import pytest

from coactbench.storage import read_run
from coactbench.storage.reader import read_attrs

_WRITER = """
import os, sys
import numpy as np
from coactbench.storage import RunWriter
w = RunWriter(sys.argv[1], attrs={"kind": "step", "name": "durable", "sample_hz": 1000.0},
              protocol_yaml="kind: step\\n", rig_yaml="rig_id: test\\n", chunk_rows=1024)
def rows(a, b):
    for k in range(a, b):
        w.append(k * 1e-3, 1.0, 2.0, 3.0 + k, (0.1, 0.2, 0.3 + k), 1, 0.0)
"""


def _child(tmp_path: Path, body: str) -> Path:
    out = tmp_path / "run.h5"
    done = subprocess.run(
        [sys.executable, "-c", _WRITER + body + "\nos._exit(0)\n", str(out)], capture_output=True, text=True
    )
    assert done.returncode == 0, done.stderr
    return out


def test_rows_in_the_extent_past_the_committed_count_are_left_out(tmp_path):
    # the second flush reaches the file, but its count is never committed (as when its write failed)
    out = _child(
        tmp_path,
        "rows(0, 3000); w.event(1.0, 'info', 'kept'); w.flush()\n"
        "w._commit = lambda: None\n"
        "rows(3000, 5000); w.event(4.0, 'info', 'not committed'); w.flush()\n",
    )
    run = read_run(out)
    assert run.n == 3000 and run.unwritten_rows == 2000
    np.testing.assert_array_equal(run.samples["link"], 3.0 + np.arange(3000))
    assert [e.message for e in run.events] == ["kept"]
    assert run.interrupted and run.status == "interrupted"


def test_every_committed_row_reads_and_the_hash_of_a_killed_run_is_of_what_it_holds(tmp_path):
    out = _child(tmp_path, "rows(0, 2500); w.flush(); rows(2500, 2600)\n")  # the last 100 rows never flushed
    run = read_run(out)
    assert run.n == 2500 and run.unwritten_rows == 0
    np.testing.assert_array_equal(run.samples["force"][:, 2], 0.3 + np.arange(2500))
    assert run.samples_sha256 == run.computed_samples_sha256()


@pytest.mark.parametrize("states", [["failed"], ["aborted", "failed"], ["aborted", "complete", "failed"]])
def test_the_last_state_recorded_is_the_one_read(tmp_path, states):
    body = "rows(0, 1500); w.flush()\n" + "".join(
        f"w._record_state({{'status': {s!r}, 'status_reason': 'because {s}', 'tare_drift_n': 0.5}})\n" for s in states
    )
    out = _child(tmp_path, body)
    run = read_run(out)
    assert run.status == states[-1] and not run.interrupted and not run.final_form
    assert run.attrs["status_reason"] == f"because {states[-1]}" and run.attrs["tare_drift_n"] == 0.5
    assert read_attrs(out)["status"] == states[-1]  # the catalog's view, too


def test_events_the_table_could_not_take_come_from_the_state(tmp_path):
    out = _child(
        tmp_path,
        "rows(0, 1100); w.event(0.5, 'info', 'in the table'); w.flush()\n"
        "w.event(1.0, 'error', 'after the fault', code='safe_stop', values={'link_deg': 2.5})\n"
        "w._record_state({'status': 'failed', 'status_reason': 'recorder fault'})\n",
    )
    run = read_run(out)
    assert [(e.message, e.code, e.values) for e in run.events] == [
        ("in the table", "info", {}),
        ("after the fault", "safe_stop", {"link_deg": 2.5}),
    ]


@pytest.mark.parametrize(
    "damage",
    [
        "os.pwrite(w._fd, np.array([1500, 0, (7 << 32) | 10], '<i8').tobytes(), w._committed_at)",  # no slot 7
        "os.pwrite(w._fd, np.array([1500, 0, (1 << 32) | 99999], '<i8').tobytes(), w._committed_at)",  # too long
        "os.pwrite(w._fd, b'{not json', w._state_at); "
        "os.pwrite(w._fd, np.array([1500, 0, (1 << 32) | 9], '<i8').tobytes(), w._committed_at)",
    ],
    ids=["slot", "length", "json"],
)
def test_a_state_that_does_not_read_is_no_state_and_the_rows_still_read(tmp_path, damage):
    out = _child(tmp_path, f"rows(0, 1500); w.flush()\n{damage}\n")
    run = read_run(out)
    assert run.n == 1500 and run.interrupted
