"""`coactbench run` and `coactbench show` as a user meets them."""

from __future__ import annotations

import json
import subprocess
import sys
from pathlib import Path

import pytest

from coactbench.cli import main
from coactbench.storage import read_run
from tests.conftest import PROTOCOLS


def test_run_writes_runs_utc_name_and_prints_its_path(tmp_path, monkeypatch, capsys):
    monkeypatch.chdir(tmp_path)
    assert main(["run", str(PROTOCOLS / "wall.yaml"), "--operator", "Ada"]) == 0
    printed = capsys.readouterr().out.strip().splitlines()[-1]
    path = Path(printed)
    assert path.parent == Path("runs") and path.exists()
    stamp, name = path.stem.split("_", 1)
    assert name == "wall-10deg" and len(stamp) == 16 and stamp.endswith("Z") and stamp[8] == "T"
    run = read_run(path)
    assert run.attrs["operator"] == "Ada" and run.attrs["seed"] == 0


def test_out_folder_and_seed(tmp_path, capsys):
    assert main(["run", str(PROTOCOLS / "step.yaml"), "--out", str(tmp_path / "elsewhere"), "--seed", "5", "-q"]) == 0
    files = list((tmp_path / "elsewhere").glob("*_step-response.h5"))
    assert len(files) == 1 and read_run(files[0]).attrs["seed"] == 5


def test_dry_run_prints_the_plan_and_writes_nothing(tmp_path, monkeypatch, capsys):
    monkeypatch.chdir(tmp_path)
    assert main(["run", str(PROTOCOLS / "sweep.yaml"), "--dry-run"]) == 0
    out = capsys.readouterr().out
    assert "clearance-sweep" in out and "60.2 s" in out and "Segments" in out and "dry run" in out
    assert "cycle(s) of +/-48 deg at 0.2 Hz" in out
    assert not (tmp_path / "runs").exists()


def test_existing_output_file_is_never_overwritten(tmp_path, capsys):
    out = tmp_path / "x.h5"
    out.write_bytes(b"precious")
    assert main(["run", str(PROTOCOLS / "step.yaml"), "-o", str(out), "-q"]) == 2
    assert out.read_bytes() == b"precious"
    assert "already exists" in capsys.readouterr().err


def test_out_that_is_a_file_says_so_and_touches_it_not(tmp_path, capsys):
    out = tmp_path / "x.h5"
    out.write_bytes(b"precious")
    assert main(["run", str(PROTOCOLS / "step.yaml"), "--out", str(out), "-q"]) == 2
    assert out.read_bytes() == b"precious"
    assert capsys.readouterr().err.strip() == (
        f"error: {out}: --out names the folder for run files, and this is a file; name the run file with -o"
    )


def test_a_run_file_that_cannot_be_created_is_bad_input(tmp_path, capsys):
    (tmp_path / "plain-file").write_text("not a folder")
    out = tmp_path / "plain-file" / "x.h5"
    assert main(["run", str(PROTOCOLS / "step.yaml"), "-o", str(out), "-q"]) == 2
    err = capsys.readouterr().err
    assert err.startswith(f"error: {out}: cannot create the run file (") and err.rstrip().endswith("nothing was run")
    assert len(err.strip().splitlines()) == 1


def test_a_run_that_would_not_fit_is_refused_before_anything_moves(tmp_path):
    import resource
    import signal

    def small_files_only():
        signal.signal(signal.SIGXFSZ, signal.SIG_IGN)  # a write past the limit fails (EFBIG) instead of killing
        resource.setrlimit(resource.RLIMIT_FSIZE, (400_000, 400_000))

    out = tmp_path / "big.h5"
    proc = subprocess.run(
        [sys.executable, "-m", "coactbench.cli", "run", str(PROTOCOLS / "sweep.yaml"), "-o", str(out), "-q"],
        preexec_fn=small_files_only,
        capture_output=True,
        text=True,
        timeout=60,
    )
    assert proc.returncode == 2, proc.stderr
    assert proc.stderr.strip() == (
        f"error: {out}: the run file needs up to 8.4 MB and this process may write files of at most 0.4 MB (ulimit -f)"
    )
    assert not out.exists()


def test_the_size_estimate_bounds_a_real_run_file(example_run):
    import h5py

    from coactbench.storage import estimated_run_bytes

    run = read_run(example_run("wall"))
    estimate = estimated_run_bytes(run.n, len(run.truth))
    # it bounds the file written during the run, whose channels are stored raw; the final form is
    # compressed (decision 0020), so it is smaller still
    with h5py.File(run.path, "r") as f:
        raw = sum(ds.size * ds.dtype.itemsize for g in ("samples", "truth") for ds in f[g].values())
    assert run.path.stat().st_size < raw <= estimate <= 2 * raw + 1_000_000


