"""The odd random-phase multisine and its BLA on independent data: the paper's T(s) simulated by
scipy (exact ZOH at 1 kHz, the 7 ms delay as 7 samples) from the held multisine, with white
output noise, then through static odd and even nonlinearities."""

from __future__ import annotations

import numpy as np
import pytest
from scipy import signal

from coactbench.analysis.bla import (
    ONE_DB_RELATIVE,
    Frf,
    analyze_level,
    design_multisine,
    fit_tf,
    linear_to_hz,
    multisine_periods,
    sampled_response,
    verdict_text,
)

NUM, DEN, DELAY_S = [179.2, 41386.0], [1.0, 240.4, 43170.0], 0.007
FS_HZ, P, T = 1000.0, 2, 1
NOISE_DEG = 0.005  # about 1/4 count of the 0.022 deg encoder
DESIGN = design_multisine(
    period_s=1.0, command_hz=100, sample_hz=FS_HZ, max_frequency_hz=49, group_size=3, realisations=4, seed=1
)


def paper_t(f_hz: np.ndarray) -> np.ndarray:
    """T(j2πf) of Eq. 3, written out here (not through coactbench.lti)."""
    s = 2j * np.pi * f_hz
    return (179.2 * s + 41386.0) / (s**2 + 240.4 * s + 43170.0) * np.exp(-s * DELAY_S)


def record(amplitude_deg=2.2, nonlinearity=None, noise_deg=NOISE_DEG, seed=0):
    """(M, P, N) steady-state periods of command and output of the simulated plant."""
    a, b, c, d, _ = signal.cont2discrete(signal.tf2ss(NUM, DEN), 1 / FS_HZ, method="zoh")
    rng = np.random.default_rng(seed)
    us, ys = [], []
    n = DESIGN.period_samples
    for period in multisine_periods(DESIGN, amplitude_deg):
        u = np.tile(period, T + P)
        _, y, _ = signal.dlsim((a, b, c, d, 1 / FS_HZ), np.concatenate([np.zeros(7), u[:-7]]))
        y = y[:, 0] if nonlinearity is None else nonlinearity(y[:, 0])
        y = y + noise_deg * rng.standard_normal(y.size)
        us.append(u[T * n :].reshape(P, n))
        ys.append(y[T * n :].reshape(P, n))
    return np.array(us), np.array(ys)


def test_the_design_excites_odd_lines_only_with_one_in_each_group_left_out():
    assert DESIGN.f0_hz == 1.0 and DESIGN.period_samples == 1000 and DESIGN.samples_per_command == 10
    odd = np.arange(1, 50, 2)
    assert np.all(DESIGN.excited % 2 == 1) and DESIGN.excited.max() == 49
    assert np.array_equal(np.union1d(DESIGN.excited, DESIGN.odd_detection), odd)
    for g in range(0, 24, 3):  # 8 full groups of 3: exactly one left out of each
        assert np.isin(odd[g : g + 3], DESIGN.odd_detection).sum() == 1
    assert np.array_equal(DESIGN.even_detection, np.arange(2, 49, 2))
    periods = multisine_periods(DESIGN, 2.2)
    assert periods.shape == (4, 1000)
    assert np.max(np.abs(periods)) == pytest.approx(2.2)  # the peak bound, over all realisations
    # held between command ticks (10 samples), and the same flat amplitude spectrum in every realisation
    assert np.all(periods.reshape(4, 100, 10) == periods.reshape(4, 100, 10)[:, :, :1])
    spectrum = np.abs(np.fft.rfft(periods[:, ::10], axis=1)) / 100
    assert np.allclose(spectrum[:, DESIGN.excited], spectrum[0, DESIGN.excited[0]], rtol=1e-9)
    quiet = np.setdiff1d(np.arange(50), DESIGN.excited)
    assert np.max(spectrum[:, quiet]) < 1e-12
    again = design_multisine(
        period_s=1.0, command_hz=100, sample_hz=FS_HZ, max_frequency_hz=49, group_size=3, realisations=4, seed=1
    )
    assert np.array_equal(again.phases_rad, DESIGN.phases_rad)
    other = design_multisine(
        period_s=1.0, command_hz=100, sample_hz=FS_HZ, max_frequency_hz=49, group_size=3, realisations=4, seed=2
    )
    assert not np.allclose(other.phases_rad[:, :5], DESIGN.phases_rad[:, :5])


