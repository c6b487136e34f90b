"""Bring logs from other tools (MATLAB exports, old lab scripts) in as run files (device=import).

A CSV has a header row; a MATLAB .mat file (v4 to v7.3) has one vector per channel, struct
fields named `struct.field`. The canonical column names are `t` (s), `command`, `constraint`, `link` (deg),
`force_x`, `force_y`, `force_z` (N), and `mode` when present (0 free, 1 constrained, 2 excitation,
as `coactbench export` writes it; else the kind's); `SRC=DST` mappings rename columns first. Columns a kind does
not need may be absent (they are recorded as 0 and the run's events say so). Everything is
checked before the run file is created, so a bad file leaves nothing behind.

A CSV is streamed, never held whole (issue 12, class 9: a 2-million-row file took 16 times its
size in memory): a first pass reads it a block at a time, checks every cell, and keeps only the
time column (for the spacing checks) and the file's hash; a second pass reads it again and writes
it through the RunWriter CHUNK_ROWS rows at a time. A file that changed between the passes is
refused. A write that fails (a full disk) is one `error:` line (exit 1), and the partial run file
is removed.
"""

from __future__ import annotations

import bisect
import codecs
import csv
import errno
import hashlib
import math
import os
from collections.abc import Callable, Iterator
from dataclasses import dataclass
from pathlib import Path

import numpy as np
import yaml

from . import kinds
from .errors import InputError, Interrupted, RecorderFault
from .protocol import LoadedProtocol, load_protocol, protocol_from_text
from .rig import Rig
from .storage import MODE_EXCITATION, MODE_FREE, RunWriter, os_error_reason
from .storage.layout import MODE_NAMES, STAMP_NAMES

_MODES = ", ".join(f"{value} {name}" for value, name in MODE_NAMES.items())

CANONICAL = ("t", "command", "constraint", "link", "force_x", "force_y", "force_z")
# read when present (a coactbench export carries them): the run's mode per sample, else the kind's default;
# the devices' clocks of a serial run (decision 0021), a board time NaN and a frame -1 where a tick had none
OPTIONAL = ("mode", *STAMP_NAMES)
READ = CANONICAL + OPTIONAL
UNITS = {"t": "s", "command": "deg", "constraint": "deg", "link": "deg", "force_x": "N", "force_y": "N", "force_z": "N"}
MIN_ROWS = 20
# rows parsed, checked and written at a time (also the run file's chunk): memory is bounded by this
CHUNK_ROWS = 16384
READ_BLOCK_BYTES = 1 << 20  # the CSV's bytes are read this many at a time


@dataclass(frozen=True)
class ImportedData:
    """A checked data file: its size, rate, hash and channels, and its rows a block at a time."""

    n: int
    t0_s: float  # the first sample's time; the run file's time starts at 0
    absent: tuple[str, ...]
    ignored: tuple[str, ...]
    sample_hz: float
    csv_sha256: str
    stamps: tuple[str, ...]  # the devices' clocks the file has (STAMP_NAMES), recorded as the run's
    # the channels present (READ names) CHUNK_ROWS rows at a time; a CSV is read again for them
    blocks: Callable[[], Iterator[dict[str, np.ndarray]]]


def parse_mapping(items: list[str]) -> dict[str, str]:
    """`SRC=DST` pairs: DST must be a canonical column name."""
    mapping: dict[str, str] = {}
    for item in items:
        src, sep, dst = item.partition("=")
        src, dst = src.strip(), dst.strip()
        if not sep or not src or not dst:
            raise InputError(f"--map {item!r}: expected SRC=DST, e.g. --map time_s=t")
        if dst not in READ:
            raise InputError(f"--map {item!r}: {dst!r} is not a column coactbench knows; use one of {', '.join(READ)}")
        if src in mapping:
            raise InputError(f"--map {item!r}: column {src!r} is mapped twice")
        mapping[src] = dst
    return mapping


