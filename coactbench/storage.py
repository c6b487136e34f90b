"""Run files (DESIGN 3.3): the HDF5 writer used by the runner and the reader used by everything else.

The writer opens the file in HDF5's single-writer/multiple-reader (SWMR) mode: the file on
disk is consistent at every moment, so a run killed at any point (even SIGKILL) still
opens and holds every sample flushed so far; the recorder flushes at least once a second.
SWMR forbids new objects and attributes once it is on, so the final status, the hashes and
the events (as variable-length strings) are written after the SWMR file is closed, by
reopening it normally. Until then, events live in a fixed-width table.

`samples_sha256` is the SHA-256 over the SHA-256 digests of t, command, constraint, link,
force and mode in that order (little-endian bytes): timing (tick_late) is left out so two
runs with the same seed hash the same.
"""

from __future__ import annotations

import hashlib
import json
import os
import platform
import socket
import tempfile
import time
import uuid
from dataclasses import dataclass, field
from datetime import datetime, timezone
from pathlib import Path
from typing import Any

import h5py
import numpy as np

from . import __version__
from .errors import InputError

FORMAT = "coactbench.run"
FORMAT_VERSION = 1
STATUSES = ("running", "complete", "aborted", "failed")

# name, dtype, per-row shape, unit
CHANNELS: tuple[tuple[str, str, tuple[int, ...], str], ...] = (
    ("t", "<f8", (), "s"),
    ("command", "<f8", (), "deg"),
    ("constraint", "<f8", (), "deg"),
    ("link", "<f8", (), "deg"),
    ("force", "<f8", (3,), "N"),
    ("mode", "u1", (), ""),
    ("tick_late", "<f8", (), "s"),
)
HASHED = ("t", "command", "constraint", "link", "force", "mode")
MODE_FREE, MODE_CONSTRAINED, MODE_EXCITATION = 0, 1, 2
_EVENT_LIVE = np.dtype([("t", "<f8"), ("level", "S16"), ("message", "S400")])
_EVENT_FINAL = np.dtype([("t", "<f8"), ("level", h5py.string_dtype()), ("message", h5py.string_dtype())])


def utc_now() -> str:
    return datetime.now(timezone.utc).strftime("%Y-%m-%dT%H:%M:%S.%fZ")


def run_file_name(protocol_name: str, when: datetime | None = None) -> str:
    when = when or datetime.now(timezone.utc)
    return f"{when.strftime('%Y%m%dT%H%M%SZ')}_{protocol_name}.h5"


_ABANDONED: list = []  # HDF5 handles of files whose writes failed (see RunWriter._abandon)


class RecorderError(OSError):
    """The run file could not be written (a full disk, a file-size limit, a vanished medium)."""


def os_error_reason(exc: BaseException) -> str:
    """The operating system's reason for a failed file operation, e.g. 'No space left on device',
    also when it sits inside h5py's paragraph around it."""
    import re

    found = re.search(r"error message = '([^']+)'", str(exc))
    if found:
        return found.group(1)
    errno = getattr(exc, "errno", None)
    return os.strerror(errno) if errno else str(exc).splitlines()[0]


def estimated_run_bytes(n_rows: int, n_truth: int, chunk_rows: int = 4096) -> int:
    """An upper bound of a run file's size: every channel's chunks filled, plus 1 MB for the rest."""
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
        raise InputError(f"{path}: {need} and only {free / 1e6:.1f} MB are free on that disk; "
                         f"free some space or write elsewhere (--out)")
    soft, _ = resource.getrlimit(resource.RLIMIT_FSIZE)
    if soft != resource.RLIM_INFINITY and soft < n_bytes:
        raise InputError(f"{path}: {need} and this process may write files of at most {soft / 1e6:.1f} MB "
                         f"(ulimit -f)")


@dataclass
class Event:
    t: float
    level: str
    message: str


