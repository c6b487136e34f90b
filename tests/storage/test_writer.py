"""The writer: run files match docs/run-file.md field for field, hash reproducibly, survive being killed,
and record coded events."""

from __future__ import annotations

import json
import signal
import subprocess
import sys
import time
from datetime import UTC, datetime
from pathlib import Path

import h5py
import numpy as np
import pytest

from coactbench.storage import EVENT_CODES, Event, RunWriter, read_run, samples_sha256
from tests.conftest import PROTOCOLS

ROOT_ATTRS = {
    "format",
    "format_version",
    "run_id",
    "kind",
    "name",
    "status",
    "status_reason",
    "started_utc",
    "ended_utc",
    "device",
    "software_version",
    "python_version",
    "host",
    "operator",
    "rig_id",
    "seed",
    "protocol_sha256",
    "samples_sha256",
}
SAMPLES = {  # name: (dtype, trailing shape, units)
    "t": ("float64", (), "s"),
    "command": ("float64", (), "deg"),
    "constraint": ("float64", (), "deg"),
    "link": ("float64", (), "deg"),
    "force": ("float64", (3,), "N"),
    "mode": ("uint8", (), ""),
    "tick_late": ("float64", (), "s"),
}


def test_layout_matches_design_field_for_field(example_run):
    path = example_run("wall")
    with h5py.File(path, "r") as f:
        assert ROOT_ATTRS <= set(f.attrs)
        assert f.attrs["format"] == "coactbench.run" and f.attrs["format_version"] == 2
        assert f.attrs["status"] == "complete" and f.attrs["device"] == "sim"
        assert f.attrs["kind"] == "virtual_wall" and f.attrs["name"] == "wall-10deg"
        assert len(f.attrs["run_id"]) == 36
        for key in ("started_utc", "ended_utc"):
            datetime.strptime(f.attrs[key], "%Y-%m-%dT%H:%M:%S.%fZ")
        assert f["protocol"].attrs["yaml"] == (PROTOCOLS / "wall.yaml").read_text()
        assert "rig_id: paper-usm-linear" in f["rig"].attrs["yaml"]
        assert "devices:" in f["rig"].attrs["yaml"]
        g = f["samples"]
        assert (g.attrs["NX_class"], g.attrs["signal"], g.attrs["axes"]) == ("NXdata", "constraint", "t")
        assert set(g) == set(SAMPLES)
        n = g["t"].shape[0]
        assert n == 9700
        for name, (dtype, shape, units) in SAMPLES.items():
            ds = g[name]
            assert ds.dtype == np.dtype(dtype), name
            assert ds.shape == (n, *shape), name
            assert ds.attrs["units"] == units, name
            assert ds.chunks is not None and ds.maxshape[0] is None, name
        np.testing.assert_allclose(np.diff(g["t"][...]), 1e-3, atol=1e-12)
        assert set(np.unique(g["mode"][...])) == {0, 1}
        ev = f["events"]
        assert ev.dtype.names == ("t", "level", "message", "code", "values")
        assert "units" in ev.attrs
        assert all(h5py.check_string_dtype(ev.dtype[k]) for k in ("level", "message", "code", "values"))
        messages = [m.decode() if isinstance(m, bytes) else m for m in ev["message"]]
        assert any(m.startswith("slip") for m in messages)
        assert "truth" in f and all("units" in ds.attrs for ds in f["truth"].values())
        assert f["truth/link"].shape == (n,)
    run = read_run(path)
    assert run.computed_samples_sha256() == run.attrs["samples_sha256"]


def _run(tmp_path: Path, name: str, seed: int, *extra: str) -> Path:
    out = tmp_path / f"{name}-{seed}-{len(list(tmp_path.iterdir()))}.h5"
    from coactbench.cli import main

    assert main(["run", str(PROTOCOLS / f"{name}.yaml"), "-o", str(out), "--seed", str(seed), "--quiet", *extra]) == 0
    return out


