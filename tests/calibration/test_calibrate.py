"""`coactbench calibrate` end to end on the simulated rig: the shipped campaign, its certificate and
calibrated rig file, decisions that move with U, and a campaign interrupted and resumed."""

from __future__ import annotations

import json
import math
import os
import shutil
import signal
import subprocess
import sys
import time
from pathlib import Path

import pytest

from coactbench.calibration.evaluate import evaluate_campaign
from coactbench.calibration.run import load_state
from coactbench.cli import main
from coactbench.rig import load_rig
from tests.report._chromium import find_chromium, inspect_page

# on one xdist worker: the shipped campaign (15 runs) is run once, not once per worker (decision 0018)
pytestmark = pytest.mark.xdist_group("shipped_campaign")

REPO = Path(__file__).resolve().parents[2]
TRUE_DC_GAIN = 41386.0 / 43170.0  # the simulated USM's nominal plant (sim.plant)


@pytest.fixture(scope="module")
def shipped(tmp_path_factory):
    """The shipped campaign, run once: (folder, calibration.json, exit code)."""
    out = tmp_path_factory.mktemp("calibrations")
    code = main(["calibrate", str(REPO / "calibrations" / "paper-usm.yaml"), "--out", str(out), "--operator", "tester"])
    (folder,) = [p for p in out.iterdir() if p.is_dir()]
    return folder, json.loads((folder / "calibration.json").read_text(encoding="utf-8")), code


def test_show_of_a_campaigns_folder_gives_its_decision_and_its_files(shipped, tmp_path, capsys):
    folder, doc, _ = shipped
    capsys.readouterr()
    assert main(["show", str(folder)]) == 0
    first = capsys.readouterr().out.splitlines()[0]
    judged = sum(r["decision"] != "none" for r in doc["results"])
    assert first == (
        f"calibration paper-usm of {doc['rig']['rig_id']}: PASS ({len(doc['results']) - judged} no limit, "
        f"{judged} pass), operator tester, ended {doc['ended_utc']}; certificate {folder / 'certificate.html'}, "
        f"calibrated rig file {folder / 'rig.calibrated.yaml'}"
    )
    assert main(["show", str(folder), "--json"]) == 0
    told = json.loads(capsys.readouterr().out)["calibration"]
    assert told["finished"] and told["decision"] == "pass" and told["results"]["pass"] == judged
    assert main(["show", str(folder.parent)]) == 0  # the folder it is in (runs/) names it
    assert f"{folder}/: a calibration, PASS" in capsys.readouterr().out.splitlines()
    # a campaign stopped before its evaluation says how to finish it
    unfinished = tmp_path / "stopped"
    unfinished.mkdir()
    shutil.copy(folder / "campaign.json", unfinished / "campaign.json")
    assert main(["show", str(unfinished)]) == 0
    assert capsys.readouterr().out.splitlines()[0] == (
        f"an unfinished calibration campaign: `coactbench calibrate --resume {unfinished}` runs what is left "
        "and evaluates it"
    )


def _result(doc, protocol_kind: str, name: str) -> dict:
    return next(r for r in doc["results"] if r["kind"] == protocol_kind and r["name"] == name)


def test_the_shipped_campaign_writes_its_folder_and_judges_every_result(shipped):
    folder, doc, code = shipped
    assert code == 0 and doc["decision"] == "pass"
    assert len(doc["runs"]) == 15 and all(r["status"] == "complete" for r in doc["runs"])
    assert {p.name for p in folder.iterdir()} >= {
        "calibration.json",
        "certificate.html",
        "rig.calibrated.yaml",
        "campaign.json",
        "01-step-response-r1.h5",
    }
    for r in doc["results"]:
        assert r["n"] == 3 and all(key in r for key in ("mean", "u_c", "U", "k", "decision")), r["name"]
        assert r["decision"] in ("pass", "fail", "none") and math.isfinite(r["U"])
    judged = [r for r in doc["results"] if r["decision"] != "none"]
    assert len(judged) == 10 and all(r["decision"] == "pass" for r in judged)


def test_the_dc_gains_uncertainty_covers_the_simulators_true_gain(shipped):
    _, doc, _ = shipped
    dc = _result(doc, "mls", "dc_gain")
    assert dc["U"] > 0 and dc["sd"] > 0  # the repeats differ: the rig's scatter is seeded per run
    assert dc["mean"] - dc["U"] <= TRUE_DC_GAIN <= dc["mean"] + dc["U"]
    assert {b["component"] for b in dc["budget"]} == {"repeatability (Type A)", "fit interval (identification)"}