def _resolve_names(
    where: str, header: list[str], mapping: dict[str, str], kind: str, force_axis: str, what: str = "column"
) -> tuple[list[str], dict[str, int]]:
    """Apply --map to the header; check for duplicates and for what the kind needs. `where` prefixes errors."""
    for src in mapping:
        if src not in header:
            raise InputError(
                f"{where}: --map names {what} {src!r}, which the file does not have (it has {', '.join(header)})"
            )
    names = [mapping.get(h, h) for h in header]
    seen: dict[str, int] = {}
    for i, name in enumerate(names):
        if name in seen and name in READ:
            raise InputError(f"{where}: {name}: two {what}s are called {name!r} ({what}s {seen[name] + 1} and {i + 1})")
        seen[name] = i
    spec = kinds.get(kind)
    assert spec is not None  # import_csv checks the kind before it reads the file
    needed = list(spec.import_needs) + ([f"force_{force_axis}"] if spec.import_force else [])
    missing = [n for n in needed if n not in seen]
    if missing:
        raise InputError(
            f"{where}: {missing[0]}: the {kind} analysis needs {what}(s) {', '.join(missing)}; "
            f"the file has {', '.join(header)} (rename with --map SRC={missing[0]})"
        )
    return names, seen


def _checked(
    t: np.ndarray,
    mode_wrong: tuple[int, float] | None,
    present: set[str],
    header: list[str],
    names: list[str],
    at: Callable[[str, int], str],
    sha256: str,
    blocks: Callable[[], Iterator[dict[str, np.ndarray]]],
) -> ImportedData:
    """The checks every source shares (time increasing and evenly spaced, modes known); `at(name, k)` locates sample k."""
    # memory: besides t, one array of steps at a time (the median sorts it in place), then slices
    dt = np.diff(t)
    bad = np.nonzero(dt <= 0)[0]
    if bad.size:
        k = int(bad[0]) + 1
        raise InputError(f"{at('t', k)}: time does not increase ({t[k - 1]:g} s, then {t[k]:g} s)")
    step = float(np.median(dt, overwrite_input=True))
    del dt
    low_hz, high_hz = _rate_bounds()
    if not low_hz <= 1.0 / step <= high_hz:
        raise InputError(
            f"{at('t', 1)}: the samples are {step:g} s apart ({1.0 / step:g} Hz); a run is sampled at "
            f"{low_hz:g} to {high_hz:g} Hz ({1.0 / high_hz:g} to {1.0 / low_hz:g} s apart): is t in seconds?"
        )
    for start in range(0, t.size - 1, CHUNK_ROWS):
        dt = np.diff(t[start : start + CHUNK_ROWS + 1])
        uneven = np.nonzero(np.abs(dt - step) > 0.05 * step)[0]
        if uneven.size:
            k = start + int(uneven[0]) + 1
            raise InputError(
                f"{at('t', k)}: samples must be evenly spaced (step {step:g} s, "
                f"but {t[k] - t[k - 1]:g} s here); resample the data first"
            )
    absent = tuple(name for name in CANONICAL if name not in present)
    ignored = tuple(h for h, name in zip(header, names) if name not in READ)
    if mode_wrong is not None:
        k, value = mode_wrong
        raise InputError(f"{at('mode', k)}: {value:g} is not a mode ({_MODES})")
    stamps = tuple(name for name in STAMP_NAMES if name in present)
    return ImportedData(int(t.size), float(t[0]), absent, ignored, 1.0 / step, sha256, stamps, blocks)


# the reasons a run file cannot be created that are the place's, not the disk's: the user gave a folder they
# may not write to (exit 2); a full disk or a file-size limit is a recorder fault (exit 1, decision 0015)
_NOT_ALLOWED = {os.strerror(e) for e in (errno.EROFS, errno.EACCES, errno.EPERM)}


