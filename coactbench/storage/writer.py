"""Writing run files: the recorder the runner and the importer use, and nothing else.

The writer opens the file in HDF5's single-writer/multiple-readers (SWMR) mode: the file on
disk is consistent at every moment, so a run killed at any point (even SIGKILL) still opens
and holds every sample flushed so far. Rows are buffered and flushed every `flush_s` of wall
time (0.5 s) or every chunk of rows, whichever comes first. Until the close, events live in a
fixed-width table (see `layout`).

What reached the file is said by the recorder's durable record (`layout.RECORDER`, decision
0015), rewritten in place with os.pwrite: after each successful flush, the sample and event rows
that are in the file whole; at the close (or at a failed write), the run's final state (status,
reason, end time, samples_sha256, the caller's extra attributes) as JSON. A reader trusts those
counts over the datasets' extents, which HDF5 grows before the data are written.

The close never reopens the SWMR file in place (a kill in that window left a file nothing could
open). It records the final state in the SWMR file, closes it, then writes the final form (root
attributes, events as variable-length strings) into a copy that is fsynced and renamed over the
run file: whatever moment the process dies, the run file is either the SWMR file, which reads
with its final state, or the final form. Without room for the copy the SWMR file stays, and
reads the same in coactbench.

The writer hashes the channels as their rows reach the file; `samples_sha256` is the SHA-256
over the SHA-256 digests of t, command, constraint, link, force and mode in that order
(little-endian bytes). tick_late is left out so two runs with the same seed hash the same.

A write that fails (a full disk, a file-size limit, a vanished medium) raises RecorderError
with the operating system's reason; the writer then refuses further writes, the final state
still goes to the durable record (in place: it needs no new disk space), and the HDF5 handles
are parked, never closed.

On a loop that keeps real time (`sliced=True`: the serial rig, `--realtime`) a flush is not
done at once when it falls due: the rows are taken as a batch and written in slices of
0.1-0.3 ms (the columns, the reservation, one channel, the events, HDF5's flush and the durable
record), one at a time when the loop calls `flush_step` in the slack before its next tick
(decision 0021). A writer thread would not help: h5py holds the GIL through its writes
(measured: the loop's thread kept from it up to 7.8 ms while another thread flushed). The
order of the writes, the reservation before them and the committed count after them are the
sync flush's; a batch left waiting SLICE_LAG_S (a loop without slack) is finished at once,
so a kill still loses nothing older than flush_s + SLICE_LAG_S. A slice that fails raises
RecorderError from `flush_step`, as the sync flush raises it from `append`.
"""

from __future__ import annotations

import errno
import hashlib
import json
import math
import numbers
import os
import platform
import shutil
import socket
import time
import uuid
from collections.abc import Iterator, Mapping
from dataclasses import dataclass
from pathlib import Path
from typing import Any

import h5py
import numpy as np

from .. import __version__
from ..errors import InputError
from .files import os_error_reason, utc_now
from .layout import (
    CHANNELS,
    COMMITTED_BYTES,
    COMMITTED_WORDS,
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
    RECORDER,
    STAMP_CHANNELS,
    STATE_BYTES,
    STATE_SLOTS,
    STATUSES,
    VALUES_BYTES,
    aligned_offset,
    channel_attrs,
)
from .reader import Event

_ABANDONED: list = []  # HDF5 handles of files whose writes failed (see RunWriter._abandon)


class RecorderError(OSError):
    """The run file could not be written (a full disk, a file-size limit, a vanished medium)."""


class _NoRoom(OSError):
    """The disk space a flush needs could not be reserved; HDF5 was not asked to write anything."""