class RunWriter:
    """Appends sample rows in chunks; flushes at least every `flush_s` of wall time."""

    def __init__(self, path: Path, *, attrs: dict[str, Any], protocol_yaml: str, rig_yaml: str,
                 truth_names: dict[str, str] | None = None, chunk_rows: int = 4096, flush_s: float = 0.5):
        self.path = Path(path)
        self.path.parent.mkdir(parents=True, exist_ok=True)
        if self.path.exists():
            raise InputError(f"{self.path}: the run file already exists; run files are never overwritten")
        self.chunk = chunk_rows
        self.flush_s = flush_s
        self.f = h5py.File(self.path, "w", libver="latest")
        root = self.f.attrs
        base = {
            "format": FORMAT, "format_version": FORMAT_VERSION, "run_id": str(uuid.uuid4()),
            "status": "running", "status_reason": "", "started_utc": utc_now(), "ended_utc": "",
            "software_version": __version__, "python_version": platform.python_version(),
            "host": socket.gethostname(), "samples_sha256": "",
        }
        base.update(attrs)
        for key, value in base.items():
            root[key] = value
        self.run_id = str(root["run_id"])
        self.f.create_group("protocol").attrs["yaml"] = protocol_yaml
        self.f.create_group("rig").attrs["yaml"] = rig_yaml
        samples = self.f.create_group("samples")
        samples.attrs.update({"NX_class": "NXdata", "signal": "constraint", "axes": "t"})
        self.datasets: dict[str, h5py.Dataset] = {}
        # rows wait as tuples: appending a tuple costs far less than writing numpy scalars
        self.rows: list[tuple] = []
        self.truth_rows: list[tuple[float, ...]] = []
        for name, dtype, shape, unit in CHANNELS:
            ds = samples.create_dataset(name, shape=(0, *shape), maxshape=(None, *shape),
                                        chunks=(chunk_rows, *shape), dtype=dtype)
            ds.attrs["units"] = unit
            self.datasets[name] = ds
        self.truth_names = dict(truth_names or {})
        if self.truth_names:
            truth = self.f.create_group("truth")
            truth.attrs["description"] = "noise-free simulator states at each sample tick"
            for name, unit in self.truth_names.items():
                ds = truth.create_dataset(name, shape=(0,), maxshape=(None,), chunks=(chunk_rows,), dtype="<f8")
                ds.attrs["units"] = unit
                self.datasets["truth/" + name] = ds
        self.events_ds = self.f.create_dataset("events", shape=(0,), maxshape=(None,), chunks=(64,), dtype=_EVENT_LIVE)
        self.events_ds.attrs["units"] = "t: s"
        self.events: list[Event] = []
        self._pending_events = 0
        self.f.swmr_mode = True
        self.n_rows = 0  # rows written to the file
        self.hashers = {name: hashlib.sha256() for name in HASHED}
        self._last_flush = time.monotonic()
        self.closed = False

    def append(self, t: float, command: float, constraint: float, link: float,
               force: tuple[float, float, float], mode: int, tick_late: float,
               truth: tuple[float, ...] | None = None) -> None:
        self.rows.append((t, command, constraint, link, force[0], force[1], force[2], mode, tick_late))
        if truth is not None and self.truth_names:
            self.truth_rows.append(truth)
        if len(self.rows) >= self.chunk or time.monotonic() - self._last_flush >= self.flush_s:
            self.flush()

    def event(self, t: float, level: str, message: str) -> None:
        self.events.append(Event(float(t), level, message))
        self._pending_events += 1

    def _abandon(self) -> None:
        """After a failed write, keep the HDF5 handles alive rather than close them.

        The library cannot write the file's metadata any more: closing or freeing a handle
        retries the write, prints errors and can crash the process. The handles are parked
        where nothing frees them; the command exits without tearing them down.
        """
        _ABANDONED.append((self.f, self.datasets, self.events_ds))

    def flush(self) -> None:
        """Write buffered rows and events to the file and make them durable for readers.

        A failed write raises RecorderError with the operating system's reason; the rows stay
        buffered.
        """
        try:
            self._write_buffered()
        except (OSError, RuntimeError) as exc:  # h5py raises either for a failed write
            raise RecorderError(os_error_reason(exc)) from None

    def _write_buffered(self) -> None:
        n = len(self.rows)
        if n:
            start, stop = self.n_rows, self.n_rows + n
            table = np.array(self.rows, dtype="<f8")
            columns = {"t": table[:, 0], "command": table[:, 1], "constraint": table[:, 2], "link": table[:, 3],
                       "force": table[:, 4:7], "mode": table[:, 7].astype("u1"), "tick_late": table[:, 8]}
            for name, _, shape, _ in CHANNELS:
                ds = self.datasets[name]
                ds.resize((stop, *shape))
                data = np.ascontiguousarray(columns[name])
                ds[start:stop] = data
                if name in self.hashers:
                    self.hashers[name].update(data.tobytes())
            if self.truth_rows:
                truth = np.array(self.truth_rows, dtype="<f8")
                for j, tname in enumerate(self.truth_names):
                    ds = self.datasets["truth/" + tname]
                    ds.resize((stop,))
                    ds[start:stop] = truth[:, j]
            self.n_rows = stop
            self.rows.clear()
            self.truth_rows.clear()
        if self._pending_events:
            new = self.events[-self._pending_events:]
            old = self.events_ds.shape[0]
            self.events_ds.resize((old + len(new),))
            self.events_ds[old:] = np.array(
                [(e.t, e.level.encode()[:16], e.message.encode("utf-8")[:400]) for e in new], dtype=_EVENT_LIVE)
            self._pending_events = 0
        self.f.flush()
        self._last_flush = time.monotonic()

    def samples_sha256(self) -> str:
        outer = hashlib.sha256()
        for name in HASHED:
            outer.update(self.hashers[name].digest())
        return outer.hexdigest()

    def close(self, status: str, reason: str = "", extra_attrs: dict[str, Any] | None = None) -> None:
        """Flush, then mark the file with its final status and reason; the file is immutable after."""
        if self.closed:
            return
        if status not in STATUSES:
            raise ValueError(f"bad status {status!r}")
        try:
            self.flush()
        except RecorderError:
            self.closed = True
            self._abandon()
            raise
        self.f.close()
        self.closed = True
        with h5py.File(self.path, "r+") as f:
            f.attrs["status"] = status
            f.attrs["status_reason"] = reason
            f.attrs["ended_utc"] = utc_now()
            f.attrs["samples_sha256"] = self.samples_sha256()
            for key, value in (extra_attrs or {}).items():
                f.attrs[key] = value
            del f["events"]
            ev = f.create_dataset("events", data=np.array([(e.t, e.level, e.message) for e in self.events],
                                                          dtype=_EVENT_FINAL), maxshape=(None,), chunks=True)
            ev.attrs["units"] = "t: s"


