"""Every kind's analysis works on imported data: a sim run written out as CSV by plain code and
brought back with `coactbench import` gives the same results as the run itself."""

from __future__ import annotations

import json
import subprocess

import numpy as np
import pytest

from coactbench.cli import main
from coactbench.storage import read_run

KEYS = {
    "step": ("step", ("delay_s", "overshoot_percent", "steady_state_error_percent")),
    "free": ("free_space", ("back_driving_force_max_n", "coulomb_friction_n")),
    "sweep": ("clearance_sweep", ("clearance_slope", "r_squared", "model_slope")),
    "wall": ("virtual_wall", ("zero_penetration_force_n", "stiffness_resolution_bound_n_per_mm", "max_penetration_mm")),
}


def _write_csv(run, path):
    s = run.samples
    with path.open("w") as f:
        f.write("Time (s),Setpoint,Motor angle,Link angle,Fx,Fy,Fz\n")
        for row in zip(s["t"], s["command"], s["constraint"], s["link"], *s["force"].T):
            f.write(",".join(f"{v:.9g}" for v in row) + "\n")


@pytest.mark.parametrize("example", list(KEYS))
def test_imported_run_analyses_like_the_original(example, example_run, tmp_path, capsys):
    kind, keys = KEYS[example]
    original = example_run(example)
    csv_path = tmp_path / f"{example}.csv"
    _write_csv(read_run(original), csv_path)
    out = tmp_path / f"{example}-imported.h5"
    mapping = [
        "Time (s)=t",
        "Setpoint=command",
        "Motor angle=constraint",
        "Link angle=link",
        "Fx=force_x",
        "Fy=force_y",
        "Fz=force_z",
    ]
    args = ["import", str(csv_path), "--kind", kind, "-o", str(out)]
    for m in mapping:
        args += ["--map", m]
    assert main(args) == 0
    capsys.readouterr()
    codes = []
    docs = []
    for path in (original, out):
        codes.append(main(["analyze", str(path), "--json"]))
        docs.append(json.loads(capsys.readouterr().out)["analyses"][0])
    assert codes[1] == 0  # imported runs carry no limits
    direct, imported = (d["results"] for d in docs)
    assert docs[1]["kind"] == kind
    for key in keys:
        assert imported[key]["value"] == pytest.approx(direct[key]["value"], rel=0.02), key
    run = read_run(out)
    assert run.attrs["device"] == "import"
    np.testing.assert_allclose(run.samples["link"], read_run(original).samples["link"], atol=1e-9)


def test_missing_force_axes_read_as_zero(tmp_path, capsys):
    rows = ["t,link,force_z"] + [f"{k * 0.001:.3f},{0.022 * (k // 10)},{0.3}" for k in range(200)]
    csv_path = tmp_path / "free.csv"
    csv_path.write_text("\n".join(rows) + "\n")
    out = tmp_path / "free.h5"
    assert main(["import", str(csv_path), "--kind", "free_space", "-o", str(out)]) == 0
    run = read_run(out)
    assert np.all(run.samples["force"][:, :2] == 0) and np.all(run.samples["force"][:, 2] == 0.3)
    absent = [e for e in run.events if e.code == "absent_channel"]
    assert [e.values for e in absent] == [
        {"command_deg": 0.0},
        {"constraint_deg": 0.0},
        {"force_x_n": 0.0},
        {"force_y_n": 0.0},
    ]
    # the report and `show` name the data file it came from, with its hash
    import hashlib

    digest = hashlib.sha256(csv_path.read_bytes()).hexdigest()
    assert main(["analyze", str(out)]) == 0
    assert main(["report", str(out), "-o", str(tmp_path / "report.html")]) == 0
    assert f"free.csv (sha256 {digest})" in (tmp_path / "report.html").read_text()
    capsys.readouterr()
    assert main(["show", str(out), "--json"]) == 0
    assert json.loads(capsys.readouterr().out)["attrs"]["source_sha256"] == digest
    assert main(["show", str(out)]) == 0
    shown = capsys.readouterr().out
    assert "free.csv" in shown and digest[:40] in shown.replace("│", "").replace(" ", "").replace("\n", "")


