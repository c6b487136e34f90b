"""Writing run files: the recorder the runner and the importer use, and nothing else.

The writer opens the file in HDF5's single-writer/multiple-readers (SWMR) mode: the file on
disk is consistent at every moment, so a run killed at any point (even SIGKILL) still opens
and holds every sample flushed so far. Rows are buffered and flushed every `flush_s` of wall
time (0.5 s) or every chunk of rows, whichever comes first. SWMR forbids new objects and
attributes once it is on, so the final status, the hashes, the serial link counts and the
events (as variable-length strings) are written after the SWMR file is closed, by reopening
it normally. Until then, events live in a fixed-width table (see `layout`).

The writer hashes the channels as it writes them; `samples_sha256` is the SHA-256 over the
SHA-256 digests of t, command, constraint, link, force and mode in that order
(little-endian bytes). tick_late is left out so two runs with the same seed hash the same.

A write that fails (a full disk, a file-size limit, a vanished medium) raises RecorderError
with the operating system's reason; the HDF5 handles are then parked, never closed.
"""

from __future__ import annotations

import hashlib
import json
import math
import numbers
import platform
import socket
import time
import uuid
from collections.abc import Mapping
from pathlib import Path
from typing import Any

import h5py
import numpy as np

from .. import __version__
from ..errors import InputError
from .files import os_error_reason, utc_now
from .layout import (
    CHANNELS,
    EVENT_CODES,
    EVENT_FINAL,
    EVENT_LIVE,
    EVENTS_UNITS,
    FORMAT,
    FORMAT_VERSION,
    HASHED,
    LEVEL_BYTES,
    MESSAGE_BYTES,
    NX_DATA_LINK,
    NX_ENTRY,
    STATUSES,
    VALUES_BYTES,
    channel_attrs,
)
from .reader import Event

_ABANDONED: list = []  # HDF5 handles of files whose writes failed (see RunWriter._abandon)


class RecorderError(OSError):
    """The run file could not be written (a full disk, a file-size limit, a vanished medium)."""


def event_values(values: Mapping[str, float] | None) -> dict[str, float]:
    """An event's values checked: string keys, real numbers as floats, a non-finite number as NaN."""
    if values is None:
        return {}
    if not isinstance(values, Mapping):
        raise TypeError(f"event values must be a mapping of names to numbers, not {type(values).__name__}")
    clean: dict[str, float] = {}
    for key, value in values.items():
        if not isinstance(key, str) or not key:
            raise TypeError(f"event value names must be non-empty strings, not {key!r}")
        if isinstance(value, bool) or not isinstance(value, numbers.Real):
            raise TypeError(f"event value {key!r} must be a number, not {value!r}")
        number = float(value)
        clean[key] = number if math.isfinite(number) else math.nan
    return clean


def values_json(values: dict[str, float]) -> str:
    """Values as compact JSON; NaN as null, since JSON has no NaN."""
    return json.dumps(
        {k: (v if math.isfinite(v) else None) for k, v in values.items()}, separators=(",", ":"), allow_nan=False
    )


def _cut(text: str, n_bytes: int) -> bytes:
    """Text as UTF-8 of at most n_bytes, cut between characters (the live table's fixed width)."""
    data = text.encode("utf-8")
    return data if len(data) <= n_bytes else data[:n_bytes].decode("utf-8", "ignore").encode("utf-8")


def add_nexus_entry(f: h5py.File) -> None:
    """The NeXus view of a run file (layout.NX_ENTRY): /entry links to /samples, and `default` attributes lead there.

    Links and attributes only: /samples stays where every reader of format 1 and 2 looks.
    """
    f.attrs["NX_class"] = "NXroot"
    f.attrs["default"] = NX_ENTRY
    entry = f.create_group(NX_ENTRY)
    entry.attrs.update({"NX_class": "NXentry", "default": NX_DATA_LINK})
    entry[NX_DATA_LINK] = h5py.SoftLink("/samples")