# errors of a reservation that mean "no room"; any other (a file system without fallocate) means "cannot tell"
_NO_ROOM = {errno.ENOSPC, errno.EFBIG, errno.EDQUOT}
# what a flush may add besides whole chunks: chunk-index blocks, object-header updates, the free-space manager
_METADATA_SLACK_BYTES = 64 * 1024
# The final form (the copy the close writes) stores the sample and truth channels byte-shuffled and
# deflated at level 1: zlib is in every HDF5 build, so every reader opens it (lzf is h5py's own). The
# SWMR file the run writes stays uncompressed: a flush every 0.5 s rewrites a partly filled chunk, which
# compressed would be rewritten elsewhere in the file at each flush (201 B a sample instead of 124 at
# 500 rows a flush) and cost the loop ~5 ms a flush; decision 0020.
FINAL_FILTERS: dict[str, Any] = {"compression": "gzip", "compression_opts": 1, "shuffle": True}
# the force is kept raw: its sensor noise fills the low bytes, and deflate saves 11 % of it for 40 % of the time
RAW_IN_FINAL = frozenset({"samples/force"})  # paths in the file
# rows the compressed copy moves at a time (whole chunks of 4096 rows): 1.5 MB of the force
COPY_ROWS = 1 << 16
# a filtered chunk's index entry holds its size and filter mask besides its address: at most this much more
_CHUNK_INDEX_ENTRY_BYTES = 32
# a sliced flush (sliced=True) still waiting this long after its batch was taken is finished at once:
# a loop with no slack to give it still commits its rows within flush_s + SLICE_LAG_S
SLICE_LAG_S = 0.1


@dataclass
class _Batch:
    """The rows and events one flush writes: taken from the buffers when the flush falls due."""

    rows: list[tuple]
    truth_rows: list[tuple[float, ...]]
    n_events: int  # the events after the committed ones that this flush writes


def _reached(step: str) -> None:
    """A named moment of the close ("state", "swmr-closed", "copied", "finalised", "replaced").

    Does nothing: the tests replace it to kill the process at that very moment.
    """


def _json_default(value: Any) -> Any:
    """numpy numbers and arrays in the durable state, as plain JSON numbers and lists."""
    if isinstance(value, np.ndarray):
        return value.tolist()
    if isinstance(value, np.generic):
        return value.item()
    raise TypeError(f"cannot record {type(value).__name__} in the run's state")


