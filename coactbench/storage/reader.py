"""Reading run files: everything but the runner and the importer reads runs through here.

`read_run` loads a whole file into a `RunData` (attributes, protocol and rig text, sample
channels with their units, events, and the simulator's truth when present). Given `channels`,
it reads only those whole, and hashes and checks every channel a block of READ_BLOCK_ROWS rows
at a time, so that a long run need not sit in memory (issue 14): another channel is read whole
the first time `samples[name]` asks for it, and `RunData.column` gives a channel (or one axis of
the force, `force_x`...) that reads from the file only the rows it is sliced to. `open_run_file`
also opens a file whose writer was killed: such a file still says it is open for writing,
and is opened the way a SWMR reader would. `samples_sha256` recomputes the hash the writer
stores (the SHA-256 over the SHA-256 digests of t, command, constraint, link, force and mode,
as little-endian bytes), and `timing_stats` summarises the tick lateness channel.

A file whose writer did not finish it (killed, or stopped by a failed write) still has the root
status `running`: its recorder's durable record (`layout.RECORDER`, decision 0015) then says how
many sample and event rows reached the file whole, which the reader trusts over the datasets'
extents (HDF5 grows them before it writes the data, so a failed write leaves fill values inside),
and the final state the writer recorded (status, reason, hash, extra attributes, events the
table could not take), which the reader gives as the file's. Files without the record (written
before it, or copies `recover` made) read as they are.

Format 1 files (those written before events had codes) hold only (t, level, message) per
event; `derive_v1_event` turns those messages into coded events with their numbers, so every
reader sees the same `Event` whichever version wrote the file.
"""

from __future__ import annotations

import hashlib
import json
import math
import re
from collections.abc import Callable, Iterable
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

import h5py
import numpy as np

from ..errors import InputError
from .layout import (
    CHANNELS,
    COMMITTED_WORDS,
    FORCE_COLUMNS,
    FORMAT,
    FORMAT_VERSION,
    HASHED,
    RECORDER,
    STAMP_CHANNELS,
    STATE_BYTES,
    STATE_SLOTS,
    STATUSES,
    aligned_offset,
    channel_unit,
    value_key,
)


@dataclass(frozen=True)
class Event:
    """One entry of /events: its time (s from the run's start), level (info, warning, error), the
    message in words, its code (one of EVENT_CODES) and its numbers, units in the key names."""

    t: float
    level: str
    message: str
    code: str = "info"
    values: dict[str, float] = field(default_factory=dict)


# rows a streaming read takes at a time: 65 536 rows of the widest channel (the force, 3 x 8 bytes) are 1.5 MB
READ_BLOCK_ROWS = 1 << 16


class Samples(dict):
    """A run's sample channels: those read when the file was read, and any other read whole on first use.

    `samples[name]` of a channel not read yet reads it (and keeps it); `in`, `get` and iteration
    see only the channels read so far.
    """

    def __init__(self, loaded: dict[str, np.ndarray], loader: Callable[[str], np.ndarray] | None = None):
        super().__init__(loaded)
        self._loader = loader

    def __missing__(self, name: str) -> np.ndarray:
        if self._loader is None:
            raise KeyError(name)
        value = self._loader(name)
        self[name] = value
        return value


@dataclass(frozen=True)
class SampleScan:
    """What a streaming read found over every sample row: the samples' SHA-256 (as the writer defines it)
    and, per floating-point channel, how many values are not finite numbers."""

    sha256: str
    nonfinite: dict[str, int]


class Column:
    """One channel of a run file (or one axis of the force), read from the file only as far as it is sliced.

    `column[a:b]` reads rows a..b (one HDF5 read of those rows, opened for it: the file is
    never held open between reads); `np.asarray(column)` reads it whole. Rows past the run's
    `n` (fill values of a failed write) are never read.
    """

    def __init__(self, path: Path, name: str, n: int, axis: int | None = None):
        self.path, self.name, self.n, self.axis = path, name, n, axis

    def __len__(self) -> int:
        return self.n

    @property
    def shape(self) -> tuple[int]:
        return (self.n,)

    @property
    def size(self) -> int:
        return self.n

    def __getitem__(self, key: slice | int) -> Any:
        if isinstance(key, slice):
            start, stop, step = key.indices(self.n)
            if step != 1:  # no caller strides; read whole rather than get the edges of a stride wrong
                return self._read(0, self.n)[key]
            return self._read(start, max(stop, start))
        index = int(key) + (self.n if int(key) < 0 else 0)
        if not 0 <= index < self.n:
            raise IndexError(f"row {key} of {self.n}")
        return self._read(index, index + 1)[0]

    def __array__(self, dtype: Any = None, copy: Any = None) -> np.ndarray:
        data = self._read(0, self.n)
        return data if dtype is None else data.astype(dtype, copy=False)

    def _read(self, start: int, stop: int) -> np.ndarray:
        try:
            with open_run_file(self.path) as f:
                ds = f["samples"][self.name]
                return ds[start:stop] if self.axis is None else ds[start:stop, self.axis]
        except (OSError, KeyError, RuntimeError) as exc:
            raise InputError(f"{self.path}: damaged run file: HDF5 cannot read it ({_hdf5_reason(exc)})") from None


