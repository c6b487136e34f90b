"""Transfer-function estimation, checked on data made by scipy.signal.lsim and the control library."""

from __future__ import annotations

import math

import control
import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st
from hypothesis.extra.numpy import arrays
from scipy import signal

from coactbench.analysis.sysid import (
    cutoff_hz,
    estimate_tf,
    fit_percent,
    frequency_response,
    natural_frequency_and_damping,
    on_device_clock,
    simulate_tf,
    zoh_delay_discretise,
)
from coactbench.rig import load_rig

from ._synthetic import PAPER_DELAY_S, PAPER_DEN, PAPER_NUM, lsim_held, mls_record, quantise

OTHER_NUM, OTHER_DEN, OTHER_DELAY_S = (50.0, 20000.0), (1.0, 150.0, 25000.0), 0.004


def _truth(num, den):
    wn = math.sqrt(den[2]) / (2 * math.pi)
    return num[-1] / den[-1], wn, den[1] / (2 * math.sqrt(den[2]))


@pytest.fixture(scope="module")
def paper_estimate():
    u, y = mls_record()  # bits 4, Δ 20 ms held, ±2.2°, 20 periods, 1 kHz, quantised to 0.022°
    return estimate_tf(u, y, 1e-3)


def test_rig_model_is_the_papers():
    tf = load_rig().config.usm.transfer_function
    assert tuple(tf.num) == PAPER_NUM and tuple(tf.den) == PAPER_DEN and tf.delay_s == PAPER_DELAY_S


def test_paper_plant_recovered_from_quantised_mls(paper_estimate):
    est = paper_estimate
    dc, wn_hz, zeta = _truth(PAPER_NUM, PAPER_DEN)
    print(
        f"\npaper plant: dc {100 * (est.dc_gain / dc - 1):+.3f} %, wn {100 * (est.natural_frequency_hz / wn_hz - 1):+.3f} %, "
        f"zeta {100 * (est.damping_ratio / zeta - 1):+.3f} %, delay {1e3 * (est.delay_s - PAPER_DELAY_S):+.4f} ms, "
        f"fit {est.fit_percent:.2f} %"
    )
    assert est.dc_gain == pytest.approx(dc, rel=0.01)
    assert est.natural_frequency_hz == pytest.approx(wn_hz, rel=0.02)
    assert est.damping_ratio == pytest.approx(zeta, rel=0.05)
    assert est.delay_s == pytest.approx(PAPER_DELAY_S, abs=0.5e-3)
    assert est.den[0] == 1.0 and len(est.den) == 3 and len(est.num) == 2
    assert est.fit_percent > 95 and est.fit_percent_estimation > 95
    assert est.n_estimation == est.n_validation == 3000
    # the -3 dB frequency of the identified model is the rig's ≈ 54 Hz (the paper: "approximately 50 Hz")
    assert est.cutoff_hz == pytest.approx(cutoff_hz(PAPER_NUM, PAPER_DEN), rel=0.02)


def test_paper_estimate_statistics(paper_estimate):
    est = paper_estimate
    assert est.parameter_names == ("den[1]", "den[2]", "num[0]", "num[1]", "delay_s")
    for name, value in zip(est.parameter_names, est.parameters):
        lo, hi = est.ci95[name]
        assert lo < value < hi
    for name in ("dc_gain", "natural_frequency_hz", "damping_ratio", "cutoff_hz"):
        assert est.ci95[name][0] < est.ci95[name][1]
    corr = np.array(est.correlation)
    assert corr.shape == (5, 5)
    np.testing.assert_allclose(np.diag(corr), 1.0, atol=1e-9)
    np.testing.assert_allclose(corr, corr.T, atol=1e-12)
    assert np.all(np.abs(corr) <= 1 + 1e-9)


