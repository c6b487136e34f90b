"""Step metrics on the paper's T(s), simulated with scipy.signal.lsim and quantised to one count."""

from __future__ import annotations

import numpy as np
import pytest

from coactbench.analysis.step import find_steps, step_metrics

from ._synthetic import COUNT_DEG, PAPER_DELAY_S, PAPER_DEN, PAPER_NUM, lsim_held, quantise

SAMPLE_HZ, FINE = 1000, 10
HOLD_S = 0.3
AMPLITUDES_DEG = (2.2, 4.4, 8.8, 17.6, -8.8, 13.2)  # growing steps out from 0 and back (Fig. 3)


def _record():
    dt_fine = 1.0 / (SAMPLE_HZ * FINE)
    levels = [0.0]
    for a in AMPLITUDES_DEG:
        levels += [a, 0.0]
    per = int(round(HOLD_S / dt_fine))
    command_fine = np.repeat(levels, per)
    y_fine = lsim_held(PAPER_NUM, PAPER_DEN, PAPER_DELAY_S, command_fine, dt_fine)
    t = np.arange(command_fine.size)[::FINE] * dt_fine
    return t, command_fine[::FINE], quantise(y_fine[::FINE]), (command_fine, y_fine, dt_fine)


def _reference_unit_step():
    """Figures of the continuous unit-step response, from a 100 kHz lsim (independent of the module)."""
    dt = 1e-5
    u = np.ones(int(0.3 / dt))
    y = lsim_held(PAPER_NUM, PAPER_DEN, PAPER_DELAY_S, u, dt)
    t = np.arange(u.size) * dt
    final = PAPER_NUM[1] / PAPER_DEN[2]
    out = np.nonzero(np.abs(y - final) > 0.02 * final)[0]
    return {
        "time_to_final_s": t[np.argmax(y >= final)],
        "peak_time_s": t[np.argmax(y)],
        "overshoot_percent": 100 * (y.max() - final) / final,
        "settling_time_s": t[out[-1] + 1],
        "rise_time_s": t[np.argmax(y >= 0.9 * final)] - t[np.argmax(y >= 0.1 * final)],
        "dc_gain": final,
        "first_count_s": {a: t[np.argmax(np.abs(a) * y >= COUNT_DEG)] for a in AMPLITUDES_DEG},
    }


@pytest.fixture(scope="module")
def analysis():
    t, command, output, _ = _record()
    return step_metrics(t, command, output, COUNT_DEG)


def test_reference_matches_the_brief():
    ref = _reference_unit_step()
    # the brief's figures for T(s) = (179.2s+41386)/(s²+240.4s+43170)·e^(-0.007s)
    assert ref["time_to_final_s"] == pytest.approx(0.014, abs=0.0005)
    assert ref["peak_time_s"] == pytest.approx(0.020, abs=0.0005)
    assert ref["overshoot_percent"] == pytest.approx(19.0, abs=0.5)
    assert ref["settling_time_s"] == pytest.approx(0.039, abs=0.0005)
    assert 100 * (1 - ref["dc_gain"]) == pytest.approx(4.1, abs=0.05)


def test_every_step_is_found(analysis):
    assert len(analysis.steps) == 2 * len(AMPLITUDES_DEG)
    amplitudes = [s.amplitude_deg for s in analysis.steps]
    expected = []
    for a in AMPLITUDES_DEG:
        expected += [a, -a]
    np.testing.assert_allclose(amplitudes, expected)


def test_medians_match_the_continuous_response(analysis):
    ref = _reference_unit_step()
    print(
        f"\nstep medians: delay {analysis.delay_s * 1e3:.3f} ms, rise {analysis.rise_time_s * 1e3:.2f} ms, "
        f"to final {analysis.time_to_final_s * 1e3:.2f} ms, peak {analysis.peak_time_s * 1e3:.2f} ms, "
        f"overshoot {analysis.overshoot_percent:.2f} %, settling {analysis.settling_time_s * 1e3:.2f} ms, "
        f"sse {analysis.steady_state_error_percent:.3f} %"
    )
    # delay: 7 ms plus the time to move one count (well under a sample at these amplitudes)
    assert 0.007 < analysis.delay_s < 0.0072
    assert analysis.time_to_final_s == pytest.approx(ref["time_to_final_s"], abs=0.0005)
    assert analysis.peak_time_s == pytest.approx(ref["peak_time_s"], abs=0.001)
    assert analysis.overshoot_percent == pytest.approx(ref["overshoot_percent"], abs=0.5)
    assert analysis.settling_time_s == pytest.approx(ref["settling_time_s"], abs=0.001)
    assert analysis.rise_time_s == pytest.approx(ref["rise_time_s"], abs=0.0005)
    assert analysis.steady_state_error_percent == pytest.approx(100 * (1 - ref["dc_gain"]), abs=0.1)
    assert analysis.steady_state_error_deg == pytest.approx(
        np.median([abs(a) for a in AMPLITUDES_DEG for _ in (0, 1)]) * (1 - ref["dc_gain"]), abs=COUNT_DEG
    )