@pytest.mark.parametrize(
    "fault, code, words",
    [
        (KeyboardInterrupt, 130, "the import was interrupted; nothing was written"),
        (OSError(28, "No space left on device"), 1, "No space left on device"),
    ],
)
def test_an_import_stopped_half_way_leaves_no_file(tmp_path, capsys, monkeypatch, fault, code, words):
    """Ctrl-C (or a full disk) in the middle of the rows: one line, the exit code, and no partial run file."""
    from coactbench.storage import RunWriter

    rows = ["t,link,force_z"] + [f"{k * 0.001:.3f},{0.022 * (k // 10)},0.3" for k in range(40_000)]
    csv_path = tmp_path / "free.csv"
    csv_path.write_text("\n".join(rows) + "\n")
    real_append = RunWriter.append_block
    calls = {"n": 0}

    def append(self, *args, **kwargs):  # the importer writes blocks of CHUNK_ROWS rows: fail the second
        calls["n"] += 1
        if calls["n"] == 2:
            raise fault
        return real_append(self, *args, **kwargs)

    monkeypatch.setattr(RunWriter, "append_block", append)
    out = tmp_path / "free.h5"
    assert main(["import", str(csv_path), "--kind", "free_space", "-o", str(out)]) == code
    assert words in capsys.readouterr().err
    assert not out.exists() and list(tmp_path.iterdir()) == [csv_path]


def test_bad_mapping_is_input_error(tmp_path, capsys):
    csv_path = tmp_path / "x.csv"
    csv_path.write_text("a,b\n1,2\n")
    assert main(["import", str(csv_path), "--kind", "mls", "--map", "a=time", "-o", str(tmp_path / "x.h5")]) == 2
    assert "'time' is not a column coactbench knows" in capsys.readouterr().err
    assert main(["import", str(csv_path), "--kind", "mls", "--map", "zz=t", "-o", str(tmp_path / "x.h5")]) == 2
    assert "does not have" in capsys.readouterr().err
    assert main(["import", str(csv_path), "--kind", "bogus", "-o", str(tmp_path / "x.h5")]) == 2
    assert not (tmp_path / "x.h5").exists()


from hypothesis import HealthCheck, given, settings  # noqa: E402
from hypothesis import strategies as st  # noqa: E402

cells = st.one_of(
    st.floats(allow_nan=True, allow_infinity=True).map(repr), st.text(max_size=5), st.integers(-5, 5).map(str)
)


@settings(max_examples=150, deadline=None, suppress_health_check=[HealthCheck.function_scoped_fixture])
@given(
    header=st.lists(
        st.sampled_from(["t", "command", "constraint", "link", "force_z", "x", "t"]), min_size=1, max_size=5
    ),
    rows=st.lists(st.lists(cells, min_size=0, max_size=6), max_size=40),
)
def test_arbitrary_csv_is_a_run_or_one_clear_error(tmp_path_factory, header, rows):
    from coactbench.errors import InputError
    from coactbench.importer import import_csv
    from coactbench.rig import load_rig

    folder = tmp_path_factory.mktemp("fuzz")
    csv_path = folder / "data.csv"
    csv_path.write_text(",".join(header) + "\n" + "\n".join(",".join(r) for r in rows) + "\n")
    out = folder / "run.h5"
    try:
        import_csv(csv_path, "mls", out, load_rig(), mapping={})
    except InputError as exc:
        message = str(exc)
        assert "\n" not in message and message.startswith(f"{csv_path}:"), message
        assert not out.exists()
    else:
        assert read_run(out).n >= 20


def _mat(tmp_path, **variables):
    from scipy import io

    path = tmp_path / "data.mat"
    io.savemat(path, variables)
    return path


T = np.arange(100) * 0.001