# ---- reading ---------------------------------------------------------------------------------

@dataclass
class RunData:
    """A run file read into memory."""

    path: Path
    attrs: dict[str, Any]
    protocol_yaml: str
    rig_yaml: str
    samples: dict[str, np.ndarray]
    units: dict[str, str]
    events: list[Event]
    truth: dict[str, np.ndarray] = field(default_factory=dict)
    interrupted: bool = False  # the writer never closed it (status still 'running')

    @property
    def status(self) -> str:
        return "interrupted" if self.interrupted else str(self.attrs.get("status", ""))

    @property
    def n(self) -> int:
        return int(self.samples["t"].shape[0])

    def computed_samples_sha256(self) -> str:
        return samples_sha256(self.samples)

    @property
    def samples_sha256(self) -> str:
        """The recorded hash, or, for a file its writer never closed, the hash of what it holds."""
        return str(self.attrs.get("samples_sha256") or self.computed_samples_sha256())


def samples_sha256(samples: dict[str, np.ndarray]) -> str:
    outer = hashlib.sha256()
    for (name, dtype, _, _) in CHANNELS:
        if name in HASHED:
            data = np.ascontiguousarray(samples[name], dtype=dtype)
            outer.update(hashlib.sha256(data.tobytes()).digest())
    return outer.hexdigest()


def _text(value: Any) -> str:
    return value.decode("utf-8", "replace") if isinstance(value, bytes) else str(value)


def open_run_file(path: Path | str) -> h5py.File:
    """Open a run file read-only, also one whose writer was killed (still in SWMR-write state)."""
    path = Path(path)
    if not path.exists():
        raise InputError(f"{path}: no such file")
    try:
        return h5py.File(path, "r")
    except OSError as exc:
        if "already open for write" in str(exc):
            try:
                return h5py.File(path, "r", swmr=True)
            except OSError:
                pass
        raise InputError(f"{path}: not a readable HDF5 file ({str(exc).split('(')[0].strip()})") from None


def read_run(path: Path | str, *, with_truth: bool = True) -> RunData:
    """Read a whole run file; a foreign or damaged file is an InputError naming it."""
    path = Path(path)
    with open_run_file(path) as f:
        attrs = {k: (_text(v) if isinstance(v, (bytes, str)) else (v.item() if hasattr(v, "item") else v))
                 for k, v in f.attrs.items()}
        if attrs.get("format") != FORMAT:
            raise InputError(f"{path}: not a coactbench run file (root attribute format is {attrs.get('format')!r})")
        if int(attrs.get("format_version", 0)) > FORMAT_VERSION:
            raise InputError(f"{path}: run file format_version {attrs['format_version']} is newer than this software reads")
        if "samples" not in f:
            raise InputError(f"{path}: run file has no /samples group")
        g = f["samples"]
        samples, units = {}, {}
        for name, dtype, shape, unit in CHANNELS:
            if name not in g:
                raise InputError(f"{path}: /samples/{name} is missing")
            samples[name] = g[name][...]
            units[name] = _text(g[name].attrs.get("units", unit))
        n = min(v.shape[0] for v in samples.values())
        samples = {k: v[:n] for k, v in samples.items()}  # a killed writer may leave channels uneven
        truth = {}
        if with_truth and "truth" in f:
            for name, ds in f["truth"].items():
                truth[name] = ds[:n]
                units["truth/" + name] = _text(ds.attrs.get("units", ""))
        events = []
        if "events" in f:
            for row in f["events"][...]:
                events.append(Event(float(row["t"]), _text(row["level"]), _text(row["message"])))
        return RunData(
            path=path, attrs=attrs, protocol_yaml=_text(f["protocol"].attrs.get("yaml", "")),
            rig_yaml=_text(f["rig"].attrs.get("yaml", "")), samples=samples, units=units,
            events=events, truth=truth, interrupted=attrs.get("status") == "running",
        )


def timing_stats(tick_late_s: np.ndarray) -> dict[str, float]:
    """Tick lateness p50, p99 and max, in ms."""
    ms = np.asarray(tick_late_s, dtype=float) * 1000.0
    if ms.size == 0:
        return {"p50_ms": 0.0, "p99_ms": 0.0, "max_ms": 0.0}
    return {"p50_ms": float(np.percentile(ms, 50)), "p99_ms": float(np.percentile(ms, 99)), "max_ms": float(ms.max())}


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


