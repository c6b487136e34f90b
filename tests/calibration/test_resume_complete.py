"""`calibrate --resume` of a campaign that is already complete says so, shows its results and runs or writes
nothing (every file's bytes and mtime the same, no device opened); one missing its certificate, or whose
calibration.json was made from other samples, is finished again as before."""

from __future__ import annotations

import hashlib
import json
from pathlib import Path

import pytest

from coactbench.cli import main

REPO = Path(__file__).resolve().parents[2]


@pytest.fixture
def campaign_folder(tmp_path) -> Path:
    """A finished one-run step campaign (its runs, calibration.json, certificate.html)."""
    campaign = tmp_path / "c.yaml"
    campaign.write_text(
        f"name: quick\nseed: 3\nprotocols:\n  - protocol: {REPO / 'protocols' / 'step.yaml'}\n    repeats: 1\n",
        encoding="utf-8",
    )
    assert main(["calibrate", str(campaign), "--out", str(tmp_path / "out"), "-q"]) == 0
    (folder,) = (tmp_path / "out").iterdir()
    assert (folder / "calibration.json").is_file() and (folder / "certificate.html").is_file()
    return folder


def _snapshot(folder: Path) -> dict[str, tuple[int, int, str]]:
    """Every file under the folder: (size, mtime in ns, SHA-256)."""
    return {
        str(p.relative_to(folder)): (p.stat().st_size, p.stat().st_mtime_ns, hashlib.sha256(p.read_bytes()).hexdigest())
        for p in sorted(folder.rglob("*"))
        if p.is_file()
    }


def _no_devices(monkeypatch) -> None:
    def refuse(*args, **kwargs):
        raise AssertionError("a device was opened for a complete campaign")

    monkeypatch.setattr("coactbench.calibration.run.open_devices", refuse)


def test_resuming_a_complete_campaign_says_so_and_writes_nothing(campaign_folder, monkeypatch, capsys):
    before = _snapshot(campaign_folder)
    doc = json.loads((campaign_folder / "calibration.json").read_text(encoding="utf-8"))
    capsys.readouterr()
    _no_devices(monkeypatch)
    assert main(["calibrate", "--resume", str(campaign_folder)]) == 0
    captured = capsys.readouterr()
    assert f"campaign quick: already complete in {campaign_folder}" in captured.err
    assert f"(ended {doc['ended_utc']}); nothing was run or rewritten" in captured.err
    assert "runs in" not in captured.err  # not the start of a campaign's runs
    assert "calibration quick: PASS" in captured.out and "certificate.html" in captured.out
    assert _snapshot(campaign_folder) == before
    assert {p.name for p in campaign_folder.iterdir()} == {Path(k).parts[0] for k in before}
    # and again: still complete, still untouched
    assert main(["calibrate", "--resume", str(campaign_folder)]) == 0
    assert "already complete" in capsys.readouterr().err and _snapshot(campaign_folder) == before


def test_a_complete_campaign_that_failed_its_limit_still_exits_3_without_writing(campaign_folder, capsys):
    path = campaign_folder / "calibration.json"
    doc = json.loads(path.read_text(encoding="utf-8"))
    doc["decision"] = "fail"
    path.write_text(json.dumps(doc), encoding="utf-8")
    before = _snapshot(campaign_folder)
    capsys.readouterr()
    assert main(["calibrate", "--resume", str(campaign_folder)]) == 3
    err = capsys.readouterr().err
    assert "already complete" in err and "a result failed its limit" in err
    assert _snapshot(campaign_folder) == before


def test_a_campaign_short_of_its_certificate_is_finished_again(campaign_folder, monkeypatch, capsys):
    (campaign_folder / "certificate.html").unlink()
    runs = {k: v for k, v in _snapshot(campaign_folder).items() if k.endswith(".h5")}
    capsys.readouterr()
    _no_devices(monkeypatch)  # its runs are finished: only the evaluation is done again
    assert main(["calibrate", "--resume", str(campaign_folder)]) == 0
    assert "already complete" not in capsys.readouterr().err
    assert (campaign_folder / "certificate.html").is_file()
    assert {k: v for k, v in _snapshot(campaign_folder).items() if k.endswith(".h5")} == runs


def test_a_calibration_made_from_other_samples_is_not_complete(campaign_folder, capsys):
    path = campaign_folder / "calibration.json"
    doc = json.loads(path.read_text(encoding="utf-8"))
    doc["runs"][0]["samples_sha256"] = "0" * 64
    path.write_text(json.dumps(doc), encoding="utf-8")
    capsys.readouterr()
    assert main(["calibrate", "--resume", str(campaign_folder)]) == 0
    assert "already complete" not in capsys.readouterr().err
    rewritten = json.loads(path.read_text(encoding="utf-8"))
    assert rewritten["runs"][0]["samples_sha256"] != "0" * 64
