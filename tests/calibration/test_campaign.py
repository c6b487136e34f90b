"""Campaign files: schema and protocol problems as file:line: field, before anything runs."""

from __future__ import annotations

from pathlib import Path

import pytest

from coactbench.calibration.campaign import load_campaign
from coactbench.errors import InputErrors

REPO = Path(__file__).resolve().parents[2]


def _problems(tmp_path, text: str, rig) -> list[str]:
    path = tmp_path / "c.yaml"
    path.write_text(text, encoding="utf-8")
    with pytest.raises(InputErrors) as info:
        load_campaign(path, rig.config)
    return info.value.problems


def test_the_shipped_campaign_loads_and_plans_its_runs(paper_rig):
    campaign = load_campaign(REPO / "calibrations" / "paper-usm.yaml", paper_rig.config)
    runs = campaign.planned_runs()
    assert len(runs) == 15 and runs[0].file == "01-step-response-r1.h5" and runs[0].seed == 100
    assert runs[4].seed == 201 and len({r.seed for r in runs}) == 15


def test_problems_name_file_line_and_field(tmp_path, paper_rig):
    protocols = REPO / "protocols"
    text = f"name: Bad Name\ndecision_rule: strict\nprotocols:\n  - protocol: {protocols}/step.yaml\n    repeats: 0\n"
    found = _problems(tmp_path, text, paper_rig)
    src = tmp_path / "c.yaml"
    assert any(p.startswith(f"{src}:1: name:") for p in found)
    assert any(p.startswith(f"{src}:2: decision_rule:") for p in found)
    assert any(p.startswith(f"{src}:5: protocols[0].repeats:") for p in found)


def test_a_missing_protocol_and_an_unknown_result_are_located(tmp_path, paper_rig):
    protocols = REPO / "protocols"
    text = (
        f"name: c\nprotocols:\n  - protocol: nowhere.yaml\n  - protocol: {protocols}/mls.yaml\n"
        f"    limits:\n      dc_gainn: {{min: 0.9}}\n"
    )
    found = _problems(tmp_path, text, paper_rig)
    src = tmp_path / "c.yaml"
    assert (
        found[0]
        == f"{src}:3: protocols[0].protocol: nowhere.yaml: no such protocol file (paths are relative to the campaign file)"
    )
    assert found[1].startswith(f"{src}:6: protocols[1].limits.dc_gainn: mls has no result called 'dc_gainn'")


def test_the_emulators_operator_plays_each_planned_run_with_its_seed(paper_rig):
    """Campaign.hands: `sim serve --campaign` gives the k-th EN 1 the k-th planned run's hand (its protocol, its seed),
    as `calibrate --device serial` enables the motor once a run, in the campaign's order."""
    from coactbench.kinds import make_hand

    campaign = load_campaign(REPO / "calibrations" / "paper-usm.yaml", paper_rig.config)
    planned = campaign.planned_runs()
    hands = campaign.hands(paper_rig.config)
    assert hands.describe() == "the hand plays the 15 runs of campaign 'paper-usm' in turn, one from each EN 1"
    for n, run in enumerate([*planned, planned[0]]):
        hand = hands()
        want = make_hand(campaign.protocols[run.entry].model, paper_rig.config, run.seed)
        assert type(hand) is type(want) and vars(hand) == vars(want)  # the same script, drawn from the same seed
        assert hands.playing == f"run {n % len(planned) + 1} of 15, {run.file}"
    # the step and MLS runs keep the link off the hand; free space, the sweep and the wall are played by it
    attached = [make_hand(campaign.protocols[r.entry].model, paper_rig.config, r.seed).link_attached for r in planned]
    assert attached == [False] * 6 + [True] * 9
