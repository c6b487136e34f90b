"""`coactbench export`: the CSV round trip through `import`, the .mat file in scipy, the NeXus file in silx;
bad input names the file, exits 2 and writes nothing; the run file is never modified."""

from __future__ import annotations

import hashlib
import json
import subprocess
from pathlib import Path

import h5py
import numpy as np
import pytest
from scipy import io

from coactbench.cli import main
from coactbench.storage import read_run
from coactbench.storage.layout import MODE_NAMES


def _sha(path: Path) -> str:
    return hashlib.sha256(path.read_bytes()).hexdigest()


def _numeric_results(doc: dict) -> dict[str, float]:
    return {
        k: float(r["value"])
        for k, r in doc["results"].items()
        if isinstance(r["value"], (int, float)) and not isinstance(r["value"], bool)
    }


def _analysis(path: Path, capsys) -> dict:
    capsys.readouterr()
    main(["analyze", str(path), "--json"])
    return json.loads(capsys.readouterr().out)["analyses"][0]


# results read from the run's events (the USM's first slip), which a CSV of samples does not carry
FROM_EVENTS = {"mls": set(), "step": set(), "wall": {"slip_t_s"}}


@pytest.mark.parametrize("name", sorted(FROM_EVENTS))
def test_csv_then_import_gives_the_same_analysis(example_run, tmp_path, capsys, name):
    source = tmp_path / f"{name}.h5"
    source.write_bytes(example_run(name).read_bytes())
    before = _sha(source)
    csv = tmp_path / f"{name}.csv"
    assert main(["export", str(source), "--format", "csv", "-o", str(csv)]) == 0
    protocol, rig = tmp_path / f"{name}.protocol.yaml", tmp_path / f"{name}.rig.yaml"
    assert protocol.exists() and rig.exists()
    header = csv.read_text().splitlines()[0]
    assert header == "t,command,constraint,link,force_x,force_y,force_z,mode"
    kind = read_run(source).attrs["kind"]
    back = tmp_path / f"{name}-back.h5"
    args = ["import", str(csv), "--kind", kind, "--protocol", str(protocol), "--rig", str(rig), "-o", str(back)]
    assert main(args) == 0
    original, imported = read_run(source), read_run(back)
    # 17 significant digits: every hashed channel comes back bit for bit
    assert imported.attrs["samples_sha256"] == original.attrs["samples_sha256"]
    a, b = _numeric_results(_analysis(source, capsys)), _numeric_results(_analysis(back, capsys))
    assert set(a) - set(b) == FROM_EVENTS[name] and set(b) <= set(a) and b
    for key, value in b.items():
        assert value == pytest.approx(a[key], rel=1e-3, abs=1e-12), key
    assert _sha(source) == before


def test_mat_holds_every_channel_with_its_unit(example_run, tmp_path):
    source = example_run("wall")
    before = _sha(source)
    out = tmp_path / "wall.mat"
    assert main(["export", str(source), "--format", "mat", "-o", str(out)]) == 0
    run = read_run(source)
    mat = io.loadmat(out, squeeze_me=True, struct_as_record=False)
    for name in ("t", "command", "constraint", "link", "tick_late"):
        np.testing.assert_array_equal(mat[name], run.samples[name])
    for j, axis in enumerate("xyz"):
        np.testing.assert_array_equal(mat[f"force_{axis}"], run.samples["force"][:, j])
    np.testing.assert_array_equal(mat["mode"], run.samples["mode"])
    units = mat["units"]
    # MATLAB's empty text '' (the mode has no unit) loads as an empty array
    assert {n: getattr(units, n) if len(getattr(units, n)) else "" for n in units._fieldnames} == {
        "t": "s",
        "command": "deg",
        "constraint": "deg",
        "link": "deg",
        "mode": "",
        "tick_late": "s",
        "force_x": "N",
        "force_y": "N",
        "force_z": "N",
    }
    names = mat["mode_names"]
    assert {n: int(getattr(names, n)) for n in names._fieldnames} == {v: k for k, v in MODE_NAMES.items()}
    assert mat["run"].run_id == run.attrs["run_id"] and mat["protocol_yaml"] == run.protocol_yaml
    # column vectors, as MATLAB writes its own logs
    assert io.loadmat(out)["t"].shape == (run.n, 1)
    assert _sha(source) == before