@dataclass
class RunData:
    """A run file read into memory (or, read with `channels`, the channels asked for and the rest on demand)."""

    path: Path
    attrs: dict[str, Any]
    protocol_yaml: str
    rig_yaml: str
    samples: dict[str, np.ndarray]
    units: dict[str, str]
    events: list[Event]
    truth: dict[str, np.ndarray] = field(default_factory=dict)
    interrupted: bool = False  # the writer never recorded a final status (killed mid-run)
    left_open: bool = False  # still flagged open for write: plain HDF5 tools refuse it, `recover` copies it
    unwritten_rows: int = 0  # rows inside the datasets' extent that never reached the file (a failed write)
    final_form: bool = True  # the root attributes hold the final status (else the durable record does)
    rows: int | None = None  # the sample rows (None: as many as samples["t"] holds)
    # a run read with `channels`: its hash and non-finite counts, found a block at a time when first asked for
    scan_later: Callable[[], SampleScan] | None = field(default=None, repr=False)
    _scan: SampleScan | None = field(default=None, init=False, repr=False)

    @property
    def status(self) -> str:
        return "interrupted" if self.interrupted else str(self.attrs.get("status", ""))

    @property
    def n(self) -> int:
        return int(self.samples["t"].shape[0]) if self.rows is None else self.rows

    @property
    def scan(self) -> SampleScan | None:
        """The block-wise scan of a run read with `channels` (made on first use); None for a whole read."""
        if self._scan is None and self.scan_later is not None:
            self._scan = self.scan_later()
        return self._scan

    def computed_samples_sha256(self) -> str:
        scan = self.scan
        return scan.sha256 if scan is not None else samples_sha256(self.samples)

    @property
    def samples_sha256(self) -> str:
        """The recorded hash, or, for a file its writer never closed, the hash of what it holds."""
        return str(self.attrs.get("samples_sha256") or self.computed_samples_sha256())

    def nonfinite(self, name: str) -> int:
        """How many values of a floating-point channel are not finite numbers (NaN, infinite)."""
        scan = self.scan
        if scan is not None and name in scan.nonfinite:
            return scan.nonfinite[name]
        data = self.samples[name]
        return int(data.size - np.count_nonzero(np.isfinite(data)))

    def column(self, name: str) -> Any:
        """A channel, or one axis of the force (`force_x`, `force_y`, `force_z`), as an array or a `Column`.

        The array when the channel is in memory; otherwise a `Column` that reads from the file
        only the rows it is sliced to (a run read with `channels`).
        """
        axis = FORCE_COLUMNS.index(name) if name in FORCE_COLUMNS else None
        base = "force" if axis is not None else name
        if dict.__contains__(self.samples, base) or not isinstance(self.samples, Samples):
            data = self.samples[base]
            return data if axis is None else data[:, axis]
        if base not in {c for c, *_ in CHANNELS}:
            raise KeyError(name)
        return Column(self.path, base, self.n, axis)


def samples_sha256(samples: dict[str, np.ndarray]) -> str:
    outer = hashlib.sha256()
    for name, dtype, _, _ in CHANNELS:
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
    if path.is_dir():
        raise InputError(f"{path}: a folder, not a run file (its runs: {path / '*.h5'})")
    try:
        return h5py.File(path, "r")
    except OSError as exc:
        if "already open for write" in str(exc):
            try:
                return h5py.File(path, "r", swmr=True)
            except OSError:
                pass
        raise InputError(f"{path}: not a readable HDF5 file ({_hdf5_reason(exc)})") from None