def _rate_bounds() -> tuple[float, float]:
    """The sample rates a protocol accepts (CommonProtocol.sample_hz's bounds), in Hz."""
    from .kinds.base import CommonProtocol

    low, high = 0.0, math.inf
    for rule in CommonProtocol.model_fields["sample_hz"].metadata:
        low = float(getattr(rule, "ge", low))
        high = float(getattr(rule, "le", high))
    return low, high


def run_name(data_file: Path | str) -> str:
    """A protocol name from a data file's name: lower-case ASCII letters, digits, - and _ (as the schema's
    pattern asks), accents dropped (é -> e, ß -> ss), any other character a -; "imported" if no letter or
    digit is left."""
    import unicodedata

    text = unicodedata.normalize("NFKD", Path(data_file).stem.casefold())
    chars = "".join(
        c if c.isascii() and (c.isalnum() or c in "-_") else "-" for c in text if not unicodedata.combining(c)
    )
    return chars[:64] if chars.strip("-_") else "imported"


def _first_wrong_mode(mode: np.ndarray, offset: int = 0) -> tuple[int, float] | None:
    wrong = np.nonzero(~np.isin(mode, list(MODE_NAMES)))[0]
    return (offset + int(wrong[0]), float(mode[wrong[0]])) if wrong.size else None


def _read_bytes(path: Path) -> bytes:
    try:
        return path.read_bytes()
    except OSError as exc:
        raise InputError(f"{path}: cannot read it ({exc.strerror or exc.__class__.__name__})") from None


def _text_lines(path: Path, digest) -> Iterator[str]:
    """The file's lines exactly as `text.splitlines()` of the whole decoded file, read a block at a time.

    Every byte read goes into `digest`. A line break split between blocks (\r, then \n) is
    held back until the next block says whether it is one break or two.
    """
    decoder = codecs.getincrementaldecoder("utf-8-sig")()
    carry = ""
    try:
        with open(path, "rb") as fh:
            while True:
                raw = fh.read(READ_BLOCK_BYTES)
                digest.update(raw)
                text = carry + decoder.decode(raw, final=not raw)
                if not raw:
                    if text:
                        yield from text.splitlines()
                    return
                parts = text.splitlines(keepends=True)
                # the last part may go on in the next block: no line end yet, or a \r a \n may follow
                carry = (
                    parts.pop() if parts and (parts[-1].splitlines()[0] == parts[-1] or parts[-1][-1] == "\r") else ""
                )
                for part in parts:
                    yield part.splitlines()[0]
    except UnicodeDecodeError:
        raise InputError(f"{path}: not a text file (it is not UTF-8)") from None
    except OSError as exc:
        raise InputError(f"{path}: cannot read it ({exc.strerror or exc.__class__.__name__})") from None


def _data_chunks(path: Path, digest) -> Iterator[tuple[list[str], list[list[str]], int]]:
    """(header, a chunk of data rows, the CSV row count so far): the header first with no rows, then the rows.

    Data rows are those with a cell that is not blank; the count is of every CSV row (the
    header and blank rows included), the old `len(rows)`.
    """
    reader = csv.reader(_text_lines(path, digest))
    header = next(reader, None)
    yield (header or []), [], 1 if header is not None else 0
    chunk: list[list[str]] = []
    count = 1
    for row in reader:
        count += 1
        if any(cell.strip() for cell in row):
            chunk.append(row)
            if len(chunk) >= CHUNK_ROWS:
                yield header or [], chunk, count
                chunk = []
        else:
            chunk.append([])  # a blank row: kept as a marker so that line numbers stay right
    if chunk:
        yield header or [], chunk, count


class _Lines:
    """The file line of each data row: data row k is on line k + 2 + the blank rows before it."""

    def __init__(self) -> None:
        self.starts: list[int] = [0]  # data row where the offset below begins
        self.offsets: list[int] = [0]  # blank rows before it

    def blank(self, next_data_row: int) -> None:
        if self.starts[-1] == next_data_row:
            self.offsets[-1] += 1
        else:
            self.starts.append(next_data_row)
            self.offsets.append(self.offsets[-1] + 1)

    def line(self, k: int) -> int:
        return k + 2 + self.offsets[bisect.bisect_right(self.starts, k) - 1]


