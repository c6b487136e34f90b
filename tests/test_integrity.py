"""Samples are verified before they are analysed or reported (issue 12, class 5), and `analyze`
without arguments analyses every good run in runs/ and lists the bad ones (class 6).

The files are real run files of the example protocols, copied and edited in place with h5py as
somebody editing a run would; the analysis, the exit codes and the files written are checked.
"""

from __future__ import annotations

import shutil

import h5py
import numpy as np
import pytest

from coactbench.analyze import analyze_run, verify_samples
from coactbench.cli import main
from coactbench.errors import InputError
from coactbench.report import write_report
from coactbench.storage import analysis_path, read_run


def _copy(src, dst):
    shutil.copyfile(src, dst)
    return dst


def _edit(path, channel: str, change) -> None:
    with h5py.File(path, "r+") as f:
        data = f["samples"][channel][...]
        f["samples"][channel][...] = change(data)


def test_an_untouched_run_is_verified(example_run):
    run = read_run(example_run("step"), with_truth=False)
    assert verify_samples(run) is None
    assert not [w for w in analyze_run(run).warnings if "SHA-256" in w]


def test_nan_samples_are_never_analysed(example_run, tmp_path, capsys):
    path = _copy(example_run("free"), tmp_path / "nan.h5")

    def nan_200(link):
        link[1000:1200] = np.nan
        return link

    _edit(path, "link", nan_200)
    for allow in ([], ["--allow-modified"]):
        assert main(["analyze", str(path), *allow]) == 2
        message = capsys.readouterr().err
        assert "200 samples of link are not finite numbers (NaN or infinite)" in message and str(path) in message
    assert not analysis_path(path).exists()


def test_modified_samples_are_refused_unless_allowed_and_then_said(example_run, tmp_path, capsys):
    path = _copy(example_run("step"), tmp_path / "edited.h5")
    _edit(path, "constraint", lambda c: c + 0.022)  # one count everywhere: plausible, and not what was recorded
    with pytest.raises(InputError, match=r"its samples are not the ones recorded .* give --allow-modified"):
        verify_samples(read_run(path, with_truth=False))
    assert main(["analyze", str(path)]) == 2
    assert "--allow-modified" in capsys.readouterr().err
    assert not analysis_path(path).exists()
    assert main(["analyze", str(path), "--allow-modified"]) == 0
    doc_warnings = analyze_run(read_run(path, with_truth=False), allow_modified=True).warnings
    assert doc_warnings[0].startswith("its samples are not the ones recorded")
    # the report refuses it too, and with --allow-modified says it is not verified
    out = tmp_path / "report.html"
    with pytest.raises(InputError, match="not the ones recorded"):
        write_report([path], out)
    assert not out.exists()
    write_report([path], out, allow_modified=True)
    html = out.read_text()
    assert "not verified: its samples are not the ones recorded" in html


def test_the_report_says_the_samples_are_verified(example_run, tmp_path):
    path = _copy(example_run("step"), tmp_path / "step.h5")
    assert main(["analyze", str(path)]) == 0
    out = tmp_path / "report.html"
    write_report([path], out)
    assert "verified: the samples match the SHA-256 their writer recorded" in out.read_text()


def test_analyze_of_runs_analyses_every_good_run_and_lists_the_bad_ones(example_run, tmp_path, monkeypatch, capsys):
    runs = tmp_path / "runs"
    runs.mkdir()
    good = [_copy(example_run(n), runs / f"{n}.h5") for n in ("step", "wall")]
    (runs / "garbage.h5").write_bytes(b"not an HDF5 file at all" * 100)
    edited = _copy(example_run("step"), runs / "edited.h5")
    _edit(edited, "command", lambda c: c * 2.0)
    monkeypatch.chdir(tmp_path)
    assert main(["analyze"]) == 2
    err = capsys.readouterr().err
    assert all(analysis_path(p).exists() for p in good)  # the good ones were analysed, whatever came first
    assert not analysis_path(edited).exists()
    listed = [line for line in err.splitlines() if line.startswith("not analysed: ")]
    assert len(listed) == 2
    assert any("garbage.h5" in line for line in listed) and any("edited.h5" in line for line in listed)
    assert "2 run file(s) in runs/ could not be analysed" in err
    # a second pass has nothing new to analyse, and still names the bad ones
    assert main(["analyze"]) == 2


def test_analyze_of_an_empty_runs_folder_says_it_is_empty(tmp_path, monkeypatch, capsys):
    (tmp_path / "runs").mkdir()
    monkeypatch.chdir(tmp_path)
    assert main(["analyze"]) == 0
    assert capsys.readouterr().out.strip() == "nothing to analyse: runs/ holds no run files"