def _hdf5_reason(exc: BaseException) -> str:
    """HDF5's reason for refusing a file, in words: a truncated file says how much of it is there."""
    text = exc.args[0] if exc.args and isinstance(exc.args[0], str) else str(exc)  # a KeyError's text unquoted
    cut = re.search(r"truncated file: eof = (\d+), sblock->base_addr = \d+, stored_eof = (\d+)", text)
    if cut:
        return f"truncated: it holds {int(cut.group(1))} bytes of the {int(cut.group(2))} its header records"
    inner = re.search(r"\(([^()]*)\)\s*$", text)
    head = text.split("(")[0].strip()
    return f"{head}: {inner.group(1)}" if inner and inner.group(1) else head or exc.__class__.__name__


@dataclass(frozen=True)
class DurableRecord:
    """What a writer's durable record says: rows and event rows in the file whole, and its final state."""

    rows: int
    event_rows: int
    attrs: dict[str, Any]
    events: list[Event]


def durable_record(f: h5py.File) -> DurableRecord | None:
    """The recorder's durable record of a file, or None (a file without one, or one that does not read)."""
    if RECORDER not in f or "committed" not in f[RECORDER] or "state" not in f[RECORDER]:
        return None
    committed = f[RECORDER]["committed"]
    offset = committed.id.get_offset()
    if offset is None:
        return None
    skip = aligned_offset(int(offset)) - int(offset)
    raw = committed[...].tobytes()[skip : skip + 8 * COMMITTED_WORDS]
    if len(raw) < 8 * COMMITTED_WORDS:
        return None
    rows, event_rows, pointer = (int(w) for w in np.frombuffer(raw, dtype="<i8"))
    attrs: dict[str, Any] = {}
    events: list[Event] = []
    slot, size = (pointer >> 32) - 1, pointer & 0xFFFFFFFF
    if 0 <= slot < STATE_SLOTS and 0 < size <= STATE_BYTES:
        try:
            doc = json.loads(f[RECORDER]["state"][slot, :size].tobytes().decode("utf-8"))
        except ValueError:  # a state that does not read is no state; the counts still hold
            doc = {}
        if isinstance(doc, dict) and isinstance(doc.get("attrs"), dict):
            attrs = doc["attrs"]
            for e in doc.get("events") or []:
                try:
                    events.append(
                        Event(
                            float(e["t"]),
                            str(e["level"]),
                            str(e["message"]),
                            str(e["code"]),
                            values_from_json(e["values"]),
                        )
                    )
                except (KeyError, TypeError, ValueError):
                    continue
    return DurableRecord(max(rows, 0), max(event_rows, 0), attrs, events)


# root attributes every writer has recorded since format 1 (the runner's and the importer's alike)
REQUIRED_TEXT = ("run_id", "kind", "name", "status", "samples_sha256")
# the rates, when there (every run and import records them), are positive numbers
RATES = ("sample_hz", "command_hz")
# optional root attributes read as numbers: name -> how many (0: one number)
NUMBERS = {
    "seed": 0,
    "tare_samples": 0,
    "tare_window_s": 0,
    "tare_drift_n": 0,
    "tare_mean_n": 3,
    "tare_sd_n": 3,
    "tare_after_mean_n": 3,
    "tare_after_sd_n": 3,
}


def _is_number(value: Any) -> bool:
    return isinstance(value, (int, float)) and not isinstance(value, bool)


