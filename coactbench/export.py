"""A run file for a colleague's tools: CSV (which `coactbench import` reads back), MATLAB .mat and NeXus/HDF5.

- **csv**: the importer's canonical columns `t, command, constraint, link, force_x, force_y,
  force_z` and `mode` (which the importer reads when present), every number written with 17 significant digits (a float64 survives the text
  exactly), then the devices' clocks where the run has them (`usm_board_t`, `force_frame`: a serial
  run's, decision 0021; the importer reads them back), and beside it
  `<stem>.protocol.yaml` and `<stem>.rig.yaml` (the run's protocol and rig), so
  `coactbench import FILE.csv --kind K --protocol … --rig …` gives the same analysis;
- **mat**: MATLAB v5 (`scipy.io.savemat`): one vector per channel named as the CSV's columns
  (`import` reads them back too), `mode`, `tick_late` and the devices' clocks where the run has
  them, a struct `units` (channel -> unit), a
  struct `mode_names`, a struct `run` with the root attributes, and the protocol and rig texts;
- **nexus**: an NXroot with `default` -> NXentry `entry` -> NXdata `data` (the constraint against
  t, the command and the link as auxiliary signals), labelled force columns as their own
  datasets, the mode with its enumeration written out, the devices' clocks where the run has them,
  the run's attributes, protocol and rig.

The run file is only read. Every check comes before the first byte is written, and each output
is written beside its place and renamed, so a refused or failed export leaves nothing behind.
"""

from __future__ import annotations

import os
import tempfile
from collections.abc import Callable
from pathlib import Path
from typing import Any

import numpy as np
import yaml

from .errors import InputError
from .storage import RunData, os_error_reason, read_run, write_text_atomic
from .storage.layout import FORCE_COLUMNS, MODE_NAMES, STAMP_NAMES

FORMATS = ("csv", "mat", "nexus")
SUFFIX = {"csv": ".csv", "mat": ".mat", "nexus": ".nxs"}
# the importer's canonical columns, in its order (importer.CANONICAL), and their units
CSV_COLUMNS = ("t", "command", "constraint", "link", *FORCE_COLUMNS)
CSV_MODE = "mode"  # read back by the importer too (importer.OPTIONAL)


def default_output(run_path: Path, fmt: str) -> Path:
    return Path(run_path).with_suffix(SUFFIX[fmt])


def sidecars(csv_path: Path) -> tuple[Path, Path]:
    """The protocol and rig files a CSV export writes beside the CSV."""
    stem = csv_path.with_suffix("")
    return stem.with_name(stem.name + ".protocol.yaml"), stem.with_name(stem.name + ".rig.yaml")


def columns_of(run: RunData) -> dict[str, np.ndarray]:
    """The run's channels as the importer names them (the force split into its three axes)."""
    s = run.samples
    out = {name: np.asarray(s[name], dtype=float) for name in ("t", "command", "constraint", "link")}
    for j, name in enumerate(FORCE_COLUMNS):
        out[name] = np.asarray(s["force"][:, j], dtype=float)
    return out


def stamps_of(run: RunData) -> dict[str, np.ndarray]:
    """The devices' own clocks the run recorded (a serial run's; none for the simulated rig), in their order."""
    return {name: np.asarray(run.samples[name]) for name in STAMP_NAMES if name in run.samples}


def units_of(run: RunData) -> dict[str, str]:
    names = ("t", "command", "constraint", "link", "mode", "tick_late", *stamps_of(run))
    units = {name: run.units[name] for name in names}
    units.update(dict.fromkeys(FORCE_COLUMNS, run.units["force"]))
    return units


def rig_file_text(run: RunData) -> str:
    """The run's rig as a rig file `--rig` loads: the resolved rig without what the run added (devices, draws)."""
    data = yaml.safe_load(run.rig_yaml) or {}
    data.pop("devices", None)
    data.pop("simulated", None)
    return yaml.safe_dump(data, sort_keys=False)