def test_same_seed_same_samples_sha256(tmp_path):
    a = read_run(_run(tmp_path, "step", 7))
    b = read_run(_run(tmp_path, "step", 7))
    c = read_run(_run(tmp_path, "step", 8))
    assert a.attrs["run_id"] != b.attrs["run_id"]
    assert a.attrs["samples_sha256"] == b.attrs["samples_sha256"] == samples_sha256(b.samples)
    # the step has no noise in its encoder channels, but the force noise follows the seed
    assert c.attrs["samples_sha256"] != a.attrs["samples_sha256"]


def _start_realtime(out: Path, protocol: str = "free") -> subprocess.Popen:
    return subprocess.Popen(
        [
            sys.executable,
            "-m",
            "coactbench.cli",
            "run",
            str(PROTOCOLS / f"{protocol}.yaml"),
            "-o",
            str(out),
            "--realtime",
            "--quiet",
        ],
        stdout=subprocess.PIPE,
        stderr=subprocess.PIPE,
        text=True,
    )


def _wait_for_file(out: Path, proc: subprocess.Popen, timeout_s: float = 30.0) -> float:
    deadline = time.monotonic() + timeout_s
    while not out.exists():
        assert proc.poll() is None, proc.communicate()
        assert time.monotonic() < deadline, "the run file never appeared"
        time.sleep(0.02)
    return time.time()


@pytest.mark.realtime
def test_sigkill_after_3_s_keeps_every_sample_older_than_1_s(tmp_path):
    out = tmp_path / "killed.h5"
    proc = _start_realtime(out)
    _wait_for_file(out, proc)
    time.sleep(3.0)
    proc.send_signal(signal.SIGKILL)
    killed_at = time.time()
    proc.wait(timeout=10)
    run = read_run(out)
    assert run.interrupted and run.status == "interrupted"
    started = datetime.strptime(run.attrs["started_utc"], "%Y-%m-%dT%H:%M:%S.%fZ").replace(tzinfo=UTC)
    elapsed_s = killed_at - started.timestamp()
    assert elapsed_s >= 3.0
    # every sample older than one second at the moment of the kill is in the file; on a busy machine the paced
    # run lags the wall clock by its ticks' lateness (recorded), which is not the recorder's to make up
    lag_s = float(run.samples["tick_late"].max())
    assert run.samples["t"][-1] >= elapsed_s - 1.0 - 0.2 - lag_s  # 0.2 s: the clock starts after the devices open
    assert np.all(np.diff(run.samples["t"]) > 0)
    # and `show` reads it, reporting it as interrupted
    shown = subprocess.run([sys.executable, "-m", "coactbench.cli", "show", str(out)], capture_output=True, text=True)
    assert shown.returncode == 0 and "interrupted" in shown.stdout
    # and `analyze` works on what was kept, saying the run was interrupted: its verdict is incomplete (exit 3)
    analyzed = subprocess.run(
        [sys.executable, "-m", "coactbench.cli", "analyze", str(out)], capture_output=True, text=True
    )
    assert analyzed.returncode == 3, analyzed.stderr
    assert "status is interrupted" in analyzed.stderr and "incomplete: " in analyzed.stderr
    # the fixed-width live table's events read back coded
    assert run.events and all(e.code in EVENT_CODES for e in run.events)


def test_ctrl_c_aborts_keeps_samples_and_exits_130(tmp_path):
    out = tmp_path / "interrupted.h5"
    proc = _start_realtime(out)
    _wait_for_file(out, proc)
    time.sleep(2.0)
    proc.send_signal(signal.SIGINT)
    _, stderr = proc.communicate(timeout=20)
    assert proc.returncode == 130
    assert "Traceback" not in stderr
    assert len(stderr.strip().splitlines()) == 1, stderr
    run = read_run(out)
    assert run.attrs["status"] == "aborted"
    assert "Ctrl-C" in run.attrs["status_reason"]
    assert run.samples["t"][-1] >= 1.5
    assert run.attrs["samples_sha256"] == run.computed_samples_sha256()
    assert any(e.code == "safe_stop" and e.level == "info" for e in run.events)