def _parse_column(cells: list[str]) -> np.ndarray | None:
    """Cells as floats, at C speed; None if one is not a number (the slow path then finds which)."""
    try:
        return np.fromiter(map(float, cells), dtype=float, count=len(cells))
    except ValueError:
        return None


def _column_error(cells: list[str], values: np.ndarray | None, name: str = "") -> tuple[int, str] | None:
    """The first bad cell of a column chunk (its index and what is wrong), as the old per-cell loop said it."""
    if values is not None and name in STAMP_NAMES:
        stamp = _stamp_error(name, values)
        return (stamp[0], f"{cells[stamp[0]].strip()!r} {stamp[1]}") if stamp else None
    if values is None:
        for k, cell in enumerate(cells):
            try:
                value = float(cell)
            except ValueError:
                stripped = cell.strip()
                return k, "is empty" if not stripped else f"is not a number ({stripped!r})"
            if name in STAMP_NAMES:
                stamp = _stamp_error(name, np.array([value]))
                if stamp is not None:
                    return k, f"{cell.strip()!r} {stamp[1]}"
            elif not math.isfinite(value):
                return k, f"{cell.strip()!r} is not a finite number"
        return None
    bad = np.nonzero(~np.isfinite(values))[0]
    return (int(bad[0]), f"{cells[int(bad[0])].strip()!r} is not a finite number") if bad.size else None


def _stamp_error(name: str, values: np.ndarray) -> tuple[int, str] | None:
    """A device clock's first bad value: a board time is a finite number or NaN (no reply that tick), a
    frame number a whole number from -1 (no frame yet) on."""
    if name == "force_frame":
        bad = np.nonzero(~np.isfinite(values) | (values < -1) | (values != np.round(values)))[0]
        return (int(bad[0]), "is not a frame number (a whole number, -1 for none)") if bad.size else None
    bad = np.nonzero(np.isinf(values))[0]
    return (int(bad[0]), "is not a time (a finite number, or nan for none)") if bad.size else None


def read_csv(path: Path, kind: str, mapping: dict[str, str], force_axis: str) -> ImportedData:
    """Read and check the CSV for a kind, streaming; every problem names the file, the line and the column."""
    path = Path(path)
    digest = hashlib.sha256()
    chunks = _data_chunks(path, digest)
    header_cells, _, _ = next(chunks)
    if not header_cells or not any(cell.strip() for cell in header_cells):
        raise InputError(f"{path}:1: header: the file is empty; expected a header row such as t,command,constraint")
    header = [cell.strip() for cell in header_cells]
    names, seen = _resolve_names(f"{path}:1", header, mapping, kind, force_axis)
    present = [name for name in READ if name in seen]
    lines = _Lines()
    first_error: dict[str, tuple[int, str]] = {}  # per column, its first bad cell (data row, what)
    times: list[np.ndarray] = []
    mode_wrong: tuple[int, float] | None = None
    n = 0
    csv_rows = 1
    for _, chunk, count in chunks:
        csv_rows = count
        data = []
        for row in chunk:
            if row:
                data.append(row)
            else:
                lines.blank(n + len(data))
        for name in present:
            j = seen[name]
            if name in first_error:
                continue  # only a column's first bad cell is reported
            cells = [row[j] if j < len(row) else "" for row in data]
            values = _parse_column(cells)
            wrong = _column_error(cells, values, name)
            if wrong is not None:
                first_error[name] = (n + wrong[0], wrong[1])
                continue
            assert values is not None
            if name == "t":
                times.append(values)
            elif name == "mode" and mode_wrong is None:
                mode_wrong = _first_wrong_mode(values, n)
        n += len(data)
    if n < MIN_ROWS:
        raise InputError(f"{path}:{csv_rows}: t: {n} data rows; at least {MIN_ROWS} are needed")
    for name in present:  # in column order, as the checks ran when the file was read whole
        if name in first_error:
            k, what = first_error[name]
            raise InputError(f"{path}:{lines.line(k)}: {name}: {what}")
    sha = digest.hexdigest()

    def blocks() -> Iterator[dict[str, np.ndarray]]:
        again = hashlib.sha256()
        for _, chunk, _ in _data_chunks(path, again):
            data = [row for row in chunk if row]
            if not data:
                continue
            block = {}
            for name in present:
                j = seen[name]
                values = _parse_column([row[j] if j < len(row) else "" for row in data])
                if values is None:
                    raise InputError(f"{path}: the file changed while it was imported; import it again")
                block[name] = values
            yield block
        if again.hexdigest() != sha:
            raise InputError(f"{path}: the file changed while it was imported; import it again")

    t = np.concatenate(times)
    times.clear()  # the time column once, not twice
    return _checked(
        t,
        mode_wrong,
        set(present),
        header,
        names,
        lambda name, k: f"{path}:{lines.line(k)}: {name}",
        sha,
        blocks,
    )