@pytest.mark.parametrize(
    "variables, message",
    [
        (
            {"t": T, "command": np.zeros(100), "constraint": np.zeros(99)},
            "constraint: has 99 samples, but the time has 100",
        ),
        (
            {"t": T, "command": np.zeros(100), "constraint": np.where(np.arange(100) == 7, np.nan, 0.0)},
            "constraint[8]: nan is not a finite number",
        ),
        (
            {"t": T, "command": np.zeros((100, 2)), "constraint": np.zeros(100)},
            "command: is a 100x2 array; each channel must be a vector",
        ),
        (
            {"t": np.r_[T[:50], T[49:99]], "command": np.zeros(100), "constraint": np.zeros(100)},
            "t[51]: time does not increase (0.049 s, then 0.049 s)",
        ),
        (
            {"t": T, "command": np.zeros(100)},
            "constraint: the mls analysis needs variable(s) constraint; the file has t, command (rename with --map SRC=constraint)",
        ),
        ({"label": "only text"}, "the file holds no numeric variables"),
    ],
)
def test_bad_matlab_files_are_one_clear_error_and_write_nothing(tmp_path, capsys, variables, message):
    path = _mat(tmp_path, **variables)
    out = tmp_path / "x.h5"
    assert main(["import", str(path), "--kind", "mls", "-o", str(out)]) == 2
    err = capsys.readouterr().err.strip()
    assert err.startswith(f"error: {path}: ") and message in err, err
    assert len(err.splitlines()) == 1 and not out.exists()


def test_a_file_named_mat_that_is_not_matlab(tmp_path, capsys):
    path = tmp_path / "data.mat"
    path.write_text("t,command\n0,0\n")
    assert main(["import", str(path), "--kind", "mls", "-o", str(tmp_path / "x.h5")]) == 2
    assert capsys.readouterr().err.startswith(f"error: {path}: not a readable MATLAB file (")


@settings(max_examples=60, deadline=None, suppress_health_check=[HealthCheck.function_scoped_fixture])
@given(prefix=st.sampled_from([b"", b"MATLAB 5.0 MAT-file", b"\x89HDF\r\n\x1a\n"]), body=st.binary(max_size=400))
def test_arbitrary_bytes_named_mat_are_one_clear_error(tmp_path_factory, prefix, body):
    from coactbench.errors import InputError
    from coactbench.importer import import_csv
    from coactbench.rig import load_rig

    folder = tmp_path_factory.mktemp("fuzz-mat")
    path = folder / "data.mat"
    path.write_bytes(prefix + body)
    out = folder / "run.h5"
    with pytest.raises(InputError) as caught:
        import_csv(path, "mls", out, load_rig(), mapping={})
    assert "\n" not in str(caught.value) and str(caught.value).startswith(f"{path}: ")
    assert not out.exists()


# ---- streaming (issue 12, class 9) and a full disk (class 4) ------------------------------------


def _free_csv(path, rows: int, blank_every: int = 0) -> None:
    lines = ["t,link,force_z"]
    for k in range(rows):
        lines.append(f"{k * 0.001:.3f},{0.022 * (k // 10):.3f},0.3")
        if blank_every and k % blank_every == blank_every - 1:
            lines.append("")
    path.write_text("\n".join(lines) + "\n")


