"""Back-driving force: statistics and the friction/inertia regression on synthetic data with known truth."""

from __future__ import annotations

import numpy as np
import pytest
from scipy import signal

from coactbench.analysis.backdrive import (
    backdrive_analysis,
    backdrive_analysis_in_blocks,
    tip_kinematics,
    tip_kinematics_at,
)
from coactbench.analysis.inertia import apparent_mass_kg

from ._synthetic import COUNT_DEG, quantise

RADIUS_M = 0.16
FC_N, B_N_S_PER_M = 0.28, 0.6
MASS_KG = apparent_mass_kg(1693.63, RADIUS_M)  # the link alone: 0.0662 kg at the tip


def _motion(duration_s=60.0, fs=1000.0, seed=0, noise_n=0.01):
    """Random-looking hand motion (sum of sines, ±~25°), the force it takes, quantised angle."""
    rng = np.random.default_rng(seed)
    t = np.arange(0.0, duration_s, 1.0 / fs)
    freqs = np.array([0.23, 0.41, 0.67, 1.1, 1.7])
    amps = np.radians([12.0, 8.0, 5.0, 3.0, 1.5])
    phases = rng.uniform(0, 2 * np.pi, freqs.size)
    w = 2 * np.pi * freqs
    theta = (amps * np.sin(np.outer(t, w) + phases)).sum(axis=1)
    omega = (amps * w * np.cos(np.outer(t, w) + phases)).sum(axis=1)
    alpha = (-amps * w**2 * np.sin(np.outer(t, w) + phases)).sum(axis=1)
    v, acc = omega * RADIUS_M, alpha * RADIUS_M
    force = FC_N * np.sign(v) + B_N_S_PER_M * v + MASS_KG * acc + noise_n * rng.standard_normal(t.size)
    return t, quantise(np.degrees(theta)), force, v, acc


def test_link_apparent_mass():
    assert MASS_KG == pytest.approx(0.0662, abs=0.00005)


def test_kinematics_from_the_quantised_angle():
    t, link, _, v, acc = _motion(duration_s=10.0)
    v_est, a_est, window = tip_kinematics(t, link, RADIUS_M)
    inner = slice(window, -window)
    assert window == 51
    assert np.max(np.abs(v_est[inner] - v[inner])) < 0.005  # m/s
    assert np.sqrt(np.mean((a_est[inner] - acc[inner]) ** 2)) < 0.1 * np.std(acc)


def test_regression_recovers_friction_and_mass():
    t, link, force, _, _ = _motion()
    result = backdrive_analysis(t, link, force, RADIUS_M, resolution_deg=COUNT_DEG)
    print(
        f"\nbackdrive: fc {result.coulomb_friction_n:.4f} N, b {result.viscous_damping_n_s_per_m:.4f} N·s/m, "
        f"m {result.apparent_mass_kg:.4f} kg, R² {result.r_squared:.4f}, used {result.n_regression_samples}/{result.n_samples}"
    )
    assert result.coulomb_friction_n == pytest.approx(FC_N, rel=0.05)
    assert result.viscous_damping_n_s_per_m == pytest.approx(B_N_S_PER_M, rel=0.10)
    assert result.apparent_mass_kg == pytest.approx(MASS_KG, rel=0.10)
    for name, truth in (
        ("coulomb_friction_n", FC_N),
        ("viscous_damping_n_s_per_m", B_N_S_PER_M),
        ("apparent_mass_kg", MASS_KG),
    ):
        lo, hi = result.ci95[name]
        assert lo <= truth <= hi, name
    assert result.warnings == ()


def test_force_statistics_are_of_the_force_not_the_noise():
    t, link, noisy, _, _ = _motion(duration_s=20.0, noise_n=0.01)
    _, _, clean, _, _ = _motion(duration_s=20.0, noise_n=0.0)
    result = backdrive_analysis(t, link, noisy, RADIUS_M)
    inner = slice(100, -100)  # the filter's edges are extrapolated
    print(
        f"\nforce max {result.force_max_n:.4f} N (truth {np.max(np.abs(clean)):.4f}, raw {result.force_max_raw_n:.4f})"
    )
    assert result.force_max_raw_n == pytest.approx(np.max(np.abs(noisy)))
    # white noise inflates the raw maximum by ~4σ; the smoothed statistics follow the noise-free force
    assert result.force_max_raw_n > np.max(np.abs(clean[inner])) + 0.02
    assert result.force_max_n == pytest.approx(np.max(np.abs(clean)), abs=0.01)
    assert result.force_rms_n == pytest.approx(np.sqrt(np.mean(clean**2)), rel=0.01)
    assert result.force_p95_n == pytest.approx(np.percentile(np.abs(clean), 95), rel=0.02)