def _mat_variables(path: Path) -> dict[str, np.ndarray]:
    """The numeric vectors of a MATLAB file (v4 to v7.3), structs' fields as `struct.field`."""
    import h5py
    from scipy import io

    found: dict[str, np.ndarray] = {}
    if h5py.is_hdf5(path):  # -v7.3 files are HDF5, each variable a dataset (MATLAB stores them transposed)

        def visit(name: str, obj) -> None:
            if isinstance(obj, h5py.Dataset) and not name.startswith("#") and obj.dtype.kind in "fiub":
                found[name.replace("/", ".")] = np.asarray(obj[()], dtype=float)

        try:
            with h5py.File(path, "r") as f:
                f.visititems(visit)
        except (OSError, RuntimeError, ValueError, KeyError) as exc:
            reason = str(exc).split(" (")[0] or exc.__class__.__name__
            raise InputError(f"{path}: not a readable MATLAB -v7.3 (HDF5) file ({reason})") from None
        return found
    try:
        content = io.loadmat(path, squeeze_me=True, struct_as_record=False)
    except Exception as exc:  # scipy raises several types for a file that is not MATLAB's
        raise InputError(f"{path}: not a readable MATLAB file ({exc})") from None

    def add(name: str, value) -> None:
        if isinstance(value, io.matlab.mat_struct):
            for field_name in value._fieldnames:
                add(f"{name}.{field_name}", getattr(value, field_name))
        elif isinstance(value, io.matlab.MatlabOpaque):
            found[name] = value  # an object (e.g. iddata): named in the error if it is asked for
        elif isinstance(value, np.ndarray) and value.dtype.kind in "fiub":
            found[name] = value.astype(float)
        elif isinstance(value, (int, float)) and not isinstance(value, bool):
            found[name] = np.asarray(value, dtype=float)

    for name, value in content.items():
        if not name.startswith("__"):
            add(name, value)
    return found