def test_lines_stay_below_half_the_command_rate():
    d = design_multisine(
        period_s=0.5, command_hz=100, sample_hz=1000, max_frequency_hz=80, group_size=4, realisations=2, seed=0
    )
    assert d.frequency_hz(d.excited).max() < 50 and d.frequency_hz(d.even_detection).max() < 50


def test_a_linear_plant_gives_its_t_and_no_distortion():
    u, y = record()
    level = analyze_level(u, y, DESIGN, 2.2)
    f = level.frf.frequency_hz
    ratio = level.frf.bla / paper_t(f)
    # the BLA is T(jω) up to the noise and the aliasing of the held input's images (0.05 dB at 49 Hz)
    assert np.max(np.abs(20 * np.log10(np.abs(ratio)))) < 0.1
    assert np.max(np.abs(np.degrees(np.angle(ratio)))) < 0.3
    exact = level.frf.bla / sampled_response(NUM, DEN, DELAY_S, f, FS_HZ)
    assert np.max(np.abs(exact - 1)) < 5 * np.max(level.frf.total_std_of_bla / np.abs(level.frf.bla))
    assert not level.frf.distortion_detected.any()
    assert not level.odd.any_detected and not level.even.any_detected
    assert level.linear_to_hz == 49.0
    assert level.verdict.startswith("linear to within 1 dB up to 49 Hz (the whole band) at ±2.2°")
    assert "no odd distortion above noise, no even distortion above noise" in level.verdict


def test_the_fit_recovers_the_papers_t():
    u, y = record()
    fit = analyze_level(u, y, DESIGN, 2.2).fit
    assert fit is not None
    assert np.allclose(fit.num, NUM, rtol=0.01) and np.allclose(fit.den, DEN, rtol=0.01)
    assert fit.delay_s == pytest.approx(DELAY_S, abs=0.05e-3)
    assert fit.dc_gain == pytest.approx(41386 / 43170, rel=0.005)
    lo, hi = fit.ci95["delay_s"]
    assert lo < DELAY_S < hi
    assert fit.chi2_per_dof < 3 and fit.max_error_db < 0.05


def test_the_fitted_model_through_python_control_matches_the_bla():
    import control

    u, y = record()
    level = analyze_level(u, y, DESIGN, 2.2)
    assert level.fit is not None
    f = level.frf.frequency_hz
    w = 2 * np.pi * f
    response = control.frequency_response(control.tf(list(level.fit.num), list(level.fit.den)), w)
    h = response.complex.ravel() * np.exp(-1j * w * level.fit.delay_s)
    assert np.max(np.abs(h / level.frf.bla - 1)) < 0.01


def test_an_odd_nonlinearity_shows_at_the_odd_lines_only():
    u, y = record(nonlinearity=lambda y: y - 0.02 * y**3)
    level = analyze_level(u, y, DESIGN, 2.2)
    assert level.odd.detected.all() and not level.even.any_detected
    assert np.min(level.odd.level / level.odd.noise) > 100  # 20 dB over the noise at every odd line
    assert -40 < level.odd_distortion_db < -25 and level.even_distortion_db < -55
    # the excited lines carry stochastic distortion well above the noise too
    assert level.frf.distortion_detected.all()
    assert np.all(level.frf.distortion_var > 10 * level.frf.noise_var)
    assert "odd distortion above noise at 8/8 lines, no even distortion above noise" in level.verdict


