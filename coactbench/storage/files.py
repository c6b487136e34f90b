"""File-system helpers around run files and the files made from them: run file names and
timestamps, the disk-space and file-size check before a run, the operating system's reason
for a failed write, atomic text and JSON writes (analyses, reports), a folder's run files, and
where a run's analysis lives.
"""

from __future__ import annotations

import hashlib
import json
import os
import re
import tempfile
from datetime import UTC, datetime
from pathlib import Path
from typing import Any

import numpy as np

from ..errors import InputError
from .layout import CHANNELS


def utc_now() -> str:
    return datetime.now(UTC).strftime("%Y-%m-%dT%H:%M:%S.%fZ")


def run_file_name(protocol_name: str, when: datetime | None = None) -> str:
    when = when or datetime.now(UTC)
    return f"{when.strftime('%Y%m%dT%H%M%SZ')}_{protocol_name}.h5"


def file_sha256(path: Path) -> str:
    """The SHA-256 of a file's bytes, read a megabyte at a time (a run file may be hundreds of MB)."""
    digest = hashlib.sha256()
    with open(path, "rb") as fh:
        for block in iter(lambda: fh.read(1 << 20), b""):
            digest.update(block)
    return digest.hexdigest()


def file_identity(path: Path) -> tuple[int, int] | None:
    """(size, mtime in ns) of a file, or None where it cannot be read: what says it is still the file once seen."""
    try:
        st = path.stat()
    except OSError:
        return None
    return st.st_size, st.st_mtime_ns


def os_error_reason(exc: BaseException) -> str:
    """The operating system's reason for a failed file operation, e.g. 'No space left on device',
    also when it sits inside h5py's paragraph around it."""
    found = re.search(r"error message = '([^']+)'", str(exc))
    if found:
        return found.group(1)
    errno = getattr(exc, "errno", None)
    return os.strerror(errno) if errno else str(exc).splitlines()[0]


def estimated_run_bytes(n_rows: int, n_truth: int, chunk_rows: int = 4096) -> int:
    """An upper bound of a run file's size while it is written: every channel's chunks filled, plus 1 MB for the rest.

    The SWMR file is uncompressed; the final form the close writes in its place is compressed
    (decision 0020): about half its channels' bytes for a simulated run with its truth.
    """
    chunks = -(-max(n_rows, 1) // chunk_rows) * chunk_rows
    row = sum(np.dtype(dtype).itemsize * int(np.prod(shape)) for _, dtype, shape, _ in CHANNELS) + 8 * n_truth
    return chunks * row + 1_000_000


def check_room_for(path: Path, n_bytes: int) -> None:
    """Refuse (InputError) a run whose file would not fit: the disk's free space, or the process's file-size limit.

    Checked before anything moves: a disk that fills mid-run takes the HDF5 file's metadata
    with it, and the run is lost.
    """
    import resource
    import shutil

    folder = Path(path).absolute().parent
    while not folder.exists() and folder != folder.parent:
        folder = folder.parent
    need = f"the run file needs up to {n_bytes / 1e6:.1f} MB"
    free = shutil.disk_usage(folder).free
    if free < n_bytes:
        raise InputError(
            f"{path}: {need} and only {free / 1e6:.1f} MB are free on that disk; "
            f"free some space or write elsewhere (--out)"
        )
    soft, _ = resource.getrlimit(resource.RLIMIT_FSIZE)
    if soft != resource.RLIM_INFINITY and soft < n_bytes:
        raise InputError(f"{path}: {need} and this process may write files of at most {soft / 1e6:.1f} MB (ulimit -f)")


def write_text_atomic(path: Path, text: str) -> None:
    """Write text beside its final place, then rename: readers never see half a file.

    The file gets the permissions of any file the user creates (0666 less the umask), not
    the private 0600 of a temporary file: analyses and reports are for sharing.
    """
    path = Path(path)
    fd, tmp = tempfile.mkstemp(prefix=f".{path.name}.", suffix=".tmp", dir=path.parent)
    try:
        umask = os.umask(0)
        os.umask(umask)
        os.fchmod(fd, 0o666 & ~umask)
        with os.fdopen(fd, "w", encoding="utf-8") as fh:
            fh.write(text)
        os.replace(tmp, path)
    except BaseException:
        try:
            os.unlink(tmp)
        except OSError:
            pass
        raise


def write_json_atomic(path: Path, data: Any) -> None:
    """`data` as indented JSON, written atomically (NaN is refused: JSON has none)."""
    write_text_atomic(path, json.dumps(data, indent=2, sort_keys=False, allow_nan=False) + "\n")


def run_files_in(folder: Path, *, give: str = "run files") -> list[Path]:
    """The run files (*.h5) of a folder, sorted by name (that is, by start time); a missing folder is an InputError."""
    folder = Path(folder)
    if not folder.is_dir():
        raise InputError(f"{folder}: no such folder; give {give}, or run `coactbench run` first")
    return sorted(folder.glob("*.h5"))


def analysis_path(run_path: Path | str) -> Path:
    run_path = Path(run_path)
    return run_path.with_name(run_path.name.removesuffix(".h5") + ".analysis.json")
