"""A clean copy of a run file whose writer was killed, for tools that cannot open it.

A SWMR writer killed mid-run leaves HDF5's "open for write" flag set in the superblock (and the
file in the latest library format): coactbench reads it the way a SWMR reader would, but plain
`h5py.File(path)`, MATLAB or HDFView refuse it ("file is already open for write (may use
<h5clear file>…)"), and the project ships no `h5clear`. `recover_run` reads every sample the
file holds (the channels cut to the shortest, as a killed writer may leave them uneven), its
events (the live fixed-width table) and its truth, and writes `RUN.recovered.h5`: status
`interrupted`, the reason, the hash of those samples, the original's name and SHA-256, in the
HDF5 1.8 file format, closed normally. The original file is only read, never modified.

A file whose writer recorded its final state but was stopped before it could close the file (a
failed write on a full disk, or a kill in the close window; decision 0015) is copied the same
way, keeping the status and reason it recorded, and only the rows that reached the file whole.
"""

from __future__ import annotations

from dataclasses import dataclass
from pathlib import Path

import h5py
import numpy as np

from .errors import InputError
from .storage import CHANNELS, FORMAT_VERSION, STAMP_CHANNELS, RunData, file_sha256, read_run, utc_now
from .storage.layout import EVENT_FINAL, EVENTS_UNITS, channel_attrs
from .storage.writer import add_nexus_entry, values_json


@dataclass(frozen=True)
class Recovered:
    path: Path
    source_sha256: str
    samples: int
    duration_s: float
    events: int
    samples_sha256: str


def recovered_path(run_path: Path) -> Path:
    run_path = Path(run_path)
    return run_path.with_name(run_path.name.removesuffix(".h5") + ".recovered.h5")


def recover_run(run_path: Path, out: Path | None = None) -> Recovered:
    """Write the clean copy of a killed run file; refuses a file that was closed, and an existing output."""
    run_path = Path(run_path)
    out = Path(out) if out is not None else recovered_path(run_path)
    run = read_run(run_path)
    if run.final_form:
        raise InputError(
            f"{run_path}: its writer closed it (status {run.status}); any HDF5 reader opens it, there is nothing to recover"
        )
    if out.exists():
        raise InputError(f"{out}: already exists; recovered copies are never overwritten")
    source_sha = file_sha256(run_path)
    tmp = out.with_name(f".{out.name}.tmp")
    tmp.unlink(missing_ok=True)
    try:
        digest = _write_copy(run, tmp, run_path.name, source_sha)
        tmp.replace(out)
    except BaseException:
        tmp.unlink(missing_ok=True)
        raise
    t = run.samples["t"]
    rate = float(run.attrs.get("sample_hz") or 0.0)
    duration = float(t[-1] - t[0] + (1.0 / rate if rate else 0.0)) if run.n else 0.0
    return Recovered(out, source_sha, run.n, duration, len(run.events), digest)


def _write_copy(run: RunData, path: Path, source_name: str, source_sha: str) -> str:
    """The copy itself, in the HDF5 1.8 format; returns its samples_sha256."""
    digest = run.computed_samples_sha256()
    t = run.samples["t"]
    last_s = float(t[-1]) if run.n else 0.0
    with h5py.File(path, "w", libver=("earliest", "v108")) as f:
        for key, value in run.attrs.items():
            f.attrs[key] = value
        f.attrs["format_version"] = FORMAT_VERSION  # the events are written with their codes, as version 2's
        if run.interrupted:
            f.attrs["status"] = "interrupted"
            f.attrs["status_reason"] = (
                f"the writer was killed; recovered from {source_name}: {run.n} samples to t = {last_s:.3f} s"
            )
        else:  # the writer recorded its end (e.g. a failed write) but could not close the file: keep what it said
            f.attrs["status_reason"] = (
                f"{run.attrs.get('status_reason', '')}; recovered from {source_name}: "
                f"{run.n} samples to t = {last_s:.3f} s"
            ).lstrip("; ")
        f.attrs["samples_sha256"] = digest
        f.attrs["recovered_from"] = source_name
        f.attrs["recovered_from_sha256"] = source_sha
        f.attrs["recovered_utc"] = utc_now()
        f.create_group("protocol").attrs["yaml"] = run.protocol_yaml
        f.create_group("rig").attrs["yaml"] = run.rig_yaml
        samples = f.create_group("samples")
        samples.attrs.update(
            {"NX_class": "NXdata", "signal": "constraint", "axes": "t", "auxiliary_signals": ["command", "link"]}
        )
        # the devices' clocks (layout.STAMP_CHANNELS) of a serial run, when it recorded them
        stamps = tuple(c for c in STAMP_CHANNELS if c[0] in run.samples)
        for name, dtype, _shape, unit in CHANNELS + stamps:
            ds = samples.create_dataset(
                name, data=np.ascontiguousarray(run.samples[name], dtype=dtype), maxshape=(None, *_shape)
            )
            ds.attrs["units"] = run.units.get(name, unit)
            ds.attrs.update(channel_attrs(name, unit))
        add_nexus_entry(f)
        if run.truth:
            truth = f.create_group("truth")
            truth.attrs["description"] = "noise-free simulator states at each sample tick"
            for name, values in run.truth.items():
                truth.create_dataset(name, data=values).attrs["units"] = run.units.get("truth/" + name, "")
        rows = [(e.t, e.level, e.message, e.code, values_json(e.values)) for e in run.events]
        ev = f.create_dataset("events", data=np.array(rows, dtype=EVENT_FINAL), maxshape=(None,), chunks=True)
        ev.attrs["units"] = EVENTS_UNITS
    return digest
