"""The mls kind's model validation (decision 0011): the residual tests and the candidate
structures as results, the warning when the residuals are not white, the limit a protocol can
put on them, and the report's residual figure and candidate table.

The records are the paper's T(s) simulated by independent code (tests/analysis/test_validation),
wrapped as a run: 200 samples at rest (the settle), then the excitation (mode 2)."""

from __future__ import annotations

import functools
from types import SimpleNamespace

import numpy as np
import pytest
import yaml

from coactbench import kinds
from coactbench.analyze import analyze_run, judge
from coactbench.protocol import protocol_from_text
from coactbench.report.plotting import FigureContext
from coactbench.rig import load_rig
from coactbench.storage import MODE_EXCITATION, MODE_FREE, read_run
from tests.analysis.test_validation import DEAD_BAND_DEG, NOISE_DEG, plant_output
from tests.conftest import PROTOCOLS

SETTLE = 200


def _protocol(paper_rig, extra: str = "", model: str = "{poles: 2, zeros: 1, delay: true}"):
    text = (PROTOCOLS / "mls.yaml").read_text().replace("{poles: 2, zeros: 1, delay: true}", model)
    return protocol_from_text(text + extra, paper_rig.config)


def _run(dead_band_deg: float, seed: int = 5) -> SimpleNamespace:
    u, y = plant_output(dead_band_deg)
    noise = NOISE_DEG * np.random.default_rng(seed).standard_normal(SETTLE + y.size)
    command = np.concatenate((np.zeros(SETTLE), u))
    mode = np.concatenate((np.full(SETTLE, MODE_FREE), np.full(u.size, MODE_EXCITATION)))
    samples = {
        "t": np.arange(command.size) * 1e-3,
        "command": command,
        "constraint": np.concatenate((np.zeros(SETTLE), y)) + noise,
        "mode": mode,
    }
    return SimpleNamespace(samples=samples, attrs={"sample_hz": 1000.0}, path="synthetic.h5")


@functools.cache
def _analysed(dead_band_deg: float, model: str = "{poles: 2, zeros: 1, delay: true}"):
    from coactbench.rig import load_rig

    loaded = _protocol(load_rig("paper-usm-linear"), model=model)
    run = _run(dead_band_deg)
    return run, loaded.kind.analyze(run, loaded.model, None)


def test_the_example_run_on_the_linear_rig_passes_the_residual_test(example_run):
    analysis = analyze_run(read_run(example_run("mls")))
    r = analysis.results
    worst = r["residual_worst_lag"].value
    assert r["residual_test"].value <= 1.0 and worst["passed"] is True, worst
    assert not [w for w in analysis.warnings if "residual tests" in w]
    # the residual is the ideal quantiser's rounding: the note says the model's error is below it
    assert worst["rounding_share"] > 0.9
    assert any("the model's error is below what this encoder can show" in n for n in analysis.notes)
    n = r["estimation_samples"].value  # the validation part is the other half of 6000
    assert worst["samples"] == 6000 - n and worst["lags_tested"] == 76
    auto, cross = r["residual_autocorrelation"].value, r["residual_cross_correlation"].value
    assert len(auto["lag"]) == 25 and len(cross["lag"]) == 51
    assert auto["bound_per_lag"] == pytest.approx(2.5758 / np.sqrt(6000 - n), rel=1e-4)


def test_the_example_runs_residuals_fail_only_by_the_quantiser(example_run):
    """The linear rig's residual is its pure quantiser's rounding, constant over each held part: taken
    as unrounded data it fails; with the encoder's count allowed for, or read through a dithered
    quantiser (0.5 count of jitter before rounding, as paper-usm's encoder), it passes."""
    run = read_run(example_run("mls"))
    count = 0.022
    recorded = run.samples["constraint"].copy()
    np.testing.assert_allclose(recorded, np.round(run.truth["constraint"] / count) * count, atol=1e-9)
    loaded = protocol_from_text(run.protocol_yaml, load_rig("paper-usm-linear").config)
    unrounded = loaded.kind.analyze(run, loaded.model, None).results  # no rig: no count allowed for
    assert unrounded["residual_test"].value > 2.0  # the pure quantiser's residual holds over each shift
    assert unrounded["residual_worst_lag"].value["correlation"] == "autocorrelation"
    jitter = 0.5 * count * np.random.default_rng(0).standard_normal(recorded.size)
    run.samples["constraint"] = np.round((run.truth["constraint"] + jitter) / count) * count
    try:
        dithered = loaded.kind.analyze(run, loaded.model, None).results
    finally:
        run.samples["constraint"] = recorded
    assert dithered["residual_test"].value <= 1.0, dithered["residual_worst_lag"].value
    assert dithered["selected_structure"].value == "2/1"


