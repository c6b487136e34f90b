"""Contact between the link and the constraint, judged from the two encoders.

The link touches the constraint when the gap between them reaches the largest clearance the
mechanism allows, less one count of the link encoder (the encoders cannot resolve closer). A
gap that sits at that threshold flickers by a count from sample to sample, so the detector has
hysteresis: a contact begins when |gap| >= max_clearance - 1 count and ends only when
|gap| < max_clearance - 3 counts. The runner feeds it one gap per tick (`ContactDetector`); the
analysis applies the same rule to a whole record (`contact_intervals`), or to a long one a block
at a time, the detector's state carried from block to block (`contact_intervals_in_blocks`, which
holds one block of gaps at a time), and all three agree sample for sample.
"""

from __future__ import annotations

from collections.abc import Iterable
from dataclasses import dataclass

import numpy as np

BEGIN, END = 1, -1
ON_COUNTS, OFF_COUNTS = 1.0, 3.0


@dataclass(frozen=True)
class ContactThresholds:
    on_deg: float
    off_deg: float

    @classmethod
    def of(cls, max_clearance_deg: float, resolution_deg: float) -> ContactThresholds:
        # a hair of tolerance: a gap of exactly (clearance - 1 count) in floating point is a contact
        return cls(
            max_clearance_deg - ON_COUNTS * resolution_deg - 1e-9, max_clearance_deg - OFF_COUNTS * resolution_deg
        )


class ContactDetector:
    """The streaming form: `update(gap_deg)` returns BEGIN on the tick a contact begins, END on
    the tick it ends, else 0."""

    def __init__(self, max_clearance_deg: float, resolution_deg: float):
        self.thresholds = ContactThresholds.of(max_clearance_deg, resolution_deg)
        self.touching = False

    def update(self, gap_deg: float) -> int:
        gap = abs(gap_deg)
        if not self.touching and gap >= self.thresholds.on_deg:
            self.touching = True
            return BEGIN
        if self.touching and gap < self.thresholds.off_deg:
            self.touching = False
            return END
        return 0


def in_contact(gap_deg: np.ndarray, max_clearance_deg: float, resolution_deg: float) -> np.ndarray:
    """Per sample, whether the link touches the constraint (the detector's state after that sample)."""
    th = ContactThresholds.of(max_clearance_deg, resolution_deg)
    gap = np.abs(np.asarray(gap_deg, dtype=float))
    # 1 where a contact is on, 0 where it is off, -1 in the hysteresis band (the previous state holds)
    state = np.where(gap >= th.on_deg, 1, np.where(gap < th.off_deg, 0, -1))
    known = np.nonzero(state >= 0)[0]
    if known.size == 0:
        return np.zeros(gap.size, dtype=bool)
    last_known = np.maximum.accumulate(np.where(state >= 0, np.arange(gap.size), -1))
    filled = np.where(last_known >= 0, state[np.maximum(last_known, 0)], 0)
    return filled.astype(bool)


def contact_intervals(gap_deg: np.ndarray, max_clearance_deg: float, resolution_deg: float) -> list[tuple[int, int]]:
    """(first sample in contact, first sample after it) for every contact in the record."""
    on = in_contact(gap_deg, max_clearance_deg, resolution_deg).astype(np.int8)
    edges = np.diff(np.concatenate(([0], on, [0])))
    starts, ends = np.nonzero(edges == 1)[0], np.nonzero(edges == -1)[0]
    return [(int(a), int(b)) for a, b in zip(starts, ends)]


def contact_intervals_in_blocks(
    gap_blocks: Iterable[np.ndarray], max_clearance_deg: float, resolution_deg: float
) -> list[tuple[int, int]]:
    """`contact_intervals` of the record the blocks make end to end, one block of gaps in memory at a time.

    The detector's state after a block's last sample is the state before the next block's
    first, as it is from sample to sample, so the intervals are those of the whole record.
    """
    th = ContactThresholds.of(max_clearance_deg, resolution_deg)
    touching = False  # before the record, as `in_contact` has it: no contact
    begins: list[int] = []
    ends: list[int] = []
    offset = 0
    for block in gap_blocks:
        gap = np.abs(np.asarray(block, dtype=float))
        if gap.size == 0:
            continue
        # 1 on, 0 off, -1 in the hysteresis band (the previous state holds), as in `in_contact`
        state = np.full(gap.size, -1, dtype=np.int8)
        state[gap < th.off_deg] = 0
        state[gap >= th.on_deg] = 1
        last_known = np.maximum.accumulate(np.where(state >= 0, np.arange(gap.size), -1))
        on = np.where(last_known >= 0, state[np.maximum(last_known, 0)], np.int8(touching)).astype(np.int8)
        edges = np.diff(np.concatenate((np.array([touching], dtype=np.int8), on)))
        begins.extend(int(i) + offset for i in np.nonzero(edges == 1)[0])
        ends.extend(int(i) + offset for i in np.nonzero(edges == -1)[0])
        touching = bool(on[-1])
        offset += gap.size
    if touching:
        ends.append(offset)
    return list(zip(begins, ends))
