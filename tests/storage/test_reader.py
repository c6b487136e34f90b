"""The reader: foreign files refused, and format-1 files (events without codes) read as coded events."""

from __future__ import annotations

import json
import math
import shutil
from pathlib import Path

import h5py
import numpy as np
import pytest

from coactbench.cli import main
from coactbench.errors import InputError
from coactbench.storage import EVENT_CODES, Event, RunWriter, derive_v1_event, read_run

OLD_FINAL = np.dtype([("t", "<f8"), ("level", h5py.string_dtype()), ("message", h5py.string_dtype())])
OLD_LIVE = np.dtype([("t", "<f8"), ("level", "S16"), ("message", "S400")])


def test_foreign_and_missing_files_are_input_errors(tmp_path):
    foreign = tmp_path / "foreign.h5"
    with h5py.File(foreign, "w") as f:
        f.attrs["format"] = "something.else"
    with pytest.raises(InputError, match="not a coactbench run file"):
        read_run(foreign)
    text = tmp_path / "text.h5"
    text.write_text("hello")
    with pytest.raises(InputError, match="not a readable HDF5 file"):
        read_run(text)
    with pytest.raises(InputError, match="no such file"):
        read_run(tmp_path / "absent.h5")
    newer = tmp_path / "newer.h5"
    with h5py.File(newer, "w") as f:
        f.attrs["format"], f.attrs["format_version"] = "coactbench.run", 3
    with pytest.raises(InputError, match="format_version 3 is newer"):
        read_run(newer)


# ---- format 1 ---------------------------------------------------------------------------------

# every message form the runner and the importer wrote into format-1 files -> (code, values)
V1_FORMS = [
    ("usm: coact-usm-sim serial SIM-0001 firmware sim-1", "identity", {}),
    ("force_sensor: SRI M8128 + M3701 serial n/a firmware 2.1 (build 7)", "identity", {}),
    (
        "contact: link 1.234 deg, constraint 0.123 deg, clearance 1.111 deg",
        "contact_begin",
        {"link_deg": 1.234, "constraint_deg": 0.123, "gap_deg": 1.111},
    ),
    (
        "contact: link -10.625 deg, constraint -9.005 deg, clearance 1.620 deg",
        "contact_begin",
        {"link_deg": -10.625, "constraint_deg": -9.005, "gap_deg": 1.62},
    ),
    (
        (
            "placement: the wall asked at 10 deg stands at 9.658 deg (constraint 8.038 deg + clearance 1.62 deg; "
            "error -0.342 deg)"
        ),
        "placement",
        {"wall_deg": 10.0, "placed_deg": 9.658, "constraint_deg": 8.038, "clearance_deg": 1.62, "error_deg": -0.342},
    ),
    (
        (
            "placement: the wall asked at -7.5 deg stands at -7.412 deg (constraint -5.792 deg + clearance 1.62 deg; "
            "error +0.088 deg)"
        ),
        "placement",
        {"wall_deg": -7.5, "placed_deg": -7.412, "constraint_deg": -5.792, "clearance_deg": 1.62, "error_deg": 0.088},
    ),
    (
        "slip: the USM was back-driven at 4.36 N (link 10.123 deg, constraint 8.000 deg)",
        "slip",
        {"force_n": 4.36, "link_deg": 10.123, "constraint_deg": 8.0},
    ),
    ("abort: limit: force 12.31 N exceeds 10 N", "limit", {}),
    ("abort: limit: link at 61.20 deg is outside +/-60 deg", "limit", {}),
    ("abort: loop overrun: a tick started 31 ms late (the limit is 20 ms)", "limit", {}),
    ("abort: interrupted by the user (Ctrl-C)", "interrupted", {}),
    ("abort: terminated (SIGTERM)", "interrupted", {}),
    ("device fault: usm: no answer to SP within 50 ms", "device_fault", {}),
    ("internal error: ZeroDivisionError: division by zero", "internal_error", {}),
    ("safe stop: USM held and disabled", "safe_stop", {}),
    ("safe stop: could not send the hold setpoint (SerialException)", "safe_stop", {}),
    ("safe stop: could not disable the USM (port closed); its watchdog stops it", "safe_stop", {}),
    ("imported from old_log.csv (sha256 0123456789abcdef...) with time=t, usm=constraint", "import", {}),
    ("imported from session.mat (sha256 0123456789abcdef...)", "import", {}),
    (
        "link usm: sent 9700, lost 0, corrupted 2, resynchronised 1, gaps 0",
        "link_stats",
        {"sent": 9700.0, "lost": 0.0, "corrupted": 2.0, "resynchronised": 1.0, "gaps": 0.0},
    ),
    ("columns not imported: temperature, comment", "info", {}),
    ("the operator adjusted the grip", "info", {}),
    ("", "info", {}),
    ("contacts: 3", "info", {}),  # a prefix alone is not a form
]