def test_white_residuals_pass_with_a_note_and_no_warning():
    _, analysis = _analysed(0.0)
    r = analysis.results
    assert r["residual_test"].value <= 1.0
    assert not [w for w in analysis.warnings if "residual tests" in w]
    assert any(n.startswith("the residual tests pass at 99 % as a whole") for n in analysis.notes)
    assert r["selected_structure"].value == "2/1"
    assert not [n for n in analysis.notes if "BIC selects" in n]
    rows = r["candidate_structures"].value["rows"]
    assert [row["structure"] for row in rows] == ["1/0", "2/0", "2/1", "3/1", "3/2"]
    assert [row["structure"] for row in rows if row["selected"] and row["protocol_model"]] == ["2/1"]


def test_a_dead_band_fails_with_a_warning_that_names_the_test_and_widens_nothing():
    _, analysis = _analysed(DEAD_BAND_DEG)
    r = analysis.results
    worst = r["residual_worst_lag"].value
    assert r["residual_test"].value > 1.0 and worst["passed"] is False
    assert r["residual_test"].value == pytest.approx(abs(worst["value"]) / worst["bound"])
    assert r["residual_autocorr_worst"].value == pytest.approx(abs(worst["value"]))
    (warning,) = [w for w in analysis.warnings if "residual tests" in w]
    assert "not adequate" in warning and "assume white residuals" in warning and "widens" in warning
    assert f"{worst['correlation']} at lag {worst['lag']:+d}: {worst['value']:+.4f}" in warning
    assert f"±{worst['bound']:.4f}" in warning
    # the intervals are the Jacobian's, as without the test: nothing is widened in secret
    _, white = _analysed(0.0)
    for name in ("dc_gain", "natural_frequency_hz"):
        lo, hi = r[name].ci95
        lo_w, hi_w = white.results[name].ci95
        assert (hi - lo) / (hi_w - lo_w) < 20  # the residual is larger, so the interval is; no factor is applied


def test_a_protocol_can_limit_the_residual_test(paper_rig):
    loaded = _protocol(paper_rig, "  residual_test: {max: 1}\n")
    assert "residual_test" in loaded.model.limits
    assert judge(_analysed(DEAD_BAND_DEG)[1].results, loaded.model.limits)["residual_test"].outcome == "fail"
    assert judge(_analysed(0.0)[1].results, loaded.model.limits)["residual_test"].outcome == "pass"
    assert {"residual_test", "residual_autocorr_worst", "residual_crosscorr_worst"} <= set(loaded.kind.limitable)
    assert "selected_structure" not in loaded.kind.limitable


def test_a_selection_that_disagrees_with_the_protocol_is_a_note_and_the_protocols_model_is_reported():
    _, analysis = _analysed(0.0, "{poles: 1, zeros: 0, delay: true}")
    r = analysis.results
    assert len(r["model"].value["den"]) == 2  # the protocol's 1/0 is the model reported
    assert r["selected_structure"].value == "2/1"
    assert any(
        "BIC selects 2/1" in n and "protocol's model 1/0 is the one reported and used" in n for n in analysis.notes
    )
    # a first-order model cannot be white here
    assert r["residual_test"].value > 1.0


def test_the_report_draws_the_residual_correlations_and_tabulates_the_candidates():
    run, analysis = _analysed(DEAD_BAND_DEG)
    results = {name: result.as_json() for name, result in analysis.results.items()}
    protocol = yaml.safe_load((PROTOCOLS / "mls.yaml").read_text())
    ctx = FigureContext(run=run, results=results, rig={}, protocol=protocol)  # type: ignore[arg-type]
    kind = kinds.get("mls")
    figures = {f.figure_id: f for f in kind.figures(ctx, "m")}
    residuals = figures["m-residuals"]
    assert "fail at 99 % as a whole" in residuals.svg and "±2.576/√N" in residuals.caption
    (table,) = [t for t in kind.tables(results) if t.title.startswith("Candidate structures")]
    assert [row[0] for row in table.rows] == ["1/0", "2/0", "2/1", "3/1", "3/2"]
    selected = results["selected_structure"]["value"]
    assert [row[0] for row in table.rows if "selected" in row[-1]] == [selected]
    assert "the protocol's model" in table.rows[2][-1]


def test_a_failed_candidate_is_a_row_saying_so():
    rows = [
        {"structure": "2/1", "parameters": 5, "fit_percent": 99.5, "aic": -10.0, "bic": -5.0, "selected": True},
        {"structure": "3/2", "parameters": 7, "failure": "the fitted model is not stable"},
    ]
    results = {
        "candidate_structures": {"value": {"delay_s": 0.007, "rows": rows}, "unit": ""},
        "selected_structure": {"value": "2/1", "unit": ""},
    }
    (table,) = [t for t in kinds.get("mls").tables(results) if t.title.startswith("Candidate structures")]
    assert table.rows[1][-1] == "failed: the fitted model is not stable" and table.rows[1][4] == "—"
    assert table.rows[0][5] == "0"  # ΔBIC of the selected one
