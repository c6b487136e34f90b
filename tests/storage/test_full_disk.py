"""A disk that fills during a run (issue 12, class 1): every sample written before the fault reads back
identical, nothing that was not written looks like data, and `show` and the run's status say why.

Two ways to fill it. A file-size limit (RLIMIT_FSIZE) always works; a small tmpfs is the real thing and
needs root (mount), which CI has; without it those cases are skipped and say so. In both the run's
pre-flight room check is switched off in the child process, so the run starts and the disk fills
mid-run, as when something else fills it.
"""

from __future__ import annotations

import contextlib
import io
import os
import resource
import signal
import subprocess
import sys
import uuid
from pathlib import Path

import h5py
import numpy as np
import pytest

from coactbench.cli import main
from coactbench.storage import read_run
from tests.conftest import PROTOCOLS

SEED = 5
PROTOCOL = PROTOCOLS / "free.yaml"  # 30 s at 1 kHz with the simulator's truth: about 3 MB


def _run_unchecked(
    out: Path, limit_bytes: int | None = None, protocol: Path = PROTOCOL, *extra: str
) -> subprocess.CompletedProcess:
    """`coactbench run` in a child whose room check is off (and whose files are limited to `limit_bytes`)."""

    def small_files_only() -> None:
        signal.signal(signal.SIGXFSZ, signal.SIG_IGN)  # a write past the limit fails (EFBIG) instead of killing
        if limit_bytes is not None:
            resource.setrlimit(resource.RLIMIT_FSIZE, (limit_bytes, limit_bytes))

    code = (
        "import sys; import coactbench.runner as runner; runner.check_room_for = lambda *a: None; "
        "from coactbench.cli import main; "
        f"sys.argv = ['coactbench', 'run', {str(protocol)!r}, '-o', {str(out)!r}, '--seed', '{SEED}', '-q', "
        f"*{list(extra)!r}]; "
        "raise SystemExit(main())"
    )
    return subprocess.run(
        [sys.executable, "-c", code], preexec_fn=small_files_only, capture_output=True, text=True, timeout=300
    )


@pytest.fixture(scope="module")
def reference(tmp_path_factory):
    """The same run (protocol, seed) on a disk with room: what every kept sample must equal."""
    out = tmp_path_factory.mktemp("reference") / "free.h5"
    assert main(["run", str(PROTOCOL), "-o", str(out), "--seed", str(SEED), "-q"]) == 0
    return read_run(out)


def _show(path: Path, *args: str) -> str:
    """What `coactbench show PATH ARGS` prints (it must exit 0)."""
    printed = io.StringIO()
    with contextlib.redirect_stdout(printed):
        code = main(["show", str(path), *args])
    assert code == 0, printed.getvalue()
    return printed.getvalue()


def _check_faulted(out: Path, proc: subprocess.CompletedProcess, reference, reason: str) -> int:
    """The checks every full-disk run must pass; returns the number of samples kept."""
    assert proc.returncode == 1, proc.stderr  # a recorder fault, not a crash in HDF5's teardown (-11)
    assert proc.stderr.splitlines() == [
        f"error: run failed: recorder fault: cannot write the run file ({reason}); "
        f"the motor was stopped, and {out} may be incomplete"
    ]
    run = read_run(out)
    assert run.status == "failed" and not run.interrupted
    assert run.attrs["status_reason"] == f"recorder fault: cannot write the run file ({reason})"
    n = run.n
    assert n < reference.n
    # every sample written before the fault reads back identical, in every channel and the truth
    for name in ("t", "command", "constraint", "link", "force", "mode"):
        np.testing.assert_array_equal(run.samples[name], reference.samples[name][:n], err_msg=name)
    for name, values in run.truth.items():
        np.testing.assert_array_equal(values, reference.truth[name][:n], err_msg=name)
    # and nothing that was not written looks like data: no zero rows, the time strictly increasing
    assert np.all(np.diff(run.samples["t"]) > 0)
    assert not np.any(np.all(run.samples["force"] == 0, axis=1))
    # the hash it records is the hash of what it holds
    assert run.attrs["samples_sha256"] == run.computed_samples_sha256()
    # the safe stop after the fault is in its events, recorded where no new disk space was needed
    assert any(e.code == "safe_stop" and e.level == "info" for e in run.events)
    # `show` reports the fault: the status, the reason, and what the file holds (in this process: what it prints
    # does not depend on the process, and a `show` subprocess costs its start-up, twice per faulted run)
    shown = _show(out)
    flat = " ".join(shown.replace("│", " ").split())
    assert "failed" in flat and f"recorder fault: cannot write the run file ({reason})" in flat
    assert f"the file holds the {n} samples" in flat
    assert '"recorder_fault": "the file holds the' in _show(out, "--json")
    return n