@pytest.mark.parametrize("message, code, values", V1_FORMS, ids=[m[:40] for m, _, _ in V1_FORMS])
def test_every_v1_message_form_derives_its_code_and_values(message, code, values):
    [event] = derive_v1_event(2.5, "warning", message)
    assert event == Event(2.5, "warning", message, code, values)
    assert event.code in EVENT_CODES


@pytest.mark.parametrize("prefix", ["absent in the CSV", "absent in the data file"])
def test_an_absent_channels_event_becomes_one_event_per_channel_with_its_unit(prefix):
    events = derive_v1_event(0.0, "info", f"{prefix}, recorded as 0: t, constraint, force_x, force_z")
    assert [(e.code, e.values) for e in events] == [
        ("absent_channel", {"t_s": 0.0}),
        ("absent_channel", {"constraint_deg": 0.0}),
        ("absent_channel", {"force_x_n": 0.0}),
        ("absent_channel", {"force_z_n": 0.0}),
    ]
    # each still says, in words, which channel it is about
    assert [e.message for e in events][1] == f"{prefix}, recorded as 0: constraint"
    assert all(e.t == 0.0 and e.level == "info" for e in events)


def _v1_file(path: Path, events: list[tuple[float, str, str]], *, live: bool = False) -> Path:
    """A format-1 run file: written by today's writer, then given the old events table and version."""
    w = RunWriter(path, attrs={"kind": "step", "name": "old"}, protocol_yaml="kind: step\n", rig_yaml="rig_id: x\n")
    for k in range(5):
        w.append(k / 1000, 0.0, 0.0, 0.0, (0.0, 0.0, 0.0), 0, 0.0)
    w.close("complete")
    with h5py.File(path, "r+") as f:
        f.attrs["format_version"] = 1
        del f["events"]
        if live:  # the fixed-width table a killed format-1 writer left behind
            rows = np.array([(t, level.encode(), message.encode()) for t, level, message in events], dtype=OLD_LIVE)
        else:
            rows = np.array(events, dtype=OLD_FINAL)
        f.create_dataset("events", data=rows, maxshape=(None,), chunks=True).attrs["units"] = "t: s"
    return path


@pytest.mark.parametrize("live", [False, True], ids=["closed", "killed"])
def test_a_v1_file_reads_as_coded_events(tmp_path, live):
    path = _v1_file(
        tmp_path / "old.h5",
        [
            (0.0, "info", "usm: coact-usm-sim serial SIM-0001 firmware sim-1"),
            (0.0, "info", "absent in the CSV, recorded as 0: force_x, force_y"),
            (1.5, "info", "contact: link 1.234 deg, constraint 0.123 deg, clearance 1.111 deg"),
            (2.0, "warning", "slip: the USM was back-driven at 4.36 N (link 10.123 deg, constraint 8.000 deg)"),
            (2.0, "error", "abort: limit: force 12.31 N exceeds 10 N"),
            (2.0, "info", "safe stop: USM held and disabled"),
            (2.0, "info", "link usm: sent 2000, lost 1"),
        ],
        live=live,
    )
    run = read_run(path)
    assert run.attrs["format_version"] == 1
    assert [(e.t, e.level, e.code) for e in run.events] == [
        (0.0, "info", "identity"),
        (0.0, "info", "absent_channel"),
        (0.0, "info", "absent_channel"),
        (1.5, "info", "contact_begin"),
        (2.0, "warning", "slip"),
        (2.0, "error", "limit"),
        (2.0, "info", "safe_stop"),
        (2.0, "info", "link_stats"),
    ]
    assert [e.values for e in run.events if e.code == "absent_channel"] == [{"force_x_n": 0.0}, {"force_y_n": 0.0}]
    assert run.events[3].values == {"link_deg": 1.234, "constraint_deg": 0.123, "gap_deg": 1.111}
    assert run.events[-1].values == {"sent": 2000.0, "lost": 1.0}