class RunWriter:
    """Appends sample rows in chunks; flushes at least every `flush_s` of wall time."""

    def __init__(
        self,
        path: Path,
        *,
        attrs: dict[str, Any],
        protocol_yaml: str,
        rig_yaml: str,
        truth_names: dict[str, str] | None = None,
        chunk_rows: int = 4096,
        flush_s: float = 0.5,
    ):
        self.path = Path(path)
        self.path.parent.mkdir(parents=True, exist_ok=True)
        if self.path.exists():
            raise InputError(f"{self.path}: the run file already exists; run files are never overwritten")
        self.chunk = chunk_rows
        self.flush_s = flush_s
        self.f = h5py.File(self.path, "w", libver="latest")
        root = self.f.attrs
        base = {
            "format": FORMAT,
            "format_version": FORMAT_VERSION,
            "run_id": str(uuid.uuid4()),
            "status": "running",
            "status_reason": "",
            "started_utc": utc_now(),
            "ended_utc": "",
            "software_version": __version__,
            "python_version": platform.python_version(),
            "host": socket.gethostname(),
            "samples_sha256": "",
        }
        base.update(attrs)
        for key, value in base.items():
            root[key] = value
        self.run_id = str(root["run_id"])
        self.f.create_group("protocol").attrs["yaml"] = protocol_yaml
        self.f.create_group("rig").attrs["yaml"] = rig_yaml
        samples = self.f.create_group("samples")
        samples.attrs.update(
            {"NX_class": "NXdata", "signal": "constraint", "axes": "t", "auxiliary_signals": ["command", "link"]}
        )
        add_nexus_entry(self.f)
        self.datasets: dict[str, h5py.Dataset] = {}
        # rows wait as tuples: appending a tuple costs far less than writing numpy scalars
        self.rows: list[tuple] = []
        self.truth_rows: list[tuple[float, ...]] = []
        for name, dtype, shape, unit in CHANNELS:
            ds = samples.create_dataset(
                name, shape=(0, *shape), maxshape=(None, *shape), chunks=(chunk_rows, *shape), dtype=dtype
            )
            ds.attrs["units"] = unit
            ds.attrs.update(channel_attrs(name, unit))
            self.datasets[name] = ds
        self.truth_names = dict(truth_names or {})
        if self.truth_names:
            truth = self.f.create_group("truth")
            truth.attrs["description"] = "noise-free simulator states at each sample tick"
            for name, unit in self.truth_names.items():
                ds = truth.create_dataset(name, shape=(0,), maxshape=(None,), chunks=(chunk_rows,), dtype="<f8")
                ds.attrs["units"] = unit
                self.datasets["truth/" + name] = ds
        self.events_ds = self.f.create_dataset("events", shape=(0,), maxshape=(None,), chunks=(64,), dtype=EVENT_LIVE)
        self.events_ds.attrs["units"] = EVENTS_UNITS
        self.events: list[Event] = []
        self._values_json: list[str] = []  # each event's values as stored, beside self.events
        self._pending_events = 0
        self.f.swmr_mode = True
        self.n_rows = 0  # rows written to the file
        self.hashers = {name: hashlib.sha256() for name in HASHED}
        self._last_flush = time.monotonic()
        self.closed = False

    def append(
        self,
        t: float,
        command: float,
        constraint: float,
        link: float,
        force: tuple[float, float, float],
        mode: int,
        tick_late: float,
        truth: tuple[float, ...] | None = None,
    ) -> None:
        self.rows.append((t, command, constraint, link, force[0], force[1], force[2], mode, tick_late))
        if truth is not None and self.truth_names:
            self.truth_rows.append(truth)
        if len(self.rows) >= self.chunk or time.monotonic() - self._last_flush >= self.flush_s:
            self.flush()

    def event(
        self, t: float, level: str, message: str, *, code: str = "info", values: Mapping[str, float] | None = None
    ) -> None:
        """Record an event: `code` one of EVENT_CODES, `values` its numbers (units in the key names).

        An unknown code, or values too long for the live table (VALUES_BYTES of JSON), is a
        ValueError; values that are not a mapping of names to numbers are a TypeError. A non-finite number (NaN, infinity) is kept as
        NaN, stored as JSON null: an event is never refused for what a sensor read.
        """
        if code not in EVENT_CODES:
            raise ValueError(f"unknown event code {code!r}; the codes are {', '.join(EVENT_CODES)}")
        clean = event_values(values)
        text = values_json(clean)
        if len(text.encode("utf-8")) > VALUES_BYTES:
            raise ValueError(
                f"event values take {len(text.encode('utf-8'))} bytes of JSON; the live table holds {VALUES_BYTES}"
            )
        self.events.append(Event(float(t), level, message, code, clean))
        self._values_json.append(text)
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
            columns = {
                "t": table[:, 0],
                "command": table[:, 1],
                "constraint": table[:, 2],
                "link": table[:, 3],
                "force": table[:, 4:7],
                "mode": table[:, 7].astype("u1"),
                "tick_late": table[:, 8],
            }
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
            new = zip(self.events[-self._pending_events :], self._values_json[-self._pending_events :])
            rows = np.array(
                [
                    (
                        e.t,
                        _cut(e.level, LEVEL_BYTES),
                        _cut(e.message, MESSAGE_BYTES),
                        e.code.encode(),
                        values.encode("utf-8"),
                    )
                    for e, values in new
                ],
                dtype=EVENT_LIVE,
            )
            old = self.events_ds.shape[0]
            self.events_ds.resize((old + len(rows),))
            self.events_ds[old:] = rows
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
            rows = [(e.t, e.level, e.message, e.code, values) for e, values in zip(self.events, self._values_json)]
            ev = f.create_dataset("events", data=np.array(rows, dtype=EVENT_FINAL), maxshape=(None,), chunks=True)
            ev.attrs["units"] = EVENTS_UNITS