@pytest.mark.parametrize("limit_bytes", [800_000, 1_400_000, 2_300_000])
def test_a_file_size_limit_reached_mid_run_keeps_every_sample_before_it(tmp_path, reference, limit_bytes):
    out = tmp_path / "limited.h5"
    proc = _run_unchecked(out, limit_bytes)
    assert _check_faulted(out, proc, reference, "File too large") >= 4096  # at least the first flush's rows
    # the writer could close the file (the flush that failed never reached HDF5): plain h5py opens it
    with h5py.File(out, "r") as f:
        assert f["samples/t"].shape[0] == read_run(out).n


def test_a_limit_below_the_first_flush_keeps_no_sample_and_still_reads_failed(tmp_path, reference):
    out = tmp_path / "tiny.h5"
    proc = _run_unchecked(out, 150_000)
    assert _check_faulted(out, proc, reference, "File too large") == 0


# a 5 s step run: its rows pass the first 4096-row chunk, so a flush late in the run must reserve new chunks
PACED_STEP = """\
kind: step
name: paced-full
command_hz: 100
sample_hz: 1000
settle_s: 0.2
amplitudes_deg: [1, 4, 8]
hold_s: 0.8
return_to_zero: true
"""


@pytest.mark.realtime
def test_a_file_size_limit_reached_by_the_paced_loop_keeps_every_sample_before_it(tmp_path):
    """On the wall clock (`--realtime`, as on the serial rig) the flush is written in slices in the
    loop's slack (decision 0021): the limit reached at the flush that starts the second chunks is
    the same recorder fault, with every sample before it, as the flush at once gives."""
    protocol = tmp_path / "paced.yaml"
    protocol.write_text(PACED_STEP)
    # the reference takes the per-tick loop, as --realtime does (the block-stepped one agrees with it
    # in /truth to 1e-13 only: decision 0019)
    from coactbench.backends import open_devices
    from coactbench.protocol import load_protocol
    from coactbench.rig import load_rig
    from coactbench.runner import run_protocol

    rig = load_rig()
    loaded = load_protocol(protocol, rig.config)
    reference_path = tmp_path / "reference.h5"
    devices = open_devices("sim", rig, loaded.model, SEED)
    run_protocol(loaded, rig, devices, reference_path, seed=SEED, block_stepping=False)
    reference = read_run(reference_path)
    out = tmp_path / "limited.h5"
    proc = _run_unchecked(out, 1_000_000, protocol, "--realtime")
    assert _check_faulted(out, proc, reference, "File too large") >= 4000  # the flushes within the first chunks


# ---- a real, small file system ----------------------------------------------------------------


def _mount_tmpfs(folder: Path, size: str) -> str | None:
    """Mount a tmpfs of `size` on folder; the reason it cannot be done, or None."""
    if os.geteuid() != 0:
        return "mounting a small tmpfs needs root"
    done = subprocess.run(["mount", "-t", "tmpfs", "-o", f"size={size}", "tmpfs", str(folder)], capture_output=True)
    if done.returncode:
        return f"mount -t tmpfs failed: {done.stderr.decode(errors='replace').strip()}"
    return None