def _v1_message(e: Event) -> str | None:
    """What a format-1 runner wrote for this event (None: format 1 had no such event)."""
    v = e.values
    if e.code == "contact_begin":
        return (
            f"contact: link {v['link_deg']:.3f} deg, constraint {v['constraint_deg']:.3f} deg, "
            f"clearance {v['gap_deg']:.3f} deg"
        )
    if e.code == "placement":
        return (
            f"placement: the wall asked at {v['wall_deg']:g} deg stands at {v['placed_deg']:.3f} deg "
            f"(constraint {v['constraint_deg']:.3f} deg + clearance {v['clearance_deg']:g} deg; "
            f"error {v['error_deg']:+.3f} deg)"
        )
    if e.code == "slip":
        return (
            f"slip: the USM was back-driven at {v['force_n']:.2f} N (link {v['link_deg']:.3f} deg, "
            f"constraint {v['constraint_deg']:.3f} deg)"
        )
    if e.code in ("contact_end", "tare", "stop"):
        return None
    return e.message


def _analysis(path: Path, capsys) -> dict:
    assert main(["analyze", "--json", str(path)]) == 0
    [doc] = json.loads(capsys.readouterr().out)["analyses"]
    return doc


def test_a_v1_wall_run_shows_analyses_and_reports_like_its_v2_original(tmp_path, example_run, capsys):
    new = tmp_path / "new.h5"
    shutil.copyfile(example_run("wall"), new)
    original = read_run(new)
    old = tmp_path / "old.h5"
    shutil.copyfile(new, old)
    rows = [(e.t, e.level, m) for e in original.events if (m := _v1_message(e)) is not None]
    with h5py.File(old, "r+") as f:
        f.attrs["format_version"] = 1
        del f["events"]
        f.create_dataset("events", data=np.array(rows, dtype=OLD_FINAL), maxshape=(None,), chunks=True)
    run = read_run(old)
    codes = {e.code for e in run.events}
    assert {"identity", "contact_begin", "placement", "slip", "safe_stop"} <= codes
    placement = next(e for e in run.events if e.code == "placement")
    assert set(placement.values) == {"wall_deg", "placed_deg", "error_deg", "constraint_deg", "clearance_deg"}
    assert all(math.isfinite(v) for v in placement.values.values())

    assert main(["show", str(old)]) == 0
    assert "placement" in capsys.readouterr().out
    new_doc, old_doc = _analysis(new, capsys), _analysis(old, capsys)
    assert old_doc["results"] == new_doc["results"] and old_doc["verdicts"] == new_doc["verdicts"]
    assert main(["report", str(old), "-o", str(tmp_path / "r.html")]) == 0
    assert (tmp_path / "r.html").stat().st_size > 0


# ---- damaged files: one sentence naming the file and the part (issue 12, class 4) -------------------------------


def _replace(group: str, name: str, data):
    def damage(f):
        del f[group][name]
        f[group].create_dataset(name, data=data)

    return damage


def _truncate(name: str, rows: int):
    def damage(f):
        data = f["samples"][name][:rows]
        del f["samples"][name]
        f["samples"].create_dataset(name, data=data)

    return damage


def _swap_for_dataset(name: str):
    def damage(f):
        del f[name]
        f.create_dataset(name, data=[1, 2, 3])

    return damage


def _set_attr(key: str, value):
    def damage(f):
        f.attrs[key] = value

    return damage


def _del_attr(key: str, where: str = "/"):
    def damage(f):
        del f[where].attrs[key]

    return damage


def _del(name: str):
    def damage(f):
        del f[name]

    return damage


