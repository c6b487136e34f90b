"""The recorder on a loop that keeps real time: the flush written in slices (RunWriter(sliced=True),
decision 0021), with the crash guarantees of the flush written at once, and the devices' clocks
recorded as optional channels."""

from __future__ import annotations

import errno
import os
import random
from pathlib import Path

import numpy as np
import pytest

from coactbench.storage import RecorderError, RunWriter, read_run
from coactbench.storage import writer as writer_module


def _writer(path: Path, **kwargs) -> RunWriter:
    return RunWriter(
        path,
        attrs={"kind": "step", "name": "sliced", "sample_hz": 1000.0},
        protocol_yaml="kind: step\n",
        rig_yaml="rig_id: test\n",
        **kwargs,
    )


def _feed(w: RunWriter, n: int, rng: random.Random, *, slack: bool = True) -> None:
    """n rows (with the stamps, and an event now and then), the loop's slack given to the slices at random."""
    for i in range(n):
        t = i / 1000
        w.append(t, 0.5 * i, 0.25 * i, -0.1 * i, (0.01 * i, 0.0, -1.0), i % 3, 1e-5 * i, None, (1.5 + t, 3 + i))
        if i % 97 == 0:
            w.event(t, "info", f"event at row {i}", values={"row": i})
        if slack and w.flushing and rng.random() < 0.5:
            w.flush_step()


@pytest.mark.parametrize("flush_rows", [64, 500])
def test_a_sliced_flush_writes_the_file_a_flush_at_once_writes(tmp_path, flush_rows):
    files = {}
    for sliced in (False, True):
        w = _writer(tmp_path / f"sliced-{sliced}.h5", chunk_rows=flush_rows, stamps=True, sliced=sliced)
        _feed(w, 3001, random.Random(1))
        assert w.sliced == sliced
        w.close("complete")
        files[sliced] = read_run(w.path)
    at_once, sliced_run = files[False], files[True]
    assert sliced_run.n == at_once.n == 3001
    for name in ("t", "command", "constraint", "link", "force", "mode", "tick_late", "usm_board_t", "force_frame"):
        assert np.array_equal(sliced_run.samples[name], at_once.samples[name]), name
    assert sliced_run.samples["force_frame"].dtype.kind == "i" and sliced_run.samples["force_frame"][5] == 8
    assert sliced_run.units["usm_board_t"] == "s" and sliced_run.units["force_frame"] == "frames"
    assert sliced_run.attrs["samples_sha256"] == at_once.attrs["samples_sha256"]
    assert sliced_run.attrs["samples_sha256"] == sliced_run.computed_samples_sha256()
    assert [(e.t, e.message, e.values) for e in sliced_run.events] == [
        (e.t, e.message, e.values) for e in at_once.events
    ]


def test_slices_are_written_only_when_the_loop_asks_and_counted_only_when_whole(tmp_path):
    w = _writer(tmp_path / "steps.h5", chunk_rows=100, sliced=True)
    _feed(w, 100, random.Random(0), slack=False)
    assert w.flushing and w.n_rows == 0  # the batch is taken, nothing written yet
    steps = 0
    while w.flush_step():
        steps += 1
        assert w.n_rows == 0  # rows count once HDF5's flush is done, in the last slice
    assert w.n_rows == 100 and not w.flushing
    assert steps >= len(w.channels)  # the columns, the reservation, a channel at a time, the record
    w.close("complete")


def test_a_batch_the_loop_gives_no_slack_is_finished_within_the_lag(tmp_path, monkeypatch):
    monkeypatch.setattr(writer_module, "SLICE_LAG_S", 0.0)
    w = _writer(tmp_path / "lag.h5", chunk_rows=50, sliced=True)
    _feed(w, 50, random.Random(0), slack=False)
    assert w.flushing and w.n_rows == 0
    _feed(w, 1, random.Random(0), slack=False)  # the next row: the batch waited long enough
    assert not w.flushing and w.n_rows == 50
    w.close("complete")
    assert read_run(w.path).n == 51


def test_a_slice_that_finds_no_room_is_the_recorder_error_and_keeps_every_committed_row(tmp_path, monkeypatch):
    """The disk fills at the third flush's reservation: flush_step raises RecorderError (an OSError,
    which the runner turns into the recorder fault), every later write is refused, and the file
    reads `failed` with every row of the first two flushes, identical to the rows given."""
    calls = {"n": 0}
    real = os.posix_fallocate

    def fallocate(fd, offset, length):
        calls["n"] += 1
        if calls["n"] == 3:
            raise OSError(errno.ENOSPC, os.strerror(errno.ENOSPC))
        return real(fd, offset, length)

    monkeypatch.setattr(writer_module.os, "posix_fallocate", fallocate)
    w = _writer(tmp_path / "full.h5", chunk_rows=200, stamps=True, sliced=True)
    rng = random.Random(0)
    with pytest.raises(RecorderError, match="No space left on device") as raised:
        _feed(w, 1000, rng)
        w.flush()
    assert isinstance(raised.value, OSError)
    assert w.n_rows == 400
    with pytest.raises(RecorderError, match="No space left on device"):
        w.flush()  # refused without asking HDF5 for anything
    with pytest.raises(RecorderError):
        w.close("failed", "recorder fault: cannot write the run file (No space left on device)")
    run = read_run(w.path)
    assert run.status == "failed" and run.n == 400
    assert np.array_equal(run.samples["t"], np.arange(400) / 1000)
    assert np.array_equal(run.samples["usm_board_t"], 1.5 + np.arange(400) / 1000)
    assert run.attrs["samples_sha256"] == run.computed_samples_sha256()


def test_a_file_without_the_device_clocks_reads_without_them(tmp_path):
    w = _writer(tmp_path / "plain.h5")
    w.append(0.0, 0, 0, 0, (0, 0, 0), 0, 0.0, None, (1.0, 2))  # stamps a writer without them ignores
    w.close("complete")
    run = read_run(w.path)
    assert "usm_board_t" not in run.samples and "force_frame" not in run.samples
    with pytest.raises(KeyError):
        read_run(w.path, channels=["t"]).samples["usm_board_t"]


def test_rows_appended_as_a_block_have_no_device_clock(tmp_path):
    w = _writer(tmp_path / "block.h5", stamps=True)
    z = np.zeros(3)
    w.append_block(z, z, z, z, np.zeros((3, 3)), np.zeros(3, dtype="u1"))
    w.close("complete")
    run = read_run(w.path)
    assert np.all(np.isnan(run.samples["usm_board_t"])) and list(run.samples["force_frame"]) == [-1, -1, -1]
