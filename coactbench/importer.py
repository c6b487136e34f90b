"""Bring logs from other tools (MATLAB exports, old lab scripts) in as run files (device=import).

A CSV has a header row; a MATLAB .mat file (v4 to v7.3) has one vector per channel, struct
fields named `struct.field`. The canonical column names are `t` (s), `command`, `constraint`, `link` (deg),
`force_x`, `force_y`, `force_z` (N), and `mode` when present (0 free, 1 constrained, 2 excitation,
as `coactbench export` writes it; else the kind's); `SRC=DST` mappings rename columns first. Columns a kind does
not need may be absent (they are recorded as 0 and the run's events say so). Everything is
checked before the run file is created, so a bad file leaves nothing behind.
"""

from __future__ import annotations

import csv
import hashlib
import math
from dataclasses import dataclass
from pathlib import Path

import numpy as np
import yaml

from . import kinds
from .errors import InputError, Interrupted
from .protocol import LoadedProtocol, load_protocol, protocol_from_text
from .rig import Rig
from .storage import MODE_EXCITATION, MODE_FREE, RunWriter
from .storage.layout import MODE_NAMES

_MODES = ", ".join(f"{value} {name}" for value, name in MODE_NAMES.items())

CANONICAL = ("t", "command", "constraint", "link", "force_x", "force_y", "force_z")
# read when present (a coactbench export carries it): the run's mode per sample, else the kind's default
OPTIONAL = ("mode",)
READ = CANONICAL + OPTIONAL
UNITS = {"t": "s", "command": "deg", "constraint": "deg", "link": "deg", "force_x": "N", "force_y": "N", "force_z": "N"}
MIN_ROWS = 20


@dataclass(frozen=True)
class ImportedData:
    columns: dict[str, np.ndarray]
    absent: tuple[str, ...]
    ignored: tuple[str, ...]
    sample_hz: float
    csv_sha256: str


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


def _checked(columns: dict[str, np.ndarray], header: list[str], names: list[str], at, raw: bytes) -> ImportedData:
    """The checks every source shares (time increasing and evenly spaced); `at(name, k)` locates sample k."""
    t = columns["t"]
    dt = np.diff(t)
    bad = np.nonzero(dt <= 0)[0]
    if bad.size:
        k = int(bad[0]) + 1
        raise InputError(f"{at('t', k)}: time does not increase ({t[k - 1]:g} s, then {t[k]:g} s)")
    step = float(np.median(dt))
    uneven = np.nonzero(np.abs(dt - step) > 0.05 * step)[0]
    if uneven.size:
        k = int(uneven[0]) + 1
        raise InputError(
            f"{at('t', k)}: samples must be evenly spaced (step {step:g} s, "
            f"but {dt[k - 1]:g} s here); resample the data first"
        )
    n = t.size
    absent = tuple(name for name in CANONICAL if name not in columns)
    ignored = tuple(h for h, name in zip(header, names) if name not in READ)
    if "mode" in columns:
        wrong = np.nonzero(~np.isin(columns["mode"], list(MODE_NAMES)))[0]
        if wrong.size:
            k = int(wrong[0])
            raise InputError(f"{at('mode', k)}: {columns['mode'][k]:g} is not a mode ({_MODES})")
    for name in absent:
        columns[name] = np.zeros(n)
    return ImportedData(columns, absent, ignored, 1.0 / step, hashlib.sha256(raw).hexdigest())


def _read_bytes(path: Path) -> bytes:
    try:
        return path.read_bytes()
    except OSError as exc:
        raise InputError(f"{path}: cannot read it ({exc.strerror or exc.__class__.__name__})") from None


def read_csv(path: Path, kind: str, mapping: dict[str, str], force_axis: str) -> ImportedData:
    """Read and check the CSV for a kind; every problem names the file, the line and the column."""
    path = Path(path)
    raw = _read_bytes(path)
    try:
        text = raw.decode("utf-8-sig")
    except UnicodeDecodeError:
        raise InputError(f"{path}: not a text file (it is not UTF-8)") from None
    rows = list(csv.reader(text.splitlines()))
    if not rows or not any(cell.strip() for cell in rows[0]):
        raise InputError(f"{path}:1: header: the file is empty; expected a header row such as t,command,constraint")
    header = [cell.strip() for cell in rows[0]]
    names, seen = _resolve_names(f"{path}:1", header, mapping, kind, force_axis)
    data = [r for r in rows[1:] if any(cell.strip() for cell in r)]
    if len(data) < MIN_ROWS:
        raise InputError(f"{path}:{len(rows)}: t: {len(data)} data rows; at least {MIN_ROWS} are needed")
    columns: dict[str, np.ndarray] = {}
    line_of = [i + 2 for i, r in enumerate(rows[1:]) if any(cell.strip() for cell in r)]
    for name in READ:
        if name not in seen:
            continue
        j = seen[name]
        values = np.empty(len(data))
        for k, row in enumerate(data):
            cell = row[j].strip() if j < len(row) else ""
            try:
                value = float(cell)
            except ValueError:
                what = "is empty" if not cell else f"is not a number ({cell!r})"
                raise InputError(f"{path}:{line_of[k]}: {name}: {what}") from None
            if not math.isfinite(value):
                raise InputError(f"{path}:{line_of[k]}: {name}: {cell!r} is not a finite number")
            values[k] = value
        columns[name] = values
    return _checked(columns, header, names, lambda name, k: f"{path}:{line_of[k]}: {name}", raw)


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
        bad = np.nonzero(~np.isfinite(values))[0]
        if bad.size:
            raise InputError(f"{path}: {source}[{int(bad[0]) + 1}]: {values[bad[0]]} is not a finite number")
    if n < MIN_ROWS:
        raise InputError(f"{path}: {header[seen['t']]}: {n} samples; at least {MIN_ROWS} are needed")
    return _checked(columns, header, names, lambda name, k: f"{path}: {header[seen[name]]}[{k + 1}]", raw)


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
    return protocol_from_text(yaml.safe_dump(data, sort_keys=False), rig.config, f"<protocol for {source}>")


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
    name = "".join(c if c.isalnum() or c in "-_" else "-" for c in Path(csv_path).stem.lower())[:64] or "imported"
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
    c = imported.columns
    n = c["t"].size
    default_mode = MODE_EXCITATION if spec.excitation else MODE_FREE
    mode = c["mode"].astype(np.uint8) if "mode" in c else np.full(n, default_mode, dtype=np.uint8)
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
        chunk_rows=max(1024, min(n, 1 << 16)),
    )
    try:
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
        t0 = float(c["t"][0])
        force = np.column_stack([c["force_x"], c["force_y"], c["force_z"]])
        for k in range(n):
            writer.append(
                float(c["t"][k] - t0),
                float(c["command"][k]),
                float(c["constraint"][k]),
                float(c["link"][k]),
                (force[k, 0], force[k, 1], force[k, 2]),
                int(mode[k]),
                0.0,
            )
    except BaseException as exc:
        # an import either writes the whole run or nothing: no partial file is left to look like data
        try:
            writer.close("failed", "the import was interrupted")
        except Exception:
            pass  # the disk that failed the append may fail the close too: the file goes either way
        out.unlink(missing_ok=True)
        if isinstance(exc, KeyboardInterrupt):
            raise Interrupted(f"{csv_path}: the import was interrupted; nothing was written") from None
        raise
    writer.close("complete", "")
    return out
