"""The wall's contact is the encoders' (issue 13): the runner's contact event, the same detector on an
imported record, and the loading of Fig. 9 starts there; the 0.5 N push threshold is its own result."""

from __future__ import annotations

import dataclasses

from coactbench.analyze import analyze_run
from coactbench.storage import read_run


def test_the_contact_is_the_runners_contact_event_and_the_push_comes_after(example_run):
    run = read_run(example_run("wall"))
    results = analyze_run(run).results
    (begin, *_) = [e for e in run.events if e.code == "contact_begin"]
    period_s = 1.0 / run.attrs["sample_hz"]
    assert abs(results["contact_t_s"].value - begin.t) <= period_s
    # the force passes 0.5 N a quarter of a second later: that is the push, not the contact
    assert results["push_t_s"].value - results["contact_t_s"].value > 0.1


def test_without_events_the_same_detector_finds_the_same_contact(example_run):
    run = read_run(example_run("wall"))
    with_events = analyze_run(run).results["contact_t_s"].value
    bare = dataclasses.replace(run, events=[])  # as an imported log: no contact events
    without = analyze_run(bare).results["contact_t_s"].value
    assert abs(without - with_events) <= 1.0 / run.attrs["sample_hz"]