def test_the_import_reads_and_writes_in_blocks_of_chunk_rows(tmp_path, monkeypatch):
    import coactbench.importer as importer
    from coactbench.storage import RunWriter

    monkeypatch.setattr(importer, "CHUNK_ROWS", 1000)
    monkeypatch.setattr(importer, "READ_BLOCK_BYTES", 4096)  # lines and \r\n split between reads
    sizes: list[int] = []
    real = RunWriter.append_block

    def spy(self, t, *args, **kwargs):
        sizes.append(len(t))
        return real(self, t, *args, **kwargs)

    monkeypatch.setattr(RunWriter, "append_block", spy)
    csv_path = tmp_path / "free.csv"
    _free_csv(csv_path, 10_500)
    csv_path.write_bytes(csv_path.read_bytes().replace(b"\n", b"\r\n"))
    out = tmp_path / "free.h5"
    assert main(["import", str(csv_path), "--kind", "free_space", "-o", str(out)]) == 0
    assert sizes == [1000] * 10 + [500]
    run = read_run(out)
    np.testing.assert_allclose(run.samples["t"], np.arange(10_500) * 0.001, atol=1e-12)
    np.testing.assert_allclose(run.samples["link"], 0.022 * (np.arange(10_500) // 10), atol=1e-9)
    assert run.attrs["samples_sha256"] == run.computed_samples_sha256()


def _traced_peak_bytes(tmp_path, rows: int) -> tuple[int, int]:
    """The Python heap's peak (tracemalloc: every Python and numpy allocation, counted, not timed) of one import."""
    import tracemalloc

    from coactbench.importer import import_csv
    from coactbench.rig import load_rig

    rig = load_rig()
    csv_path = tmp_path / f"free-{rows}.csv"
    _free_csv(csv_path, rows)
    tracemalloc.start()
    try:
        import_csv(csv_path, "free_space", tmp_path / f"free-{rows}.h5", rig, mapping={})
        _, peak = tracemalloc.get_traced_memory()
    finally:
        tracemalloc.stop()
    return peak, csv_path.stat().st_size


def test_the_import_memory_grows_far_slower_than_the_file(tmp_path, monkeypatch):
    # read whole, every row cost some 300 bytes of Python objects (its cells as strings, its list, the
    # decoded text) on top of its 8-byte floats; streamed, only the time column grows with the file:
    # 8 bytes a row, and 8 more while its steps are checked. Both files are past the fixed cost of
    # one block of rows (CHUNK_ROWS rows as strings) and of one read (READ_BLOCK_BYTES), which the
    # smaller would not fill. Both are made smaller than shipped so that the files can be (20 000 and
    # 60 000 rows instead of 100 000 and 300 000: measured 4 bytes a row, 13 at the shipped sizes;
    # with the rows gathered whole 400, with the file read whole 110).
    import coactbench.importer as importer

    monkeypatch.setattr(importer, "CHUNK_ROWS", 2048)
    monkeypatch.setattr(importer, "READ_BLOCK_BYTES", 64 * 1024)
    _traced_peak_bytes(tmp_path, 100)  # the modules an import loads on first use, outside the comparison
    small_peak, _ = _traced_peak_bytes(tmp_path, 20_000)
    big_peak, _ = _traced_peak_bytes(tmp_path, 60_000)
    per_row = (big_peak - small_peak) / 40_000
    assert per_row < 24.0, (small_peak, big_peak, per_row)


def test_a_bad_cell_after_blank_rows_in_a_later_block_names_its_line(tmp_path, capsys, monkeypatch):
    import coactbench.importer as importer

    monkeypatch.setattr(importer, "CHUNK_ROWS", 100)
    csv_path = tmp_path / "free.csv"
    _free_csv(csv_path, 1000, blank_every=7)
    lines = csv_path.read_text().splitlines()
    target = next(i for i, line in enumerate(lines) if line.startswith("0.750,"))
    lines[target] = lines[target].replace(",0.3", ",x")
    lines.insert(900, lines[900].replace("0.3", "inf") if lines[900] else "0.9,1,inf")
    csv_path.write_text("\n".join(lines) + "\n")
    out = tmp_path / "free.h5"
    assert main(["import", str(csv_path), "--kind", "free_space", "-o", str(out)]) == 2
    err = capsys.readouterr().err.strip()
    # the first bad cell of the first column that has one, at its line (1-based; blank rows counted)
    assert err == f"error: {csv_path}:{target + 1}: force_z: is not a number ('x')", err
    assert not out.exists()


def test_a_file_that_changes_between_the_passes_is_refused_and_leaves_nothing(tmp_path, capsys, monkeypatch):
    import coactbench.importer as importer

    csv_path = tmp_path / "free.csv"
    _free_csv(csv_path, 3000)
    real = importer.read_csv

    def read_then_edit(*args, **kwargs):
        checked = real(*args, **kwargs)
        csv_path.write_text(csv_path.read_text().replace("0.3\n", "0.4\n"))
        return checked

    monkeypatch.setattr(importer, "read_csv", read_then_edit)
    out = tmp_path / "free.h5"
    assert main(["import", str(csv_path), "--kind", "free_space", "-o", str(out)]) == 2
    assert "the file changed while it was imported" in capsys.readouterr().err
    assert not out.exists() and sorted(p.name for p in tmp_path.iterdir()) == ["free.csv"]


@pytest.mark.parametrize("limit_bytes", [20_000, 300_000, 1_500_000])
def test_an_import_past_a_file_size_limit_is_one_line_exit_1_and_leaves_nothing(tmp_path, limit_bytes):
    """The disk fills during the import (a file-size limit: no mount needed, runs everywhere)."""
    import resource
    import signal
    import subprocess
    import sys

    def small_files_only():
        signal.signal(signal.SIGXFSZ, signal.SIG_IGN)
        resource.setrlimit(resource.RLIMIT_FSIZE, (limit_bytes, limit_bytes))

    csv_path = tmp_path / "free.csv"
    _free_csv(csv_path, 60_000)  # 1.3 MB of CSV, a 4 MB run file
    out = tmp_path / "free.h5"
    proc = subprocess.run(
        [sys.executable, "-m", "coactbench.cli", "import", str(csv_path), "--kind", "free_space", "-o", str(out)],
        preexec_fn=small_files_only,
        capture_output=True,
        text=True,
        timeout=300,
    )
    assert proc.returncode == 1, proc.stderr  # not a crash in HDF5's teardown (-11)
    assert proc.stderr.splitlines() == [
        f"error: {out}: cannot write the run file (File too large); nothing was written"
    ]
    assert sorted(p.name for p in tmp_path.iterdir()) == ["free.csv"]


# ---- times that cannot be a run's, data that cannot be the kind, names (issue 12, classes 4 and 10) --------------


def _canonical_csv(run, path) -> None:
    s = run.samples
    with path.open("w", encoding="utf-8") as f:
        f.write("t,command,constraint,link,force_x,force_y,force_z\n")
        for row in zip(s["t"], s["command"], s["constraint"], s["link"], *s["force"].T):
            f.write(",".join(f"{v:.9g}" for v in row) + "\n")


def _timed_csv(path, times, n: int = 200) -> None:
    """A step-like CSV whose time column is `times(k)` (text), k = 0..n-1."""
    with path.open("w", encoding="utf-8") as f:
        f.write("t,command,constraint\n")
        for k in range(n):
            f.write(f"{times(k)},{8.0 if k >= 50 else 0.0},{7.5 if k >= 57 else 0.0}\n")


@pytest.mark.parametrize(
    "times, message",
    [
        (lambda k: repr(k * 1e8), "{p}:3: t: the samples are 1e+08 s apart (1e-08 Hz); a run is sampled at 1 to 20000"),
        (lambda k: repr(k * 1e300), "{p}:3: t: the samples are 1e+300 s apart (1e-300 Hz)"),
        (lambda k: repr(k * 1e-300), "{p}:3: t: the samples are 1e-300 s apart (1e+300 Hz)"),
        (lambda k: repr(k * 2.0), "{p}:3: t: the samples are 2 s apart (0.5 Hz)"),
        (lambda k: repr(k * 1e-5), "{p}:3: t: the samples are 1e-05 s apart (100000 Hz)"),
        (
            lambda k: repr(k),
            "times.csv: the step example protocol does not fit data sampled at 1 Hz (hold_s: 0.3 s is not a whole number of command periods (1 s)",
        ),
        (lambda k: repr((k // 2) * 0.001), "{p}:3: t: time does not increase (0 s, then 0 s)"),
        (lambda k: repr(0.001 * k if k != 120 else 0.05), "{p}:122: t: time does not increase (0.119 s, then 0.05 s)"),
        (lambda k: repr(1.0 - 0.001 * k), "{p}:3: t: time does not increase (1 s, then 0.999 s)"),
        (lambda k: "nan" if k == 7 else repr(0.001 * k), "{p}:9: t: 'nan' is not a finite number"),
        (lambda k: "-inf" if k == 0 else repr(0.001 * k), "{p}:2: t: '-inf' is not a finite number"),
        (lambda k: "" if k == 30 else repr(0.001 * k), "{p}:32: t: is empty"),
    ],
    ids=[
        "1e8 s",
        "1e300 s",
        "1e-300 s",
        "2 s",
        "10 us",
        "1 s",
        "repeated",
        "back",
        "decreasing",
        "nan",
        "-inf",
        "blank",
    ],
)
def test_a_time_column_no_run_could_have_is_one_line_and_writes_nothing(tmp_path, capsys, times, message):
    path = tmp_path / "times.csv"
    _timed_csv(path, times)
    out = tmp_path / "times.h5"
    code = main(["import", str(path), "--kind", "step", "-o", str(out)])
    err = capsys.readouterr().err
    assert code == 2, err
    assert err.startswith(f"error: {message.format(p=path)}"), err
    assert len(err.splitlines()) == 1 and "internal error" not in err
    assert sorted(p.name for p in tmp_path.iterdir()) == ["times.csv"]


def test_a_time_step_out_of_range_in_a_mat_file_names_its_variable(tmp_path, capsys):
    from scipy import io

    path = tmp_path / "slow.mat"
    k = np.arange(100.0)
    io.savemat(path, {"t": k * 1e8, "command": (k >= 30) * 8.0, "constraint": (k >= 35) * 7.5})
    assert main(["import", str(path), "--kind", "step", "-o", str(tmp_path / "slow.h5")]) == 2
    assert capsys.readouterr().err.startswith(f"error: {path}: t[2]: the samples are 1e+08 s apart (1e-08 Hz)")


@pytest.mark.parametrize(
    "stem, name",
    [
        ("messung-größe", "messung-grosse"),
        ("Ölmessung Été", "olmessung-ete"),
        ("測定", "imported"),
        ("проба_1", "-----_1"),
        ("données (v2)", "donnees--v2-"),
        ("plain-ascii_1", "plain-ascii_1"),
        ("x" * 80, "x" * 64),
    ],
)
def test_a_data_file_of_any_name_imports_without_a_protocol(example_run, tmp_path, capsys, stem, name):
    path = tmp_path / f"{stem}.csv"
    _canonical_csv(read_run(example_run("step")), path)
    out = tmp_path / "named.h5"
    assert main(["import", str(path), "--kind", "step", "-o", str(out)]) == 0, capsys.readouterr().err
    run = read_run(out)
    assert run.attrs["name"] == name and run.attrs["source_file"] == path.name


def _analyse_as(tmp_path, capsys, csv_path, kind: str) -> tuple[int, str, str]:
    out = tmp_path / f"as-{kind}.h5"
    assert main(["import", str(csv_path), "--kind", kind, "-o", str(out)]) == 0
    capsys.readouterr()
    code = main(["analyze", str(out)])
    captured = capsys.readouterr()
    return code, captured.out, captured.err


def _assert_no_number_that_is_not_one(text: str) -> None:
    import re

    assert not re.search(r"\binf\b|\bnan\b|\d{20,}", text, re.IGNORECASE), text


def test_a_step_record_imported_as_mls_is_refused_with_its_reason(example_run, tmp_path, capsys):
    csv_path = tmp_path / "steps.csv"
    _canonical_csv(read_run(example_run("step")), csv_path)
    code, out, err = _analyse_as(tmp_path, capsys, csv_path, "mls")
    assert code == 2 and out == ""
    assert err.splitlines() == [
        f"error: {tmp_path / 'as-mls.h5'}: cannot analyse it: the command takes 6 levels (0, 0.5, 1, 2, 4, 8 deg); "
        "an MLS switches between two (+/- amplitude_deg, perhaps from a rest level): these data are not an MLS "
        "record (import them as the kind they are)"
    ]
    assert not (tmp_path / "as-mls.analysis.json").exists()


@pytest.mark.parametrize(
    "command, constraint, reason",
    [
        # one step, held to the end: nothing switches in the validation half (its fit was -inf %)
        (lambda k: 8.0 * (k >= 300), lambda k: 7.5 * (k >= 320), "the command is constant over the validation part"),
        (lambda k: 8.0 * (k >= 2000), lambda k: 7.5 * (k >= 2020), "the command is constant over the estimation part"),
        (lambda k: 8.0 * (k // 40 % 2), lambda k: 0.0, "the constraint does not move over the validation part"),
    ],
    ids=["held step", "late step", "no response"],
)
def test_records_that_cannot_be_an_mls_are_not_analysed(tmp_path, capsys, command, constraint, reason):
    csv_path = tmp_path / "record.csv"
    with csv_path.open("w") as f:
        f.write("t,command,constraint\n")
        for k in range(3000):
            f.write(f"{k / 1000:.3f},{command(k):g},{constraint(k):g}\n")
    code, out, err = _analyse_as(tmp_path, capsys, csv_path, "mls")
    assert code == 2 and len(err.splitlines()) == 1 and reason in err, err
    _assert_no_number_that_is_not_one(out + err)


def test_an_mls_record_with_a_rest_level_still_analyses(example_run, tmp_path, capsys):
    """Three levels (a rest, then +/- amplitude) are an MLS from another tool that records its settle as excitation."""
    run = read_run(example_run("mls"))
    csv_path = tmp_path / "mls.csv"
    _canonical_csv(run, csv_path)
    code, out, err = _analyse_as(tmp_path, capsys, csv_path, "mls")
    assert code == 0, err
    doc = json.loads((tmp_path / "as-mls.analysis.json").read_text())
    assert 50 < doc["results"]["fit_percent"]["value"] <= 100
    matrix = doc["results"]["parameter_correlation"]["value"]["matrix"]
    assert all(-1.0 <= c <= 1.0 for row in matrix for c in row)
    _assert_no_number_that_is_not_one(out + err)


# ---- a folder it cannot write to, a disk that is full (issue 12, class 4) ----------------------------------------
# a folder the user may not write to is their mistake (exit 2, "cannot create"); a disk that fills is the
# recorder's fault (exit 1, "cannot write", decision 0015); either way one line and no file


def test_an_import_into_a_read_only_folder_is_one_line_exit_2_and_leaves_nothing(tmp_path):
    from tests.commands.test_report_cmd import leftovers, one_error, run_unprivileged, shared_folder

    with shared_folder() as shared:
        csv_path = shared / "free.csv"
        _free_csv(csv_path, 3000)
        csv_path.chmod(0o644)
        folder = shared / "ro"
        folder.mkdir()
        folder.chmod(0o555)
        for k, out in enumerate((folder / "free.h5", folder / "sub" / "free.h5")):  # in it, in a folder to make
            warm = ["import", str(csv_path), "--kind", "free_space", "-o", str(tmp_path / f"warm{k}.h5")]
            proc = run_unprivileged(["import", str(csv_path), "--kind", "free_space", "-o", str(out)], warm)
            assert proc.returncode == 2 and proc.stdout == "", proc.stderr
            one_error(proc.stderr, f"{out}: cannot create the run file (Permission denied); nothing was written")
        assert leftovers(folder) == []


def test_an_import_on_a_read_only_file_system_is_one_line_exit_2(tmp_path):
    from tests.commands.test_report_cmd import CLI, cli_env, leftovers, one_error, read_only

    csv_path = tmp_path / "free.csv"
    _free_csv(csv_path, 3000)
    folder = tmp_path / "ro"
    folder.mkdir()
    with read_only(folder):
        out = folder / "free.h5"
        proc = subprocess.run(
            [*CLI, "import", str(csv_path), "--kind", "free_space", "-o", str(out)],
            capture_output=True,
            text=True,
            env=cli_env(),
        )
        assert proc.returncode == 2, proc.stderr
        one_error(proc.stderr, f"{out}: cannot create the run file (Read-only file system); nothing was written")
        assert leftovers(folder) == []


@pytest.mark.parametrize("leave", [0, 200_000, 1_000_000])
def test_an_import_on_a_disk_that_fills_is_one_line_exit_1_and_leaves_nothing(tmp_path, leave):
    """A real full file system: a small tmpfs with `leave` bytes free for a 4 MB run file."""
    from tests.commands.test_report_cmd import CLI, cli_env, fill, leftovers, one_error, small_tmpfs

    csv_path = tmp_path / "free.csv"
    _free_csv(csv_path, 60_000)
    with small_tmpfs(tmp_path / "small", "8m") as folder:
        fill(folder, leave=leave)
        out = folder / "free.h5"
        proc = subprocess.run(
            [*CLI, "import", str(csv_path), "--kind", "free_space", "-o", str(out)],
            capture_output=True,
            text=True,
            env=cli_env(),
            timeout=600,
        )
        assert proc.returncode == 1, proc.stderr  # not a crash in HDF5's teardown (-11)
        one_error(proc.stderr, f"{out}: cannot write the run file (No space left on device); nothing was written")
        assert leftovers(folder) == []