def test_free_space_mask_leaves_contacts_out():
    t, link, force, _, _ = _motion(duration_s=20.0)
    spiked = force.copy()
    contact = (t > 5.0) & (t < 5.5)
    spiked[contact] = 4.0  # a contact: not back-driving force
    with_mask = backdrive_analysis(t, link, spiked, RADIUS_M, free_space=~contact)
    assert with_mask.force_max_n < 1.0 and with_mask.force_max_raw_n < 1.0
    assert with_mask.n_samples == np.count_nonzero(~contact)
    assert backdrive_analysis(t, link, spiked, RADIUS_M).force_max_raw_n == 4.0


def test_still_link_has_no_regression():
    t = np.arange(0.0, 5.0, 1e-3)
    result = backdrive_analysis(t, np.zeros_like(t), 0.01 * np.ones_like(t), RADIUS_M)
    assert result.coulomb_friction_n is None and result.apparent_mass_kg is None
    assert any("no friction regression" in w for w in result.warnings)
    assert result.force_max_n == pytest.approx(0.01)


def test_bad_inputs():
    t = np.arange(0.0, 1.0, 1e-3)
    with pytest.raises(ValueError):
        backdrive_analysis(t, np.zeros(10), np.zeros(10), RADIUS_M)
    with pytest.raises(ValueError):
        backdrive_analysis(t, np.zeros_like(t), np.zeros_like(t), 0.0)
    with pytest.raises(ValueError):
        backdrive_analysis(t, np.zeros_like(t), np.zeros_like(t), RADIUS_M, free_space=np.zeros(t.size, bool))


def test_slow_motion_gets_a_longer_regression_window_and_an_unbiased_mass():
    """A slow hand accelerates little: the 50 ms acceleration is mostly quantisation noise there."""
    rng = np.random.default_rng(3)
    t = np.arange(0.0, 60.0, 0.001)
    w = 2 * np.pi * np.array([0.07, 0.11, 0.17])
    amps, phases = np.radians([20.0, 12.0, 6.0]), rng.uniform(0, 2 * np.pi, 3)
    theta = (amps * np.sin(np.outer(t, w) + phases)).sum(axis=1)
    v = (amps * w * np.cos(np.outer(t, w) + phases)).sum(axis=1) * RADIUS_M
    acc = (-amps * w**2 * np.sin(np.outer(t, w) + phases)).sum(axis=1) * RADIUS_M
    force = FC_N * np.sign(v) + B_N_S_PER_M * v + MASS_KG * acc + 0.01 * rng.standard_normal(t.size)
    link = quantise(np.degrees(theta))
    fixed = backdrive_analysis(t, link, force, RADIUS_M, resolution_deg=COUNT_DEG, regression_window_s=0.05)
    chosen = backdrive_analysis(t, link, force, RADIUS_M, resolution_deg=COUNT_DEG)
    print(
        f"\nslow motion: m {fixed.apparent_mass_kg:.4f} kg at 50 ms, {chosen.apparent_mass_kg:.4f} kg at "
        f"{chosen.regression_window_s * 1e3:.0f} ms (truth {MASS_KG:.4f} kg)"
    )
    assert chosen.regression_window_s > 0.05
    assert chosen.smoothing_window_s == pytest.approx(0.051)  # the statistics keep theirs
    assert fixed.apparent_mass_kg < 0.9 * MASS_KG  # the bias this guards against
    assert chosen.apparent_mass_kg == pytest.approx(MASS_KG, rel=0.10)
    lo, hi = chosen.ci95["apparent_mass_kg"]
    assert lo <= MASS_KG <= hi