def _root_attrs(f: Any, path: Path) -> dict[str, Any]:
    """The root attributes, each one the reader relies on checked: a damaged file is an InputError naming it."""
    try:
        attrs = {k: attr_value(v) for k, v in f.attrs.items()}
    except (OSError, TypeError, ValueError) as exc:
        raise InputError(f"{path}: its root attributes do not read ({_hdf5_reason(exc)})") from None
    if attrs.get("format") != FORMAT:
        raise InputError(f"{path}: not a coactbench run file (root attribute format is {attrs.get('format')!r})")
    version = attrs.get("format_version")
    if version is None:
        raise InputError(f"{path}: damaged run file: the root attribute format_version is missing")
    if not isinstance(version, int) or isinstance(version, bool) or version < 1:
        raise InputError(f"{path}: damaged run file: the root attribute format_version is {version!r}, not 1 or 2")
    if version > FORMAT_VERSION:
        raise InputError(f"{path}: run file format_version {version} is newer than this software reads")
    missing = [k for k in REQUIRED_TEXT if k not in attrs]
    if missing:
        raise InputError(
            f"{path}: damaged run file: the root attribute{'s' if len(missing) > 1 else ''} "
            f"{', '.join(missing)} {'are' if len(missing) > 1 else 'is'} missing"
        )
    for key in REQUIRED_TEXT:
        if not isinstance(attrs[key], str):
            raise InputError(f"{path}: damaged run file: the root attribute {key} is {attrs[key]!r}, not text")
    if attrs["status"] not in STATUSES:
        raise InputError(
            f"{path}: damaged run file: the root attribute status is {attrs['status']!r}, "
            f"not one of {', '.join(STATUSES)}"
        )
    if attrs["status"] != "running" and not attrs["samples_sha256"]:
        raise InputError(
            f"{path}: damaged run file: the root attribute samples_sha256 is empty, "
            f"but a run that is {attrs['status']} records it"
        )
    for key in RATES:
        value = attrs.get(key, 1.0)
        if not _is_number(value) or not math.isfinite(value) or value <= 0:
            raise InputError(
                f"{path}: damaged run file: the root attribute {key} is {value!r}, not a positive number of Hz"
            )
    for key, count in NUMBERS.items():
        if key not in attrs:
            continue
        value = attrs[key]
        ok = (
            _is_number(value)
            if count == 0
            else isinstance(value, list) and len(value) == count and all(_is_number(v) for v in value)
        )
        if not ok:
            what = "a number" if count == 0 else f"{count} numbers"
            raise InputError(f"{path}: damaged run file: the root attribute {key} is {value!r}, not {what}")
    return attrs


def read_attrs(path: Path | str) -> dict[str, Any]:
    """A run file's root attributes only (status, hashes, the tares), without reading its samples."""
    path = Path(path)
    with open_run_file(path) as f:
        attrs = _root_attrs(f, path)
        record = durable_record(f) if attrs.get("status") == "running" else None
        return {**attrs, **record.attrs} if record is not None else attrs


def read_run(path: Path | str, *, with_truth: bool = True, channels: Iterable[str] | None = None) -> RunData:
    """Read a run file; a foreign or damaged file is an InputError naming it and what is wrong.

    Damage the reader meets (a root attribute, a group or a channel missing, a channel of the
    wrong shape, type or length, a part HDF5 cannot read) is one sentence naming the file and
    the part, never an exception from h5py or numpy.

    `channels`: None reads every sample channel whole. Otherwise only those are read whole; the
    samples' hash and the non-finite counts (`RunData.scan`) are computed over every row a block at
    a time when first needed, and any other channel is read when first asked for (`Samples`,
    `RunData.column`). Every channel's dataset is checked either way.
    """
    path = Path(path)
    wanted = None if channels is None else tuple(channels)
    unknown = sorted(set(wanted or ()) - {c for c, *_ in CHANNELS + STAMP_CHANNELS})
    if unknown:  # a caller's mistake, not the file's
        raise ValueError(f"not sample channels: {', '.join(unknown)}")
    with open_run_file(path) as f:
        attrs = _root_attrs(f, path)
        try:
            return _read_body(f, path, attrs, with_truth, wanted)
        except (OSError, KeyError, RuntimeError) as exc:  # HDF5 could not read a part the checks let through
            raise InputError(f"{path}: damaged run file: HDF5 cannot read it ({_hdf5_reason(exc)})") from None


def _scan_samples(g: h5py.Group, n: int) -> SampleScan:
    """The samples' SHA-256 and non-finite counts over rows 0..n, READ_BLOCK_ROWS rows at a time.

    The same digest as `samples_sha256` of the whole arrays: each channel's SHA-256 is fed its
    rows in order, as little-endian bytes of the channel's layout type.
    """
    outer = hashlib.sha256()
    nonfinite: dict[str, int] = {}
    for name, dtype, _, _ in CHANNELS:
        ds = g[name]
        inner = hashlib.sha256()
        bad = 0
        floating = np.issubdtype(ds.dtype, np.floating)
        for start in range(0, n, READ_BLOCK_ROWS):
            block = ds[start : min(start + READ_BLOCK_ROWS, n)]
            if name in HASHED:
                inner.update(np.ascontiguousarray(block, dtype=dtype).tobytes())
            if floating:
                bad += int(block.size - np.count_nonzero(np.isfinite(block)))
        if name in HASHED:
            outer.update(inner.digest())
        if floating:
            nonfinite[name] = bad
    return SampleScan(outer.hexdigest(), nonfinite)


