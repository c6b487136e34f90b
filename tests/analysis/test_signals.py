"""MLS design checks against the paper's numbers (Eq. 1-2, Fig. 4) and an FFT of the held sequence."""

import numpy as np
import pytest
from hypothesis import given
from hypothesis import strategies as st

from coactbench.analysis.signals import (
    eq1_shift_period_advice,
    held_sequence,
    mls_design,
    mls_envelope_db,
    mls_sequence,
)


def test_mls_sequence_is_kept():
    seq = mls_sequence(4)
    assert seq.size == 15 and set(np.unique(seq)) == {-1.0, 1.0}
    # an MLS has one more +1 than -1 and a two-valued circular autocorrelation
    assert seq.sum() == 1
    corr = [np.dot(seq, np.roll(seq, k)) for k in range(15)]
    assert corr[0] == 15 and all(c == -1 for c in corr[1:])


@pytest.mark.parametrize(
    "frequency_hz, expected_db",
    [(1 / (3 * 0.02), -1.65), (0.443 / 0.02, -3.0), (33.0, -7.5), (54.0, -23.0)],
)
def test_envelope_values_from_design(frequency_hz, expected_db):
    # the envelope Δ·sinc²(ωΔ/2) for Δ = 20 ms: -1.65 dB at 1/(3Δ), -3 dB at 0.443/Δ, -7.5 dB at 33 Hz, -23 dB at 54 Hz
    # (exactly: -22.7 dB at 54 Hz, -22.9 dB at the rig's 53.9 Hz cut-off)
    tolerance = 0.01 if expected_db > -2 else (0.02 if expected_db == -3.0 else 0.5)
    assert mls_envelope_db(frequency_hz, 0.02) == pytest.approx(expected_db, abs=tolerance)


def test_envelope_matches_fft_of_the_held_sequence():
    """The line spectrum of a periodic held MLS follows sinc² (independent of our formula)."""
    shift_s, fs = 0.02, 1000.0
    seq = mls_sequence(7)
    x = held_sequence(seq, shift_s, 1 / fs)
    spectrum = np.abs(np.fft.rfft(x)) ** 2
    freqs = np.fft.rfftfreq(x.size, 1 / fs)
    k = np.arange(1, 200)  # lines below 1/Δ = 50 Hz ... and past it, skipping the nulls
    k = k[np.abs(np.sinc(freqs[k] * shift_s)) > 0.05]
    ratio_db = 10 * np.log10(spectrum[k] / spectrum[1]) - (
        mls_envelope_db(freqs[k], shift_s) - mls_envelope_db(freqs[1], shift_s)
    )
    # the sampled hold adds a tiny Dirichlet-vs-sinc difference (20 samples per value)
    assert np.max(np.abs(ratio_db)) < 0.1


def test_paper_design_warns_about_eq1_and_the_cutoff():
    design = mls_design(4, 0.02, 2.2, cutoff_hz=50.0, natural_frequency_hz=33.0)
    assert design.length == 15
    assert design.duration_s == pytest.approx(0.3)
    assert design.band_rule_hz == pytest.approx(16.667, abs=1e-3)
    assert design.half_power_hz == pytest.approx(22.15, abs=0.01)
    assert design.envelope_db_at("band_rule") == pytest.approx(-1.65, abs=0.01)
    assert design.envelope_db_at("natural_frequency") == pytest.approx(-7.5, abs=0.1)
    assert any("1/(3Δ) = 16.7 Hz does not exceed the cut-off 50 Hz (Eq. 1)" in w for w in design.warnings)
    assert any("at a null" in w and "cut-off 50 Hz" in w for w in design.warnings)
    assert not any("natural frequency" in w for w in design.warnings)  # -7.5 dB is weak but not "barely"
    at_rig_cutoff = mls_design(4, 0.02, 2.2, cutoff_hz=53.9)
    assert any("-22.9 dB at the cut-off 53.9 Hz" in w for w in at_rig_cutoff.warnings)
    np.testing.assert_array_equal(design.sequence_deg, 2.2 * mls_sequence(4))


def test_fast_design_has_no_warnings():
    design = mls_design(6, 0.005, 1.0, cutoff_hz=54.0, natural_frequency_hz=33.0, settling_time_s=0.04)
    assert design.warnings == ()


def test_eq2_warning():
    design = mls_design(2, 0.005, 1.0, settling_time_s=0.018)
    assert any("Eq. 2" in w for w in design.warnings)


def test_bad_inputs():
    with pytest.raises(ValueError):
        mls_design(4, 0.0, 1.0)
    with pytest.raises(ValueError):
        mls_design(4, 0.02, -1.0)
    with pytest.raises(ValueError):
        held_sequence(np.ones(3), 0.0105, 0.001)


def _advised(text: str) -> tuple[float | None, float]:
    """The command_hz (None: unchanged) and shift_period_s an Eq. 1 advice names."""
    import re

    shift = float(re.search(r"shift_period_s: ([0-9.e+-]+)", text).group(1))
    rate = re.search(r"command_hz: ([0-9.e+-]+)", text)
    return (float(rate.group(1)) if rate else None), shift


@given(
    cutoff_hz=st.floats(0.5, 400.0),
    command_hz=st.sampled_from([10.0, 20.0, 50.0, 100.0, 125.0, 200.0, 250.0, 500.0, 1000.0]),
    command_hz_max=st.sampled_from([100.0, 250.0, 1000.0]),
)
def test_eq1_advice_names_a_shift_period_a_protocol_accepts(cutoff_hz, command_hz, command_hz_max):
    """Whatever the rates, the advice is a design the validator takes (whole command periods, a
    command rate that divides sample_hz within the driver's maximum) that meets Eq. 1, or it says none exists."""
    sample_hz = 1000.0
    text = eq1_shift_period_advice(cutoff_hz, command_hz, sample_hz, command_hz_max)
    if "cannot be met" in text or "no command rate" in text:
        allowed_hz = [sample_hz / n for n in range(1, 1001) if sample_hz / n <= command_hz_max]
        assert max(allowed_hz) <= 3.0 * cutoff_hz  # one period at the fastest allowed rate is too long
        return
    rate_hz, shift_s = _advised(text)
    rate_hz = command_hz if rate_hz is None else rate_hz
    assert 1.0 / (3.0 * shift_s) > cutoff_hz  # Eq. 1
    periods = shift_s * rate_hz
    assert periods >= 1 - 1e-6 and abs(periods - round(periods)) <= 1e-6  # the protocol's own rule
    assert abs(sample_hz / rate_hz - round(sample_hz / rate_hz)) <= 1e-6 and rate_hz <= max(command_hz, command_hz_max)


def test_eq1_advice_on_the_paper_rig_says_the_driver_cannot_meet_it():
    """The paper's rig: cut-off 53.9 Hz needs Δ < 6.18 ms, and the driver takes 100 Hz at most."""
    text = eq1_shift_period_advice(53.9, 100.0, 1000.0, 100.0)
    assert "Δ < 6.18 ms" in text and "exceeds the driver's 100 Hz: Eq. 1 cannot be met" in text
    assert eq1_shift_period_advice(53.9, 100.0, 1000.0, 1000.0).endswith(
        "command_hz: 200 with shift_period_s: 0.005 would"
    )
    assert eq1_shift_period_advice(10.0, 100.0) == "shift_period_s: 0.03 (3 command periods at 100 Hz) would satisfy it"
    assert "not a whole number of 10 ms" in " ".join(mls_design(4, 0.005, 1.0, command_hz=100.0).warnings)
