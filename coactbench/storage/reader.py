"""Reading run files: everything but the runner and the importer reads runs through here.

`read_run` loads a whole file into a `RunData` (attributes, protocol and rig text, sample
channels with their units, events, and the simulator's truth when present). `open_run_file`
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
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

import h5py
import numpy as np

from ..errors import InputError
from .layout import (
    CHANNELS,
    COMMITTED_WORDS,
    FORMAT,
    FORMAT_VERSION,
    HASHED,
    RECORDER,
    STATE_BYTES,
    STATE_SLOTS,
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
    interrupted: bool = False  # the writer never recorded a final status (killed mid-run)
    left_open: bool = False  # still flagged open for write: plain HDF5 tools refuse it, `recover` copies it
    unwritten_rows: int = 0  # rows inside the datasets' extent that never reached the file (a failed write)
    final_form: bool = True  # the root attributes hold the final status (else the durable record does)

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
    try:
        return h5py.File(path, "r")
    except OSError as exc:
        if "already open for write" in str(exc):
            try:
                return h5py.File(path, "r", swmr=True)
            except OSError:
                pass
        raise InputError(f"{path}: not a readable HDF5 file ({str(exc).split('(')[0].strip()})") from None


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


def _root_attrs(f: Any, path: Path) -> dict[str, Any]:
    attrs = {k: attr_value(v) for k, v in f.attrs.items()}
    if attrs.get("format") != FORMAT:
        raise InputError(f"{path}: not a coactbench run file (root attribute format is {attrs.get('format')!r})")
    if int(attrs.get("format_version", 0)) > FORMAT_VERSION:
        raise InputError(f"{path}: run file format_version {attrs['format_version']} is newer than this software reads")
    return attrs


def read_attrs(path: Path | str) -> dict[str, Any]:
    """A run file's root attributes only (status, hashes, the tares), without reading its samples."""
    path = Path(path)
    with open_run_file(path) as f:
        attrs = _root_attrs(f, path)
        record = durable_record(f) if attrs.get("status") == "running" else None
        return {**attrs, **record.attrs} if record is not None else attrs


def read_run(path: Path | str, *, with_truth: bool = True) -> RunData:
    """Read a whole run file; a foreign or damaged file is an InputError naming it."""
    path = Path(path)
    with open_run_file(path) as f:
        attrs = _root_attrs(f, path)
        if "samples" not in f:
            raise InputError(f"{path}: run file has no /samples group")
        # a file its writer finished says so at the root; one it did not, in the durable record
        record = durable_record(f) if attrs.get("status") == "running" else None
        if record is not None:
            attrs.update(record.attrs)
        g = f["samples"]
        samples, units = {}, {}
        for name, _dtype, _shape, unit in CHANNELS:
            if name not in g:
                raise InputError(f"{path}: /samples/{name} is missing")
            samples[name] = g[name][...]
            units[name] = _text(g[name].attrs.get("units", unit))
        extent = min(v.shape[0] for v in samples.values())  # a killed writer may leave channels uneven
        # rows past the committed count are fill values HDF5 put in the grown extent, never data
        n = min(extent, record.rows) if record is not None else extent
        samples = {k: v[:n] for k, v in samples.items()}
        truth = {}
        if with_truth and "truth" in f:
            for name, ds in f["truth"].items():
                truth[name] = ds[:n]
                units["truth/" + name] = _text(ds.attrs.get("units", ""))
        events = read_events(f["events"], record.event_rows if record is not None else None) if "events" in f else []
        if record is not None:
            events += record.events  # recorded after the table could take no more (a full disk)
        return RunData(
            path=path,
            attrs=attrs,
            protocol_yaml=_text(f["protocol"].attrs.get("yaml", "")),
            rig_yaml=_text(f["rig"].attrs.get("yaml", "")),
            samples=samples,
            units=units,
            events=events,
            truth=truth,
            interrupted=attrs.get("status") == "running",
            left_open=bool(f.swmr_mode),
            unwritten_rows=max(extent - n, 0),
            final_form=record is None and attrs.get("status") != "running",
        )


def read_events(ds: h5py.Dataset, committed: int | None = None) -> list[Event]:
    """The events of an /events table: coded as stored (format 2), or derived from the messages (format 1).

    `committed`: the rows the durable record says are whole; the rest of the extent is left out.
    """
    rows = ds[...] if committed is None else ds[: min(committed, ds.shape[0])]
    names = rows.dtype.names or ()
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
    ms = np.asarray(tick_late_s, dtype=float) * 1000.0
    if ms.size == 0:
        return {"p50_ms": 0.0, "p99_ms": 0.0, "max_ms": 0.0}
    return {"p50_ms": float(np.percentile(ms, 50)), "p99_ms": float(np.percentile(ms, 99)), "max_ms": float(ms.max())}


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