@pytest.fixture
def small_disk(tmp_path):
    """A 2 MB tmpfs, unmounted at teardown; skipped (with the reason) where it cannot be mounted."""
    folder = tmp_path / f"disk-{uuid.uuid4().hex[:8]}"
    folder.mkdir()
    why = _mount_tmpfs(folder, "2m")
    if why:
        pytest.skip(why)
    try:
        yield folder
    finally:
        subprocess.run(["umount", "-l", str(folder)], check=False)


def _ballast(folder: Path, n_bytes: int) -> None:
    """Fill part of the disk first, as another program would."""
    if n_bytes:
        (folder / "ballast.bin").write_bytes(b"\xa5" * n_bytes)


@pytest.mark.parametrize("ballast_bytes", [0, 700_000, 1_500_000])
def test_a_small_file_system_filled_mid_run_keeps_every_sample_before_the_fault(small_disk, reference, ballast_bytes):
    _ballast(small_disk, ballast_bytes)
    out = small_disk / "full.h5"
    proc = _run_unchecked(out)
    n = _check_faulted(out, proc, reference, "No space left on device")
    run = read_run(out)
    # the root attributes still say running (there was no room to rewrite them); `recover` copies what
    # it holds, here to the roomier disk, and the copy keeps the fault's status and reason
    assert not run.final_form
    copy = small_disk.parent / f"{small_disk.name}-recovered.h5"
    assert main(["recover", str(out), "-o", str(copy)]) == 0
    with h5py.File(copy, "r") as f:  # plain h5py opens it
        assert f.attrs["status"] == "failed" and "No space left on device" in f.attrs["status_reason"]
        assert f["samples/t"].shape == (n,)
        np.testing.assert_array_equal(f["samples/link"][...], reference.samples["link"][:n])


def test_a_run_whose_final_copy_has_no_room_stays_readable_and_complete(small_disk, tmp_path):
    """The run fits, but the close's copy does not: the SWMR file stays, and reads complete with its hash."""
    out = small_disk / "step.h5"
    proc = _run_unchecked(out, protocol=PROTOCOLS / "step.yaml")
    assert proc.returncode == 0, proc.stderr
    size = out.stat().st_size
    free = os.statvfs(small_disk).f_bavail * os.statvfs(small_disk).f_frsize
    assert free < size + 1_000_000  # the copy would not have fitted
    run = read_run(out)
    assert run.status == "complete" and run.attrs["samples_sha256"] == run.computed_samples_sha256()
    ref = tmp_path / "step.h5"
    assert main(["run", str(PROTOCOLS / "step.yaml"), "-o", str(ref), "--seed", str(SEED), "-q"]) == 0
    assert run.attrs["samples_sha256"] == read_run(ref).attrs["samples_sha256"]
    assert [e.code for e in run.events] == [e.code for e in read_run(ref).events]
    assert not list(small_disk.glob(".*.closing"))


def test_an_import_onto_a_full_file_system_is_one_line_and_leaves_nothing(small_disk, tmp_path):
    rows = ["t,link,force_z"] + [f"{k * 0.001:.3f},{0.022 * (k // 10)},0.3" for k in range(60_000)]
    csv_path = tmp_path / "free.csv"
    csv_path.write_text("\n".join(rows) + "\n")
    out = small_disk / "free.h5"
    proc = subprocess.run(
        [sys.executable, "-m", "coactbench.cli", "import", str(csv_path), "--kind", "free_space", "-o", str(out)],
        capture_output=True,
        text=True,
        timeout=300,
    )
    assert proc.returncode == 1, proc.stderr
    assert proc.stderr.splitlines() == [
        f"error: {out}: cannot write the run file (No space left on device); nothing was written"
    ]
    assert list(small_disk.iterdir()) == []
