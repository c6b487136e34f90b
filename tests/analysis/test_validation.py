"""Model validation (analysis.validation): resid's residual tests as one test at 99 %, and the
choice of structure by BIC, on MLS data made by independent code (scipy.signal.max_len_seq and
lsim of the paper's T(s), held like protocols/mls.yaml, with white output noise)."""

from __future__ import annotations

import functools
import math

import numpy as np
import pytest
from scipy import signal, stats

from coactbench.analysis.sysid import estimate_tf
from coactbench.analysis.validation import (
    autocorrelation,
    compare_structures,
    cross_correlation,
    information_criteria,
    model_residual_test,
    output_sensitivities,
    residual_test,
    validation_residual,
    whole_test_z,
)
from tests.analysis._synthetic import PAPER_DELAY_S, PAPER_DEN, PAPER_NUM, lsim_held

TS = 1e-3
FINE = 10  # the plant is simulated at 10 kHz, then sampled at 1 kHz
NOISE_DEG = 0.01  # white output noise, about half an encoder count
DEAD_BAND_DEG = 0.1
SEEDS = range(40)


@functools.cache
def _held_mls_fine() -> np.ndarray:
    """protocols/mls.yaml's command on the fine grid: N = 15, ±2.2 deg, 20 ms per value, 20 periods."""
    bits = signal.max_len_seq(4)[0].astype(float)
    return np.repeat(np.tile(2.2 * (2.0 * bits - 1.0), 20), int(round(0.02 / (TS / FINE))))


def backlash(x: np.ndarray, half_width_deg: float) -> np.ndarray:
    """A position dead band (play): the output stays put until the input is more than half_width away
    from it, then is dragged along at that distance."""
    out = np.empty_like(x)
    held = float(x[0])
    for i, v in enumerate(x.tolist()):
        if v - held > half_width_deg:
            held = v - half_width_deg
        elif held - v > half_width_deg:
            held = v + half_width_deg
        out[i] = held
    return out


@functools.cache
def plant_output(dead_band_deg: float) -> tuple[np.ndarray, np.ndarray]:
    """(u, y) at 1 kHz without noise: the paper's T(s) with its 7 ms delay, then the dead band if any."""
    u_fine = _held_mls_fine()
    y_fine = lsim_held(PAPER_NUM, PAPER_DEN, PAPER_DELAY_S, u_fine, TS / FINE)
    if dead_band_deg:
        y_fine = backlash(y_fine, dead_band_deg)
    return u_fine[::FINE], y_fine[::FINE]


def _record(seed: int, dead_band_deg: float = 0.0) -> tuple[np.ndarray, np.ndarray, float]:
    """(u, y, rest): the excitation with noise, and the mean of 100 noisy samples at rest before it
    (as the mls kind takes the rest level from the settle)."""
    u, y = plant_output(dead_band_deg)
    noise = NOISE_DEG * np.random.default_rng(seed).standard_normal(100 + y.size)
    return u, y + noise[100:], float(np.mean(noise[:100]))


def _test_of(u: np.ndarray, y: np.ndarray, rest: float):
    # the delay is fixed at the truth to keep 80 fits fast; its search is test_sysid's business
    est = estimate_tf(u, y, TS, n_poles=2, n_zeros=1, delay_s=PAPER_DELAY_S, rest_deg=rest)
    return model_residual_test(u, y, est)


# ---- the correlations themselves ---------------------------------------------------------------


def test_correlations_match_numpy_correlate_and_the_lag_sign():
    rng = np.random.default_rng(3)
    u = rng.standard_normal(500)
    e = np.concatenate((np.zeros(3), u[:-3])) + 0.5 * rng.standard_normal(500)  # e follows u by 3 samples
    ud, ed = u - u.mean(), e - e.mean()
    full_ee = np.correlate(ed, ed, "full")[ed.size :] / np.dot(ed, ed)  # lags 1, 2, ...
    np.testing.assert_allclose(autocorrelation(e, 10), full_ee[:10], rtol=1e-12, atol=1e-15)
    full_ue = np.correlate(ed, ud, "full") / math.sqrt(np.dot(ud, ud) * np.dot(ed, ed))
    zero = ed.size - 1  # np.correlate(e, u)[zero + k] = Σ e(t+k)·u(t)
    r = cross_correlation(u, e, 10)
    np.testing.assert_allclose(r, full_ue[zero - 10 : zero + 11], rtol=1e-12, atol=1e-15)
    assert int(np.argmax(r)) - 10 == 3  # a residual after the input is a positive lag


def test_whole_test_bound_is_bonferroni_over_76_lags():
    assert whole_test_z(76, 0.99) == pytest.approx(stats.norm.ppf(1 - 0.01 / 152), rel=1e-9)
    rt = residual_test(np.ones(3000).cumsum() % 7, np.random.default_rng(0).standard_normal(3000))
    assert rt.per_lag_z == pytest.approx(2.5758, abs=1e-4)
    assert rt.autocorrelation.bound_per_lag == pytest.approx(2.5758 / math.sqrt(3000), abs=1e-6)
    assert rt.cross_correlation.bound_whole_test == pytest.approx(np.full(51, whole_test_z(76, 0.99) / math.sqrt(3000)))
    assert rt.autocorrelation.lags.tolist() == list(range(1, 26))
    assert rt.cross_correlation.lags.tolist() == list(range(-25, 26))


