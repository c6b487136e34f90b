"""`coactbench report` as a user meets it: which runs, where the file goes, exit codes, one-line errors."""

from __future__ import annotations

import json
import shutil
from pathlib import Path

import pytest

from coactbench.cli import main
from coactbench.storage import analysis_path
from tests.conftest import PROTOCOLS


@pytest.fixture()
def step_copy(tmp_path, example_run) -> Path:
    """A fresh copy of the step example run in <tmp>/runs/, not analysed."""
    folder = tmp_path / "runs"
    folder.mkdir()
    target = folder / "step.h5"
    shutil.copyfile(example_run("step"), target)
    return target


def _error_line(err: str) -> str:
    lines = [line for line in err.strip().splitlines() if line.strip()]
    assert len(lines) == 1 and lines[0].startswith("error: ") and "Traceback" not in err, err
    return lines[0]


def test_run_without_analysis_is_refused_with_one_line(step_copy, tmp_path, capsys):
    out = tmp_path / "r.html"
    assert main(["report", str(step_copy), "-o", str(out)]) == 2
    line = _error_line(capsys.readouterr().err)
    assert str(step_copy) in line and "coactbench analyze" in line and "first" in line
    assert not out.exists()


def test_stale_analysis_is_refused(step_copy, tmp_path, capsys):
    assert main(["analyze", str(step_copy)]) in (0, 3)
    doc = json.loads(analysis_path(step_copy).read_text())
    doc["samples_sha256"] = "0" * 64
    analysis_path(step_copy).write_text(json.dumps(doc))
    capsys.readouterr()
    assert main(["report", str(step_copy), "-o", str(tmp_path / "r.html")]) == 2
    line = _error_line(capsys.readouterr().err)
    assert "other samples" in line and "coactbench analyze" in line


def test_broken_analysis_file_is_an_input_error(step_copy, tmp_path, capsys):
    analysis_path(step_copy).write_text("{not json")
    assert main(["report", str(step_copy), "-o", str(tmp_path / "r.html")]) == 2
    assert "not a readable analysis file" in _error_line(capsys.readouterr().err)


def test_no_argument_reports_every_analyzed_run_in_runs(step_copy, example_run, tmp_path, monkeypatch, capsys):
    monkeypatch.chdir(tmp_path)
    assert main(["analyze", str(step_copy)]) in (0, 3)
    other = tmp_path / "runs" / "wall.h5"
    shutil.copyfile(example_run("wall"), other)  # not analysed: left out, with a note
    capsys.readouterr()
    assert main(["report"]) == 0
    captured = capsys.readouterr()
    report = tmp_path / "runs" / "report.html"
    assert report.exists() and "wrote runs/report.html" in captured.out
    assert "wall.h5 left out" in captured.err and "coactbench analyze" in captured.err
    page = report.read_text(encoding="utf-8")
    assert "step-response" in page and "wall-10deg" not in page


def test_no_argument_and_nothing_analyzed(step_copy, tmp_path, monkeypatch, capsys):
    monkeypatch.chdir(tmp_path)
    assert main(["report"]) == 2
    assert "coactbench analyze" in _error_line(capsys.readouterr().err)


def test_no_runs_folder(tmp_path, monkeypatch, capsys):
    monkeypatch.chdir(tmp_path)
    assert main(["report"]) == 2
    assert "no such folder" in _error_line(capsys.readouterr().err)


def test_default_output_with_runs_given_is_report_html_here(step_copy, tmp_path, monkeypatch, capsys):
    monkeypatch.chdir(tmp_path)
    main(["analyze", str(step_copy)])
    assert main(["report", "runs/step.h5"]) == 0
    assert (tmp_path / "report.html").exists()


def test_output_into_a_missing_folder(step_copy, tmp_path, capsys):
    main(["analyze", str(step_copy)])
    capsys.readouterr()
    assert main(["report", str(step_copy), "-o", str(tmp_path / "nowhere" / "r.html")]) == 2
    assert "does not exist" in _error_line(capsys.readouterr().err)


def test_a_failed_verdict_exits_3_after_writing_the_report(tmp_path, capsys):
    text = (PROTOCOLS / "step.yaml").read_text(encoding="utf-8")
    text = text.replace("delay_s: {max: 0.010}", "delay_s: {max: 0.001}")
    assert "delay_s: {max: 0.001}" in text
    protocol = tmp_path / "strict-step.yaml"
    protocol.write_text(text, encoding="utf-8")
    run = tmp_path / "strict.h5"
    assert main(["run", str(protocol), "-o", str(run), "-q"]) == 0
    assert main(["analyze", str(run)]) == 3
    capsys.readouterr()
    out = tmp_path / "strict.html"
    assert main(["report", str(run), "-o", str(out)]) == 3
    captured = capsys.readouterr()
    assert out.exists() and "wrote" in captured.out
    assert "a limit failed" in _error_line(captured.err) and str(out) in captured.err
    page = out.read_text(encoding="utf-8")
    assert '<span class="outcome fail">FAIL</span>' in page and "At least one result failed its limit." in page


def test_an_output_that_is_a_folder_is_a_one_line_error(step_copy, tmp_path, capsys):
    assert main(["analyze", str(step_copy)]) == 0
    capsys.readouterr()
    folder = tmp_path / "out"
    folder.mkdir()
    assert main(["report", str(step_copy), "-o", str(folder)]) == 2
    line = _error_line(capsys.readouterr().err)
    assert line == f"error: {folder}: is a folder; give the report's file name, e.g. {folder / 'report.html'}"
    assert list(folder.iterdir()) == []  # nothing written, no temporary file left
    assert not list(tmp_path.glob(".out.*"))