def test_other_plant_with_noise():
    u, y = mls_record(
        OTHER_NUM, OTHER_DEN, OTHER_DELAY_S, bits=7, shift_period_s=0.005, periods=6, noise_deg=0.02, seed=3
    )
    est = estimate_tf(u, y, 1e-3)
    dc, wn_hz, zeta = _truth(OTHER_NUM, OTHER_DEN)
    print(
        f"\nother plant: dc {100 * (est.dc_gain / dc - 1):+.3f} %, wn {100 * (est.natural_frequency_hz / wn_hz - 1):+.3f} %, "
        f"zeta {100 * (est.damping_ratio / zeta - 1):+.3f} %, delay {1e3 * (est.delay_s - OTHER_DELAY_S):+.4f} ms"
    )
    assert est.dc_gain == pytest.approx(dc, rel=0.01)
    assert est.natural_frequency_hz == pytest.approx(wn_hz, rel=0.02)
    assert est.damping_ratio == pytest.approx(zeta, rel=0.05)
    assert est.delay_s == pytest.approx(OTHER_DELAY_S, abs=0.5e-3)
    # with white noise dominating, the 95 % intervals cover the truth
    truth = dict(zip(est.parameter_names, (*OTHER_DEN[1:], *OTHER_NUM, OTHER_DELAY_S)))
    for name, value in truth.items():
        lo, hi = est.ci95[name]
        assert lo <= value <= hi, name


def test_paper_mls_at_20ms_through_other_plant_with_noise():
    """The brief's MLS (Δ 20 ms) on a plant unlike the paper's, with noise: still within tolerance."""
    u, y = mls_record(OTHER_NUM, OTHER_DEN, OTHER_DELAY_S, noise_deg=0.01, seed=1)
    est = estimate_tf(u, y, 1e-3)
    dc, wn_hz, zeta = _truth(OTHER_NUM, OTHER_DEN)
    assert est.dc_gain == pytest.approx(dc, rel=0.01)
    assert est.natural_frequency_hz == pytest.approx(wn_hz, rel=0.02)
    assert est.damping_ratio == pytest.approx(zeta, rel=0.05)
    assert est.delay_s == pytest.approx(OTHER_DELAY_S, abs=0.5e-3)


def test_100_hz_sampling_makes_zero_and_delay_collinear():
    """At 100 Hz the zero and the delay of the paper's model correlate ≈ 0.997."""
    u, y = mls_record(sample_hz=100.0, fine=100)
    est = estimate_tf(u, y, 1e-2)
    names = est.parameter_names
    corr = est.correlation[names.index("num[0]")][names.index("delay_s")]
    assert corr == pytest.approx(0.997, abs=0.002)
    assert any("num[0] and delay_s" in w and "fix the delay" in w for w in est.warnings)
    assert est.delay_s == pytest.approx(PAPER_DELAY_S, abs=0.5e-3)


def test_fixed_delay():
    u, y = mls_record()
    est = estimate_tf(u, y, 1e-3, delay_s=0.007)
    assert est.delay_fixed and est.delay_s == 0.007
    assert "delay_s" not in est.parameter_names
    assert est.dc_gain == pytest.approx(PAPER_NUM[1] / PAPER_DEN[2], rel=0.01)


def test_offset_is_removed_from_the_first_sample():
    u, y = mls_record()
    shifted = estimate_tf(u + 10.0, y + 10.0, 1e-3, delay_s=PAPER_DELAY_S)  # (fixed: quicker)
    assert shifted.offset_deg == pytest.approx(10.0)
    assert shifted.dc_gain == pytest.approx(PAPER_NUM[1] / PAPER_DEN[2], rel=0.01)


# --------------------------------------------------------------------------- simulation


def test_simulate_tf_matches_control_library_for_whole_sample_delay():
    rng = np.random.default_rng(0)
    u = np.repeat(rng.choice([-1.0, 1.0], 200), 5)
    ts = 1e-3
    mine = simulate_tf(PAPER_NUM, PAPER_DEN, 0.007, u, ts)
    plant = control.sample_system(control.tf(list(PAPER_NUM), list(PAPER_DEN)), ts, method="zoh")
    _, theirs = control.forced_response(plant, np.arange(u.size) * ts, u)
    theirs = np.concatenate((np.zeros(7), theirs[:-7]))
    np.testing.assert_allclose(mine, theirs, atol=1e-10)