@pytest.mark.parametrize(
    "signals, why",
    [
        ((signal.SIGTERM,), "terminated (SIGTERM)"),
        # an impatient user: the second Ctrl-C 2 ms after the first
        ((signal.SIGINT, signal.SIGINT), "interrupted by the user (Ctrl-C)"),
    ],
)
def test_sigterm_and_a_double_ctrl_c_abort_like_ctrl_c(tmp_path, signals, why):
    out = tmp_path / "stopped.h5"
    proc = _start_realtime(out, "step")
    _wait_for_file(out, proc)
    time.sleep(1.0)
    for signum in signals:
        proc.send_signal(signum)
        time.sleep(0.002)
    _, stderr = proc.communicate(timeout=20)
    assert proc.returncode == 130, stderr
    assert "Traceback" not in stderr
    run = read_run(out)
    assert run.attrs["status"] == "aborted" and run.attrs["status_reason"] == why
    assert run.attrs["samples_sha256"] == run.computed_samples_sha256()
    assert any(e.code == "safe_stop" and e.level == "info" for e in run.events)


def test_a_file_that_stops_growing_mid_run_is_a_clean_recorder_fault(tmp_path):
    """The disk fills during a run (here: a file-size limit the pre-flight check is told to ignore)."""
    import resource

    def small_files_only():
        signal.signal(signal.SIGXFSZ, signal.SIG_IGN)  # a write past the limit fails (EFBIG) instead of killing
        resource.setrlimit(resource.RLIMIT_FSIZE, (400_000, 400_000))

    out = tmp_path / "full.h5"
    code = (
        "import sys; import coactbench.runner as runner; runner.check_room_for = lambda *a: None; "
        "from coactbench.cli import main; "
        f"sys.argv = ['coactbench', 'run', {str(PROTOCOLS / 'sweep.yaml')!r}, '-o', {str(out)!r}, '-q']; "
        "raise SystemExit(main())"
    )
    proc = subprocess.run(
        [sys.executable, "-c", code], preexec_fn=small_files_only, capture_output=True, text=True, timeout=120
    )
    assert proc.returncode == 1  # not a crash of HDF5's teardown (-11)
    assert proc.stderr.splitlines() == [
        f"error: run failed: recorder fault: cannot write the run file (File too large); "
        f"the motor was stopped, and {out} may be incomplete"
    ]


# ---- events ---------------------------------------------------------------------------------


def _writer(tmp_path: Path, name: str = "events.h5") -> RunWriter:
    return RunWriter(
        tmp_path / name,
        attrs={"kind": "step", "name": "events"},
        protocol_yaml="kind: step\n",
        rig_yaml="rig_id: test\n",
    )


def test_the_event_codes_are_the_documented_set():
    assert list(EVENT_CODES) == [
        "identity",
        "contact_begin",
        "contact_end",
        "placement",
        "slip",
        "limit",
        "device_fault",
        "interrupted",
        "internal_error",
        "safe_stop",
        "tare",
        "absent_channel",
        "import",
        "link_stats",
        "stop",
        "info",
    ]
    assert all(isinstance(v, str) and v and "\n" not in v for v in EVENT_CODES.values())
    docs = (Path(__file__).resolve().parents[2] / "docs" / "run-file.md").read_text()
    assert all(f"`{code}`" in docs for code in EVENT_CODES)