def _fsync(path: Path) -> None:
    fd = os.open(path, os.O_RDONLY)
    try:
        os.fsync(fd)
    finally:
        os.close(fd)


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
        stamps: bool = False,
        sliced: bool = False,
    ):
        """stamps: also record the devices' clocks (layout.STAMP_CHANNELS; each row then carries them).
        sliced: a due flush is written in slices by flush_step, in the loop's slack (see the module)."""
        self.path = Path(path)
        self.path.parent.mkdir(parents=True, exist_ok=True)
        if self.path.exists():
            raise InputError(f"{self.path}: the run file already exists; run files are never overwritten")
        self.chunk = chunk_rows
        self.flush_s = flush_s
        self.stamps = bool(stamps)
        self.sliced = bool(sliced)
        self.channels = CHANNELS + (STAMP_CHANNELS if self.stamps else ())
        self._flushing: Iterator[None] | None = None  # the sliced flush under way
        self._batch_at = 0.0  # when its batch was taken (time.monotonic)
        self.datasets: dict[str, h5py.Dataset] = {}
        # rows wait as tuples: appending a tuple costs far less than writing numpy scalars
        self.rows: list[tuple] = []
        self.truth_rows: list[tuple[float, ...]] = []
        self.truth_names = dict(truth_names or {})
        self.events: list[Event] = []
        self._values_json: list[str] = []  # each event's values as stored, beside self.events
        self._pending_events = 0
        self._events_written = 0  # event rows in the file whole (the committed count)
        self.n_rows = 0  # sample rows in the file whole (the committed count)
        self.hashers = {name: hashlib.sha256() for name in HASHED}
        self.fault = ""  # the operating system's reason once a write failed; nothing is written after
        self._intact = False  # the fault came before HDF5 wrote anything (no room reserved): it can close
        self.closed = False
        self.final_form = False  # the close wrote the final form (root attributes, variable-length events)
        self._state_ptr = 0
        self._fd = -1
        self.f: h5py.File | None = None
        # The file is made under a name no listing takes for a run (`.NAME.h5.creating`) and renamed
        # to its own once it is a SWMR file with its durable record: a kill while HDF5 writes the
        # first metadata (1 of 30 timed kills of benchmarks/campaign_sigkill.py) left a file that
        # opened nowhere; now the run file is either absent or a file that reads.
        creating = self.path.with_name(f".{self.path.name}.creating")
        try:
            creating.unlink(missing_ok=True)  # what a kill left of an earlier try at this name
            self._create(creating, attrs, protocol_yaml, rig_yaml)
            os.rename(creating, self.path)
        except (OSError, RuntimeError) as exc:
            # a disk that is full already: leave no half-made file behind, and never tear down the handle
            if self.f is not None:
                _ABANDONED.append(self.f)
            if self._fd >= 0:
                os.close(self._fd)
            creating.unlink(missing_ok=True)
            raise RecorderError(os_error_reason(exc)) from None
        self._last_flush = time.monotonic()

    def _create(self, path: Path, attrs: dict[str, Any], protocol_yaml: str, rig_yaml: str) -> None:
        self.f = f = h5py.File(path, "w", libver="latest")
        root = f.attrs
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
        f.create_group("protocol").attrs["yaml"] = protocol_yaml
        f.create_group("rig").attrs["yaml"] = rig_yaml
        samples = f.create_group("samples")
        samples.attrs.update(
            {"NX_class": "NXdata", "signal": "constraint", "axes": "t", "auxiliary_signals": ["command", "link"]}
        )
        add_nexus_entry(f)
        chunk_rows = self.chunk
        for name, dtype, shape, unit in self.channels:
            ds = samples.create_dataset(
                name, shape=(0, *shape), maxshape=(None, *shape), chunks=(chunk_rows, *shape), dtype=dtype
            )
            ds.attrs["units"] = unit
            ds.attrs.update(channel_attrs(name, unit))
            self.datasets[name] = ds
        if self.truth_names:
            truth = f.create_group("truth")
            truth.attrs["description"] = "noise-free simulator states at each sample tick"
            for name, unit in self.truth_names.items():
                ds = truth.create_dataset(name, shape=(0,), maxshape=(None,), chunks=(chunk_rows,), dtype="<f8")
                ds.attrs["units"] = unit
                self.datasets["truth/" + name] = ds
        self.events_ds = f.create_dataset("events", shape=(0,), maxshape=(None,), chunks=(64,), dtype=EVENT_LIVE)
        self.events_ds.attrs["units"] = EVENTS_UNITS
        recorder = f.create_group(RECORDER)
        recorder.attrs["description"] = (
            "what reached the file: the sample and event rows written whole, and the run's final state "
            "(decision 0015); rewritten in place, read by coactbench for a file its writer did not finish"
        )
        committed = recorder.create_dataset("committed", data=np.zeros(COMMITTED_BYTES, dtype="u1"))
        state = recorder.create_dataset("state", data=np.zeros((STATE_SLOTS, STATE_BYTES), dtype="u1"))
        f.flush()  # allocates and writes both blocks: from here on they are only overwritten
        self._committed_at = aligned_offset(int(committed.id.get_offset()))
        self._state_at = int(state.id.get_offset())
        del committed, state  # HDF5 never touches them again; only os.pwrite below does
        f.swmr_mode = True
        self._fd = os.open(path, os.O_WRONLY)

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
        stamps: tuple[float, int] | None = None,
    ) -> None:
        """One sample row; `stamps` (usm_board_t, force_frame) on a writer made with stamps=True."""
        if self.stamps:
            st = stamps if stamps is not None else (math.nan, -1)
            self.rows.append((t, command, constraint, link, force[0], force[1], force[2], mode, tick_late, *st))
        else:
            self.rows.append((t, command, constraint, link, force[0], force[1], force[2], mode, tick_late))
        if truth is not None and self.truth_names:
            self.truth_rows.append(truth)
        now = time.monotonic()
        if self._flushing is not None and now - self._batch_at >= SLICE_LAG_S:
            self._finish_slices()  # the loop gave it no slack: the rest of it now
        if len(self.rows) >= self.chunk or now - self._last_flush >= self.flush_s:
            if self.sliced:
                self._start_slices(now)
            else:
                self.flush()

    def append_rows(
        self,
        t: list[float],
        command: float,
        constraint: list[float],
        link: list[float],
        force: list[tuple[float, float, float]],
        mode: int,
        first_tick_late: float,
        truth: list[tuple[float, ...]] | None = None,
    ) -> None:
        """The rows of a command period at once, as append gives them row by row: one command and
        mode over them, the first row late by first_tick_late and the rest on time (the block-stepped
        simulated loop, decision 0019). The same buffer, so the same flushes and crash guarantees;
        a due flush is taken after the whole block (at most a block more than `chunk` rows)."""
        n = len(t)
        if not n:
            return
        late = [first_tick_late] + [0.0] * (n - 1)
        if self.stamps:  # a block source has no device clocks: recorded as absent
            self.rows.extend(
                [
                    (ti, command, c, lk, f[0], f[1], f[2], mode, lt, math.nan, -1)
                    for ti, c, lk, f, lt in zip(t, constraint, link, force, late)
                ]
            )
        else:
            self.rows.extend(
                [
                    (ti, command, c, lk, f[0], f[1], f[2], mode, lt)
                    for ti, c, lk, f, lt in zip(t, constraint, link, force, late)
                ]
            )
        if truth is not None and self.truth_names:
            self.truth_rows.extend(truth)
        now = time.monotonic()
        if self._flushing is not None and now - self._batch_at >= SLICE_LAG_S:
            self._finish_slices()
        if len(self.rows) >= self.chunk or now - self._last_flush >= self.flush_s:
            if self.sliced:
                self._start_slices(now)
            else:
                self.flush()

    @property
    def rows_to_chunk(self) -> int:
        """How many more rows the buffer takes before it holds a chunk and append flushes it."""
        return self.chunk - len(self.rows)

    @property
    def flushing(self) -> bool:
        """A sliced flush is under way: flush_step has work to do."""
        return self._flushing is not None

    def flush_step(self) -> bool:
        """Write the next slice of the flush under way (0.1-0.3 ms); whether more is left.

        A failed slice raises RecorderError, as a failed flush does, and the writer refuses
        every later write.
        """
        steps = self._flushing
        if steps is None:
            return False
        try:
            next(steps)
        except StopIteration:
            self._flushing = None
            return False
        except (OSError, RuntimeError) as exc:
            self._flushing = None
            self._failed(exc)
        return True

    def _start_slices(self, now: float) -> None:
        """Take the buffered rows and events as a batch for flush_step (the previous one finished first)."""
        if self.fault:
            raise RecorderError(self.fault)
        self._finish_slices()
        if not self.rows and not self._pending_events:
            return
        self._flushing = self._flush_steps(self._take_batch(), None)
        self._batch_at = self._last_flush = now

    def _finish_slices(self) -> None:
        while self.flush_step():
            pass

    def append_block(
        self,
        t: np.ndarray,
        command: np.ndarray,
        constraint: np.ndarray,
        link: np.ndarray,
        force: np.ndarray,
        mode: np.ndarray,
        tick_late: np.ndarray | None = None,
        stamps: Mapping[str, np.ndarray] | None = None,
    ) -> None:
        """Append many rows at once (the importer's chunks), written and flushed at once; force is n x 3.

        The stamp channels, on a writer that has them, are `stamps`' (by name), or else recorded as
        absent (NaN, -1)."""
        self.flush()  # rows appended one by one go first, in order
        n = len(t)
        columns = {
            "t": np.asarray(t, dtype="<f8"),
            "command": np.asarray(command, dtype="<f8"),
            "constraint": np.asarray(constraint, dtype="<f8"),
            "link": np.asarray(link, dtype="<f8"),
            "force": np.asarray(force, dtype="<f8").reshape(n, 3),
            "mode": np.asarray(mode, dtype="u1"),
            "tick_late": np.zeros(n) if tick_late is None else np.asarray(tick_late, dtype="<f8"),
        }
        if self.stamps:
            given = stamps or {}
            columns["usm_board_t"] = np.asarray(given.get("usm_board_t", np.full(n, np.nan)), dtype="<f8")
            columns["force_frame"] = np.asarray(given.get("force_frame", np.full(n, -1)), dtype="<i8")
        if any(len(v) != n for v in columns.values()):
            raise ValueError("append_block: the columns differ in length")
        self._flush_guarded(columns)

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

        A sliced flush under way is finished first. A failed write raises RecorderError with the
        operating system's reason; the rows are not counted, and every later write is refused with
        the same reason (after a failed flush HDF5's view of the file cannot be trusted to grow it
        further).
        """
        if self.fault:
            raise RecorderError(self.fault)
        self._finish_slices()
        self._flush_guarded(None)

    def _failed(self, exc: BaseException) -> None:
        """A write failed: refuse every later one, and raise RecorderError with the reason."""
        self.fault = os_error_reason(exc)
        self._intact = isinstance(exc, _NoRoom)  # HDF5 wrote nothing of this flush: it can still close
        raise RecorderError(self.fault) from None

    def _flush_guarded(self, block: dict[str, np.ndarray] | None) -> None:
        if self.fault:
            raise RecorderError(self.fault)
        batch = None if block is not None else self._take_batch()
        try:
            for _ in self._flush_steps(batch, block):
                pass
        except (OSError, RuntimeError) as exc:  # h5py raises either for a failed write
            self._failed(exc)

    def _take_batch(self) -> _Batch:
        batch = _Batch(self.rows, self.truth_rows, self._pending_events)
        self.rows, self.truth_rows, self._pending_events = [], [], 0
        return batch

    def _row_columns(self, rows: list[tuple]) -> dict[str, np.ndarray]:
        table = np.array(rows, dtype="<f8")
        columns = {
            "t": table[:, 0],
            "command": table[:, 1],
            "constraint": table[:, 2],
            "link": table[:, 3],
            "force": table[:, 4:7],
            "mode": table[:, 7].astype("u1"),
            "tick_late": table[:, 8],
        }
        if self.stamps:
            columns["usm_board_t"] = table[:, 9]
            columns["force_frame"] = table[:, 10].astype("<i8")  # exact: frame counts stay far below 2^53
        return columns

    def _flush_steps(self, batch: _Batch | None, block: dict[str, np.ndarray] | None) -> Iterator[None]:
        """One flush, yielding between its slices: the columns, the reservation, each channel, the
        events, then HDF5's flush, the hashes and the committed count (the last slice).

        Rows reach the datasets only after the reservation, and are counted and hashed only after
        HDF5's flush: a failure at any slice leaves the committed count at the previous flush.
        """
        from_rows = batch is not None and bool(batch.rows)
        columns = block
        if from_rows:
            assert batch is not None
            columns = self._row_columns(batch.rows)
            yield
        n_events = batch.n_events if batch is not None else 0
        digests: list[tuple[str, bytes]] = []  # hashed only once the rows are in the file
        start = stop = self.n_rows
        n_new = 0 if columns is None else len(columns["t"])
        self._reserve(start, start + n_new, n_events)
        if columns is not None:
            stop = start + n_new
            # the extent grows before the data are written: a failed write leaves fill values
            # inside it, which is why readers trust the committed count and not the extent
            for name, _, shape, _ in self.channels:
                yield
                ds = self.datasets[name]
                ds.resize((stop, *shape))
                data = np.ascontiguousarray(columns[name])
                ds[start:stop] = data
                if name in self.hashers:
                    digests.append((name, data.tobytes()))
            if from_rows and batch is not None and batch.truth_rows:
                yield
                truth = np.array(batch.truth_rows, dtype="<f8")
                for j, tname in enumerate(self.truth_names):
                    ds = self.datasets["truth/" + tname]
                    ds.resize((stop,))
                    ds[start:stop] = truth[:, j]
        events_stop = self._events_written
        if n_events:
            yield
            first = self._events_written
            new = zip(self.events[first : first + n_events], self._values_json[first : first + n_events])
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
            events_stop = old + len(rows)
        yield
        assert self.f is not None
        self.f.flush()
        # every byte above is in the file now: count it, hash it, then say so in the durable record
        for name, written in digests:
            self.hashers[name].update(written)
        self.n_rows = stop
        self._events_written = events_stop
        self._commit()
        self._last_flush = time.monotonic()

    def _reserve(self, start: int, stop: int, n_events: int) -> None:
        """Make sure the disk has room for what this flush writes, before HDF5 writes any of it.

        HDF5 grows the file as it writes, and a write that fails half way (a full disk) leaves its
        superblock pointing past the file's end: the file then opens nowhere. So the bytes the
        flush will add (the whole chunks it starts, and some metadata) are allocated first with
        posix_fallocate past the file's end; if that fails the flush raises _NoRoom with the file
        untouched since the last flush. HDF5 trims the file back to what it used when it flushes.
        """
        if stop == start and not n_events:
            return
        new_bytes = _METADATA_SLACK_BYTES
        for _name, dtype, shape, _ in self.channels:
            new_bytes += _new_chunk_bytes(start, stop, self.chunk, np.dtype(dtype).itemsize * int(np.prod(shape)))
        new_bytes += len(self.truth_names) * _new_chunk_bytes(start, stop, self.chunk, 8)
        old_events = self.events_ds.shape[0]
        new_bytes += _new_chunk_bytes(old_events, old_events + n_events, 64, EVENT_LIVE.itemsize)
        assert self.f is not None
        # from HDF5's own end of file: a reservation made for an earlier flush and not used is reused
        end = int(self.f.id.get_filesize())
        try:
            os.posix_fallocate(self._fd, end, new_bytes)
        except OSError as exc:
            if exc.errno in _NO_ROOM:
                raise _NoRoom(exc.errno, os.strerror(exc.errno)) from None
            # a file system that cannot reserve: write without it, the committed count still guards the rows

    def _commit(self) -> None:
        """The committed words (rows, event rows, state pointer), in place at their aligned offset."""
        words = np.array([self.n_rows, self._events_written, self._state_ptr], dtype="<i8")
        assert words.size == COMMITTED_WORDS
        os.pwrite(self._fd, words.tobytes(), self._committed_at)

    def _record_state(self, attrs: dict[str, Any]) -> None:
        """The run's final state (root attributes, and the events not in the table) into the durable record.

        In place, into the slot the pointer does not name, then the pointer: a kill in between
        leaves the previous state. Events that do not fit the slot are left out, and counted.
        """
        unwritten = [
            {"t": e.t, "level": e.level, "message": e.message, "code": e.code, "values": v}
            for e, v in zip(self.events[self._events_written :], self._values_json[self._events_written :])
        ]
        doc: dict[str, Any] = {"attrs": attrs, "events": unwritten}
        data = json.dumps(doc, default=_json_default, separators=(",", ":")).encode("utf-8")
        while len(data) > STATE_BYTES and doc["events"]:
            doc["events"] = doc["events"][:-1]
            doc["events_left_out"] = len(unwritten) - len(doc["events"])
            data = json.dumps(doc, default=_json_default, separators=(",", ":")).encode("utf-8")
        if len(data) > STATE_BYTES:  # the caller's extra attributes are too many: the status at least
            keep = ("status", "status_reason", "ended_utc", "samples_sha256")
            doc = {"attrs": {k: attrs[k] for k in keep if k in attrs}, "events": []}
            data = json.dumps(doc, default=_json_default, separators=(",", ":")).encode("utf-8")
        slot = 1 if (self._state_ptr >> 32) == 1 else 0
        os.pwrite(self._fd, data, self._state_at + slot * STATE_BYTES)
        self._state_ptr = ((slot + 1) << 32) | len(data)
        self._commit()

    def samples_sha256(self) -> str:
        """The hash of the rows in the file (rows still buffered, or lost to a failed write, are not in it)."""
        outer = hashlib.sha256()
        for name in HASHED:
            outer.update(self.hashers[name].digest())
        return outer.hexdigest()

    def close(self, status: str, reason: str = "", extra_attrs: dict[str, Any] | None = None) -> None:
        """Flush, record the final status and reason, and write the final form; the file is immutable after.

        A failed flush still records the state (in place, on a full disk too) and re-raises
        RecorderError: the file then reads with that status, the reason, and the rows that
        reached it.
        """
        if self.closed:
            return
        if status not in STATUSES:
            raise ValueError(f"bad status {status!r}")
        self.closed = True
        final: dict[str, Any] = {"status": status, "status_reason": reason, "ended_utc": utc_now()}
        final.update(extra_attrs or {})
        try:
            self.flush()
        except RecorderError:
            final["samples_sha256"] = self.samples_sha256()
            try:
                self._record_state(final)
            except OSError:
                pass  # the medium is gone altogether: the committed rows still read, as a killed run's
            if self._intact:
                self._close_intact(final)
            else:
                self._abandon()
            raise
        final["samples_sha256"] = self.samples_sha256()
        try:
            self._record_state(final)
        except OSError as exc:
            self.fault = os_error_reason(exc)
            self._abandon()
            raise RecorderError(self.fault) from None
        _reached("state")  # from here a kill leaves a file that reads with its final status
        assert self.f is not None
        self.f.close()
        os.close(self._fd)
        _reached("swmr-closed")
        self.final_form = self._write_final_form(final)

    def _close_intact(self, final: dict[str, Any]) -> None:
        """After a refused reservation HDF5 has nothing left to write: close the file, so plain tools open it too.

        It holds every row committed, and the final state in the durable record; the final form
        follows if there is room for it after all.
        """
        assert self.f is not None
        try:
            self.f.close()
        except (OSError, RuntimeError):
            self._abandon()
            return
        os.close(self._fd)
        self.final_form = self._write_final_form(final)

    def _deflate_slack_bytes(self) -> int:
        """What the compressed copy may need beyond the SWMR file's size: deflate's worst case on every chunk.

        HDF5's deflate filter gives zlib an output buffer of ceil(1.001 n) + 12 bytes for a chunk of n
        bytes (H5Z_DEFLATE_SIZE_ADJUST); a chunk that needs more fails the optional filter and is
        stored as it is. So no chunk is stored more than ceil(n / 1000) + 12 bytes longer than raw, and
        a filtered chunk's index entry also records its size and filter mask (_CHUNK_INDEX_ENTRY_BYTES).
        """
        row_bytes = {
            f"samples/{name}": np.dtype(dtype).itemsize * int(np.prod(shape)) for name, dtype, shape, _ in self.channels
        }
        row_bytes.update({f"truth/{name}": 8 for name in self.truth_names})
        chunks = -(-self.n_rows // self.chunk)
        slack = 0
        for path, width in row_bytes.items():
            if path in RAW_IN_FINAL:
                continue
            chunk_bytes = self.chunk * width
            per_chunk = -(-chunk_bytes // 1000) + 12 + _CHUNK_INDEX_ENTRY_BYTES
            slack += chunks * per_chunk
        return slack

    def _write_final_form(self, final: dict[str, Any]) -> bool:
        """The final form in a copy beside the run file, fsynced and renamed over it; False if there was no room.

        The copy is named `.NAME.h5.closing`, which no folder listing takes for a run file. A
        kill leaves it behind, and the run file intact.
        """
        tmp = self.path.with_name(f".{self.path.name}.closing")
        size = self.path.stat().st_size
        if not _room_for_copy(self.path.parent, size + self._deflate_slack_bytes()):
            return False  # the SWMR file stays: it reads with its final state
        try:
            tmp.unlink(missing_ok=True)
            _copy_compressed(self.path, tmp)
            _reached("copied")
            f = h5py.File(tmp, "r+")
            try:
                for key, value in final.items():
                    f.attrs[key] = value
                del f["events"]
                rows = [(e.t, e.level, e.message, e.code, values) for e, values in zip(self.events, self._values_json)]
                ev = f.create_dataset("events", data=np.array(rows, dtype=EVENT_FINAL), maxshape=(None,), chunks=True)
                ev.attrs["units"] = EVENTS_UNITS
            except BaseException:
                _ABANDONED.append(f)  # a handle whose writes failed is never torn down (see _abandon)
                raise
            f.close()
            _reached("finalised")
            _fsync(tmp)
            os.replace(tmp, self.path)
            _reached("replaced")
            _fsync_folder(self.path.parent)
        except (OSError, RuntimeError):
            tmp.unlink(missing_ok=True)  # the disk filled during the copy: the SWMR file stays
            return False
        return True


def _copy_compressed(src: Path, dst: Path) -> None:
    """A copy of the closed SWMR file whose sample and truth channels are compressed (FINAL_FILTERS).

    Everything else (root attributes, /protocol, /rig, /entry and its soft link, /events, /recorder)
    is copied as it is, by HDF5 (H5Ocopy) or attribute by attribute with its stored type. The
    values are the same bytes, so samples_sha256 still holds. Channels are copied COPY_ROWS rows
    at a time, whole chunks each, so each chunk is compressed once and memory stays bounded.
    """
    source = h5py.File(src, "r")
    try:
        target = h5py.File(dst, "w", libver="latest")
        try:
            _copy_attrs(source, target)
            for name in source:
                link = source.get(name, getlink=True)
                if isinstance(link, (h5py.SoftLink, h5py.ExternalLink)):
                    target[name] = link
                elif name in ("samples", "truth") and isinstance(source[name], h5py.Group):
                    _copy_channels(source[name], target.create_group(name), name)
                else:
                    source.copy(source[name], target, name=name)
        except BaseException:
            _ABANDONED.append(target)  # a handle whose writes failed is never torn down (see RunWriter._abandon)
            raise
        target.close()
    finally:
        source.close()


def _copy_attrs(source: Any, target: Any) -> None:
    """An object's attributes, each with the type it is stored as (fixed or variable-length text, arrays)."""
    for key in source.attrs:
        target.attrs.create(key, source.attrs[key], dtype=source.attrs.get_id(key).dtype)