def test_nexus_file_is_valid_nxdata_and_its_default_is_found(example_run, tmp_path):
    from silx.io.nxdata import get_default, is_valid_nxdata

    source = example_run("wall")
    out = tmp_path / "wall.nxs"
    assert main(["export", str(source), "--format", "nexus", "-o", str(out)]) == 0
    run = read_run(source)
    with h5py.File(out, "r") as f:
        assert f.attrs["NX_class"] == "NXroot" and f["entry"].attrs["NX_class"] == "NXentry"
        assert is_valid_nxdata(f["entry/data"]) and is_valid_nxdata(f["entry/force"])
        plot = get_default(f)
        assert plot is not None and plot.signal_name == "constraint (deg)"
        np.testing.assert_array_equal(plot.signal[...], run.samples["constraint"])
        np.testing.assert_array_equal(plot.axes[0][...], run.samples["t"])
        force = get_default(f["entry/force"])
        assert force is not None and force.signal_name == "force_z (N)" and len(force.auxiliary_signals) == 2
        for j, axis in enumerate("xyz"):
            ds = f[f"entry/force/force_{axis}"]
            assert ds.attrs["units"] == "N" and ds.attrs["long_name"] == f"force_{axis} (N)"
            np.testing.assert_array_equal(ds[...], run.samples["force"][:, j])
        mode = f["entry/data/mode"]
        assert list(mode.attrs["enum_values"]) == [0, 1, 2]
        assert [n.decode() if isinstance(n, bytes) else n for n in mode.attrs["enum_names"]] == [
            "free",
            "constrained",
            "excitation",
        ]
        assert f["entry/coactbench"].attrs["run_id"] == run.attrs["run_id"]


def test_the_run_file_itself_opens_in_silx_at_its_plot(example_run):
    """The run files carry the NeXus view (root `default` -> /entry -> /samples), for h5web and silx."""
    from silx.io.nxdata import get_default

    with h5py.File(example_run("mls"), "r") as f:
        plot = get_default(f)
        assert plot is not None and plot.signal_name == "constraint (deg)"
        assert [a.decode() if isinstance(a, bytes) else a for a in f["samples/force"].attrs["column_names"]] == [
            "force_x",
            "force_y",
            "force_z",
        ]
        assert list(f["samples/mode"].attrs["enum_values"]) == list(MODE_NAMES)


@pytest.mark.parametrize(
    "args, message",
    [
        (["--format", "xlsx"], "--format: 'xlsx' is not a format"),
        (["--format", "csv", "-o", "{tmp}/nowhere/x.csv"], "no such folder"),
        (["--format", "mat", "-o", "{tmp}/taken.mat"], "taken.mat: already exists"),
        (["--format", "csv", "-o", "{tmp}/clash.csv"], "clash.rig.yaml: already exists"),
    ],
)
def test_bad_input_is_one_line_exit_2_and_writes_nothing(example_run, tmp_path, capsys, args, message):
    source = tmp_path / "run.h5"
    source.write_bytes(example_run("step").read_bytes())
    (tmp_path / "taken.mat").write_text("mine")
    (tmp_path / "clash.rig.yaml").write_text("mine")
    before = sorted(p.name for p in tmp_path.iterdir())
    capsys.readouterr()
    assert main(["export", str(source), *[a.format(tmp=tmp_path) for a in args]]) == 2
    err = capsys.readouterr().err.strip().splitlines()
    assert len(err) == 1 and message in err[0], err
    assert sorted(p.name for p in tmp_path.iterdir()) == before
    assert (tmp_path / "taken.mat").read_text() == "mine"


def test_a_file_that_is_not_a_run_is_refused(tmp_path, capsys):
    bogus = tmp_path / "x.h5"
    bogus.write_bytes(b"not hdf5")
    assert main(["export", str(bogus), "--format", "csv"]) == 2
    assert "x.h5: not a readable HDF5 file" in capsys.readouterr().err
    assert [p.name for p in tmp_path.iterdir()] == ["x.h5"]


def test_import_refuses_a_mode_that_is_not_one(tmp_path, capsys):
    lines = ["t,command,constraint,mode"] + [f"{k / 1000},0,0,{2 if k != 7 else 5}" for k in range(40)]
    (tmp_path / "bad.csv").write_text("\n".join(lines) + "\n")
    assert main(["import", str(tmp_path / "bad.csv"), "--kind", "step", "-o", str(tmp_path / "b.h5")]) == 2
    assert "bad.csv:9: mode: 5 is not a mode (0 free, 1 constrained, 2 excitation)" in capsys.readouterr().err
    assert not (tmp_path / "b.h5").exists()


# ---- a folder it cannot write to, a full disk (issue 12, class 4): one line, exit 2, nothing left ----------------


def _export_error(target: Path, reason: str) -> str:
    return f"{target}: cannot write the export ({reason}); nothing was written"