def test_the_stiffness_bounds_budget_holds_the_encoder_resolution(shipped):
    _, doc, _ = shipped
    k = _result(doc, "virtual_wall", "stiffness_resolution_bound_n_per_mm")
    lines = {b["component"]: b for b in k["budget"]}
    count_mm = math.radians(0.022) * 160.0
    resolution = lines["encoder resolution"]
    assert resolution["distribution"] == "rectangular" and resolution["value"] == pytest.approx(count_mm / 2)
    assert resolution["sensitivity"] == pytest.approx(-k["mean"] / count_mm)
    assert "force sensor accuracy" in lines and "force zero drift" in lines


def test_the_calibrated_rig_file_carries_the_campaigns_model(shipped, capsys):
    folder, doc, _ = shipped
    path = folder / "rig.calibrated.yaml"
    rig = load_rig(path)
    tf = rig.config.usm.transfer_function
    assert tf.dc_gain == pytest.approx(_result(doc, "mls", "dc_gain")["mean"], rel=1e-12)
    assert tf.provenance is not None and len(tf.provenance.runs) == 3
    assert tf.provenance.expanded_uncertainty["dc_gain"] == pytest.approx(_result(doc, "mls", "dc_gain")["U"])
    assert rig.config.calibration.by == "tester"
    assert rig.config.calibration.force_tare_n == pytest.approx(tuple(doc["force_zero_n"]), abs=1e-6)
    # every other line as it was
    original = load_rig().text.splitlines()
    changed = [(a, b) for a, b in zip(original, path.read_text(encoding="utf-8").splitlines()) if a != b]
    assert len(changed) == 4 and "transfer_function" in changed[0][1]
    capsys.readouterr()
    assert main(["model", "clearance", "--rig", str(path), "--json"]) == 0
    model = json.loads(capsys.readouterr().out)
    builtin_code = main(["model", "clearance", "--json"])
    builtin = json.loads(capsys.readouterr().out)
    assert builtin_code == 0 and model != builtin and json.dumps(tf.num)[1:-1].split(",")[0] in json.dumps(model)


def test_a_guarded_decision_fails_when_the_limit_moves_inside_u(shipped):
    folder, doc, _ = shipped
    dc = _result(doc, "mls", "dc_gain")
    state = load_state(folder)
    entry = next(i for i, p in enumerate(state.campaign.protocols) if p.kind.name == "mls")
    limits = dict(state.campaign.model.protocols[entry].limits)

    def decided(limit) -> str:
        limits["dc_gain"] = limit
        entries = list(state.campaign.model.protocols)
        entries[entry] = entries[entry].model_copy(update={"limits": limits})
        campaign = state.campaign.__class__(
            state.campaign.model.model_copy(update={"protocols": entries}),
            state.campaign.source,
            state.campaign.text,
            state.campaign.protocols,
        )
        moved = state.__class__(**{**vars(state), "campaign": campaign})
        return next(
            r for r in evaluate_campaign(moved).results if r.kind == "mls" and r.uncertainty.name == "dc_gain"
        ).decision.outcome

    inside = limits["dc_gain"].model_copy(update={"max": dc["mean"] + dc["U"] / 2})
    assert decided(inside) == "fail"
    assert decided(inside.model_copy(update={"rule": "simple"})) == "pass"


@pytest.mark.skipif(find_chromium() is None, reason="Chromium is not installed (.ci/run installs it)")
def test_the_certificate_renders_without_errors(shipped):
    folder, doc, _ = shipped
    seen = inspect_page(folder / "certificate.html", evaluate="document.body.innerText")
    assert seen["exceptions"] == [] and seen["requests"] == []
    assert [c for c in seen["console"] if c["level"] in ("error", "warning")] == []
    text = seen["value"]
    for needed in (
        "Calibration certificate",
        "paper-usm-prototype",
        "dc_gain",
        "guarded acceptance",
        "encoder resolution",
        doc["runs"][0]["samples_sha256"],
        "tester",
    ):
        assert needed in text, needed


RESUMABLE = """name: resumable
seed: 7
protocols:
  - protocol: {protocols}/step.yaml
    repeats: 2
    limits: {{delay_s: {{max: 0.010}}}}
  - protocol: {long_free}
    repeats: 1
  - protocol: {protocols}/mls.yaml
    repeats: 1
    limits: {{dc_gain: {{min: 0.9, max: 1.0}}}}
"""


def _calibrate(*args: str, cwd: Path) -> subprocess.Popen:
    return subprocess.Popen(
        [sys.executable, "-m", "coactbench.cli", "calibrate", *args],
        cwd=cwd,
        stdout=subprocess.PIPE,
        stderr=subprocess.PIPE,
        text=True,
    )