def test_a_short_record_keeps_a_window_that_fits():
    t, link, force, _, _ = _motion(duration_s=0.5)
    result = backdrive_analysis(t, link, force, RADIUS_M, resolution_deg=COUNT_DEG)
    assert result.regression_window_s < 0.5


class _Rows:
    """A channel that can only be sliced (as the reader's file-backed columns are): it records each read's
    length and refuses to be turned into a whole array."""

    def __init__(self, data):
        self.data, self.reads = np.asarray(data), []

    def __len__(self):
        return self.data.size

    def __getitem__(self, key):
        assert isinstance(key, slice)
        out = self.data[key]
        self.reads.append(out.size)
        return out

    def __array__(self, *_, **__):
        raise AssertionError("read whole")


# the regression is solved from block QR factors: the whole record's least squares to rounding
REGRESSION = ("coulomb_friction_n", "viscous_damping_n_s_per_m", "apparent_mass_kg")


@pytest.mark.parametrize("block_rows", [3000, 65536])
@pytest.mark.parametrize(
    "options",
    [{}, {"resolution_deg": COUNT_DEG}, {"resolution_deg": COUNT_DEG, "regression_window_s": 0.1}],
    ids=["plain", "chosen-window", "given-window"],
)
def test_the_analysis_in_blocks_is_the_whole_records(block_rows, options):
    t, link, force, _, _ = _motion(duration_s=90.0)
    mask = np.ones(t.size, bool)
    mask[30_000:30_500] = mask[61_000:61_040] = False  # two contacts left out, one across a block edge
    whole = backdrive_analysis(t, link, force, RADIUS_M, free_space=mask, **options)
    link_rows, force_rows = _Rows(link), _Rows(force)
    blocks = backdrive_analysis_in_blocks(
        _Rows(t), link_rows, force_rows, RADIUS_M, free_space=mask, block_rows=block_rows, **options
    )
    for name in whole.__dataclass_fields__:
        got, want = getattr(blocks, name), getattr(whole, name)
        if name in REGRESSION:
            assert got == pytest.approx(want, rel=1e-9, abs=0.0), name
        elif name == "ci95":
            assert got.keys() == want.keys()
            for key in want:
                assert got[key] == pytest.approx(want[key], rel=1e-9, abs=0.0), key
        elif name == "r_squared":
            assert got == pytest.approx(want, rel=1e-12), name
        else:
            assert got == want, name  # the statistics, windows, counts and peak speed: exactly
    # by construction no read is longer than a block and its overlap (the 8x window, 401 samples, both sides)
    assert max(link_rows.reads + force_rows.reads) <= block_rows + 2 * (401 + 4)


def test_the_kinematics_at_samples_are_the_whole_records():
    t, link, force, _, _ = _motion(duration_s=30.0)
    idx = np.array([0, 3, 1999, 2000, 2001, 15_000, t.size - 2, t.size - 1])
    v, a, window = tip_kinematics(t, link, RADIUS_M, smoothing_window_s=0.2)
    smooth = signal.savgol_filter(force, window, 3, mode="interp")
    v_at, a_at, f_at, window_at = tip_kinematics_at(
        _Rows(t), _Rows(link), _Rows(force), idx, RADIUS_M, smoothing_window_s=0.2, block_rows=2000
    )
    assert window_at == window
    assert np.array_equal(v_at, v[idx]) and np.array_equal(a_at, a[idx]) and np.array_equal(f_at, smooth[idx])


def test_the_analysis_in_blocks_refuses_what_the_whole_one_does():
    t = np.arange(0.0, 1.0, 0.001)
    for bad, match in (
        ((t, np.zeros(t.size - 1), np.zeros(t.size)), "same length"),
        ((t**2, np.zeros_like(t), np.zeros_like(t)), "uniformly"),
    ):
        with pytest.raises(ValueError, match=match):
            backdrive_analysis_in_blocks(*bad, RADIUS_M)
        with pytest.raises(ValueError, match=match):
            backdrive_analysis(*bad, RADIUS_M)
    with pytest.raises(ValueError, match="no free-space"):
        backdrive_analysis_in_blocks(t, t, t, RADIUS_M, free_space=np.zeros(t.size, bool))