def read_mat(path: Path, kind: str, mapping: dict[str, str], force_axis: str) -> ImportedData:
    """Read and check a MATLAB .mat file for a kind: one vector per channel, named as the CSV columns are."""
    path = Path(path)
    raw = _read_bytes(path)
    variables = _mat_variables(path)
    if not variables:
        raise InputError(
            f"{path}: the file holds no numeric variables; save the channels as vectors, "
            f"e.g. save('{path.name}', 't', 'command', 'constraint')"
        )
    header = list(variables)
    names, seen = _resolve_names(str(path), header, mapping, kind, force_axis, what="variable")
    columns: dict[str, np.ndarray] = {}
    for name in READ:
        if name not in seen:
            continue
        source = header[seen[name]]
        value = variables[source]
        if not isinstance(value, np.ndarray):
            raise InputError(
                f"{path}: {source}: is a MATLAB object, not numbers; save its data as vectors "
                f"(for an iddata: u = {source}.InputData; y = {source}.OutputData; "
                f"t = {source}.SamplingInstants)"
            )
        if value.ndim > 1 and sorted(value.shape)[:-1] != [1] * (value.ndim - 1):
            raise InputError(
                f"{path}: {source}: is a {'x'.join(map(str, value.shape))} array; each channel must be a vector"
            )
        columns[name] = value.reshape(-1)
    n = columns["t"].size
    for name, values in columns.items():
        source = header[seen[name]]
        if values.size != n:
            raise InputError(f"{path}: {source}: has {values.size} samples, but the time has {n}")
        if name in STAMP_NAMES:
            stamp = _stamp_error(name, values)
            if stamp is not None:
                raise InputError(f"{path}: {source}[{stamp[0] + 1}]: {values[stamp[0]]} {stamp[1]}")
            continue
        bad = np.nonzero(~np.isfinite(values))[0]
        if bad.size:
            raise InputError(f"{path}: {source}[{int(bad[0]) + 1}]: {values[bad[0]]} is not a finite number")
    if n < MIN_ROWS:
        raise InputError(f"{path}: {header[seen['t']]}: {n} samples; at least {MIN_ROWS} are needed")

    def blocks() -> Iterator[dict[str, np.ndarray]]:
        for start in range(0, n, CHUNK_ROWS):
            yield {name: values[start : start + CHUNK_ROWS] for name, values in columns.items()}

    return _checked(
        columns["t"],
        _first_wrong_mode(columns["mode"]) if "mode" in columns else None,
        set(columns),
        header,
        names,
        lambda name, k: f"{path}: {header[seen[name]]}[{k + 1}]",
        hashlib.sha256(raw).hexdigest(),
        blocks,
    )


def read_data(path: Path, kind: str, mapping: dict[str, str], force_axis: str) -> ImportedData:
    """A CSV, or a MATLAB .mat file (by its suffix)."""
    reader = read_mat if Path(path).suffix.lower() == ".mat" else read_csv
    return reader(path, kind, mapping, force_axis)


def generated_protocol(kind: str, name: str, sample_hz: float, rig: Rig, source: str) -> LoadedProtocol:
    """A protocol for imported data: the kind's template with the data's rates and no limits."""
    spec = kinds.get(kind)
    assert spec is not None, kind  # the caller has checked the kind
    text = spec.template_text()
    data = yaml.safe_load(text)
    max_hz = rig.config.usm.command_hz_max
    data.update(
        name=name,
        description=f"imported from {source}",
        sample_hz=sample_hz,
        command_hz=sample_hz / math.ceil(sample_hz / max_hz - 1e-9),
        settle_s=0.0,
    )
    data.pop("limits", None)
    try:
        return protocol_from_text(yaml.safe_dump(data, sort_keys=False), rig.config, f"<protocol for {source}>")
    except InputError as exc:  # the user wrote no protocol: say which one it is and how to give the right one
        problems = getattr(exc, "problems", None) or str(exc).splitlines()
        first = problems[0].split(": ", 1)[-1] if problems else str(exc)
        raise InputError(
            f"{source}: the {kind} example protocol does not fit data sampled at {sample_hz:g} Hz ({first}); "
            f"give the protocol the data were taken with (--protocol PROTOCOL.yaml)"
        ) from None