def export_run(run_path: Path, fmt: str, out: Path | None = None) -> list[Path]:
    """Export a run file; returns the files written (the main one first). Refuses an existing output."""
    if fmt not in FORMATS:
        raise InputError(f"--format: {fmt!r} is not a format; use one of {', '.join(FORMATS)}")
    run_path = Path(run_path)
    run = read_run(run_path, with_truth=False)
    if run.n == 0:
        raise InputError(f"{run_path}: the run holds no samples; there is nothing to export")
    out = Path(out) if out is not None else default_output(run_path, fmt)
    targets = [out, *sidecars(out)] if fmt == "csv" else [out]
    for target in targets:
        if target.resolve() == run_path.resolve():
            raise InputError(f"{target}: is the run file itself; give another -o")
        if target.exists():
            raise InputError(f"{target}: already exists; exports never overwrite (give another -o)")
        if not target.parent.is_dir():
            raise InputError(f"{target}: no such folder {target.parent}")
    written: list[Path] = []
    target = out
    try:
        if fmt == "csv":
            protocol_path, rig_path = sidecars(out)
            _write_atomic(out, lambda tmp: tmp.write_text(csv_text(run), encoding="utf-8"))
            written.append(target := out)
            write_text_atomic(target := protocol_path, run.protocol_yaml)
            written.append(protocol_path)
            write_text_atomic(target := rig_path, rig_file_text(run))
        elif fmt == "mat":
            _write_atomic(out, lambda tmp: write_mat(run, tmp))
        else:
            _write_atomic(out, lambda tmp: write_nexus(run, tmp))
    except OSError as exc:  # a read-only folder, a full disk: the files written so far go too (all or nothing)
        for path in written:
            path.unlink(missing_ok=True)
        raise InputError(f"{target}: cannot write the export ({os_error_reason(exc)}); nothing was written") from None
    return targets


def _write_atomic(path: Path, write: Callable[[Path], object]) -> None:
    """`write(tmp)` beside `path`, then rename: a failed export leaves no half file."""
    fd, name = tempfile.mkstemp(prefix=f".{path.name}.", suffix=".tmp", dir=path.parent)
    os.close(fd)
    tmp = Path(name)
    try:
        write(tmp)
        umask = os.umask(0)
        os.umask(umask)
        os.chmod(tmp, 0o666 & ~umask)  # for sharing, as the analyses are
        os.replace(tmp, path)
    except BaseException:
        tmp.unlink(missing_ok=True)
        raise


def csv_text(run: RunData) -> str:
    """The canonical columns and the mode with a header row; 17 significant digits give each float64 back exactly."""
    cols = columns_of(run)
    table = np.column_stack([cols[name] for name in CSV_COLUMNS])
    modes = np.asarray(run.samples["mode"], dtype=int).tolist()
    stamps = stamps_of(run)
    lines = [",".join((*CSV_COLUMNS, CSV_MODE, *stamps))]
    # a frame counter is an integer and a board clock a float: each in its own exact form
    extra = list(zip(*(v.tolist() for v in stamps.values()))) if stamps else [()] * run.n
    lines += [
        ",".join(
            (*(f"{v:.17g}" for v in row), str(m), *(f"{v:.17g}" if isinstance(v, float) else str(v) for v in more))
        )
        for row, m, more in zip(table.tolist(), modes, extra)
    ]
    return "\n".join(lines) + "\n"


def _mat_safe(attrs: dict[str, Any]) -> dict[str, Any]:
    """Root attributes as MATLAB struct fields: names MATLAB accepts, text or numbers only."""
    out: dict[str, Any] = {}
    for key, value in attrs.items():
        name = "".join(c if c.isalnum() or c == "_" else "_" for c in key)
        if not name or not name[0].isalpha():
            name = "a_" + name
        out[name[:63]] = value if isinstance(value, (str, int, float, list)) else str(value)
    return out


