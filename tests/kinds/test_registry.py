"""The kinds registry: a kind added from outside the package runs, analyses and reports with no other edit."""

from __future__ import annotations

from typing import Literal

import numpy as np
import pytest
from pydantic import Field

from coactbench import kinds
from coactbench.analyze import analysis_document, analyze_run
from coactbench.backends import open_devices
from coactbench.cli import main
from coactbench.kinds.base import Analyzed, CommonProtocol, Kind, Result, ResultSpec, Schedule, Segment, settle_segment
from coactbench.protocol import protocol_from_text
from coactbench.report import write_report
from coactbench.runner import run_protocol
from coactbench.storage import MODE_EXCITATION, analysis_path, read_run, write_json_atomic


class RampProtocol(CommonProtocol):
    kind: Literal["ramp_test"]
    target_deg: float = Field(gt=0, le=20)
    ramp_s: float = Field(gt=0, le=10)
    hold_s: float = Field(0.5, gt=0)


class Ramp(Kind):
    """A test-only kind: the constraint ramps to a target and holds; the result is the error at the end."""

    name = "ramp_test"
    model = RampProtocol
    template = ""
    summary = "a ramp and a hold (test only)"
    excitation = True
    import_needs = ("t", "command", "constraint")
    results = (
        ResultSpec("final_error_deg", "deg", "constraint minus target at the end of the hold"),
        ResultSpec("ramp_samples", "samples", "samples of the ramp", limitable=False),
    )

    def template_text(self) -> str:
        return "kind: ramp_test\nname: ramp\ntarget_deg: 5\nramp_s: 1\n"

    def schedule(self, model: RampProtocol) -> Schedule:
        start, ramp, hold = model.settle_ticks, model.ticks(model.ramp_s), model.ticks(model.hold_s)
        setpoints = np.zeros(start + ramp + hold)
        setpoints[start : start + ramp] = np.linspace(0, model.target_deg, ramp)
        setpoints[start + ramp :] = model.target_deg
        segments = (
            *settle_segment(model),
            Segment(start, start + ramp, "ramp"),
            Segment(start + ramp, start + ramp + hold, "hold"),
        )
        return Schedule(model.sample_hz, setpoints.size, segments, setpoints)

    def analyze(self, run, model: RampProtocol, rig) -> Analyzed:
        s = run.samples
        ramp = int(np.count_nonzero(np.diff(s["command"][s["mode"] == MODE_EXCITATION]) > 0))
        return Analyzed(
            {
                "final_error_deg": Result(float(s["constraint"][-1] - model.target_deg), "deg"),
                "ramp_samples": Result(ramp, "samples"),
            }
        )

    def figures(self, ctx, prefix):
        from coactbench.report.plotting import finish, new_figure

        fig = new_figure(2.0)
        ax = fig.add_subplot()
        ax.plot(ctx.run.samples["t"], ctx.run.samples["constraint"])
        return [finish(fig, f"{prefix}-ramp", "The ramp (test kind).")]


@pytest.fixture
def ramp_kind():
    kind = kinds.register(Ramp())
    yield kind
    kinds.unregister(kind.name)


def test_a_registered_kind_validates_runs_analyses_and_reports(ramp_kind, paper_rig, tmp_path):
    text = ramp_kind.template_text() + "limits:\n  final_error_deg: {min: -0.5, max: 0.5}\n"
    loaded = protocol_from_text(text, paper_rig.config, "ramp.yaml")
    assert loaded.kind is ramp_kind and loaded.schedule.n_ticks == 200 + 1000 + 500
    path = tmp_path / "ramp.h5"
    result = run_protocol(loaded, paper_rig, open_devices("sim", paper_rig, loaded.model, 0), path, seed=0)
    assert result.status == "complete" and result.samples == 1700
    run = read_run(path)
    analysis = analyze_run(run)
    # the USM's DC gain leaves the hold 4 % short of 5 deg, within the limit
    assert analysis.results["final_error_deg"].value == pytest.approx(-0.2, abs=0.05)
    assert analysis.verdicts["final_error_deg"].outcome == "pass"
    write_json_atomic(analysis_path(path), analysis_document(run, analysis))
    written = write_report([path], tmp_path / "report.html")
    page = written.path.read_text(encoding="utf-8")
    assert "ramp_test" in page and "final_error_deg" in page and 'id="run1-ramp' in page


def test_a_registered_kind_is_in_the_cli(ramp_kind, tmp_path, capsys):
    assert main(["protocol", "new", "ramp_test", "-o", str(tmp_path / "r.yaml")]) == 0
    assert main(["protocol", "validate", str(tmp_path / "r.yaml")]) == 0
    assert main(["run", str(tmp_path / "r.yaml"), "-o", str(tmp_path / "r.h5"), "-q"]) == 0
    assert main(["analyze", str(tmp_path / "r.h5")]) == 0
    assert "final_error_deg" in capsys.readouterr().out


def test_a_limit_on_an_unknown_result_names_the_kinds_results(ramp_kind, paper_rig):
    from coactbench.errors import InputErrors

    with pytest.raises(InputErrors) as info:
        protocol_from_text(
            ramp_kind.template_text() + "limits:\n  ramp_samples: {max: 3}\n", paper_rig.config, "r.yaml"
        )
    (problem,) = info.value.problems
    assert problem.startswith("r.yaml:6: limits.ramp_samples: ramp_test has no result called 'ramp_samples'")


def test_builtin_kinds_come_first_and_cannot_be_unregistered():
    assert kinds.names()[: len(kinds.BUILTIN)] == kinds.BUILTIN
    with pytest.raises(ValueError):
        kinds.unregister("step")
