"""`coactbench recover`: a real `coactbench run --realtime` killed with SIGKILL, then a clean copy that plain
h5py opens, holding every sample older than a second before the kill; the original is never modified."""

from __future__ import annotations

import hashlib
import signal
import subprocess
import sys
import time
from pathlib import Path

import h5py
import numpy as np
import pytest

from coactbench.cli import main
from coactbench.storage import EVENT_CODES, read_run
from tests.conftest import PROTOCOLS


def _sha(path: Path) -> str:
    return hashlib.sha256(path.read_bytes()).hexdigest()


def _watch_then_kill(out: Path, proc: subprocess.Popen, run_for_s: float) -> tuple[float, float, np.ndarray]:
    """Read the file as a SWMR reader while it is written; kill the writer `run_for_s` after its first samples.

    Returns (the kill's wall time, the earliest wall time the paced clock can have started, the samples
    seen at the last look before the kill). A sample seen at wall time w with time t was made by then, so
    the clock started no later than w - t: the smallest such bound over many looks is the start, up to
    the lateness of a flush.
    """
    deadline = time.monotonic() + 60.0
    while True:
        assert proc.poll() is None, proc.communicate()
        assert time.monotonic() < deadline, "the run never wrote samples"
        try:
            f = h5py.File(out, "r", swmr=True)
            break
        except (OSError, FileNotFoundError):
            time.sleep(0.02)
    start_bound, seen, first_seen = np.inf, np.empty(0), None
    with f:
        t_ds = f["samples/t"]
        while True:
            t_ds.refresh()
            now = time.time()
            if t_ds.shape[0]:
                seen = t_ds[...]
                start_bound = min(start_bound, now - float(seen[-1]))
                first_seen = first_seen or now
            if first_seen is not None and now - first_seen >= run_for_s:
                proc.send_signal(signal.SIGKILL)
                killed_at = time.time()
                break
            time.sleep(0.01)
    proc.wait(timeout=10)
    return killed_at, start_bound, seen


@pytest.mark.realtime
def test_a_killed_run_recovered_opens_in_plain_h5py_with_every_old_sample(tmp_path, capsys):
    out = tmp_path / "killed.h5"
    cmd = [sys.executable, "-m", "coactbench.cli", "run", str(PROTOCOLS / "free.yaml"), "-o", str(out)]
    proc = subprocess.Popen([*cmd, "--realtime", "--quiet"], stdout=subprocess.PIPE, stderr=subprocess.PIPE)
    killed_at, started_by, seen = _watch_then_kill(out, proc, 3.0)
    with pytest.raises(OSError, match="already open for write"):
        h5py.File(out, "r")
    before = _sha(out)
    capsys.readouterr()
    assert main(["show", str(out)]) == 0
    assert "coactbench recover" in capsys.readouterr().out.replace("\n", " ").replace("│", "")

    assert main(["recover", str(out)]) == 0
    copy = tmp_path / "killed.recovered.h5"
    assert capsys.readouterr().out.strip().splitlines()[-1] == str(copy)
    assert _sha(out) == before  # the original is never modified
    killed = read_run(out)
    with h5py.File(copy, "r") as f:  # plain h5py, no SWMR
        assert f.attrs["status"] == "interrupted" and "killed" in f.attrs["status_reason"]
        assert f.attrs["recovered_from_sha256"] == before
        t = f["samples/t"][...]
        for name, values in killed.samples.items():
            np.testing.assert_array_equal(f[f"samples/{name}"][...], values)
    with open(copy, "rb") as fh:  # superblock 0 or 2: the HDF5 1.8 format (SWMR's 3 needs 1.10)
        assert fh.read(9)[8] in (0, 2)
    run = read_run(copy)
    assert run.status == "interrupted" and run.attrs["samples_sha256"] == run.computed_samples_sha256()
    assert run.attrs["samples_sha256"] == killed.computed_samples_sha256()
    assert run.events and all(e.code in EVENT_CODES for e in run.events)
    assert [e.message for e in run.events] == [e.message for e in killed.events]
    # every sample older than a second before the kill: those the clock made before killed_at - 1 s
    assert t.size >= seen.size and np.array_equal(t[: seen.size], seen)
    assert t[-1] >= killed_at - 1.0 - started_by
    assert t[-1] >= 2.0  # 3 s of samples were seen, less a flush


def test_a_closed_run_is_refused_and_nothing_written(example_run, tmp_path, capsys):
    source = tmp_path / "done.h5"
    source.write_bytes(example_run("step").read_bytes())
    assert main(["recover", str(source)]) == 2
    err = capsys.readouterr().err.strip().splitlines()
    assert len(err) == 1 and "done.h5: its writer closed it (status complete)" in err[0]
    assert [p.name for p in tmp_path.iterdir()] == ["done.h5"]


def test_a_missing_file_is_refused(tmp_path, capsys):
    assert main(["recover", str(tmp_path / "nope.h5")]) == 2
    assert "nope.h5: no such file" in capsys.readouterr().err


def test_the_recovered_copy_keeps_the_device_clocks_of_a_serial_run(tmp_path, capsys):
    """A killed run that recorded the devices' clocks (a serial run: usm_board_t, force_frame) is copied
    with them (layout.STAMP_CHANNELS), not only with the core channels."""
    out = tmp_path / "killed.h5"
    script = (
        "import os, random, sys\n"
        "from pathlib import Path\n"
        "from tests.storage.test_sliced_flush import _feed, _writer\n"
        "w = _writer(Path(sys.argv[1]), chunk_rows=200, stamps=True)\n"
        "_feed(w, 1000, random.Random(0))\n"
        "w.flush()\n"
        "os._exit(0)  # killed: the file is never closed\n"
    )
    repo = Path(__file__).resolve().parents[1]
    subprocess.run([sys.executable, "-c", script, str(out)], check=True, cwd=repo, timeout=60)
    killed = read_run(out)
    assert killed.interrupted and killed.n == 1000
    assert main(["recover", str(out)]) == 0
    copy = read_run(tmp_path / "killed.recovered.h5")
    assert copy.n == killed.n
    for name in ("usm_board_t", "force_frame"):
        np.testing.assert_array_equal(copy.samples[name], killed.samples[name])
        assert copy.units[name] == killed.units[name]