def test_per_lag_bounds_fail_white_noise_often_and_the_whole_test_does_not():
    """The pitfall: any of 76 lags outside its own 99 % bound rejects white noise far more than 1 % of the time."""
    u = plant_output(0.0)[0][3000:]
    per_lag_failures = whole_failures = 0
    for seed in range(200):
        rt = residual_test(u, np.random.default_rng(1000 + seed).standard_normal(u.size))
        values = np.concatenate((rt.autocorrelation.values, rt.cross_correlation.values))
        per_lag_failures += bool(np.any(np.abs(values) > rt.autocorrelation.bound_per_lag))
        whole_failures += not rt.passed
    assert per_lag_failures >= 40  # about a third to a half (the held input's lags move together)
    assert whole_failures <= 6  # at most 1 % expected (Bonferroni is conservative): 6 is a generous ceiling


def test_bad_arguments_are_refused():
    with pytest.raises(ValueError, match="too few"):
        residual_test(np.zeros(50), np.zeros(50))
    with pytest.raises(ValueError, match="same length"):
        residual_test(np.zeros(500), np.zeros(400))


def test_the_fitted_parameters_error_widens_the_cross_correlation_bound_as_measured():
    """The validation residual holds the estimate's own error ψᵀδθ: over 300 seeds, the spread of the
    cross-correlation at each lag matches √(1/N + gᵀPg/(Σu²Σe²)), not the 1/√N of white noise."""
    values, predicted = [], []
    for seed in range(300):
        u, y, rest = _record(2000 + seed)
        est = estimate_tf(u, y, TS, n_poles=2, n_zeros=1, delay_s=PAPER_DELAY_S, rest_deg=rest)
        rt = model_residual_test(u, y, est)
        values.append(rt.cross_correlation.values)
        predicted.append(rt.cross_correlation.bound_whole_test / rt.whole_test_z)
    sd = np.std(values, axis=0)
    expected = np.mean(predicted, axis=0)
    n = 3000
    assert np.max(expected) > 1.2 / math.sqrt(n)  # the widening is real (up to √2 for a 50/50 split)
    np.testing.assert_allclose(sd, expected, rtol=0.15)  # 300 seeds: the sd itself is known to ±4 %
    assert np.mean(np.abs(sd - 1 / math.sqrt(n))) > 3 * np.mean(np.abs(sd - expected))


def test_sensitivities_are_the_model_outputs_derivatives():
    u, y, rest = _record(0)
    est = estimate_tf(u, y, TS, n_poles=2, n_zeros=1, rest_deg=rest)
    psi = output_sensitivities(u, est)
    assert psi.shape == (u.size, 5)  # den[1], den[2], num[0], num[1], delay_s
    # the DC gain's direction: scaling num by (1 + ε) moves ŷ by ε·ŷ
    y_hat = est.simulate(u - est.offset_deg)
    np.testing.assert_allclose(psi[:, 2] * est.num[0] + psi[:, 3] * est.num[1], y_hat, rtol=1e-5, atol=1e-6)


# ---- the verdict on data with and without a dead band ------------------------------------------


def test_the_linear_plant_passes_in_at_least_95_percent_of_40_seeds():
    outcomes = [_test_of(*_record(seed)) for seed in SEEDS]
    passed = sum(rt.passed for rt in outcomes)
    assert passed >= 38, [round(rt.statistic, 3) for rt in outcomes]


def test_a_dead_band_of_0_1_deg_fails_in_at_least_95_percent_of_40_seeds():
    outcomes = [_test_of(*_record(seed, DEAD_BAND_DEG)) for seed in SEEDS]
    failed = sum(not rt.passed for rt in outcomes)
    assert failed >= 38, [round(rt.statistic, 3) for rt in outcomes]
    # what it is like: the output lags the linear one by up to the band, so the residual holds over each shift
    worst = outcomes[0].worst
    assert worst.correlation == "autocorrelation" and worst.lag == 1 and worst.value > 0.3


def test_the_dead_band_is_not_a_gain_on_the_binary_input():
    """A plain gain change on ±2.2 deg would be fitted away; the dead band leaves a residual the model cannot take."""
    u, y = plant_output(DEAD_BAND_DEG)
    _, y0 = plant_output(0.0)
    est = estimate_tf(u, y, TS, n_poles=2, n_zeros=1, delay_s=PAPER_DELAY_S)
    misfit = float(np.sqrt(np.mean(validation_residual(u, y, est) ** 2)))
    assert 0.02 < misfit < DEAD_BAND_DEG
    assert np.max(np.abs(y - y0)) == pytest.approx(DEAD_BAND_DEG, abs=1e-9)


# ---- structures --------------------------------------------------------------------------------


def test_information_criteria_by_hand():
    aic, bic = information_criteria(sse=3.0, n=1000, n_parameters=5)
    assert aic == pytest.approx(1000 * math.log(0.003) + 10)
    assert bic == pytest.approx(1000 * math.log(0.003) + 5 * math.log(1000))