@pytest.mark.parametrize("delay_s", [0.0, 0.0003, 0.0071, 0.0125])
@pytest.mark.parametrize(
    "num, den", [(PAPER_NUM, PAPER_DEN), ((2.0, 1.0, 900.0), (1.0, 30.0, 900.0)), ((5.0,), (1.0, 5.0))]
)
def test_simulate_tf_sub_sample_delay_matches_fine_lsim(num, den, delay_s):
    """Exact ZOH with sub-sample delay vs lsim on a grid 1000 times finer (biproper case included)."""
    ts, fine = 1e-3, 1000
    rng = np.random.default_rng(1)
    u = np.repeat(rng.normal(size=20), 3)
    u_fine = np.repeat(u, fine)
    y_fine = lsim_held(num, den, round(delay_s * ts**-1 * fine) / fine * ts, u_fine, ts / fine)
    y_ref = y_fine[::fine]
    mine = simulate_tf(num, den, delay_s, u, ts)
    np.testing.assert_allclose(mine, y_ref, atol=1e-9 * max(1.0, np.abs(y_ref).max()))


@settings(max_examples=25, deadline=None)
@given(
    wn=st.floats(5.0, 500.0),
    zeta=st.floats(0.1, 2.0),
    gain=st.floats(0.1, 3.0),
    delay_samples=st.floats(0.0, 8.0),
)
def test_simulated_output_of_the_true_model_fits_100_percent(wn, zeta, gain, delay_samples):
    ts = 1e-3
    num, den = (gain * wn**2,), (1.0, 2 * zeta * wn, wn**2)
    u = np.repeat(np.random.default_rng(2).choice([-1.0, 1.0], 60), 10)
    y = simulate_tf(num, den, delay_samples * ts, u, ts)
    assert fit_percent(y, y) == 100.0
    assert fit_percent(y, np.full_like(y, y.mean())) == pytest.approx(0.0, abs=1e-9)


@given(arrays(np.float64, st.integers(2, 50), elements=st.floats(-1e3, 1e3)), st.floats(-1e3, 1e3))
def test_fit_percent_is_offset_invariant_and_at_most_100(y, offset):
    model = y[::-1].copy()
    if np.ptp(y) < 1e-6:
        return
    assert fit_percent(y, model) <= 100.0
    assert fit_percent(y + offset, model + offset) == pytest.approx(fit_percent(y, model), abs=1e-6)


def test_fit_percent_definition():
    y = np.array([0.0, 1.0, 2.0, 3.0])
    y_hat = np.array([0.0, 1.0, 2.0, 2.0])
    # 100·(1 - ‖y - ŷ‖/‖y - ȳ‖) = 100·(1 - 1/√5)
    assert fit_percent(y, y_hat) == pytest.approx(100 * (1 - 1 / math.sqrt(5)))


def test_zoh_discretisation_matches_scipy():
    b, a = zoh_delay_discretise(PAPER_NUM, PAPER_DEN, 0.0, 1e-3)
    bd, ad, _ = signal.cont2discrete((PAPER_NUM, PAPER_DEN), 1e-3, method="zoh")
    np.testing.assert_allclose(b[:3], np.ravel(bd), atol=1e-12)
    np.testing.assert_allclose(a, ad, atol=1e-12)


# --------------------------------------------------------------------------- model properties