def test_unknown_device_is_bad_input(tmp_path, capsys):
    assert main(["run", str(PROTOCOLS / "step.yaml"), "--device", "usb", "--out", str(tmp_path)]) == 2
    assert "--device" in capsys.readouterr().err
    assert not list(tmp_path.iterdir())


def test_a_serial_rig_without_ports_is_a_rig_file_error(tmp_path, monkeypatch, capsys):
    monkeypatch.chdir(tmp_path)
    assert main(["run", str(PROTOCOLS / "step.yaml"), "--device", "serial"]) == 2
    assert capsys.readouterr().err.splitlines() == [
        "error: <built-in paper-usm.yaml>:39: connection.usm.port: no port configured; "
        "give the USM driver board's serial port, e.g. /dev/ttyUSB0",
        "error: <built-in paper-usm.yaml>:40: connection.force_sensor.port: no port configured; "
        "give the SRI M8128 box's serial port, e.g. /dev/ttyUSB0",
    ]
    assert not list(tmp_path.iterdir())


def test_a_tripped_limit_aborts_safely_keeps_samples_and_exits_1(tmp_path, capsys):
    protocol = tmp_path / "tight.yaml"
    text = (PROTOCOLS / "wall.yaml").read_text() + "safety: {max_force_n: 2.5}\n"
    protocol.write_text(text)
    out = tmp_path / "tight.h5"
    assert main(["run", str(protocol), "-o", str(out), "-q"]) == 1
    err = capsys.readouterr().err
    assert "limit: force" in err and "Traceback" not in err
    run = read_run(out)
    assert run.attrs["status"] == "aborted"
    assert run.attrs["status_reason"].startswith("limit: force")
    assert run.samples["force"][:, 2].max() > 2.5
    assert run.samples["t"][-1] > 5.0  # everything up to the trip is kept
    assert [e.level for e in run.events if e.code == "limit"] == ["error"]
    assert [e.level for e in run.events if e.code == "safe_stop"] == ["info"]


def test_show_lists_metadata_channels_events_and_timing(example_run, capsys):
    path = example_run("wall")
    assert main(["show", str(path)]) == 0
    out = capsys.readouterr().out
    for text in (
        "complete",
        "virtual_wall",
        "/samples/force",
        "(9700, 3)",
        "tick lateness",
        "p99",
        "slip",
        "/truth/link",
    ):
        assert text in out, text
    assert main(["show", str(path), "--json"]) == 0
    data = json.loads(capsys.readouterr().out)
    assert data["status"] == "complete" and data["samples"] == 9700
    assert data["channels"]["force"]["units"] == "N"
    assert set(data["timing"]) == {"p50_ms", "p99_ms", "max_ms"}


def test_console_script_gives_one_line_errors_without_traceback(tmp_path):
    proc = subprocess.run(
        [sys.executable, "-m", "coactbench.cli", "show", str(tmp_path / "nope.h5")], capture_output=True, text=True
    )
    assert proc.returncode == 2
    assert proc.stderr.strip().count("\n") == 0 and "no such file" in proc.stderr
    assert "Traceback" not in proc.stderr


def test_show_a_folder_lists_every_run_with_its_analysis(example_run, tmp_path, capsys):
    import shutil

    folder = tmp_path / "runs"
    folder.mkdir()
    for name in ("step", "wall"):
        shutil.copy(example_run(name), folder / f"{name}.h5")
    assert main(["analyze", str(folder / "step.h5")]) == 0
    # an analysis made from other samples is stale; a file that is not HDF5 is listed, not fatal
    shutil.copy(folder / "step.analysis.json", folder / "wall.analysis.json")
    shutil.copy(example_run("wall"), folder / "wall-again.h5")
    (folder / "notes.h5").write_text("not a run")
    capsys.readouterr()
    assert main(["show", str(folder), "--json"]) == 0
    listing = json.loads(capsys.readouterr().out)
    by_file = {r["file"]: r for r in listing["runs"]}
    assert list(by_file) == ["notes.h5", "step.h5", "wall-again.h5", "wall.h5"]
    assert by_file["step.h5"]["analysis"] == "pass" and by_file["step.h5"]["kind"] == "step"
    assert by_file["wall.h5"]["analysis"] == "stale"
    assert by_file["wall-again.h5"]["analysis"] == "not analysed"
    assert (
        by_file["wall-again.h5"]["duration_s"] == pytest.approx(9.7)
        and by_file["wall-again.h5"]["status"] == "complete"
    )
    assert by_file["notes.h5"]["error"].startswith("not a readable HDF5 file")
    assert main(["show", str(folder)]) == 0
    out = capsys.readouterr().out
    assert "PASS" in out and "stale" in out and "not analysed" in out and "unreadable" in out
    assert "2 run(s) without a current analysis" in out