def _group(f: h5py.File, path: Path, name: str, what: str) -> h5py.Group:
    if name not in f:
        raise InputError(f"{path}: damaged run file: /{name} is missing ({what})")
    g = f[name]
    if not isinstance(g, h5py.Group):
        raise InputError(f"{path}: damaged run file: /{name} is a dataset, not a group ({what})")
    return g


def _yaml_text(f: h5py.File, path: Path, name: str, what: str) -> str:
    g = _group(f, path, name, what)
    if "yaml" not in g.attrs:
        raise InputError(f"{path}: damaged run file: /{name} has no yaml attribute ({what})")
    value = g.attrs["yaml"]
    if not isinstance(value, (bytes, str)):
        raise InputError(f"{path}: damaged run file: /{name}'s yaml attribute is not text ({what})")
    return _text(value)


def _channel(g: h5py.Group, path: Path, where: str, name: str, dtype: str, shape: tuple[int, ...]) -> np.ndarray:
    """A channel's data, checked against the layout: a dataset, one row per sample of its per-row shape, numbers."""
    return _checked(g, path, where, name, dtype, shape)[...]


def _checked(g: h5py.Group, path: Path, where: str, name: str, dtype: str, shape: tuple[int, ...]) -> h5py.Dataset:
    """A channel's dataset, checked against the layout as `_channel` says, its data not read."""
    if name not in g:
        raise InputError(f"{path}: damaged run file: {where}/{name} is missing")
    ds = g[name]
    if not isinstance(ds, h5py.Dataset):
        raise InputError(f"{path}: damaged run file: {where}/{name} is a group, not a dataset")
    want = np.dtype(dtype)
    family = np.integer if want.kind in "iu" else np.floating
    if not np.issubdtype(ds.dtype, family):
        expected = "whole numbers" if family is np.integer else "floating-point numbers"
        raise InputError(f"{path}: damaged run file: {where}/{name} holds {ds.dtype}, not {expected}")
    if ds.ndim != 1 + len(shape) or tuple(ds.shape[1:]) != shape:
        rows = "(n,)" if not shape else f"(n, {', '.join(map(str, shape))})"
        raise InputError(f"{path}: damaged run file: {where}/{name} has shape {ds.shape}, not {rows}")
    return ds


