"""The run file's layout, shared by the writer and the reader: its format name and version, the
sample channels with their units, the channels the samples hash covers, the mode values, the
event codes and the events tables' row types.

Nothing here opens a file; `writer` and `reader` both build on these names, so a reader never
needs the writer's machinery to know what a file should hold.
"""

from __future__ import annotations

import h5py
import numpy as np

FORMAT = "coactbench.run"
# 1: /events was (t, level, message). 2: /events also has `code` and `values` (JSON numbers).
FORMAT_VERSION = 2
# interrupted: a clean copy `coactbench recover` made of a file whose writer was killed
STATUSES = ("running", "complete", "aborted", "failed", "interrupted")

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
# Optional channels: the devices' own clocks, recorded by a backend that has them (the serial rig;
# decision 0021). The simulated rig records none (its readings are taken at the nominal tick time
# exactly), nor do files written before them; readers treat them as absent there.
STAMP_CHANNELS: tuple[tuple[str, str, tuple[int, ...], str], ...] = (
    # the USM board's clock when it read its encoders for this tick's reply (S <seq> <t_us>, unwrapped)
    ("usm_board_t", "<f8", (), "s"),
    # the package number of the force frame this tick took, unwrapped: counts frames since the stream began
    ("force_frame", "<i8", (), "frames"),
)
STAMP_NAMES = tuple(name for name, *_ in STAMP_CHANNELS)
# what samples_sha256 covers, in this order; tick_late depends on the machine, so it is left out
HASHED = ("t", "command", "constraint", "link", "force", "mode")
MODE_FREE, MODE_CONSTRAINED, MODE_EXCITATION = 0, 1, 2
# the mode channel's enumeration, written out beside it (attributes enum_names, enum_values) so a
# generic HDF5 viewer or a colleague's script need not know the numbers
MODE_NAMES: dict[int, str] = {MODE_FREE: "free", MODE_CONSTRAINED: "constrained", MODE_EXCITATION: "excitation"}
# the force channel's columns, in order (attribute column_names)
FORCE_COLUMNS = ("force_x", "force_y", "force_z")
# The NeXus view of a run file, at no cost to the readers: the root is an NXroot whose `default`
# names /entry, an NXentry whose `default` names /entry/data, a soft link to the NXdata /samples.
# silx, h5web and nexusformat follow the `default` chain and plot the constraint against t.
NX_ENTRY, NX_DATA_LINK = "entry", "data"


def channel_attrs(name: str, unit: str) -> dict[str, object]:
    """The attributes a sample channel carries besides its unit: a label, and the force's columns or the mode's enum."""
    attrs: dict[str, object] = {"long_name": f"{name} ({unit})" if unit else name}
    if name == "force":
        attrs["column_names"] = list(FORCE_COLUMNS)
    if name == "mode":
        attrs["enum_values"] = list(MODE_NAMES)
        attrs["enum_names"] = list(MODE_NAMES.values())
    return attrs


# Every event carries one of these codes (code -> what it means). `values` holds the numbers
# named here, each key ending in its unit.
EVENT_CODES: dict[str, str] = {
    "identity": "a device's identity at the start of the run",
    "contact_begin": "the link met the constraint; values link_deg, constraint_deg, gap_deg",
    "contact_end": "the link left the constraint; values link_deg, constraint_deg, gap_deg",
    "placement": "the virtual wall's position as met; values wall_deg, placed_deg, error_deg, constraint_deg, "
    "clearance_deg",
    "slip": "the USM was back-driven; values force_n, link_deg, constraint_deg",
    "limit": "a safety limit tripped; the run aborts",
    "device_fault": "a device failed; the run fails",
    "interrupted": "the run was stopped by Ctrl-C or SIGTERM",
    "internal_error": "a fault in coactbench itself; the run fails",
    "safe_stop": "the motor held and disabled, or a step of that which failed",
    "tare": "the force sensor's zero measured at rest; values mean_x_n, mean_y_n, mean_z_n, sd_x_n, sd_y_n, sd_z_n, "
    "samples (after the run also drift_n)",
    "absent_channel": "an imported channel recorded as 0; values {'<channel>_<unit>': 0.0}, one event per channel",
    "import": "where imported data came from",
    "link_stats": "a serial link's statistics; values its counts",
    "stop": "the run stopped early by design, e.g. on contact",
    "info": "anything else",
}

# The live table (written while the file is in SWMR mode, which allows no variable-length
# strings to be added) has fixed widths; longer text is cut there, and kept whole at close.
LEVEL_BYTES, CODE_BYTES, MESSAGE_BYTES, VALUES_BYTES = 16, 24, 400, 400
EVENT_LIVE = np.dtype(
    [
        ("t", "<f8"),
        ("level", f"S{LEVEL_BYTES}"),
        ("message", f"S{MESSAGE_BYTES}"),
        ("code", f"S{CODE_BYTES}"),
        ("values", f"S{VALUES_BYTES}"),
    ]
)
EVENT_FINAL = np.dtype(
    [
        ("t", "<f8"),
        ("level", h5py.string_dtype()),
        ("message", h5py.string_dtype()),
        ("code", h5py.string_dtype()),
        ("values", h5py.string_dtype()),
    ]
)
EVENTS_UNITS = "t: s; values: a JSON object of numbers, each key ending in its unit"


def channel_unit(name: str) -> str:
    """A channel's unit from the channel table, also for one axis of a vector channel ('force_x' -> 'N')."""
    units = {channel: unit for channel, _, _, unit in CHANNELS + STAMP_CHANNELS}
    if name in units:
        return units[name]
    base, _, _axis = name.rpartition("_")
    return units.get(base, "")


def value_key(name: str, unit: str) -> str:
    """The key of a number in an event's values: the name, then its unit in lower case ('force_x', 'N' -> 'force_x_n')."""
    return f"{name}_{unit.lower()}" if unit else name


# ---- the recorder's durable record (decision 0015) ---------------------------------------------
# /recorder holds two small contiguous datasets, allocated and written once before SWMR starts and
# from then on rewritten in place with os.pwrite (never through HDF5): in-place writes need no new
# disk space, so they still succeed on a full disk, and they create no HDF5 object, so they are
# safe in SWMR mode at every moment.
#
# /recorder/committed (uint8, COMMITTED_BYTES): at its first 8-byte-aligned file offset, three
# little-endian int64: the sample rows and the event rows that reached the file whole (written after
# each successful flush: rows past them in the extent never did), and the state pointer
# ((slot + 1) << 32 | bytes, 0 for none). Aligned 8-byte words never straddle a page, so a kill
# cannot tear one.
# /recorder/state (uint8, 2 x STATE_BYTES): two slots of UTF-8 JSON, the run's final state
# ({"attrs": {...}, "events": [...]}); a new state goes to the slot not pointed at, then the pointer.
RECORDER = "recorder"
COMMITTED_BYTES = 32  # room for three aligned int64 words wherever HDF5 puts the block
COMMITTED_WORDS = 3
STATE_BYTES = 32768
STATE_SLOTS = 2


def aligned_offset(offset: int) -> int:
    """The first 8-byte-aligned file offset at or after a dataset's: where the committed words live."""
    return offset + (-offset % 8)