N = 3200  # the step example's samples
DAMAGES = {
    # root attributes missing, or of the wrong type
    "no run_id": (_del_attr("run_id"), "the root attribute run_id is missing"),
    "no kind": (_del_attr("kind"), "the root attribute kind is missing"),
    "no status": (_del_attr("status"), "the root attribute status is missing"),
    "no samples_sha256": (_del_attr("samples_sha256"), "the root attribute samples_sha256 is missing"),
    "no format_version": (_del_attr("format_version"), "the root attribute format_version is missing"),
    "format_version text": (_set_attr("format_version", "two"), "format_version is 'two', not 1 or 2"),
    "status a number": (_set_attr("status", 7), "the root attribute status is 7, not text"),
    "status unknown": (_set_attr("status", "exploded"), "status is 'exploded', not one of running, complete"),
    "empty hash of a finished run": (_set_attr("samples_sha256", ""), "samples_sha256 is empty, but a run that is"),
    "sample_hz text": (_set_attr("sample_hz", "fast"), "sample_hz is 'fast', not a positive number of Hz"),
    "command_hz zero": (_set_attr("command_hz", 0.0), "command_hz is 0.0, not a positive number of Hz"),
    "sample_hz nan": (_set_attr("sample_hz", float("nan")), "sample_hz is nan, not a positive number of Hz"),
    "tare text": (_set_attr("tare_mean_n", "x"), "tare_mean_n is 'x', not 3 numbers"),
    "tare two numbers": (_set_attr("tare_sd_n", [0.1, 0.2]), "tare_sd_n is [0.1, 0.2], not 3 numbers"),
    "seed text": (_set_attr("seed", "zero"), "the root attribute seed is 'zero', not a number"),
    # groups
    "no /protocol": (_del("protocol"), "/protocol is missing (the protocol the run was made from)"),
    "no /rig": (_del("rig"), "/rig is missing (the rig the run was made on)"),
    "no /samples": (_del("samples"), "/samples is missing (the sample channels)"),
    "no /events": (_del("events"), "/events is missing (the run's events)"),
    "/protocol a dataset": (
        _swap_for_dataset("protocol"),
        "/protocol is a dataset, not a group (the protocol",
    ),
    "/samples a dataset": (_swap_for_dataset("samples"), "/samples is a dataset, not a group (the sample channels)"),
    "/protocol without yaml": (_del_attr("yaml", "protocol"), "/protocol has no yaml attribute"),
    "/rig without yaml": (_del_attr("yaml", "rig"), "/rig has no yaml attribute"),
    "/rig yaml a number": (lambda f: f["rig"].attrs.__setitem__("yaml", 5), "/rig's yaml attribute is not text"),
    "/events of numbers": (_swap_for_dataset("events"), "/events is not an events table"),
    "/events without message": (
        lambda f: (f.__delitem__("events"), f.create_dataset("events", data=np.zeros(2, dtype=[("t", "<f8")]))),
        "/events is not an events table",
    ),
    # channels
    "no link": (_del("samples/link"), "/samples/link is missing"),
    "link 2-D": (_replace("samples", "link", np.zeros((N, 2))), "/samples/link has shape (3200, 2), not (n,)"),
    "force a vector": (_replace("samples", "force", np.zeros(N)), "/samples/force has shape (3200,), not (n, 3)"),
    "force 4 columns": (_replace("samples", "force", np.zeros((N, 4))), "/samples/force has shape (3200, 4)"),
    "link text": (_replace("samples", "link", np.array([b"x"] * N)), "/samples/link holds |S1, not floating-point"),
    "t integers": (_replace("samples", "t", np.arange(N, dtype=np.int32)), "/samples/t holds int32, not floating"),
    "mode floats": (_replace("samples", "mode", np.zeros(N)), "/samples/mode holds float64, not whole numbers"),
    "link a group": (lambda f: (f["samples"].__delitem__("link"), f["samples"].create_group("link")), "is a group"),
    "link truncated": (_truncate("link", 100), "its channels hold different numbers of samples (t 3200, command"),
    "t truncated": (_truncate("t", 0), "t 0, command 3200"),
    "truth truncated": (_replace("truth", "link", np.zeros(5)), "/truth/link holds 5 rows, the samples 3200"),
    "truth text": (_replace("truth", "slip", np.array([b"no"] * N)), "/truth/slip holds |S2, not floating-point"),
}


@pytest.fixture
def damaged(example_run, tmp_path):
    """damaged(name) -> a copy of the step example with DAMAGES[name] done to it by h5py."""

    def make(name: str) -> Path:
        path = tmp_path / f"{name.replace(' ', '_').replace('/', '')}.h5"
        shutil.copyfile(example_run("step"), path)
        with h5py.File(path, "r+") as f:
            DAMAGES[name][0](f)
        return path

    return make


