"""The I-MR chart against hand computation, each Nelson rule on a series made to fire it, and the rules'
false-alarm rates on in-control numbers over many seeds against the probabilities the rules promise."""

from __future__ import annotations

import math

import numpy as np
import pytest

from coactbench.analysis.control_chart import PER_POINT_FALSE_ALARM, WINDOW, control_chart, rule_hits


def test_centre_sigma_and_limits_by_hand():
    c = control_chart([10.0, 12.0, 11.0, 13.0, 12.0, 30.0], baseline=5)
    assert c.centre == pytest.approx(11.6)  # (10 + 12 + 11 + 13 + 12) / 5
    assert c.mr_centre == pytest.approx(1.5)  # (2 + 1 + 2 + 1) / 4
    assert c.sigma == pytest.approx(1.5 / 1.128)
    assert c.ucl == pytest.approx(11.6 + 3 * 1.5 / 1.128) and c.lcl == pytest.approx(11.6 - 3 * 1.5 / 1.128)
    assert c.mr_ucl == pytest.approx(3.267 * 1.5)
    # 30 lies beyond 3 sigma (rule 1), and its moving range 18 beyond D4 x 1.5 (the MR chart)
    assert c.rules_at(5) == (0, 1) and c.first is not None and (c.first.rule, c.first.index) == (1, 5)


def _fires(values, rule, centre=0.0, sigma=1.0):
    return [int(i) for i in np.nonzero(rule_hits(np.asarray(values, float), centre, sigma)[rule])[0]]


def test_each_rule_fires_on_the_point_that_completes_its_pattern():
    assert _fires([0, 0.5, 3.2, -3.1, 2.9], 1) == [2, 3]
    assert _fires([0.1] * 10, 2) == [8, 9]
    assert _fires([0.1] * 8 + [-0.1], 2) == []
    assert _fires([0, 0.1, 0.2, 0.3, 0.4, 0.5, 0.4], 3) == [5]
    assert _fires([0, 0.1, 0.2, 0.3, 0.4, 0.4], 3) == []  # a tie breaks the trend
    assert _fires([(-1) ** k * 0.1 for k in range(14)], 4) == [13]
    assert _fires([0, 2.1, 0, 2.2], 5) == [3]
    assert _fires([2.1, -2.1, 0], 5) == []  # beyond 2 sigma, but on either side
    assert _fires([1.1, 1.2, 0, 1.3, 1.4], 6) == [4]
    assert _fires([0.5] * 15, 7) == [14]
    assert _fires([1.5, -1.5] * 4, 8) == [7]


@pytest.mark.parametrize("rule", sorted(PER_POINT_FALSE_ALARM))
def test_false_alarm_rate_in_control_is_what_the_rule_promises(rule):
    """Independent N(0, 1) values with the centre and sigma known: the share of points each rule fires on."""
    rng = np.random.default_rng(2026 + rule)
    n = 1_000_000  # one long in-control series: its windows overlap as those of many short ones do
    fired = int(rule_hits(rng.standard_normal(n), 0.0, 1.0)[rule].sum())
    windows = n - WINDOW[rule] + 1
    p = PER_POINT_FALSE_ALARM[rule]
    expected = p * windows
    # a rule fires in clusters (a run of ten fires rule 2 twice), so the count spreads more than a
    # binomial's: allow 5 binomial standard deviations, times 2 for the clustering
    assert abs(fired - expected) <= 10 * math.sqrt(expected), (fired, expected)


def test_the_promised_probabilities_by_hand():
    assert PER_POINT_FALSE_ALARM[1] == pytest.approx(0.0027, abs=1e-5)
    assert PER_POINT_FALSE_ALARM[2] == pytest.approx(1 / 256)
    assert PER_POINT_FALSE_ALARM[3] == pytest.approx(1 / 360)
    assert PER_POINT_FALSE_ALARM[4] == pytest.approx(0.004574, abs=1e-6)
    assert PER_POINT_FALSE_ALARM[7] == pytest.approx(0.682689**15, rel=1e-4)


def test_a_steady_drift_after_a_stable_baseline_fires_rule_1_first():
    """Six points in control, then 2 sigma lost per point: over many seeds the 3-sigma rule fires first,
    on a drifting point (the zone rule 5 is the runner-up); the decision record quotes these shares."""
    first_rules = []
    for seed in range(2000):
        rng = np.random.default_rng(seed)
        x = np.r_[np.zeros(6), -2.0 * np.arange(1, 7)] + rng.standard_normal(12)
        first = control_chart(x, baseline=6).first
        first_rules.append((first.rule, first.index) if first else (None, None))
    rules = [r for r, _ in first_rules]
    assert rules.count(1) / len(rules) >= 0.85
    assert sum(i is not None and i >= 6 for _, i in first_rules) / len(rules) >= 0.95
    assert rules.count(None) == 0


def test_refuses_too_few_points_and_a_bad_baseline():
    with pytest.raises(ValueError, match="at least 2"):
        control_chart([1.0])
    with pytest.raises(ValueError, match="baseline must be 2 to 3"):
        control_chart([1.0, 2.0, 3.0], baseline=5)