def write_mat(run: RunData, path: Path) -> None:
    from scipy import io

    cols = columns_of(run)
    data: dict[str, Any] = {name: cols[name] for name in CSV_COLUMNS}
    data["mode"] = np.asarray(run.samples["mode"], dtype=np.uint8)
    data["tick_late"] = np.asarray(run.samples["tick_late"], dtype=float)
    data.update(stamps_of(run))
    data["units"] = units_of(run)
    data["mode_names"] = {name: value for value, name in MODE_NAMES.items()}
    data["run"] = _mat_safe(run.attrs)
    data["protocol_yaml"] = run.protocol_yaml
    data["rig_yaml"] = run.rig_yaml
    # column vectors, as MATLAB's own logs are; v5 is read by every MATLAB since 5 and by scipy
    io.savemat(path, data, format="5", oned_as="column", long_field_names=True, do_compression=True)


def write_nexus(run: RunData, path: Path) -> None:
    """The NeXus file, built in memory and then written as bytes: a disk that fills fails a plain write (an
    OSError), never HDF5 half-way through its own, which leaves handles it cannot release (a crash at exit)."""
    import io

    image = io.BytesIO()
    _nexus_into(run, image)
    with open(path, "wb") as fh:
        fh.write(image.getbuffer())


def _nexus_into(run: RunData, target: Any) -> None:
    import h5py

    cols = columns_of(run)
    units = units_of(run)
    with h5py.File(target, "w", libver=("earliest", "v108")) as f:
        f.attrs.update({"NX_class": "NXroot", "default": "entry", "creator": "coactbench export"})
        entry = f.create_group("entry")
        entry.attrs.update({"NX_class": "NXentry", "default": "data"})
        a = run.attrs
        for key, nx_name in (("name", "title"), ("started_utc", "start_time"), ("ended_utc", "end_time")):
            entry[nx_name] = str(a.get(key, ""))
        entry["program_name"] = f"coactbench {a.get('software_version', '')}".strip()
        entry["experiment_identifier"] = str(a.get("run_id", ""))
        data = entry.create_group("data")
        data.attrs.update(
            {"NX_class": "NXdata", "signal": "constraint", "axes": "t", "auxiliary_signals": ["command", "link"]}
        )
        data.attrs["t_indices"] = 0
        for name in (*CSV_COLUMNS,):
            ds = data.create_dataset(name, data=cols[name])
            ds.attrs["units"] = units[name]
            ds.attrs["long_name"] = f"{name} ({units[name]})"
        mode = data.create_dataset("mode", data=np.asarray(run.samples["mode"], dtype=np.uint8))
        mode.attrs.update(
            {
                "long_name": "mode (" + ", ".join(f"{v} {n}" for v, n in MODE_NAMES.items()) + ")",
                "enum_values": list(MODE_NAMES),
                "enum_names": list(MODE_NAMES.values()),
            }
        )
        late = data.create_dataset("tick_late", data=np.asarray(run.samples["tick_late"], dtype=float))
        late.attrs.update({"units": "s", "long_name": "tick_late (s)"})
        for name, values in stamps_of(run).items():
            ds = data.create_dataset(name, data=values)
            ds.attrs.update({"units": units[name], "long_name": f"{name} ({units[name]})"})
        force = entry.create_group("force")
        force.attrs.update(
            {
                "NX_class": "NXdata",
                "signal": FORCE_COLUMNS[-1],
                "axes": "t",
                "auxiliary_signals": list(FORCE_COLUMNS[:2]),
            }
        )
        force["t"] = h5py.SoftLink("/entry/data/t")
        for name in FORCE_COLUMNS:
            force[name] = h5py.SoftLink(f"/entry/data/{name}")
        note = entry.create_group("coactbench")
        note.attrs["NX_class"] = "NXcollection"
        for key, value in a.items():
            note.attrs[key] = value
        note["protocol_yaml"] = run.protocol_yaml
        note["rig_yaml"] = run.rig_yaml
