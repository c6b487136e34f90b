"""`history dc_gain` over real simulated calibrations of the built-in rig: six at its nominal gain, then six whose
`sim.plant` gain drops 0.5 % per calibration (about 2 sigma of the calibrations' own scatter). The drift is
flagged with the 3-sigma rule on a drifting point (what the many-seed chart test says fires first), the
baseline is not flagged, the campaign's acceptance limits are on the chart; `compare` of two calibrations."""

from __future__ import annotations

import itertools
import json
from pathlib import Path

import pytest
import yaml

from coactbench.cli import main
from tests.conftest import PROTOCOLS

N_BASE, N_DRIFT, DRIFT_PER_CALIBRATION = 6, 6, 0.005
# the twelve calibrations (the module's fixture, ~12 s) are made once: both tests on one xdist worker
pytestmark = pytest.mark.xdist_group("history_drift")


def _rig_file(folder: Path, scale: float) -> Path:
    from coactbench.rig import load_rig

    data = yaml.safe_load(load_rig().text)
    data["sim"]["plant"]["num"] = [v * scale for v in data["sim"]["plant"]["num"]]
    path = folder / f"rig-{scale:.4f}.yaml"
    path.write_text(yaml.safe_dump(data, sort_keys=False))
    return path


@pytest.fixture(scope="module")
def calibrations(tmp_path_factory) -> Path:
    """Twelve one-run MLS campaigns (a shorter MLS: 5 periods), each with its own seed; the runs folder."""
    root = tmp_path_factory.mktemp("drift")
    protocol = yaml.safe_load((PROTOCOLS / "mls.yaml").read_text())
    protocol["periods"] = 5
    (root / "mls-short.yaml").write_text(yaml.safe_dump(protocol, sort_keys=False))
    runs = root / "runs"
    for j in range(N_BASE + N_DRIFT):
        scale = 1.0 - DRIFT_PER_CALIBRATION * max(0, j - N_BASE + 1)
        campaign = {
            "name": f"drift-{j:02d}",
            "decision_rule": "guarded",
            "seed": 500 + 7 * j,
            "protocols": [
                {
                    "protocol": str(root / "mls-short.yaml"),
                    "repeats": 1,
                    "limits": {"dc_gain": {"min": 0.93, "max": 0.99}},
                }
            ],
        }
        path = root / f"campaign-{j:02d}.yaml"
        path.write_text(yaml.safe_dump(campaign, sort_keys=False))
        code = main(["calibrate", str(path), "--rig", str(_rig_file(root, scale)), "--out", str(runs), "-q"])
        assert code in (0, 3)  # a drifted rig may fail its limit
    return runs


def test_history_flags_the_drift_with_the_3_sigma_rule(calibrations, tmp_path, capsys):
    db = str(tmp_path / "catalog.sqlite")
    assert main(["catalog", "index", str(calibrations), "--db", db]) == 0
    chart = tmp_path / "dc_gain.html"
    capsys.readouterr()
    args = ["history", "dc_gain", "--baseline", str(N_BASE), "--db", db, "-o", str(chart), "--json"]
    assert main([*args, "--fail-on-drift"]) == 3
    captured = capsys.readouterr()
    doc = json.loads(captured.out)
    assert doc["source"] == "calibration" and len(doc["points"]) == N_BASE + N_DRIFT
    assert doc["acceptance"] == {"min": 0.93, "max": 0.99}
    fired = [s for s in doc["signals"] if s["rule"]]
    assert fired and all(s["point"] > N_BASE for s in fired)  # nothing in the stable baseline
    first = min(fired, key=lambda s: (s["point"], s["rule"]))
    assert first["rule"] == 1 and first["point"] <= N_BASE + 2
    assert f"rule 1 (one point beyond 3 sigma) fires on point {first['point']}" in captured.err
    html = chart.read_text()
    assert "<svg" in html and "acceptance min" in html and "baseline (points 1-6)" in html
    # without --fail-on-drift a signal is a warning only
    assert main(["history", "dc_gain", "--baseline", str(N_BASE), "--db", db, "-o", str(chart)]) == 0


def test_the_chart_numbers_are_the_catalog_values_by_hand(calibrations, tmp_path, capsys):
    db = str(tmp_path / "catalog.sqlite")
    assert main(["catalog", "index", str(calibrations), "--db", db]) == 0
    capsys.readouterr()
    assert main(["history", "dc_gain", "--baseline", "6", "--db", db, "-o", str(tmp_path / "h.html"), "--json"]) == 0
    doc = json.loads(capsys.readouterr().out)
    means = []
    for folder in sorted(calibrations.iterdir()):
        cal = json.loads((folder / "calibration.json").read_text())
        means.append(next(r["mean"] for r in cal["results"] if r["name"] == "dc_gain"))
    assert [float(p["value"]) for p in doc["points"]] == pytest.approx(means, rel=1e-5)
    base = means[:6]
    mr = [abs(b - a) for a, b in itertools.pairwise(base)]
    assert doc["centre"] == pytest.approx(sum(base) / 6)
    assert doc["sigma"] == pytest.approx(sum(mr) / 5 / 1.128)


def test_compare_two_calibrations_flags_the_drifted_gain(calibrations, tmp_path, capsys):
    folders = sorted(calibrations.iterdir())
    first, last = folders[0], folders[-1]
    out = tmp_path / "cmp.html"
    capsys.readouterr()
    assert main(["compare", str(first), str(last), "-o", str(out), "--json"]) == 0
    captured = capsys.readouterr()
    doc = json.loads(captured.out)
    row = next(r for r in doc["results"] if r["name"] == "dc_gain")
    reference, b = row["cells"]
    assert reference["difference"] is None and reference["en"] is None
    # E_n by hand from the two calibration files
    ca = next(r for r in json.loads((first / "calibration.json").read_text())["results"] if r["name"] == "dc_gain")
    cb = next(r for r in json.loads((last / "calibration.json").read_text())["results"] if r["name"] == "dc_gain")
    en = abs(ca["mean"] - cb["mean"]) / (ca["U"] ** 2 + cb["U"] ** 2) ** 0.5
    assert b["en"] == pytest.approx(en) and b["difference"] == pytest.approx(cb["mean"] - ca["mean"])
    assert b["significant"] == (en > 1)
    assert ("dc_gain" in captured.err) == (en > 1)
    assert "<svg" in out.read_text()