def _read_body(
    f: h5py.File, path: Path, attrs: dict[str, Any], with_truth: bool, channels: tuple[str, ...] | None
) -> RunData:
    protocol_yaml = _yaml_text(f, path, "protocol", "the protocol the run was made from")
    rig_yaml = _yaml_text(f, path, "rig", "the rig the run was made on")
    g = _group(f, path, "samples", "the sample channels")
    # a file its writer finished says so at the root; one it did not, in the durable record
    finished = attrs.get("status") != "running"
    record = None if finished else durable_record(f)
    if record is not None:
        attrs.update(record.attrs)
    samples, units, lengths = {}, {}, {}
    # the stamp channels are optional: a file from the simulated rig, or written before them, has none
    present = CHANNELS + tuple(c for c in STAMP_CHANNELS if c[0] in g)
    for name, dtype, shape, unit in present:
        ds = _checked(g, path, "/samples", name, dtype, shape)  # every channel checked, read or not
        lengths[name] = ds.shape[0]
        if channels is None or name in channels:
            samples[name] = ds[...]
        units[name] = _text(g[name].attrs.get("units", unit))
    extent = min(lengths.values())  # a killed writer may leave channels uneven
    if finished and len(set(lengths.values())) > 1:
        # a writer that finished wrote every channel whole: uneven channels are damage, not a kill
        uneven = ", ".join(f"{k} {v}" for k, v in lengths.items())
        raise InputError(f"{path}: damaged run file: its channels hold different numbers of samples ({uneven})")
    # rows past the committed count are fill values HDF5 put in the grown extent, never data
    n = min(extent, record.rows) if record is not None else extent
    samples = {k: v[:n] for k, v in samples.items()}
    scan_later: Callable[[], SampleScan] | None = None
    if channels is not None:

        def later() -> SampleScan:
            with open_run_file(path) as again:
                try:
                    return _scan_samples(again["samples"], n)
                except (OSError, KeyError, RuntimeError) as exc:
                    raise InputError(f"{path}: damaged run file: HDF5 cannot read it ({_hdf5_reason(exc)})") from None

        scan_later = later
        layout = {name: (dtype, shape) for name, dtype, shape, _ in present}

        def load(name: str) -> np.ndarray:
            if name not in layout:
                raise KeyError(name)
            with open_run_file(path) as again:
                try:
                    return _channel(again["samples"], path, "/samples", name, *layout[name])[:n]
                except (OSError, KeyError, RuntimeError) as exc:
                    raise InputError(f"{path}: damaged run file: HDF5 cannot read it ({_hdf5_reason(exc)})") from None

        samples = Samples(samples, load)
    truth = {}
    if with_truth and "truth" in f:
        tg = _group(f, path, "truth", "the simulator's noise-free states")
        for name in tg:
            values = _channel(tg, path, "/truth", name, "<f8", ())
            if finished and values.shape[0] < n:
                raise InputError(
                    f"{path}: damaged run file: /truth/{name} holds {values.shape[0]} rows, the samples {n}"
                )
            truth[name] = values[:n]
            units["truth/" + name] = _text(tg[name].attrs.get("units", ""))
    if "events" not in f:
        raise InputError(f"{path}: damaged run file: /events is missing (the run's events)")
    events = read_events(f["events"], record.event_rows if record is not None else None, path=path)
    if record is not None:
        events += record.events  # recorded after the table could take no more (a full disk)
    return RunData(
        path=path,
        attrs=attrs,
        protocol_yaml=protocol_yaml,
        rig_yaml=rig_yaml,
        samples=samples,
        units=units,
        events=events,
        truth=truth,
        interrupted=attrs.get("status") == "running",
        left_open=bool(f.swmr_mode),
        unwritten_rows=max(extent - n, 0),
        final_form=record is None and attrs.get("status") != "running",
        rows=None if channels is None else n,
        scan_later=scan_later,
    )


def read_events(ds: Any, committed: int | None = None, *, path: Path | str = "") -> list[Event]:
    """The events of an /events table: coded as stored (format 2), or derived from the messages (format 1).

    `committed`: the rows the durable record says are whole; the rest of the extent is left out.
    A table that is not one (no t, level and message columns, not one row per event) is an InputError.
    """
    names = (getattr(ds, "dtype", None) is not None and ds.dtype.names) or ()
    if not isinstance(ds, h5py.Dataset) or ds.ndim != 1 or not {"t", "level", "message"} <= set(names):
        raise InputError(f"{path}: damaged run file: /events is not an events table (rows of t, level, message)")
    if not np.issubdtype(ds.dtype["t"], np.number):
        raise InputError(f"{path}: damaged run file: /events' t column holds {ds.dtype['t']}, not numbers")
    rows = ds[...] if committed is None else ds[: min(committed, ds.shape[0])]
    events: list[Event] = []
    for row in rows:
        t, level, message = float(row["t"]), _text(row["level"]), _text(row["message"])
        if "code" in names:
            values = values_from_json(_text(row["values"])) if "values" in names else {}
            events.append(Event(t, level, message, _text(row["code"]) or "info", values))
        else:
            events.extend(derive_v1_event(t, level, message))
    return events


def values_from_json(text: str) -> dict[str, float]:
    """An event's stored values: numbers as floats, null (a non-finite number when written) as NaN.

    Anything else (damaged text, a value that is not a number) is left out rather than refused:
    the rest of the run is still worth reading.
    """
    try:
        data = json.loads(text) if text else {}
    except ValueError:
        return {}
    if not isinstance(data, dict):
        return {}
    values: dict[str, float] = {}
    for key, value in data.items():
        if value is None:
            values[str(key)] = math.nan
        elif isinstance(value, (int, float)) and not isinstance(value, bool):
            values[str(key)] = float(value)
    return values


def timing_stats(tick_late_s: np.ndarray) -> dict[str, float]:
    """Tick lateness p50, p99 and max, in ms."""
    ms = np.asarray(tick_late_s, dtype=float) * 1000.0  # a new array: the caller's is never reordered
    if ms.size == 0:
        return {"p50_ms": 0.0, "p99_ms": 0.0, "max_ms": 0.0}
    top = float(ms.max())
    # both percentiles from one partition in place: no further copy of an hour's 29 MB
    p50, p99 = np.percentile(ms, [50, 99], overwrite_input=True)
    return {"p50_ms": float(p50), "p99_ms": float(p99), "max_ms": top}