@pytest.mark.parametrize("name", DAMAGES)
def test_every_structural_defect_is_an_input_error_naming_the_file_and_the_part(damaged, name):
    path = damaged(name)
    with pytest.raises(InputError) as caught:
        read_run(path)
    message = str(caught.value)
    assert message.startswith(f"{path}: "), message
    assert DAMAGES[name][1] in message, message
    assert "\n" not in message


def test_a_file_cut_short_on_disk_says_how_much_of_it_is_there(example_run, tmp_path):
    path = tmp_path / "cut.h5"
    data = example_run("step").read_bytes()
    path.write_bytes(data[:20000])
    with pytest.raises(InputError, match=rf"truncated: it holds 20000 bytes of the {len(data)} its header records"):
        read_run(path)


def test_metadata_hdf5_cannot_read_is_an_input_error(example_run, tmp_path):
    """A dataset's object header overwritten: HDF5's own checksum error, as one sentence naming the file."""
    path = tmp_path / "scribbled.h5"
    shutil.copyfile(example_run("step"), path)
    with h5py.File(path, "r") as f:
        header = h5py.h5o.get_info(f["samples/link"].id).addr
    with open(path, "r+b") as fh:
        fh.seek(header + 8)
        fh.write(b"\xff" * 40)
    with pytest.raises(InputError, match=r"damaged run file: HDF5 cannot read it \(.*checksum"):
        read_run(path)


def test_optional_attributes_and_truth_may_be_absent(damaged, example_run, tmp_path):
    """What a reader must not require: the NeXus view, the tares, the rates, the truth, the recorder."""
    path = tmp_path / "lean.h5"
    shutil.copyfile(example_run("step"), path)
    with h5py.File(path, "r+") as f:
        for key in ("tare_mean_n", "tare_sd_n", "tare_drift_n", "sample_hz", "command_hz", "default", "NX_class"):
            del f.attrs[key]
        for name in ("truth", "entry", "recorder"):
            del f[name]
    run = read_run(path)
    assert run.n == N and run.truth == {}


def test_a_killed_file_still_reads_cut_to_its_shortest_channel(tmp_path):
    """Uneven channels are damage in a finished file, but what a killed writer leaves (status running)."""
    path = tmp_path / "killed.h5"
    w = RunWriter(path, attrs={"kind": "step", "name": "k"}, protocol_yaml="kind: step\n", rig_yaml="rig_id: x\n")
    for k in range(20):
        w.append(k / 1000, 0.0, 0.0, 0.0, (0.0, 0.0, 0.0), 0, 0.0)
    w.close("complete")
    with h5py.File(path, "r+") as f:
        f.attrs["status"], f.attrs["samples_sha256"] = "running", ""
        del f["recorder"]
        _truncate("link", 12)(f)
    assert read_run(path).n == 12


# show, analyze, report and export of a damaged file: one `error:` line, exit 2, no output file
COMMAND_DAMAGES = ["no kind", "no /protocol", "no /rig", "link truncated", "force a vector", "tare text", "no /events"]


@pytest.mark.parametrize("name", COMMAND_DAMAGES)
@pytest.mark.parametrize("command", ["show", "analyze", "report", "export csv", "export mat", "export nexus"])
def test_each_command_gives_one_error_line_for_a_damaged_file(damaged, tmp_path, capsys, name, command):
    path = damaged(name)
    out = tmp_path / "out"
    args = {
        "show": ["show", str(path)],
        "analyze": ["analyze", str(path)],
        "report": ["report", str(path), "-o", str(out)],
    }.get(command) or ["export", str(path), "--format", command.split()[1], "-o", str(out)]
    assert main(args) == 2
    captured = capsys.readouterr()
    lines = captured.err.strip().splitlines()
    assert len(lines) == 1 and lines[0].startswith(f"error: {path}: damaged run file: "), captured.err
    assert DAMAGES[name][1] in lines[0]
    assert not out.exists() and not (path.parent / (path.stem + ".analysis.json")).exists()


# ---- reading a block at a time (issue 14) ----------------------------------------------------------------


