"""The multisine kind: its protocol checks, its schedule against the recorded run, the example run
end to end on the linear simulated rig (the BLA is the rig's T(s), no distortion above the
noise), the CLI's plan and the report's BLA figure."""

from __future__ import annotations

import numpy as np
import pytest

from coactbench import kinds
from coactbench.analyze import analysis_document, analyze_run
from coactbench.backends import open_devices
from coactbench.cli import main
from coactbench.errors import InputErrors
from coactbench.kinds.multisine import bla_levels, design
from coactbench.lti import frequency_response
from coactbench.planning import plan
from coactbench.protocol import load_protocol, protocol_from_text
from coactbench.rig import builtin_rig_text, rig_from_text
from coactbench.runner import run_protocol
from coactbench.storage import MODE_EXCITATION, analysis_path, read_run, write_json_atomic
from tests.conftest import PROTOCOLS

EXAMPLE = PROTOCOLS / "multisine.yaml"
PAPER = ([179.2, 41386.0], [1.0, 240.4, 43170.0], 0.007)
BASE = (
    "kind: multisine\nname: m\namplitudes_deg: [2.2]\nperiod_s: 1\nmax_frequency_hz: 49\nperiods: 2\nrealisations: 2\n"
)


@pytest.fixture(scope="module")
def multisine_run(tmp_path_factory, paper_rig):
    """protocols/multisine.yaml run once on paper-usm-linear (seed 0)."""
    path = tmp_path_factory.mktemp("multisine") / "multisine-0.h5"
    loaded = load_protocol(EXAMPLE, paper_rig.config)
    run_protocol(loaded, paper_rig, open_devices("sim", paper_rig, loaded.model, 0), path, seed=0)
    return path


@pytest.fixture(scope="module")
def multisine_analysis(multisine_run):
    run = read_run(multisine_run)
    return run, analyze_run(run)


def _problems(text: str, rig) -> list[str]:
    with pytest.raises(InputErrors) as info:
        protocol_from_text(text, rig, "m.yaml")
    return list(info.value.problems)


def test_the_kind_is_built_in():
    assert "multisine" in kinds.BUILTIN and kinds.get("multisine").excitation


def test_the_example_plans_its_lines_within_the_command_rate_and_eq_1_2(paper_rig):
    loaded = load_protocol(EXAMPLE, paper_rig.config)
    assert loaded.warnings == ()
    p = plan(loaded, paper_rig)
    assert p["duration_s"] == pytest.approx(0.2 + 2 * 4 * 3 * 1.0)
    derived = p["derived"]
    assert derived["excited_lines"] == 17 and derived["highest_line_hz"] == 49.0
    assert derived["odd_detection_lines"] == 8 and derived["even_detection_lines"] == 24
    assert derived["highest_line_hz"] < min(50.0, derived["rig_cutoff_hz"])
    assert derived["rig_settling_time_s"] < loaded.model.period_s


@pytest.mark.parametrize(
    "change, field, words",
    [
        ("max_frequency_hz: 50", "max_frequency_hz", "below half the command rate"),
        ("period_s: 1.015", "period_s", "whole number of command periods"),
        ("period_s: 0.01", "period_s", "Eq. 2 fails"),
        ("amplitudes_deg: [60]", "amplitudes_deg[0]", "exceeds the link range"),
        ("amplitudes_deg: [0]", "amplitudes_deg", "greater than 0"),
        ("max_frequency_hz: 3", "max_frequency_hz", "at least 3 are needed"),
        ("periods: 1", "periods", "greater than or equal to 2"),
    ],
)
def test_physics_and_schema_problems(paper_rig, change, field, words):
    key = change.split(":")[0]
    text = "".join(line + "\n" for line in BASE.splitlines() if not line.startswith(key + ":")) + change + "\n"
    problems = _problems(text, paper_rig.config)
    assert any(f": {field}: " in p and words in p for p in problems), problems


def test_lines_above_the_cutoff_are_warned_about_on_a_faster_driver():
    fast = rig_from_text(builtin_rig_text().replace("command_hz_max: 100 ", "command_hz_max: 1000 "), "fast.yaml")
    text = BASE.replace("max_frequency_hz: 49", "max_frequency_hz: 80") + "command_hz: 200\n"
    loaded = protocol_from_text(text, fast.config, "m.yaml")
    (warning,) = loaded.warnings
    assert "max_frequency_hz" in warning and "cut-off 53.9 Hz" in warning