def test_a_saturation_is_odd_too():
    u, y = record(nonlinearity=lambda y: np.clip(y, -1.6, 1.6))
    level = analyze_level(u, y, DESIGN, 2.2)
    assert level.odd.any_detected and not level.even.any_detected


def test_an_even_nonlinearity_shows_at_the_even_lines():
    u, y = record(nonlinearity=lambda y: y + 0.03 * y**2)
    level = analyze_level(u, y, DESIGN, 2.2)
    assert level.even.detected.all() and not level.odd.any_detected
    assert -35 < level.even_distortion_db < -20
    # y² of an odd multisine lands on even lines only: the excited (odd) lines see no distortion
    assert not level.frf.distortion_detected.any()


def test_a_stronger_cubic_bends_the_bla_and_limits_the_linear_band():
    u, y = record(nonlinearity=lambda y: y - 0.1 * y**3)
    level = analyze_level(u, y, DESIGN, 2.2, fit=False)
    assert level.fit is None
    assert np.mean(np.abs(level.frf.bla) / np.abs(paper_t(level.frf.frequency_hz))) < 0.95  # compressed
    assert level.linear_to_hz < 49.0
    rel = np.sqrt(level.frf.distortion_var) / np.abs(level.frf.bla)
    below = level.frf.frequency_hz <= level.linear_to_hz
    assert np.all(rel[below] < ONE_DB_RELATIVE)


def test_quantisation_repeating_every_period_is_measurement_noise_with_the_floor():
    """A noiseless quantised record repeats exactly: without the encoder's floor its quantisation
    error counts as odd distortion against a zero scatter; with it, it is noise."""
    q = 0.022
    u, y = record(nonlinearity=lambda y: np.round(y / q) * q, noise_deg=0.0)
    bare = analyze_level(u, y, DESIGN, 2.2, fit=False)
    assert bare.odd.any_detected and bare.frf.distortion_detected.any()
    floored = analyze_level(u, y, DESIGN, 2.2, resolution_deg=q, fit=False)
    assert not floored.odd.any_detected and not floored.even.any_detected
    assert not floored.frf.distortion_detected.any()


def test_linear_to_hz_is_the_last_line_before_the_first_that_moves_the_bla_1_db():
    f = np.array([1.0, 5.0, 7.0, 11.0])
    g = np.ones(4, complex)
    rel = np.array([0.01, 0.1, 0.13, 0.01])  # the third is past 10^(1/20) - 1 = 0.122
    frf = Frf(f, g, np.zeros(4), rel**2, rel**2, np.zeros(4, bool), 4)
    assert linear_to_hz(frf) == 5.0
    assert linear_to_hz(Frf(f, g, np.zeros(4), rel**2 * 0, rel**2 * 0, np.zeros(4, bool), 4)) == 11.0
    first_bad = np.array([0.2, 0.0, 0.0, 0.0])
    assert linear_to_hz(Frf(f, g, np.zeros(4), first_bad**2, first_bad**2, np.zeros(4, bool), 4)) == 0.0


def test_verdict_wording():
    u, y = record()
    level = analyze_level(u, y, DESIGN, 2.2, fit=False)
    assert verdict_text(2.2, 49.0, 34.0, level.odd, level.even).startswith(
        "linear to within 1 dB up to 34 Hz at ±2.2°;"
    )
    assert verdict_text(2.2, 49.0, 0.0, level.odd, level.even).startswith("not linear to within 1 dB")


def test_the_fit_needs_no_good_start():
    """Started from its delay grid, the fit finds the paper's T from noiseless lines."""
    f = DESIGN.frequency_hz(DESIGN.excited)
    h = sampled_response(NUM, DEN, DELAY_S, f, FS_HZ)
    fit = fit_tf(f, h, 1e-4 * np.abs(h), FS_HZ)
    assert np.allclose(fit.den, DEN, rtol=1e-4) and fit.delay_s == pytest.approx(DELAY_S, abs=1e-7)