def test_show_without_a_runs_folder_says_so(tmp_path, monkeypatch, capsys):
    monkeypatch.chdir(tmp_path)
    assert main(["show"]) == 2
    assert (
        capsys.readouterr().err.strip() == "error: runs: no such folder; give a run file, or run `coactbench run` first"
    )


@pytest.mark.parametrize("seed", ["-5", str(2**32)])
def test_a_seed_numpy_cannot_take_is_refused_and_nothing_is_written(tmp_path, capsys, seed):
    out = tmp_path / "r.h5"
    assert main(["run", str(PROTOCOLS / "step.yaml"), "--seed", seed, "-o", str(out), "-q"]) == 2
    assert f"--seed: {seed} is not a seed; give a whole number from 0 to 4294967295" in capsys.readouterr().err
    assert not out.exists()


def _ported_rig(tmp_path, baud: int = 115200):
    """The built-in rig with serial ports named: a real rig (the ports need not exist to plan a run)."""
    from coactbench.rig import builtin_rig_text

    text = builtin_rig_text().replace("usm: {port: null, baud: 115200", f"usm: {{port: /dev/ttyUSB0, baud: {baud}")
    text = text.replace("force_sensor: {port: null, baud: 115200", f"force_sensor: {{port: /dev/ttyUSB1, baud: {baud}")
    path = tmp_path / "real-rig.yaml"
    path.write_text(text, encoding="utf-8")
    return path


def test_a_real_rig_says_at_validate_and_dry_run_what_its_links_carry(tmp_path, capsys):
    """The link capacity is known from the rig file: validate and the plan warn with the numbers,
    a serial dry run refuses (exit 2), and a rig with ports run on the simulator says so."""
    rig = _ported_rig(tmp_path)
    step = PROTOCOLS / "step.yaml"
    assert main(["protocol", "validate", str(step), "--rig", str(rig)]) == 0
    out = capsys.readouterr().out
    assert f"{step}: ok" in out
    assert "sample_hz: 1000 Hz is more than the links carry: coact-usm/1 at 115200 baud carries 206 samples/s" in out
    assert "on the real rig use sample_hz 200 or less" in out
    assert main(["run", str(step), "--rig", str(rig), "--device", "serial", "--dry-run"]) == 2
    assert "1000 Hz is more than the links carry" in capsys.readouterr().err
    assert main(["run", str(step), "--rig", str(rig), "--dry-run"]) == 0
    said = capsys.readouterr()
    assert "names serial ports, but this run is on the simulated rig; give --device serial" in said.err
    assert "more than the links carry" in said.out  # the plan's warnings
    fast = _ported_rig(tmp_path, baud=921600)
    assert main(["protocol", "validate", str(step), "--rig", str(fast)]) == 0
    assert "links carry" not in capsys.readouterr().out
    assert main(["protocol", "validate", str(step)]) == 0  # the built-in rig has no ports: nothing to say
    assert "links carry" not in capsys.readouterr().out


def test_a_run_ends_with_a_summary_and_the_next_command(tmp_path, capsys):
    """stderr: how it ended, the headline results with their verdicts, what to type next; stdout
    stays the run file's path alone, for scripts. A sweep that stops at contact says so."""
    assert main(["run", str(PROTOCOLS / "sweep.yaml"), "--out", str(tmp_path)]) == 0
    captured = capsys.readouterr()
    (path,) = tmp_path.glob("*.h5")
    assert captured.out == f"{path}\n"
    err = captured.err
    assert "clearance-sweep: complete, 41.07 s of 60.20 s planned, 41068 samples at 1000 Hz" in err
    assert "  r_squared = 0.9884  PASS (min 0.95)" in err and "verdict: PASS on 1 limit(s)" in err
    assert f"next: coactbench analyze {path}" in err and "then coactbench report" in err
    assert not list(tmp_path.glob("*.analysis.json"))  # a quick look: the analysis is analyze's to write
    assert main(["run", str(PROTOCOLS / "step.yaml"), "--out", str(tmp_path), "-q"]) == 0
    assert capsys.readouterr().err == ""  # --quiet: nothing but the path


def test_the_progress_bar_names_the_phase_under_way():
    from coactbench.commands.run import _phases
    from coactbench.protocol import load_protocol
    from coactbench.rig import load_rig

    loaded = load_protocol(PROTOCOLS / "step.yaml", load_rig(None).config)
    phase_of = _phases(loaded)
    first_step_s = loaded.schedule.seconds(loaded.schedule.segments[1].start_tick)
    assert phase_of(0.0) == "settle" and phase_of(first_step_s - 0.001) == "settle"
    assert phase_of(first_step_s) == "step to 0.5 deg, hold"
    assert phase_of(loaded.schedule.duration_s) == "back to 0 deg, hold"
