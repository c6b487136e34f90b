"""calibrate: an analysis or a campaign record that cannot be written is one `error:` line naming the file and the
system's reason, exit 2, and no partial file; the run it was made from stays, and --resume picks up (issue 12,
class 4). The write fails for real: a file-size limit, or the campaign folder made read-only, just before it."""

from __future__ import annotations

import contextlib
import resource
import signal
from pathlib import Path

import pytest

import coactbench.calibration.run as calibration_run
from coactbench.cli import main
from tests.commands.test_report_cmd import read_only
from tests.conftest import REPO


def _campaign(tmp_path: Path) -> Path:
    path = tmp_path / "c.yaml"
    path.write_text(
        f"name: quick\nseed: 3\nprotocols:\n  - protocol: {REPO / 'protocols' / 'step.yaml'}\n    repeats: 2\n"
    )
    return path


@contextlib.contextmanager
def _file_size_limit(limit: int):
    soft, hard = resource.getrlimit(resource.RLIMIT_FSIZE)
    old = signal.signal(signal.SIGXFSZ, signal.SIG_IGN)  # a write past the limit fails (EFBIG) instead of killing
    resource.setrlimit(resource.RLIMIT_FSIZE, (limit, hard))
    try:
        yield
    finally:
        resource.setrlimit(resource.RLIMIT_FSIZE, (soft, hard))
        signal.signal(signal.SIGXFSZ, old)


def _failing_analysis_write(monkeypatch, fault: str) -> list[Path]:
    """The first analysis write of the campaign meets the fault; returns the targets it was asked to write."""
    real = calibration_run.write_json_atomic
    asked: list[Path] = []

    def write(path, data):
        if not str(path).endswith(".analysis.json"):
            return real(path, data)  # the campaign's record
        asked.append(Path(path))
        if len(asked) > 1:
            return real(path, data)
        if fault == "full":
            with _file_size_limit(16):
                return real(path, data)
        with read_only(Path(path).parent):
            return real(path, data)

    monkeypatch.setattr(calibration_run, "write_json_atomic", write)
    return asked


@pytest.mark.parametrize("fault, reason", [("full", "File too large"), ("read-only", "Read-only file system")])
def test_an_analysis_that_cannot_be_written_is_one_line_and_resume_finishes(
    tmp_path, monkeypatch, capsys, fault, reason
):
    out = tmp_path / "out"
    asked = _failing_analysis_write(monkeypatch, fault)
    assert main(["calibrate", str(_campaign(tmp_path)), "--out", str(out), "-q"]) == 2
    err = capsys.readouterr().err
    (folder,) = out.iterdir()
    target = asked[0]
    run = target.with_name(target.name.removesuffix(".analysis.json") + ".h5")
    lines = [line for line in err.strip().splitlines() if line.startswith("error")]  # after the campaign's header
    assert "Traceback" not in err and lines == [
        f"error: {target}: cannot write the analysis ({reason}); nothing was written for {run}; make room and "
        f"resume with `coactbench calibrate --resume {folder}`"
    ], err
    assert run.exists() and not target.exists()
    assert not [p for p in folder.rglob("*") if p.name.endswith(".tmp")]
    # with the room back, the campaign resumes and finishes
    assert main(["calibrate", "--resume", str(folder), "-q"]) == 0, capsys.readouterr().err
    assert len(list(folder.glob("*.analysis.json"))) == 2


def test_a_campaign_record_that_cannot_be_written_leaves_no_folder(tmp_path, monkeypatch, capsys):
    out = tmp_path / "out"
    real = calibration_run.write_json_atomic

    def write(path, data):
        with _file_size_limit(16):
            return real(path, data)

    monkeypatch.setattr(calibration_run, "write_json_atomic", write)
    assert main(["calibrate", str(_campaign(tmp_path)), "--out", str(out), "-q"]) == 2
    lines = capsys.readouterr().err.strip().splitlines()
    assert (
        len(lines) == 1
        and lines[0].startswith(f"error: {out}/")
        and lines[0].endswith("campaign.json: cannot write the campaign record (File too large); nothing was run")
    ), lines
    assert list(out.iterdir()) == []


def test_a_campaign_folder_that_cannot_be_made_is_one_line(tmp_path, capsys):
    out = tmp_path / "out"
    out.mkdir()
    with read_only(out):
        assert main(["calibrate", str(_campaign(tmp_path)), "--out", str(out), "-q"]) == 2
    lines = [line for line in capsys.readouterr().err.strip().splitlines() if line.startswith("error")]
    assert len(lines) == 1 and lines[0].startswith(f"error: {out}/"), lines
    assert lines[0].endswith(": cannot create the campaign folder (Read-only file system)")