@pytest.mark.parametrize("block_rows", [7, 4096, 1 << 16])
def test_a_run_read_by_blocks_hashes_checks_and_reads_as_the_whole_read(example_run, monkeypatch, block_rows):
    from coactbench.storage import reader

    monkeypatch.setattr(reader, "READ_BLOCK_ROWS", block_rows)
    path = example_run("free")
    whole = read_run(path, with_truth=False)
    lazy = read_run(path, with_truth=False, channels=("t",))
    assert lazy.n == whole.n and lazy.scan is not None and whole.scan is None
    # the hash of the rows fed a block at a time is the whole arrays', and the one the writer recorded
    assert lazy.computed_samples_sha256() == whole.computed_samples_sha256() == whole.attrs["samples_sha256"]
    assert {name: lazy.nonfinite(name) for name in ("t", "link", "force")} == {"t": 0, "link": 0, "force": 0}
    assert set(lazy.samples) == {"t"}  # only what was asked for is read whole
    for name in ("link", "force_z", "tick_late"):
        column = lazy.column(name)
        want = whole.column(name)
        assert len(column) == whole.n
        for rows in (slice(10, 5000), slice(-9, None), slice(50, 20), slice(None, None, -7), slice(3, 900, 4)):
            assert np.array_equal(column[rows], want[rows]), rows
        assert column[-1] == want[-1] and column[0] == want[0]
        assert np.array_equal(np.asarray(column), want)
    assert set(lazy.samples) == {"t"}  # columns read rows, never keep them
    assert np.array_equal(lazy.samples["force"], whole.samples["force"])  # read whole on first use, then kept
    assert set(lazy.samples) == {"t", "force"}


def test_the_block_read_counts_values_that_are_not_numbers(example_run, tmp_path):
    path = tmp_path / "nan.h5"
    shutil.copyfile(example_run("step"), path)
    with h5py.File(path, "r+") as f:
        f["samples/link"][3] = np.nan
        f["samples/force"][5, 1] = np.inf
    run = read_run(path, channels=())
    assert run.nonfinite("link") == 1 and run.nonfinite("force") == 1 and run.nonfinite("t") == 0
    assert run.computed_samples_sha256() == read_run(path).computed_samples_sha256() != run.attrs["samples_sha256"]


@pytest.mark.parametrize("name", DAMAGES)
def test_every_structural_defect_is_found_by_the_block_read_too(damaged, name):
    path = damaged(name)
    with pytest.raises(InputError) as caught:
        read_run(path, channels=())  # every channel checked, though none is read whole
    message = str(caught.value)
    assert message.startswith(f"{path}: ") and DAMAGES[name][1] in message and "\n" not in message, message


def test_a_killed_files_columns_stop_at_its_committed_rows(tmp_path):
    path = tmp_path / "killed.h5"
    w = RunWriter(path, attrs={"kind": "step", "name": "k"}, protocol_yaml="kind: step\n", rig_yaml="rig_id: x\n")
    for k in range(20):
        w.append(k / 1000, 0.0, 0.0, float(k), (0.0, 0.0, 0.0), 0, 0.0)
    w.close("complete")
    with h5py.File(path, "r+") as f:
        f.attrs["status"], f.attrs["samples_sha256"] = "running", ""
        del f["recorder"]
        _truncate("t", 12)(f)
    run = read_run(path, channels=())
    assert run.n == 12 and np.array_equal(np.asarray(run.column("link")), np.arange(12.0))
    assert run.column("link")[5:100].size == 7
    with pytest.raises(IndexError):
        run.column("link")[12]
    assert run.computed_samples_sha256() == read_run(path).computed_samples_sha256()


def test_asking_for_a_channel_that_does_not_exist_is_the_callers_mistake(example_run):
    with pytest.raises(ValueError, match="not sample channels: speed"):
        read_run(example_run("step"), channels=("t", "speed"))


def test_timing_stats_take_both_percentiles_from_one_partition_and_leave_the_input_alone():
    from coactbench.storage import timing_stats

    late_s = np.random.default_rng(3).exponential(1e-4, 10_001)
    kept = late_s.copy()
    ms = late_s * 1000.0
    assert timing_stats(late_s) == {
        "p50_ms": float(np.percentile(ms, 50)),
        "p99_ms": float(np.percentile(ms, 99)),
        "max_ms": float(ms.max()),
    }
    assert np.array_equal(late_s, kept)