def test_the_schedule_is_reproducible_and_recorded(paper_rig, multisine_run):
    one = load_protocol(EXAMPLE, paper_rig.config).schedule
    two = load_protocol(EXAMPLE, paper_rig.config).schedule
    assert np.array_equal(one.setpoints_deg, two.setpoints_deg)
    run = read_run(multisine_run)
    assert run.n == one.n_ticks and np.array_equal(run.samples["command"], one.setpoints_deg)
    excited = np.nonzero(run.samples["mode"] == MODE_EXCITATION)[0]
    assert excited[0] == 200 and len(one.segments) == 1 + 2 * 4
    assert [s.start_tick for s in one.segments[1:]] == [200 + 3000 * i for i in range(8)]
    # the larger level's peak is its amplitude; its realisations share one rms
    second = one.setpoints_deg[200 + 4 * 3000 :]
    assert np.max(np.abs(second)) == pytest.approx(2.2)


def test_the_example_on_the_linear_rig_finds_its_t_and_no_distortion(multisine_analysis):
    _, analysis = multisine_analysis
    declared = {spec.name: spec.unit for spec in kinds.get("multisine").results}
    assert {k: r.unit for k, r in analysis.results.items()} == declared
    r = analysis.results
    assert r["distorted_lines"].value == 0  # no line with distortion significantly above the noise
    assert r["linear_to_hz"].value == 49.0 and analysis.verdicts["linear_to_hz"].outcome == "pass"
    assert r["nonlinear_distortion_db"].value < -30
    assert r["dc_gain"].value == pytest.approx(41386 / 43170, rel=0.01)
    assert r["delay_s"].value == pytest.approx(0.007, abs=0.1e-3)
    assert r["natural_frequency_hz"].value == pytest.approx(33.07, rel=0.01)
    assert [v.split(";")[0] for v in r["verdicts"].value] == [
        "linear to within 1 dB up to 49 Hz (the whole band) at ±1.1°",
        "linear to within 1 dB up to 49 Hz (the whole band) at ±2.2°",
    ]


def test_the_bla_of_the_run_is_the_rigs_t(multisine_run):
    levels = bla_levels(read_run(multisine_run))
    assert [lv.amplitude_deg for lv in levels] == [1.1, 2.2]
    for lv in levels:
        ratio = lv.frf.bla / frequency_response(*PAPER, lv.frf.frequency_hz)
        assert np.max(np.abs(20 * np.log10(np.abs(ratio)))) < 0.2
        assert np.max(np.abs(np.degrees(np.angle(ratio)))) < 1.0
        assert not lv.frf.distortion_detected.any()
        assert not lv.odd.any_detected and not lv.even.any_detected


def test_bla_levels_refuses_another_kind(example_run):
    with pytest.raises(TypeError):
        bla_levels(read_run(example_run("step")))


def test_a_cut_short_run_analyses_the_realisations_it_holds(multisine_run, paper_rig):
    run = read_run(multisine_run)
    model = load_protocol(EXAMPLE, paper_rig.config).model
    keep = 200 + 4 * 3000 + 2 * 3000 + 10  # the first level and 2 of the second's realisations
    run.samples = {k: v[:keep] for k, v in run.samples.items()}
    analyzed = kinds.get("multisine").analyze(run, model, paper_rig.config)
    assert any("only 2 of 4 realisations" in w for w in analyzed.warnings)
    assert len(analyzed.results["levels"].value) == 2
    assert design(model).period_samples == 1000


def test_show_and_dry_run_print_the_lines(capsys):
    assert main(["protocol", "show", str(EXAMPLE)]) == 0
    out = capsys.readouterr().out
    assert "excited_lines" in out and "17" in out and "rig_cutoff_hz" in out
    assert main(["run", str(EXAMPLE), "--dry-run"]) == 0
    assert "24.2 s" in capsys.readouterr().out


def test_the_report_draws_the_bla_figure_and_table(multisine_analysis, tmp_path):
    from coactbench.report import write_report

    run, analysis = multisine_analysis
    path = tmp_path / "m.h5"
    path.write_bytes(run.path.read_bytes())
    run = read_run(path)
    write_json_atomic(analysis_path(path), analysis_document(run, analysis))
    page = write_report([path], tmp_path / "report.html").path.read_text(encoding="utf-8")
    assert 'id="run1-bla1' in page and 'id="run1-bla2' in page
    assert "Multisine levels" in page and "linear to within 1 dB up to 49 Hz" in page