def test_events_keep_code_and_values_in_the_live_and_the_final_table(tmp_path):
    w = _writer(tmp_path)
    w.event(0.0, "info", "usm: coact-usm-sim serial SIM-0001 firmware sim-1", code="identity")
    w.event(
        1.25, "info", "contact", code="contact_begin", values={"link_deg": 3.2, "constraint_deg": 1.6, "gap_deg": 1.6}
    )
    w.event(
        2, "warning", "slip", code="slip", values={"force_n": 4, "link_deg": np.float64(9.5), "constraint_deg": 8.0}
    )
    w.event(3.0, "info", "plain")  # the positional form: code info, no values
    w.append(0.0, 0.0, 0.0, 0.0, (0.0, 0.0, 0.0), 0, 0.0)
    w.flush()
    with h5py.File(w.path, "r", swmr=True) as f:  # the live table, as a reader of a killed file finds it
        live = f["events"]
        assert live.dtype.names == ("t", "level", "message", "code", "values")
        assert live.dtype["code"] == np.dtype("S24") and live.dtype["values"] == np.dtype("S400")
        assert live["code"][1] == b"contact_begin"
        assert json.loads(live["values"][1]) == {"link_deg": 3.2, "constraint_deg": 1.6, "gap_deg": 1.6}
    w.close("complete")
    events = read_run(w.path).events
    assert events == [
        Event(0.0, "info", "usm: coact-usm-sim serial SIM-0001 firmware sim-1", "identity", {}),
        Event(1.25, "info", "contact", "contact_begin", {"link_deg": 3.2, "constraint_deg": 1.6, "gap_deg": 1.6}),
        Event(2.0, "warning", "slip", "slip", {"force_n": 4.0, "link_deg": 9.5, "constraint_deg": 8.0}),
        Event(3.0, "info", "plain", "info", {}),
    ]
    assert all(type(v) is float for e in events for v in e.values.values())
    with pytest.raises(AttributeError):  # frozen
        events[0].code = "info"  # type: ignore[misc]


def test_bad_codes_and_values_are_refused_and_nothing_is_recorded(tmp_path):
    w = _writer(tmp_path)
    with pytest.raises(ValueError, match="unknown event code 'contact'"):
        w.event(0.0, "info", "x", code="contact")
    for bad in ({"force_n": "4.1"}, {"force_n": True}, {"force_n": None}, {3: 1.0}, [("force_n", 1.0)]):
        with pytest.raises(TypeError):
            w.event(0.0, "info", "x", code="slip", values=bad)
    with pytest.raises(ValueError, match="live table holds 400"):
        w.event(0.0, "info", "x", code="link_stats", values={f"counter_number_{k}": 1e6 + k for k in range(30)})
    assert w.events == []
    w.close("complete")
    assert read_run(w.path).events == []


def test_a_non_finite_value_is_kept_as_nan_and_stored_as_json_null(tmp_path):
    w = _writer(tmp_path)
    w.event(
        1.0,
        "warning",
        "slip",
        code="slip",
        values={"force_n": float("nan"), "link_deg": float("inf"), "constraint_deg": 2.0},
    )
    assert np.isnan(w.events[0].values["force_n"]) and np.isnan(w.events[0].values["link_deg"])
    w.close("complete")
    with h5py.File(w.path, "r") as f:
        stored = f["events"]["values"][0]
    assert json.loads(stored) == {"force_n": None, "link_deg": None, "constraint_deg": 2.0}
    values = read_run(w.path).events[0].values
    assert np.isnan(values["force_n"]) and np.isnan(values["link_deg"]) and values["constraint_deg"] == 2.0


def test_long_text_is_cut_whole_characters_in_the_live_table_and_kept_whole_at_close(tmp_path):
    w = _writer(tmp_path)
    message = "é" * 300  # 600 bytes of UTF-8: the live table cuts at 400, between characters
    w.event(0.0, "info", message)
    w.flush()
    with h5py.File(w.path, "r", swmr=True) as f:
        assert f["events"]["message"][0].decode("utf-8") == "é" * 200
    w.close("complete")
    assert read_run(w.path).events[0].message == message


# ---- the compressed final form (issue 14, decision 0020) ----------------------------------------------------


def _closed_with(tmp_path: Path, monkeypatch, rows: np.ndarray) -> tuple[Path, int, RunWriter]:
    """A run of these force rows (n x 3) closed to its final form, and the SWMR file's size before the copy."""
    from coactbench.storage import writer as writer_module

    sizes: dict[str, int] = {}
    path = tmp_path / "final.h5"
    monkeypatch.setattr(writer_module, "_reached", lambda step: sizes.setdefault(step, path.stat().st_size) and None)
    w = RunWriter(
        path,
        attrs={"kind": "step", "name": "final", "tare_mean_n": [0.1, 0.2, 0.3]},
        protocol_yaml="kind: step\n",
        rig_yaml="rig_id: test\n",
        truth_names={"link": "deg", "slip": ""},
    )
    for k, force in enumerate(rows):
        w.append(k / 1000, force[0], force[1], float(k % 7), tuple(force), k % 3, 0.0, truth=(force[2], 0.0))
    w.event(0.5, "info", "one event", code="info")
    w.close("complete")
    assert w.final_form
    return path, sizes["swmr-closed"], w