def test_a_campaign_interrupted_in_its_third_run_resumes_to_the_same_calibration(tmp_path):
    free = tmp_path / "free-long.yaml"
    # long enough in simulated time that the Ctrl-C, 0.1 s after its file appears, lands while it runs
    # (1 s at 60x real time, 0.3 s at 200x)
    free.write_text(
        (REPO / "protocols" / "free.yaml")
        .read_text(encoding="utf-8")
        .replace("duration_s: 30", "duration_s: 60")
        .replace("name: free-motion", "name: free-long")
    )
    campaign = tmp_path / "c.yaml"
    campaign.write_text(RESUMABLE.format(protocols=REPO / "protocols", long_free=free), encoding="utf-8")
    whole = _calibrate(str(campaign), "--out", str(tmp_path / "whole"), cwd=tmp_path)
    assert whole.wait(timeout=600) == 0, whole.stderr.read()

    cut = _calibrate(str(campaign), "--out", str(tmp_path / "cut"), cwd=tmp_path)
    deadline = time.monotonic() + 300
    third = None
    while third is None and time.monotonic() < deadline and cut.poll() is None:
        found = list((tmp_path / "cut").glob("*/02-free-long-r1.h5"))
        third = found[0] if found else None
        time.sleep(0.05)
    assert third is not None, "the third run never started"
    time.sleep(0.1)
    cut.send_signal(signal.SIGINT)
    assert cut.wait(timeout=120) == 130
    err = cut.stderr.read()
    folder = third.parent
    assert f"--resume {folder}" in err and not (folder / "calibration.json").exists()
    resumed = _calibrate("--resume", str(folder), cwd=tmp_path)
    assert resumed.wait(timeout=600) == 0, resumed.stderr.read()
    assert list((folder / "unfinished").glob("02-free-long-r1.*.h5"))  # the interrupted run is kept, set aside

    def comparable(doc: dict) -> dict:
        return {
            "results": doc["results"],
            "decision": doc["decision"],
            "identified_model": {k: v for k, v in doc["identified_model"].items() if k != "runs"},
            "samples": [(r["file"], r["seed"], r["samples_sha256"]) for r in doc["runs"]],
        }

    (whole_folder,) = (tmp_path / "whole").iterdir()
    a = json.loads((whole_folder / "calibration.json").read_text(encoding="utf-8"))
    b = json.loads((folder / "calibration.json").read_text(encoding="utf-8"))
    assert comparable(a) == comparable(b)
    assert os.path.getsize(folder / "certificate.html") > 0


def test_an_overdue_instrument_stops_a_campaign_unless_allowed_and_a_run_warns(tmp_path, capsys):
    rig = tmp_path / "rig.yaml"
    rig.write_text(
        load_rig().text.replace(
            "force_sensor: {serial: SIM-0002, certificate: null, calibration_due: null}",
            "force_sensor: {serial: SIM-0002, certificate: C-17, calibration_due: 2020-01-31}",
        ),
        encoding="utf-8",
    )
    campaign = tmp_path / "c.yaml"
    campaign.write_text(f"name: quick\nprotocols:\n  - protocol: {REPO / 'protocols' / 'step.yaml'}\n    repeats: 1\n")
    out = tmp_path / "out"
    assert main(["calibrate", str(campaign), "--rig", str(rig), "--out", str(out)]) == 2
    err = capsys.readouterr().err
    assert "force_sensor (serial SIM-0002, due 2020-01-31)" in err and "--allow-overdue" in err
    assert not out.exists()  # refused before anything was created
    assert main(["calibrate", str(campaign), "--rig", str(rig), "--out", str(out), "--allow-overdue"]) == 0
    (folder,) = out.iterdir()
    doc = json.loads((folder / "calibration.json").read_text(encoding="utf-8"))
    assert doc["allow_overdue"] and doc["overdue"] == ["force_sensor (serial SIM-0002, due 2020-01-31)"]
    assert "were allowed (--allow-overdue)" in (folder / "certificate.html").read_text(encoding="utf-8")
    capsys.readouterr()
    assert (
        main(["run", str(REPO / "protocols" / "step.yaml"), "--rig", str(rig), "-o", str(tmp_path / "r.h5"), "-q"]) == 0
    )
    assert "force_sensor (serial SIM-0002, due 2020-01-31) is past its calibration due date" in capsys.readouterr().err


def test_a_bad_device_is_refused_before_the_folder_is_made(tmp_path, capsys):
    out = tmp_path / "out"
    assert (
        main(["calibrate", str(REPO / "calibrations" / "paper-usm.yaml"), "--device", "simm", "--out", str(out)]) == 2
    )
    said = " ".join(capsys.readouterr().err.replace("│", " ").split())  # typer's usage box, unwrapped
    assert "'simm' is not one of 'sim', 'serial'" in said and not out.exists()