def test_per_step_values(analysis):
    ref = _reference_unit_step()
    for step in analysis.steps:
        a = abs(step.amplitude_deg)
        first_count_s = ref["first_count_s"][
            step.amplitude_deg if step.amplitude_deg in ref["first_count_s"] else -step.amplitude_deg
        ]
        assert step.delay_s == pytest.approx(first_count_s, abs=1e-4)
        assert step.steady_state_error_percent == pytest.approx(4.13, abs=100 * COUNT_DEG / a)
        # the placement error flips sign with the direction of the step
        assert step.placement_error_deg == pytest.approx(
            step.amplitude_deg * (1 - ref["dc_gain"]) if step.initial_deg == 0 else -step.final_deg, abs=COUNT_DEG
        )
        assert step.settling_band_deg == pytest.approx(max(0.02 * abs(step.response_deg), COUNT_DEG))
        assert step.hold_s == pytest.approx(HOLD_S - 1e-3)
    assert analysis.warnings == ()


def test_unsettled_and_tiny_steps_warn():
    t = np.arange(100) * 1e-3
    command = np.where(t >= 0.05, 0.044, 0.0)
    output = np.where(t >= 0.06, 0.044, 0.0)
    output[-1] = 0.3  # leaves the band at the very end: not settled within the hold
    result = step_metrics(t, command, output, COUNT_DEG)
    assert any("does not settle" in w for w in result.warnings)
    assert any("counts" in w for w in result.warnings)
    # the first moved sample is 10 ms after the command; the crossing of one count is
    # interpolated between it and the sample before (a 2-count jump: half-way)
    assert result.steps[0].delay_s == pytest.approx(0.0095)


def test_no_steps():
    t = np.arange(10) * 1e-3
    result = step_metrics(t, np.zeros(10), np.zeros(10), COUNT_DEG)
    assert result.steps == () and result.delay_s is None
    assert find_steps(np.array([0.0, 0.0, 1.0, 1.0, 2.0])) == [(2, 4), (4, 5)]


def test_bad_inputs():
    with pytest.raises(ValueError):
        step_metrics(np.arange(3.0), np.zeros(3), np.zeros(2), COUNT_DEG)
    with pytest.raises(ValueError):
        step_metrics(np.arange(3.0), np.zeros(3), np.zeros(3), 0.0)


def test_coarse_sampling_is_flagged():
    """At 200 Hz the 7 ms delay and 5.4 ms rise fall between samples: the analysis says so."""
    from scipy import signal as sp_signal

    ts = 0.005
    t = np.arange(0, 0.6, ts)
    u = np.where(t >= 0.1, 4.0, 0.0)
    fine = np.arange(0, 0.6, 1e-5)
    u_fine = np.where(fine >= 0.1 + 0.007, 4.0, 0.0)
    _, y_fine, _ = sp_signal.lsim(sp_signal.lti([179.2, 41386.0], [1.0, 240.4, 43170.0]), u_fine, fine)
    y = np.round(np.interp(t, fine, y_fine) / 0.022) * 0.022
    coarse = step_metrics(t, u, y, 0.022)
    assert any("resolved only to about a sample" in w for w in coarse.warnings)
    t1 = np.arange(0, 0.6, 0.001)
    y1 = np.round(np.interp(t1, fine, y_fine) / 0.022) * 0.022
    fine_metrics = step_metrics(t1, np.where(t1 >= 0.1, 4.0, 0.0), y1, 0.022)
    assert not any("resolved only" in w for w in fine_metrics.warnings)


def test_a_jittering_record_is_measured_from_its_noise():
    """Readings with 0.5 count of white jitter before the quantiser, as the built-in rig's USM encoder."""
    t, command, _, (_, y_fine, _) = _record()
    ref = _reference_unit_step()
    rng = np.random.default_rng(7)
    jittered = quantise(y_fine[::FINE] + rng.normal(0.0, 0.5 * COUNT_DEG, t.size))
    a = step_metrics(t, command, jittered, COUNT_DEG)
    clean = step_metrics(t, command, quantise(y_fine[::FINE]), COUNT_DEG)
    # a move of one count plus 3 sd of the noise: the delay a little later than the noise-free one's, never earlier
    assert clean.delay_s is not None and a.delay_s is not None
    assert clean.delay_s <= a.delay_s <= clean.delay_s + 0.0015
    assert a.delay_s == pytest.approx(PAPER_DELAY_S, abs=0.0015)
    assert a.overshoot_percent == pytest.approx(ref["overshoot_percent"], abs=1.5)
    assert a.rise_time_s == pytest.approx(ref["rise_time_s"], rel=0.15)
    assert a.time_to_final_s == pytest.approx(ref["time_to_final_s"], abs=0.0015)
    assert a.settling_time_s is not None and a.settling_time_s < 0.06
    assert a.steady_state_error_percent == pytest.approx(100 * (1 - ref["dc_gain"]), abs=0.5)
    # without the noise-aware reading, the first reading off the last one would be taken for the move
    naive_first = [
        t[i0 + np.argmax(np.abs(jittered[i0:] - jittered[i0 - 1]) >= COUNT_DEG * 0.999)] - t[i0]
        for i0, _ in find_steps(command)
    ]
    assert np.median(naive_first) < 0.004