@pytest.mark.parametrize("seed", [0, 1, 2, 3])
def test_bic_selects_2_poles_1_zero_on_the_papers_plant(seed):
    u, y, rest = _record(seed)
    selection = compare_structures(u, y, TS, delay_s=PAPER_DELAY_S, rest_deg=rest)
    assert [c.structure for c in selection.candidates] == ["1/0", "2/0", "2/1", "3/1", "3/2"]
    assert selection.selected is not None and selection.selected.structure == "2/1"
    by = {c.structure: c for c in selection.candidates}
    assert by["2/1"].n_parameters == 5  # 2 poles, 2 numerator coefficients, the delay
    assert by["2/1"].residual_sd_deg == pytest.approx(NOISE_DEG, rel=0.1)
    # each refines its own delay from the 7 ms it is given: 2/0 wants about 5 ms (the lag its missing zero leaves)
    assert by["2/1"].delay_s == pytest.approx(PAPER_DELAY_S, abs=2e-4)
    assert by["2/0"].delay_s == pytest.approx(0.0049, abs=5e-4)
    # the lower orders miss dynamics by far; the higher ones gain less than their penalty
    assert by["2/0"].bic - by["2/1"].bic > 1000
    assert by["3/1"].bic > by["2/1"].bic and by["3/2"].bic > by["2/1"].bic
    assert by["3/2"].fit_percent == pytest.approx(by["2/1"].fit_percent, abs=0.01)


def test_a_rest_level_from_one_noisy_sample_can_mislead_the_selection():
    """Why the rest level matters: seed 12's first sample is off by its noise, and a 3/2 model
    fits that offset with a slow pole-zero pair (the mean of 100 samples at rest does not)."""
    u, y, rest = _record(12)
    first_sample = compare_structures(u, y, TS, delay_s=PAPER_DELAY_S, structures=((2, 1), (3, 2)))
    at_rest = compare_structures(u, y, TS, delay_s=PAPER_DELAY_S, structures=((2, 1), (3, 2)), rest_deg=rest)
    assert first_sample.selected is not None and first_sample.selected.structure == "3/2"
    assert at_rest.selected is not None and at_rest.selected.structure == "2/1"


def test_a_structure_that_cannot_be_fitted_is_reported_failed_not_raised(monkeypatch):
    u, y, _ = _record(0)
    u, y = u[:200], y[:200]  # 100 estimation samples: too few for 6 poles and 5 zeros (12 parameters)
    selection = compare_structures(u, y, TS, delay_s=PAPER_DELAY_S, structures=((2, 1), (6, 5)), delay_estimated=False)
    failed = selection.candidates[1]
    assert failed.failure is not None and "too few" in failed.failure and failed.bic is None
    assert selection.selected is not None and selection.selected.structure == "2/1"
    fixed = selection.candidates[0]  # a delay not estimated stays put and is no parameter
    assert fixed.delay_s == PAPER_DELAY_S and fixed.n_parameters == 4

    import coactbench.analysis.validation as validation

    real = validation.estimate_tf

    def unstable(*args, **kw):
        est = real(*args, **kw)
        return est if kw["n_poles"] < 3 else type(est)(**{**est.__dict__, "den": (1.0, -5.0, 100.0, 1.0)})

    monkeypatch.setattr(validation, "estimate_tf", unstable)
    selection = compare_structures(u, y, TS, delay_s=PAPER_DELAY_S, structures=((2, 1), (3, 1)))
    assert selection.candidates[1].failure == "the fitted model is not stable"


def test_the_bounds_allow_for_what_an_encoders_rounding_can_correlate():
    """A held output's rounding error is constant over each flat part: as unrounded data its residual
    fails at once; with the count allowed for (q²/12 over var e added to the autocorrelation's bound,
    its square root to the cross-correlation's) it passes. Far above the rounding nothing changes."""
    rng = np.random.default_rng(3)
    q = 0.022
    u = np.repeat(rng.choice([-2.2, 2.2], 300), 20)  # held 20 samples, as the MLS
    held = np.repeat(rng.uniform(-q / 2, q / 2, 300), 20)  # a pure quantiser's error on a held output
    e = held + 0.001 * rng.standard_normal(u.size)
    assert not residual_test(u, e).passed
    allowed = residual_test(u, e, resolution_deg=q)
    assert allowed.passed and allowed.rounding_share == pytest.approx(min(1.0, q**2 / 12 / np.var(e)), rel=1e-12)
    assert allowed.autocorrelation.bound_whole_test[0] == pytest.approx(
        residual_test(u, e).autocorrelation.bound_whole_test[0] + allowed.rounding_share
    )
    big = 0.5 * rng.standard_normal(u.size) + held  # a residual 80 times the rounding
    plain, with_q = residual_test(u, big), residual_test(u, big, resolution_deg=q)
    assert with_q.rounding_share < 2e-4
    assert with_q.statistic == pytest.approx(plain.statistic, rel=0.02)
    with pytest.raises(ValueError, match="resolution_deg"):
        residual_test(u, e, resolution_deg=-q)
