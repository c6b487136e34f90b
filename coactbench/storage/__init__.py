"""Run files: one HDF5 file per run, written once by the recorder and read by everything else.

- `layout`: what a run file holds (format version, channels and units, the hashed channels,
  modes, event codes, the events tables' row types);
- `writer`: `RunWriter`, the SWMR recorder the runner and the importer write through;
- `reader`: `read_run` and `RunData`, `Event`, the samples hash, tick timing, and the
  codes of format-1 events derived from their messages;
- `files`: file-system helpers (run file names, the room check before a run, atomic text and
  JSON writes, a folder's run files, a run's analysis file).

The names below are the package's public interface; import them from `coactbench.storage`.
The layout of a run file is described in docs/run-file.md.
"""

from .files import (
    analysis_path,
    check_room_for,
    estimated_run_bytes,
    file_sha256,
    os_error_reason,
    run_file_name,
    run_files_in,
    utc_now,
    write_json_atomic,
    write_text_atomic,
)
from .layout import (
    CHANNELS,
    EVENT_CODES,
    FORMAT,
    FORMAT_VERSION,
    HASHED,
    MODE_CONSTRAINED,
    MODE_EXCITATION,
    MODE_FREE,
    STAMP_CHANNELS,
    STATUSES,
)
from .reader import Event, RunData, derive_v1_event, open_run_file, read_run, samples_sha256, timing_stats
from .writer import RecorderError, RunWriter

__all__ = [
    "CHANNELS",
    "EVENT_CODES",
    "FORMAT",
    "FORMAT_VERSION",
    "HASHED",
    "MODE_CONSTRAINED",
    "MODE_EXCITATION",
    "MODE_FREE",
    "STAMP_CHANNELS",
    "STATUSES",
    "Event",
    "RecorderError",
    "RunData",
    "RunWriter",
    "analysis_path",
    "check_room_for",
    "derive_v1_event",
    "estimated_run_bytes",
    "file_sha256",
    "open_run_file",
    "os_error_reason",
    "read_run",
    "run_file_name",
    "run_files_in",
    "samples_sha256",
    "timing_stats",
    "utc_now",
    "write_json_atomic",
    "write_text_atomic",
]