@pytest.mark.parametrize("fmt, suffix", [("csv", ".csv"), ("mat", ".mat"), ("nexus", ".nxs")])
def test_an_export_into_a_read_only_folder_is_one_line_and_leaves_nothing(example_run, tmp_path, fmt, suffix):
    from tests.commands.test_report_cmd import leftovers, one_error, run_unprivileged, shared_folder

    with shared_folder() as shared:
        folder = shared / "ro"
        folder.mkdir()
        run = folder / "step.h5"
        run.write_bytes(example_run("step").read_bytes())
        run.chmod(0o644)
        folder.chmod(0o555)
        warm = ["export", str(run), "--format", fmt, "-o", str(tmp_path / f"warm{suffix}")]
        proc = run_unprivileged(["export", str(run), "--format", fmt], warm)
        assert proc.returncode == 2 and proc.stdout == "", proc.stderr
        one_error(proc.stderr, _export_error(folder / f"step{suffix}", "Permission denied"))
        assert leftovers(folder) == ["step.h5"]


@pytest.mark.parametrize("fmt", ["csv", "mat", "nexus"])
def test_an_export_on_a_read_only_file_system_is_one_line(example_run, tmp_path, fmt):
    from tests.commands.test_report_cmd import CLI, cli_env, leftovers, one_error, read_only

    folder = tmp_path / "ro"
    folder.mkdir()
    (folder / "step.h5").write_bytes(example_run("step").read_bytes())
    with read_only(folder):
        out = folder / "x.out"
        proc = subprocess.run(
            [*CLI, "export", str(folder / "step.h5"), "--format", fmt, "-o", str(out)],
            capture_output=True,
            text=True,
            env=cli_env(),
        )
        assert proc.returncode == 2, proc.stderr
        one_error(proc.stderr, _export_error(out, "Read-only file system"))
        assert leftovers(folder) == ["step.h5"]


@pytest.mark.parametrize("fmt", ["csv", "mat", "nexus"])
@pytest.mark.parametrize("limit", [0, 30_000])
def test_an_export_past_a_file_size_limit_is_one_line_and_leaves_nothing(example_run, tmp_path, fmt, limit):
    from tests.commands.test_report_cmd import CLI, cli_env, leftovers, one_error, small_files_only

    out = tmp_path / "x.out"
    proc = subprocess.run(
        [*CLI, "export", str(example_run("step")), "--format", fmt, "-o", str(out)],
        capture_output=True,
        text=True,
        env=cli_env(),
        preexec_fn=small_files_only(limit),
    )
    assert proc.returncode == 2, proc.stderr
    one_error(proc.stderr, _export_error(out, "File too large"))
    assert leftovers(tmp_path) == []


