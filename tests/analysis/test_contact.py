"""The contact rule: one detector with hysteresis, the same sample for sample in its streaming and array forms."""

from __future__ import annotations

import numpy as np
from hypothesis import given, settings
from hypothesis import strategies as st

from coactbench.analysis.contact import (
    BEGIN,
    END,
    ContactDetector,
    contact_intervals,
    contact_intervals_in_blocks,
    in_contact,
)

CLEARANCE, COUNT = 1.62, 0.022


def _streamed(gaps) -> list[bool]:
    detector = ContactDetector(CLEARANCE, COUNT)
    states = []
    for g in gaps:
        detector.update(g)
        states.append(detector.touching)
    return states


def test_a_gap_flickering_by_one_count_at_the_threshold_is_one_contact():
    on = CLEARANCE - COUNT
    gaps = np.array([0.0, 0.5, on, on - COUNT, on, on - COUNT, on, on - COUNT, 0.5, 0.0])
    assert contact_intervals(gaps, CLEARANCE, COUNT) == [(2, 8)]
    detector = ContactDetector(CLEARANCE, COUNT)
    changes = [detector.update(g) for g in gaps]
    assert changes.count(BEGIN) == 1 and changes.count(END) == 1 and changes.index(END) == 8


def test_either_side_counts_and_no_contact_is_none():
    gaps = np.array([0.0, -1.7, -1.7, 0.0, 1.7, 0.0])
    assert contact_intervals(gaps, CLEARANCE, COUNT) == [(1, 3), (4, 5)]
    assert contact_intervals(np.zeros(5), CLEARANCE, COUNT) == []
    assert contact_intervals(np.full(3, 1.0), CLEARANCE, COUNT) == []


@settings(max_examples=200, deadline=None)
@given(
    st.lists(
        st.sampled_from(
            [
                0.0,
                1.0,
                CLEARANCE - 4 * COUNT,
                CLEARANCE - 2 * COUNT,
                CLEARANCE - COUNT,
                CLEARANCE,
                -CLEARANCE,
                -(CLEARANCE - 2 * COUNT),
            ]
        ),
        min_size=1,
        max_size=60,
    )
)
def test_streaming_and_array_forms_agree(gaps):
    assert in_contact(np.array(gaps), CLEARANCE, COUNT).tolist() == _streamed(gaps)


@settings(max_examples=200, deadline=None)
@given(
    st.lists(st.sampled_from([0.0, 1.55, 1.58, 1.6, 1.7, -1.6, -1.7]), min_size=1, max_size=60),
    st.integers(min_value=1, max_value=7),
)
def test_the_intervals_in_blocks_are_the_whole_records(gaps, block):
    """The detector's state carried across block edges: any split gives the whole record's intervals."""
    record = np.array(gaps)
    blocks = (record[a : a + block] for a in range(0, record.size, block))
    assert contact_intervals_in_blocks(blocks, CLEARANCE, COUNT) == contact_intervals(record, CLEARANCE, COUNT)