def _copy_channels(source: h5py.Group, target: h5py.Group, group: str) -> None:
    _copy_attrs(source, target)
    for name in source:
        ds = source[name]
        if not isinstance(ds, h5py.Dataset) or ds.chunks is None:
            source.copy(ds, target, name=name)
            continue
        filters = {} if f"{group}/{name}" in RAW_IN_FINAL else FINAL_FILTERS
        out = target.create_dataset(
            name, shape=ds.shape, maxshape=ds.maxshape, chunks=ds.chunks, dtype=ds.dtype, **filters
        )
        _copy_attrs(ds, out)
        step = max(COPY_ROWS // ds.chunks[0], 1) * ds.chunks[0]
        for start in range(0, ds.shape[0], step):
            out[start : start + step] = ds[start : start + step]


def _new_chunk_bytes(start: int, stop: int, chunk_rows: int, row_bytes: int) -> int:
    """The bytes of the chunks rows start..stop begin (a chunk is allocated whole when its first row is written)."""
    first_new = -(-start // chunk_rows)
    last = -(-stop // chunk_rows)
    return max(last - first_new, 0) * chunk_rows * row_bytes


def _room_for_copy(folder: Path, size: int) -> bool:
    """Room on the disk, and under the process's file-size limit, for a copy of `size` bytes and its new events."""
    import resource

    need = size + 1_000_000
    soft, _ = resource.getrlimit(resource.RLIMIT_FSIZE)
    if soft != resource.RLIM_INFINITY and soft < need:
        return False
    return shutil.disk_usage(folder).free >= need


def _fsync_folder(folder: Path) -> None:
    """The rename made durable; a folder that cannot be opened for it (some file systems) is left as it is."""
    try:
        fd = os.open(folder, os.O_RDONLY)
    except OSError:
        return
    try:
        os.fsync(fd)
    except OSError:
        pass
    finally:
        os.close(fd)