def test_paper_model_properties_from_control_library():
    plant = control.tf(list(PAPER_NUM), list(PAPER_DEN))
    wn, zeta, _ = control.damp(plant, doprint=False)
    wn_hz, z = natural_frequency_and_damping(PAPER_DEN)
    assert wn_hz == pytest.approx(wn[0] / (2 * math.pi), rel=1e-9)
    assert z == pytest.approx(zeta[0], rel=1e-9)
    # the half-power frequency relative to DC (control's default dbdrop is -3.000 dB, not 1/√2)
    bw_rad_s = control.bandwidth(plant, dbdrop=20 * math.log10(1 / math.sqrt(2)))
    assert cutoff_hz(PAPER_NUM, PAPER_DEN) == pytest.approx(bw_rad_s / (2 * math.pi), rel=1e-4)
    assert cutoff_hz(PAPER_NUM, PAPER_DEN) == pytest.approx(53.9, abs=0.05)
    assert natural_frequency_and_damping((1.0, 2.0, 3.0, 4.0)) == (None, None)


# --------------------------------------------------------------------------- frequency response


def test_frequency_response_matches_the_discrete_plant():
    ts = 1e-3
    rng = np.random.default_rng(4)
    u = np.repeat(rng.choice([-2.2, 2.2], 30000), 2)  # broadband: a new value every 2 ms
    y = quantise(simulate_tf(PAPER_NUM, PAPER_DEN, PAPER_DELAY_S, u, ts))
    fr = frequency_response(u, y, ts, nperseg=1024)
    plant = control.sample_system(control.tf(list(PAPER_NUM), list(PAPER_DEN)), ts, method="zoh")
    band = (fr.frequency_hz > 1) & (fr.frequency_hz < 100)
    assert np.all(fr.coherence[band] > 0.99)
    response = plant(np.exp(2j * np.pi * fr.frequency_hz[band] * ts)) * np.exp(
        -2j * np.pi * fr.frequency_hz[band] * PAPER_DELAY_S
    )
    np.testing.assert_allclose(fr.magnitude[band], np.abs(response), rtol=0.02)
    phase_error = np.angle(np.exp(1j * (np.radians(fr.phase_deg[band]) - np.angle(response))))
    assert np.max(np.abs(np.degrees(phase_error))) < 2.0
    np.testing.assert_allclose(fr.magnitude_db, 20 * np.log10(fr.magnitude))


# --------------------------------------------------------------------------- input checks


def test_bad_inputs():
    u, y = mls_record(periods=2)
    with pytest.raises(ValueError):
        estimate_tf(u, y[:-1], 1e-3)
    with pytest.raises(ValueError):
        estimate_tf(np.zeros_like(u), y, 1e-3)
    with pytest.raises(ValueError):
        estimate_tf(u, y, 1e-3, estimation_fraction=0.0)
    with pytest.raises(ValueError):
        estimate_tf(u, y, 1e-3, n_poles=1, n_zeros=2)
    with pytest.raises(ValueError):
        simulate_tf((1.0, 2.0, 3.0), (1.0, 2.0), 0.0, u, 1e-3)


# ---- read-time jitter and the device's clock (decision 0021) -----------------------------------