def test_a_csv_export_whose_sidecar_does_not_fit_takes_the_csv_back(example_run, tmp_path):
    """The CSV is written, then the disk is full for its protocol file: the CSV goes too (all or nothing)."""
    from coactbench.export import csv_text
    from tests.commands.test_report_cmd import CLI, cli_env, fill, leftovers, one_error, small_tmpfs

    with small_tmpfs(tmp_path / "small", "8m") as folder:
        run = folder / "step.h5"
        run.write_bytes(example_run("step").read_bytes())
        size = len(csv_text(read_run(run)).encode())
        fill(folder, leave=-(-size // 4096) * 4096)  # room for the CSV's pages and nothing more
        proc = subprocess.run(
            [*CLI, "export", str(run), "--format", "csv"], capture_output=True, text=True, env=cli_env()
        )
        assert proc.returncode == 2, proc.stderr
        one_error(proc.stderr, _export_error(folder / "step.protocol.yaml", "No space left on device"))
        assert leftovers(folder) == ["step.h5"]


def _stamped(example_run, path: Path):
    """The step example's samples recorded again with the devices' clocks, as the serial rig records them
    (decision 0021): the board's clock 1.25 s ahead of the run's, the force frames counted from 40."""
    from coactbench.storage import RunWriter

    src = read_run(example_run("step"), with_truth=False)
    s = src.samples
    w = RunWriter(
        path,
        attrs={"kind": "step", "name": "step-response", "sample_hz": 1000.0},
        protocol_yaml=src.protocol_yaml,
        rig_yaml=src.rig_yaml,
        stamps=True,
    )
    for i in range(src.n):
        t = float(s["t"][i])
        force = tuple(float(v) for v in s["force"][i])
        row = (float(s["command"][i]), float(s["constraint"][i]), float(s["link"][i]))
        w.append(t, *row, force, int(s["mode"][i]), float(s["tick_late"][i]), None, (1.25 + t + 1e-7 * i, 40 + i))
    w.close("complete")
    return read_run(path)


def test_the_devices_clocks_are_exported_where_the_run_has_them(example_run, tmp_path):
    run = _stamped(example_run, tmp_path / "serial.h5")
    board, frames = run.samples["usm_board_t"], run.samples["force_frame"]
    # csv: after the mode, each in its exact form; `import` takes them back
    csv = tmp_path / "serial.csv"
    assert main(["export", str(run.path), "--format", "csv", "-o", str(csv)]) == 0
    lines = csv.read_text(encoding="utf-8").splitlines()
    assert lines[0].endswith(",mode,usm_board_t,force_frame")
    table = np.genfromtxt(csv, delimiter=",", names=True)
    np.testing.assert_array_equal(table["usm_board_t"], board)
    np.testing.assert_array_equal(table["force_frame"].astype(np.int64), frames)
    assert lines[1].split(",")[-1] == "40"
    back = tmp_path / "back.h5"
    sidecar = {"--protocol": tmp_path / "serial.protocol.yaml", "--rig": tmp_path / "serial.rig.yaml"}
    args = ["import", str(csv), "--kind", "step", *(f"{k}={v}" for k, v in sidecar.items()), "-o", str(back)]
    assert main(args) == 0
    imported = read_run(back)
    np.testing.assert_array_equal(imported.samples["link"], run.samples["link"])
    np.testing.assert_array_equal(imported.samples["usm_board_t"], board)  # the board's own time base, as it was
    np.testing.assert_array_equal(imported.samples["force_frame"], frames)
    assert not [e for e in imported.events if "not imported" in e.message]
    # mat and nexus: their own vectors and datasets, with their units
    assert main(["export", str(run.path), "--format", "mat", "-o", str(tmp_path / "m.mat")]) == 0
    mat = io.loadmat(tmp_path / "m.mat", squeeze_me=True, struct_as_record=False)
    np.testing.assert_array_equal(mat["usm_board_t"], board)
    np.testing.assert_array_equal(mat["force_frame"], frames)
    assert (mat["units"].usm_board_t, mat["units"].force_frame) == ("s", "frames")
    back_mat = tmp_path / "back-mat.h5"
    args = ["import", str(tmp_path / "m.mat"), "--kind", "step", *(f"{k}={v}" for k, v in sidecar.items())]
    assert main([*args, "-o", str(back_mat)]) == 0
    np.testing.assert_array_equal(read_run(back_mat).samples["force_frame"], frames)
    assert main(["export", str(run.path), "--format", "nexus", "-o", str(tmp_path / "n.nxs")]) == 0
    with h5py.File(tmp_path / "n.nxs", "r") as f:
        np.testing.assert_array_equal(f["entry/data/usm_board_t"][()], board)
        assert f["entry/data/force_frame"].attrs["units"] == "frames"
    # a simulated run has no clocks of its own: its exports are as before
    plain = tmp_path / "plain.mat"
    assert main(["export", str(example_run("step")), "--format", "mat", "-o", str(plain)]) == 0
    assert "usm_board_t" not in io.loadmat(plain)


@pytest.mark.parametrize(
    ("column", "cell", "what"),
    [
        ("usm_board_t", "inf", "'inf' is not a time (a finite number, or nan for none)"),
        ("force_frame", "2.5", "'2.5' is not a frame number (a whole number, -1 for none)"),
        ("force_frame", "-3", "'-3' is not a frame number (a whole number, -1 for none)"),
    ],
)
def test_a_device_clock_that_is_not_one_is_refused_at_its_line(example_run, tmp_path, capsys, column, cell, what):
    run = _stamped(example_run, tmp_path / "serial.h5")
    csv = tmp_path / "serial.csv"
    assert main(["export", str(run.path), "--format", "csv", "-o", str(csv)]) == 0
    lines = csv.read_text(encoding="utf-8").splitlines()
    j = lines[0].split(",").index(column)
    cells = lines[7].split(",")
    cells[j] = cell
    lines[7] = ",".join(cells)
    lines[9] = lines[9].rsplit(",", 2)[0] + ",nan," + lines[9].rsplit(",", 1)[1]  # a tick without a reply is fine
    csv.write_text("\n".join(lines) + "\n", encoding="utf-8")
    capsys.readouterr()
    args = ["import", str(csv), "--kind", "step", f"--protocol={tmp_path / 'serial.protocol.yaml'}"]
    assert main([*args, f"--rig={tmp_path / 'serial.rig.yaml'}", "-o", str(tmp_path / "back.h5")]) == 2
    assert capsys.readouterr().err.strip() == f"error: {csv}:8: {column}: {what}"
    assert not (tmp_path / "back.h5").exists()