# ---- format 1: codes and values from the messages ---------------------------------------------

_NUM = r"([-+]?(?:\d+\.?\d*|\.\d+)(?:[eE][-+]?\d+)?|[-+]?nan|[-+]?inf)"
_CONTACT = {
    "link_deg": rf"\blink {_NUM} deg",
    "constraint_deg": rf"\bconstraint {_NUM} deg",
    "gap_deg": rf"\bclearance {_NUM} deg",
}
_PLACEMENT = {
    "wall_deg": rf"\basked at {_NUM} deg",
    "placed_deg": rf"\bstands at {_NUM} deg",
    "error_deg": rf"\berror {_NUM} deg",
    "constraint_deg": rf"\bconstraint {_NUM} deg",
    "clearance_deg": rf"\bclearance {_NUM} deg",
}
_SLIP = {
    "force_n": rf"\bback-driven at {_NUM} N\b",
    "link_deg": rf"\blink {_NUM} deg",
    "constraint_deg": rf"\bconstraint {_NUM} deg",
}
_ABSENT = re.compile(r"^(absent in the (?:CSV|data file)), recorded as 0:\s*(.*)$", re.DOTALL)
_LINK_STATS = re.compile(r"^link (\S+): (.*)$", re.DOTALL)
_LINK_PAIR = re.compile(rf"^(\w+) {_NUM}$")
_IDENTITY = re.compile(r"^[\w.-]+: .* serial .* firmware .*$", re.DOTALL)
_INTERRUPTED = ("interrupted", "terminated")


def _numbers(message: str, patterns: dict[str, str]) -> dict[str, float]:
    """The numbers of a message, key by key; a key whose text is not there is left out."""
    found = {}
    for key, pattern in patterns.items():
        m = re.search(pattern, message)
        if m:
            found[key] = float(m.group(1))
    return found


def derive_v1_event(t: float, level: str, message: str) -> list[Event]:
    """The coded event(s) a format-1 event stands for, recognised by the runner's and the importer's old messages.

    Usually one event; "absent in the data file, recorded as 0: a, b" (or "... the CSV ...")
    becomes one absent_channel event per channel. Text of no known form is `info`. The
    message and level are kept as written (absent_channel events name their one channel).
    """

    def one(code: str, values: dict[str, float] | None = None) -> list[Event]:
        return [Event(t, level, message, code, values or {})]

    if message.startswith("contact:"):
        return one("contact_begin", _numbers(message, _CONTACT))
    if message.startswith("placement:"):
        return one("placement", _numbers(message, _PLACEMENT))
    if message.startswith("slip:"):
        return one("slip", _numbers(message, _SLIP))
    if message.startswith("abort:"):
        why = message.removeprefix("abort:").strip()
        # the runner's aborts were a safety trip (limit, loop overrun) or a stop request
        return one("interrupted" if why.startswith(_INTERRUPTED) else "limit")
    if message.startswith("device fault:"):
        return one("device_fault")
    if message.startswith("internal error:"):
        return one("internal_error")
    if message.startswith("safe stop:"):
        return one("safe_stop")
    absent = _ABSENT.match(message)
    if absent:
        channels = [c.strip() for c in absent.group(2).split(",") if c.strip()]
        return [
            Event(
                t,
                level,
                f"{absent.group(1)}, recorded as 0: {c}",
                "absent_channel",
                {value_key(c, channel_unit(c)): 0.0},
            )
            for c in channels
        ] or one("absent_channel")
    if message.startswith("imported from "):
        return one("import")
    if message.startswith("columns not imported:"):
        return one("info")
    stats = _LINK_STATS.match(message)
    if stats:
        pairs = [_LINK_PAIR.match(p.strip()) for p in stats.group(2).split(",")]
        return one("link_stats", {m.group(1): float(m.group(2)) for m in pairs if m})
    if _IDENTITY.match(message):
        return one("identity")
    return one("info")


def attr_value(value: Any) -> Any:
    """An HDF5 attribute as plain Python: text, a number, or a list (an array attribute such as tare_mean_n)."""
    if isinstance(value, (bytes, str)):
        return _text(value)
    if isinstance(value, np.ndarray):
        return value.tolist() if value.ndim else value.item()
    return value.item() if hasattr(value, "item") else value