def import_csv(
    csv_path: Path,
    kind: str,
    out: Path,
    rig: Rig,
    *,
    mapping: dict[str, str],
    protocol_path: Path | None = None,
    operator: str = "",
) -> Path:
    """Check the data file (CSV or .mat) and write it as a run file; returns the run file's path."""
    spec = kinds.get(kind)
    if spec is None:
        raise InputError(f"--kind: {kind!r} is not a kind; use one of {', '.join(kinds.names())}")
    out = Path(out)
    if out.exists():
        raise InputError(f"{out}: the run file already exists; run files are never overwritten")
    imported = read_data(csv_path, kind, mapping, rig.config.force_sensor.axis)
    name = run_name(csv_path)
    if protocol_path is not None:
        loaded = load_protocol(protocol_path, rig.config)
        if loaded.model.kind != kind:
            raise InputError(f"{protocol_path}: kind: the protocol is {loaded.model.kind}, but --kind is {kind}")
        if abs(loaded.model.sample_hz - imported.sample_hz) > 0.01 * imported.sample_hz:
            raise InputError(
                f"{protocol_path}: sample_hz: the protocol says {loaded.model.sample_hz:g} Hz, "
                f"the data are sampled at {imported.sample_hz:.6g} Hz"
            )
    else:
        loaded = generated_protocol(kind, name, round(imported.sample_hz, 6), rig, Path(csv_path).name)
    n = imported.n
    default_mode = MODE_EXCITATION if spec.excitation else MODE_FREE
    writer: RunWriter | None = None
    try:
        writer = RunWriter(
            out,
            attrs={
                "kind": kind,
                "name": loaded.model.name,
                "device": "import",
                "operator": operator,
                "rig_id": rig.config.rig_id,
                "seed": 0,
                "protocol_sha256": loaded.sha256,
                "sample_hz": loaded.model.sample_hz,
                "command_hz": loaded.model.command_hz,
                "source_file": Path(csv_path).name,
                "source_sha256": imported.csv_sha256,
            },
            protocol_yaml=loaded.text,
            rig_yaml=rig.resolved_yaml(),
            chunk_rows=max(1024, min(n, CHUNK_ROWS)),
            stamps=bool(imported.stamps),
        )
        writer.event(
            0.0,
            "info",
            f"imported from {Path(csv_path).name} (sha256 {imported.csv_sha256[:16]}...)"
            + (f" with {', '.join(f'{k}={v}' for k, v in mapping.items())}" if mapping else ""),
            code="import",
        )
        for name in imported.absent:
            unit = UNITS[name].lower()
            writer.event(
                0.0,
                "info",
                f"absent in the data file, recorded as 0: {name}",
                code="absent_channel",
                values={f"{name}_{unit}": 0.0},
            )
        if imported.ignored:
            writer.event(0.0, "info", f"columns not imported: {', '.join(imported.ignored)}")
        for block in imported.blocks():
            rows = len(block["t"])
            zeros = np.zeros(rows)
            force = np.column_stack([block.get(axis, zeros) for axis in ("force_x", "force_y", "force_z")])
            mode = block["mode"].astype(np.uint8) if "mode" in block else np.full(rows, default_mode, dtype=np.uint8)
            writer.append_block(
                block["t"] - imported.t0_s,
                block.get("command", zeros),
                block.get("constraint", zeros),
                block.get("link", zeros),
                force,
                mode,
                stamps={name: block[name] for name in imported.stamps},
            )
        writer.close("complete", "")
    except BaseException as exc:
        # an import either writes the whole run or nothing: no partial file is left to look like data
        if writer is not None:
            try:
                writer.close("failed", "the import was interrupted")
            except Exception:
                pass  # the disk that failed the append may fail the close too: the file goes either way
        for leftover in (out, Path(out).with_name(f".{Path(out).name}.closing")):
            try:
                leftover.unlink(missing_ok=True)
            except OSError:  # a read-only folder: nothing could be made in it, so nothing is left either
                pass
        if isinstance(exc, KeyboardInterrupt):
            raise Interrupted(f"{csv_path}: the import was interrupted; nothing was written") from None
        if isinstance(exc, OSError):  # the recorder: a full disk, a file-size limit, a vanished medium
            reason = os_error_reason(exc)
            if writer is None and reason in _NOT_ALLOWED:  # a folder the user may not write to: bad input (2)
                raise InputError(f"{out}: cannot create the run file ({reason}); nothing was written") from None
            raise RecorderFault(f"{out}: cannot write the run file ({reason}); nothing was written") from None
        raise
    return out
