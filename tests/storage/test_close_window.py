"""SIGKILL in the close window (issue 12, class 2): whatever moment the writer dies, the run file opens in
coactbench, with every sample, and, once the final state was recorded, with its final status and hash.

The kills are deterministic: the child process replaces `storage.writer._reached` (a named moment of the
close) or a function the close calls with one that sends itself SIGKILL there. No clock is involved. The
random-moment campaign on `--realtime` runs is benchmarks/campaign_sigkill.py.
"""

from __future__ import annotations

import json
import subprocess
import sys
from pathlib import Path

import h5py
import numpy as np
import pytest

from coactbench.cli import main
from coactbench.storage import read_run, run_files_in
from tests.conftest import PROTOCOLS

SEED = 11
PROTOCOL = PROTOCOLS / "step.yaml"

_PRELUDE = """
import os, signal, sys
import coactbench.storage.writer as writer
def die():
    sys.stdout.flush(); sys.stderr.flush()
    os.kill(os.getpid(), signal.SIGKILL)
"""

# how each case kills the child: code run after the prelude, before the run
KILLS = {
    # the final state is in the SWMR file, which is still flagged open for write
    "after the state is recorded": "writer._reached = lambda step: die() if step == 'state' else None",
    # the SWMR file is closed; no final form yet
    "after the SWMR close": "writer._reached = lambda step: die() if step == 'swmr-closed' else None",
    # half of the copy written
    "in the middle of the copy": """
def half_copy(src, dst):
    data = open(src, 'rb').read()
    with open(dst, 'wb') as fh:
        fh.write(data[: len(data) // 2])
    die()
writer._copy_compressed = half_copy
""",
    # the copy reopened read-write, some of its root attributes rewritten (the moment that used to break files)
    "while the copy's attributes are rewritten": """
import h5py._hl.attrs as attrs
real_setitem = attrs.AttributeManager.__setitem__
armed = {'on': False, 'n': 0}
def setitem(self, key, value):
    if armed['on']:
        armed['n'] += 1
        if armed['n'] == 3:
            die()
    real_setitem(self, key, value)
attrs.AttributeManager.__setitem__ = setitem
writer._reached = lambda step: armed.update(on=True) if step == 'copied' else None
""",
    # the final form complete in the copy, not yet renamed
    "before the rename": "writer._reached = lambda step: die() if step == 'finalised' else None",
    # renamed, the folder not yet fsynced
    "after the rename": "writer._reached = lambda step: die() if step == 'replaced' else None",
}


def _run_killed(out: Path, kill: str) -> subprocess.CompletedProcess:
    code = (
        _PRELUDE
        + kill
        + f"\nfrom coactbench.cli import main\nsys.exit(main(['run', {str(PROTOCOL)!r}, '-o', {str(out)!r}, "
        f"'--seed', '{SEED}', '-q']))\n"
    )
    return subprocess.run([sys.executable, "-c", code], capture_output=True, text=True, timeout=300)


@pytest.fixture(scope="module")
def reference(tmp_path_factory):
    out = tmp_path_factory.mktemp("reference") / "step.h5"
    assert main(["run", str(PROTOCOL), "-o", str(out), "--seed", str(SEED), "-q"]) == 0
    return read_run(out)


@pytest.mark.parametrize("moment", list(KILLS))
def test_a_kill_anywhere_in_the_close_leaves_a_complete_readable_run(tmp_path, reference, moment):
    out = tmp_path / "killed.h5"
    proc = _run_killed(out, KILLS[moment])
    assert proc.returncode == -9, proc.stderr  # it was killed where the case says, not before
    run = read_run(out)
    assert run.status == "complete" and not run.interrupted
    assert run.n == reference.n
    for name in ("t", "command", "constraint", "link", "force", "mode"):
        np.testing.assert_array_equal(run.samples[name], reference.samples[name], err_msg=name)
    assert run.attrs["samples_sha256"] == reference.attrs["samples_sha256"] == run.computed_samples_sha256()
    assert [(e.t, e.code, e.message) for e in run.events] == [(e.t, e.code, e.message) for e in reference.events]
    # the runner's extra attributes (the force zero after the safe stop) are there too
    assert run.attrs["tare_drift_n"] == pytest.approx(reference.attrs["tare_drift_n"])
    # `show` and `analyze` read it like the finished run it is
    assert main(["show", str(out)]) == 0
    assert main(["analyze", str(out)]) == reference_analyze_code(reference)
    # a copy the kill left behind is never taken for a run file
    assert run_files_in(tmp_path) == [out]


def reference_analyze_code(reference) -> int:
    return main(["analyze", str(reference.path)])


@pytest.mark.parametrize("moment", ["after the SWMR close", "after the rename"])
def test_after_the_swmr_close_plain_h5py_opens_the_file(tmp_path, reference, moment):
    out = tmp_path / "killed.h5"
    assert _run_killed(out, KILLS[moment]).returncode == -9
    with h5py.File(out, "r") as f:
        assert f["samples/t"].shape == (reference.n,)
        # the final form says complete at the root; before it, the durable record does (read_run above)
        assert f.attrs["status"] == ("complete" if moment == "after the rename" else "running")


def test_a_kill_before_the_swmr_close_is_recovered_with_its_final_status(tmp_path, reference):
    out = tmp_path / "killed.h5"
    assert _run_killed(out, KILLS["after the state is recorded"]).returncode == -9
    run = read_run(out)
    assert run.left_open and not run.final_form  # plain HDF5 tools refuse it: `recover` copies it
    assert main(["recover", str(out)]) == 0
    with h5py.File(tmp_path / "killed.recovered.h5", "r") as f:
        assert f.attrs["status"] == "complete"
        assert f.attrs["samples_sha256"] == reference.attrs["samples_sha256"]


def test_a_finished_run_is_in_its_final_form_and_leaves_no_copy(tmp_path, reference):
    assert reference.final_form and not reference.left_open and reference.unwritten_rows == 0
    with h5py.File(reference.path, "r") as f:
        assert f.attrs["status"] == "complete"
        assert h5py.check_string_dtype(f["events"].dtype["message"])
    assert not list(reference.path.parent.glob(".*.closing"))


def test_the_copy_a_kill_left_is_shown_beside_the_intact_run(tmp_path, capsys):
    """What the kill before the rename leaves: the run file, whole, and its finished copy under a hidden name,
    which `show` of the folder names as a leftover that may be deleted (it never lists it as a run)."""
    out = tmp_path / "killed.h5"
    assert _run_killed(out, KILLS["before the rename"]).returncode == -9
    copy = tmp_path / ".killed.h5.closing"
    assert copy.is_file()
    assert main(["show", str(tmp_path)]) == 0
    said = capsys.readouterr().out
    assert "1 run file(s)" in said  # the title: the path before it may wrap
    note = next(line for line in said.splitlines() if line.startswith("note: "))
    assert note.startswith(f"note: {copy} (") and note.endswith(
        "MB): the unfinished compressed copy of killed.h5, whose writer was killed while closing it; it may be deleted"
    )
    assert main(["show", str(tmp_path), "--json"]) == 0
    (left,) = json.loads(capsys.readouterr().out)["leftovers"]
    assert left["file"] == copy.name and left["bytes"] == copy.stat().st_size