def test_the_final_form_compresses_the_channels_and_keeps_every_value(tmp_path, monkeypatch):
    rng = np.random.default_rng(0)
    rows = np.round(rng.standard_normal((20_000, 3)), 3)
    path, swmr_bytes, _ = _closed_with(tmp_path, monkeypatch, rows)
    with h5py.File(path, "r") as f:  # plain h5py: no SWMR flag, deflate is in every HDF5 build
        for name in ("t", "command", "constraint", "link", "mode", "tick_late"):
            ds = f["samples"][name]
            assert (ds.compression, ds.compression_opts, ds.shuffle) == ("gzip", 1, True), name
            assert ds.chunks == (4096,)
        assert f["samples/force"].compression is None  # its noise does not compress enough to be worth it
        assert f["truth/link"].compression == "gzip"
        assert np.array_equal(f["samples/force"][...], rows)
        assert np.array_equal(f["samples/command"][...], rows[:, 0])
        assert np.array_equal(f["truth/link"][...], rows[:, 2])
        # the attributes keep their stored types, the NeXus link stays a link
        assert list(f.attrs["tare_mean_n"]) == [0.1, 0.2, 0.3]
        assert isinstance(f.get("entry/data", getlink=True), h5py.SoftLink)
        assert list(f["samples"].attrs["auxiliary_signals"]) == ["command", "link"]
        assert f["samples/mode"].attrs["enum_names"].tolist() == ["free", "constrained", "excitation"]
    run = read_run(path)
    assert run.final_form and run.computed_samples_sha256() == run.attrs["samples_sha256"]
    assert path.stat().st_size < 0.8 * swmr_bytes  # t, mode, tick_late, the truth's slip are almost nothing


def test_the_room_asked_for_the_compressed_copy_bounds_it_when_nothing_compresses(tmp_path, monkeypatch):
    """Deflate can make incompressible chunks longer than they are raw: the copy's room covers that."""
    rng = np.random.default_rng(1)
    rows = rng.integers(0, 2**62, (20_000, 3)).view("<f8")  # every byte random, shuffled or not
    path, swmr_bytes, w = _closed_with(tmp_path, monkeypatch, rows)
    slack = w._deflate_slack_bytes()
    assert 0 < slack < 0.01 * swmr_bytes
    with h5py.File(path, "r") as f:
        stored, raw = f["samples/command"].id.get_storage_size(), 20_000 * 8
        assert stored >= 0.99 * raw  # deflate found nothing to take out
    assert path.stat().st_size <= swmr_bytes + slack


def test_a_kill_while_the_file_is_made_leaves_no_run_file_and_the_next_run_takes_the_name(tmp_path):
    """The file is made as `.NAME.h5.creating` and renamed once it is a SWMR file with its record: a
    kill before the rename (here: at it) leaves no file under the run's name, nothing a listing takes
    for a run, and a later writer at that name starts afresh."""
    out = tmp_path / "made.h5"
    code = (
        "import os, sys; from coactbench.storage import writer; "
        "writer.os.rename = lambda *a: os._exit(9); "
        f"writer.RunWriter({str(out)!r}, attrs={{'kind': 'step', 'name': 'k'}}, protocol_yaml='kind: step\\n', "
        "rig_yaml='rig_id: x\\n')"
    )
    proc = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True, timeout=60)
    assert proc.returncode == 9, proc.stderr
    assert not out.exists()
    assert [p.name for p in tmp_path.iterdir()] == [".made.h5.creating"]
    w = _writer(tmp_path, "made.h5")
    w.append(0.0, 0, 0, 0, (0, 0, 0), 0, 0.0)
    w.close("complete")
    assert sorted(p.name for p in tmp_path.iterdir()) == ["made.h5"]
    assert read_run(out).n == 1