def _jittered_serial_record(board_cycle_s: float | None, seed: int = 4, sample_hz: float = 1000.0, late: float = 0.03):
    """An MLS through the paper's T(s) as a serial rig records it, made independently of the package.

    Tick k (at sample_hz, a command every 10 ms) reaches the board at its time + 0.3 ms + a random
    lag (exponential, mean 0.15 ms; a fraction `late` of the ticks 1-3 ms late; never before the
    previous one answered). The board reads its encoders, and applies a setpoint, at its own time: the start
    of its cycle (board_cycle_s, as the emulator's 1 ms) or, with None, the moment the request
    came (to the fine grid's 0.1 ms). The host records the setpoint and the reading at the tick's
    nominal time. Returns (u, y, board_t, fine u, fine y, fine step).
    """
    from ._synthetic import lsim_held

    rng = np.random.default_rng(seed)
    ts, fine_dt = 1.0 / sample_hz, 1e-4
    n, per_shift, per_command = int(round(6.0 / ts)), int(round(0.02 / ts)), int(round(0.01 / ts))
    levels = 2.2 * np.where(rng.random(n // per_shift) < 0.5, -1.0, 1.0)
    u_nominal = np.repeat(levels, per_shift)
    lag = 0.3e-3 + rng.exponential(0.15e-3, n)
    lag += np.where(rng.random(n) < late, rng.uniform(1e-3, 3e-3, n), 0.0)
    arrive = np.arange(n) * ts + lag
    for k in range(1, n):
        arrive[k] = max(arrive[k], arrive[k - 1] + 0.15e-3)
    if board_cycle_s is None:
        board = np.round(arrive / fine_dt) * fine_dt
    else:
        board = np.floor(arrive / board_cycle_s + 1e-9) * board_cycle_s
    steps = np.round(board / fine_dt).astype(int)
    n_fine = steps[-1] + 200
    u_fine = np.zeros(n_fine)
    for k in range(0, n, per_command):  # the command applied from its board time on
        u_fine[steps[k] :] = u_nominal[k]
    y_fine = lsim_held(PAPER_NUM, PAPER_DEN, PAPER_DELAY_S, u_fine, fine_dt)
    return u_nominal, y_fine[steps], board


@pytest.mark.parametrize(
    "board_cycle_s, sample_hz, late",
    [(1e-3, 1000.0, 0.03), (None, 1000.0, 0.03), (1e-3, 200.0, 0.05)],
    ids=["1 ms board cycle", "timed on arrival", "200 Hz, 5 % of the ticks late"],
)
def test_the_device_clock_removes_the_read_time_jitter_from_the_delay(board_cycle_s, sample_hz, late):
    u, y, board = _jittered_serial_record(board_cycle_s, sample_hz=sample_hz, late=late)
    ts = 1.0 / sample_hz
    nominal = estimate_tf(u, y, ts, rest_deg=0.0)
    timed = on_device_clock(board, u, y, ts)
    corrected = estimate_tf(timed.u, timed.y, ts, rest_deg=0.0)
    err_nominal = nominal.delay_s - PAPER_DELAY_S
    err_corrected = corrected.delay_s - PAPER_DELAY_S
    print(f"delay error: nominal {err_nominal * 1e3:+.3f} ms, on the device's clock {err_corrected * 1e3:+.3f} ms")
    assert abs(err_nominal) > 2 * abs(err_corrected)  # the jitter biases the fit at the nominal ticks
    assert abs(err_corrected) < 0.05e-3
    assert corrected.fit_percent > nominal.fit_percent
    assert timed.rate == pytest.approx(1.0, abs=1e-6)


def test_the_device_clock_rate_is_taken_from_the_envelope():
    """A board clock 100 ppm fast, readings late by up to 0.5 ms: the rate from the earliest readings."""
    rng = np.random.default_rng(1)
    k = np.arange(5000)
    board = 12.0 + 1.0001 * (k * 1e-3 + rng.uniform(0.0, 0.5e-3, k.size))
    u = np.where((k // 20) % 2 == 0, 1.0, -1.0)
    timed = on_device_clock(board, u, np.zeros(k.size), 1e-3)
    assert timed.rate == pytest.approx(1.0001, abs=2e-6)
    assert timed.offset_s == pytest.approx(12.0, abs=0.02e-3)
    assert 0.0 < timed.lag_p50_s < 0.5e-3 * 1.0001 and timed.repeated == 0


@pytest.mark.parametrize(
    "board, why",
    [
        (np.r_[np.arange(30) * 1e-3, np.nan], "missing at 1 samples"),
        (np.r_[np.arange(30) * 1e-3, 0.01], "goes back at sample 30"),
        (np.arange(10) * 1e-3, "too few"),
    ],
)
def test_a_device_clock_that_cannot_be_mapped_is_refused(board, why):
    with pytest.raises(ValueError, match=why):
        on_device_clock(board, np.zeros(board.size), np.zeros(board.size), 1e-3)
