"""coactbench.lti checked against independent code: scipy.signal (cont2discrete, lsim, step) and python-control."""

from __future__ import annotations

import ast
import math
from pathlib import Path

import control
import numpy as np
import pytest
from scipy import signal

from coactbench import lti

PAPER_NUM = (179.2, 41386.0)
PAPER_DEN = (1.0, 240.4, 43170.0)
PAPER_DELAY_S = 0.007
# a proper (not strictly) third-order model with a feedthrough, and a non-monic denominator
THIRD_NUM = (0.5, 30.0, 900.0, 250000.0)
THIRD_DEN = (2.0, 400.0, 90000.0, 500000.0)


def _held_input(n: int, seed: int = 0) -> np.ndarray:
    rng = np.random.default_rng(seed)
    return rng.uniform(-2.0, 2.0, n)


def _lsim_delayed_held(num, den, delay_s: float, u: np.ndarray, ts: float, fine: int) -> np.ndarray:
    """The samples of T(s)·e^(-sτ) driven by u held over each ts, by lsim on a grid ts/fine.

    The delayed held input is itself piecewise constant on the fine grid when τ is a whole
    number of fine steps, so ZOH lsim is exact there; the output is read at the samples.
    """
    dt = ts / fine
    shift = round(delay_s / dt)
    assert abs(shift * dt - delay_s) < 1e-12
    u_fine = np.repeat(u, fine)
    delayed = np.concatenate((np.zeros(shift), u_fine[: u_fine.size - shift]))
    t = np.arange(u_fine.size) * dt
    _, y, _ = signal.lsim((list(num), list(den)), delayed, t, interp=False)
    return y[::fine]


# --------------------------------------------------------------------------- discretisation


def test_split_delay():
    assert lti.split_delay(0.007, 1e-3) == (7, 0.0)
    d, f = lti.split_delay(0.007, 0.01)
    assert d == 0 and f == pytest.approx(0.007)
    d, f = lti.split_delay(0.0025, 1e-3)
    assert d == 2 and f == pytest.approx(0.5e-3)
    with pytest.raises(ValueError):
        lti.split_delay(-1e-3, 1e-3)


@pytest.mark.parametrize("t", [1e-4, 1e-3, 1e-2])
def test_zoh_pair_matches_cont2discrete(t):
    a, b, c, d = signal.tf2ss(PAPER_NUM, PAPER_DEN)
    phi, gamma = lti.zoh(a, b, t)
    phi_ref, gamma_ref, *_ = signal.cont2discrete((a, b, c, d), t, method="zoh")
    np.testing.assert_allclose(phi, phi_ref, rtol=1e-12, atol=1e-14)
    np.testing.assert_allclose(gamma, gamma_ref, rtol=1e-12, atol=1e-14)
    # a vector B gives a vector Γ
    assert lti.zoh(a, b[:, 0], t)[1].shape == (2,)


def test_expm_matches_a_diagonalised_exponential():
    m = np.array([[-1.0, 2.0], [0.0, -3.0]])
    w, v = np.linalg.eig(m)
    expected = v @ np.diag(np.exp(w)) @ np.linalg.inv(v)
    np.testing.assert_allclose(lti.expm(m), expected, rtol=1e-13)


@pytest.mark.parametrize("norm", [1e-6, 1e-2, 0.2, 0.9, 2.0, 5.0, 40.0, 300.0])
@pytest.mark.parametrize("n", [1, 2, 3, 5])
def test_expm_matches_scipy_at_every_pade_degree_and_with_squarings(n, norm):
    """Each 1-norm band picks another Padé degree (3, 5, 7, 9, 13) or squarings: each against scipy."""
    from scipy import linalg

    rng = np.random.default_rng(n)
    for _ in range(10):
        m = rng.normal(size=(n, n)) - np.eye(n)  # mostly stable, as the plants are
        m *= norm / np.max(np.sum(np.abs(m), axis=0))
        expected = linalg.expm(m)
        scale = np.max(np.abs(expected))
        # the exponential's own condition grows with the norm: so does what two good algorithms differ by
        np.testing.assert_allclose(lti.expm(m), expected, rtol=0, atol=1e-13 * max(1.0, norm) * scale)


def test_expm_refuses_a_non_finite_matrix():
    with pytest.raises(ValueError, match="non-finite"):
        lti.expm(np.array([[0.0, np.nan], [0.0, 0.0]]))


@pytest.mark.parametrize("num, den", [(PAPER_NUM, PAPER_DEN), (THIRD_NUM, THIRD_DEN)])
@pytest.mark.parametrize("ts", [1e-3, 1e-2])
def test_discretise_zoh_without_delay_matches_cont2discrete(num, den, ts):
    b, a = lti.discretise_zoh(num, den, 0.0, ts)
    bd, ad, _ = signal.cont2discrete((num, den), ts, method="zoh")
    n = len(den)
    np.testing.assert_allclose(a, ad, rtol=1e-11, atol=1e-13)
    np.testing.assert_allclose(b[:n], np.ravel(bd), rtol=1e-9, atol=1e-12)
    np.testing.assert_allclose(b[n:], 0.0, atol=1e-12)


def test_discretise_foh_matches_cont2discrete():
    b, a = lti.discretise_foh(PAPER_NUM, PAPER_DEN, 1e-3)
    bd, ad, _ = signal.cont2discrete((PAPER_NUM, PAPER_DEN), 1e-3, method="foh")
    np.testing.assert_allclose(a, ad, rtol=1e-11, atol=1e-13)
    np.testing.assert_allclose(np.trim_zeros(b, "b"), np.ravel(bd), rtol=1e-9, atol=1e-12)


@pytest.mark.parametrize(
    "num, den, delay_s, ts, fine",
    [
        (PAPER_NUM, PAPER_DEN, 0.007, 1e-3, 10),  # the paper's 7 ms, whole samples at 1 kHz
        (PAPER_NUM, PAPER_DEN, 0.007, 1e-2, 10),  # 7 ms at 100 Hz: 0.7 of a sample
        (PAPER_NUM, PAPER_DEN, 0.0025, 1e-3, 10),  # 2.5 samples
        (PAPER_NUM, PAPER_DEN, 0.0, 1e-3, 1),
        (THIRD_NUM, THIRD_DEN, 0.007, 1e-2, 10),  # feedthrough with a fractional delay
        (THIRD_NUM, THIRD_DEN, 0.004, 1e-3, 1),  # feedthrough, whole samples
    ],
)
def test_simulate_with_a_delay_is_exact_against_lsim(num, den, delay_s, ts, fine):
    u = _held_input(300)
    y = lti.simulate(num, den, delay_s, u, ts)
    expected = _lsim_delayed_held(num, den, delay_s, u, ts, fine)
    scale = float(np.max(np.abs(expected)))
    np.testing.assert_allclose(y, expected, rtol=0, atol=1e-9 * scale)


def test_simulate_agrees_with_python_control_forced_response():
    """Zero-delay ZOH simulation against control's own discretisation of the same system."""
    ts = 1e-3
    u = _held_input(400, seed=3)
    sysd = control.sample_system(control.tf(list(PAPER_NUM), list(PAPER_DEN)), ts, method="zoh")
    response = control.forced_response(sysd, T=np.arange(u.size) * ts, U=u)
    np.testing.assert_allclose(
        lti.simulate(PAPER_NUM, PAPER_DEN, 0.0, u, ts), np.ravel(response.outputs), rtol=0, atol=1e-9
    )


def test_zoh_delayed_is_the_sum_of_its_parts():
    companion = lti.Companion(PAPER_DEN)
    held = lti.zoh_delayed(companion.a_mat, companion.b_vec, 0.01, 0.007, rate=companion.w0)
    assert held.whole_samples == 0 and held.fraction_s == pytest.approx(0.007)
    phi, gamma = lti.zoh(companion.a_mat, companion.b_vec, 0.01 * companion.w0)
    np.testing.assert_allclose(held.phi, phi, rtol=1e-12)
    # a constant input gives the whole-period Γ, however the delay splits it
    np.testing.assert_allclose(held.gamma0 + held.gamma1, gamma, rtol=1e-10)


# --------------------------------------------------------------------------- frequency response


def test_frequency_response_matches_python_control():
    freq = np.geomspace(0.1, 500.0, 200)
    omega = 2 * np.pi * freq
    response = control.frequency_response(control.tf(list(PAPER_NUM), list(PAPER_DEN)), omega)
    expected = np.ravel(response.magnitude) * np.exp(1j * (np.ravel(response.phase) - omega * PAPER_DELAY_S))
    got = lti.frequency_response(PAPER_NUM, PAPER_DEN, PAPER_DELAY_S, freq)
    np.testing.assert_allclose(got, expected, rtol=1e-12)
    assert got.shape == freq.shape
    assert complex(lti.frequency_response(PAPER_NUM, PAPER_DEN, 0.0, 0.0)) == pytest.approx(41386.0 / 43170.0)


def test_frequency_response_of_the_pade_model_at_low_frequency():
    model = lti.Lti(PAPER_NUM, PAPER_DEN, PAPER_DELAY_S)
    freq = np.array([0.5, 2.0, 10.0])
    pade = model.to_control(pade_order=6)
    expected = np.array([complex(pade(1j * 2 * np.pi * f)) for f in freq])
    np.testing.assert_allclose(model.frequency_response(freq), expected, rtol=1e-8)


def test_cutoff_matches_control_bandwidth():
    drop_db = 20 * math.log10(1 / math.sqrt(2))
    for num, den in ((PAPER_NUM, PAPER_DEN), (THIRD_NUM, THIRD_DEN)):
        bw = control.bandwidth(control.tf(list(num), list(den)), dbdrop=drop_db)
        assert lti.cutoff_hz(num, den) == pytest.approx(bw / (2 * math.pi), rel=1e-6)
    # a negative gain has the same cut-off (control.bandwidth misses it)
    negative = tuple(-v for v in PAPER_NUM)
    assert lti.cutoff_hz(negative, PAPER_DEN) == pytest.approx(lti.cutoff_hz(PAPER_NUM, PAPER_DEN), rel=1e-12)
    assert lti.cutoff_hz(PAPER_NUM, PAPER_DEN) == pytest.approx(53.9, abs=0.05)
    assert lti.cutoff_hz((1.0, 0.0), (1.0, 1.0)) is None  # a high-pass never falls 3 dB below its DC 0


# --------------------------------------------------------------------------- step response


@pytest.mark.parametrize("num, den", [(PAPER_NUM, PAPER_DEN), (THIRD_NUM, THIRD_DEN)])
def test_step_response_matches_python_control(num, den):
    t = np.linspace(0.0, 0.2, 2001)
    expected = np.ravel(control.step_response(control.tf(list(num), list(den)), T=t).outputs)
    np.testing.assert_allclose(lti.step_response(num, den, 0.0, t), expected, rtol=0, atol=1e-9)


@pytest.mark.parametrize("delay_s", [0.007, 0.00733])
def test_step_response_is_delayed_exactly(delay_s):
    """y(t + τ) of the delayed model is control's undelayed y(t), for any τ (also off the grid)."""
    t = np.linspace(0.0, 0.1, 1001)
    expected = np.ravel(control.step_response(control.tf(list(PAPER_NUM), list(PAPER_DEN)), T=t).outputs)
    np.testing.assert_allclose(lti.step_response(PAPER_NUM, PAPER_DEN, delay_s, t + delay_s), expected, atol=1e-9)
    before = lti.step_response(PAPER_NUM, PAPER_DEN, delay_s, np.array([0.0, delay_s * 0.99]))
    np.testing.assert_array_equal(before, 0.0)
    # scattered times (not a uniform grid) give the same values
    scattered = np.array([0.05, 0.011, 0.0301])
    np.testing.assert_allclose(
        lti.step_response(PAPER_NUM, PAPER_DEN, delay_s, scattered),
        np.interp(scattered - delay_s, t, expected),
        atol=2e-4,
    )


def test_first_reach_against_a_fine_scipy_step():
    t = np.linspace(0, 1.0, 20001)
    _, y = signal.step(signal.lti(PAPER_NUM, PAPER_DEN), T=t)
    final = PAPER_NUM[-1] / PAPER_DEN[-1]
    grid_first = t[np.nonzero(y >= final)[0][0]]
    reach = lti.first_reach_s(PAPER_NUM, PAPER_DEN, PAPER_DELAY_S)
    # the grid's first sample at or past the crossing is at most one grid step (50 µs) late
    assert grid_first - 50e-6 <= reach - PAPER_DELAY_S <= grid_first
    assert float(lti.step_response(PAPER_NUM, PAPER_DEN, 0.0, [reach - PAPER_DELAY_S])[0]) == pytest.approx(
        final, abs=1e-9
    )
    assert reach == pytest.approx(0.0141, abs=1e-4)  # the paper's T(s): 7 ms delay + 7.06 ms to the final value


def test_first_reach_of_an_overdamped_response_is_where_it_is_largest():
    reach = lti.first_reach_s((1.0,), (1.0, 3.0, 1.0), 0.0, horizon_s=2.0)
    assert reach == pytest.approx(2.0)


# --------------------------------------------------------------------------- the model


def test_lti_properties_match_python_control():
    model = lti.Lti(PAPER_NUM, PAPER_DEN, PAPER_DELAY_S)
    plant = model.to_control()
    wn, zeta, _ = control.damp(plant, doprint=False)
    assert model.natural_frequency_hz == pytest.approx(wn[0] / (2 * math.pi), rel=1e-12)
    assert model.damping_ratio == pytest.approx(zeta[0], rel=1e-12)
    assert model.dc_gain == pytest.approx(float(control.dcgain(plant)), rel=1e-12)
    assert model.is_stable
    np.testing.assert_allclose(np.sort_complex(model.poles), np.sort_complex(plant.poles()), rtol=1e-12)
    back = lti.Lti.from_control(plant, PAPER_DELAY_S)
    assert back == model
    assert lti.natural_frequency_and_damping((1.0, 2.0, 3.0, 4.0)) == (None, None)


def test_lti_validates_and_normalises():
    model = lti.Lti([1, 2], np.array([1.0, 3.0, 2.0]), 0)
    assert model.num == (1.0, 2.0) and model.den == (1.0, 3.0, 2.0) and model.delay_s == 0.0
    with pytest.raises(ValueError, match="proper"):
        lti.Lti((1.0, 0.0, 0.0), (1.0, 1.0))
    with pytest.raises(ValueError, match="leading"):
        lti.Lti((1.0,), (0.0, 1.0))
    with pytest.raises(ValueError, match="delay"):
        lti.Lti((1.0,), (1.0, 1.0), -1e-3)
    simulated = model.simulate(np.ones(5), 0.1)
    np.testing.assert_allclose(simulated, lti.simulate(model.num, model.den, 0.0, np.ones(5), 0.1))


def test_lti_is_the_bottom_layer():
    """lti imports no other coactbench module, and the analysis imports no project module but lti."""
    root = Path(lti.__file__).parent

    def project_imports(path: Path) -> set[str]:
        names = set()
        for node in ast.walk(ast.parse(path.read_text())):
            if isinstance(node, ast.ImportFrom) and node.module is None:  # from .. import lti
                names.update("." * node.level + alias.name for alias in node.names)
            elif isinstance(node, ast.ImportFrom) and (node.level > 0 or node.module.startswith("coactbench")):
                names.add("." * node.level + node.module)
            elif isinstance(node, ast.Import):
                names.update(alias.name for alias in node.names if alias.name.startswith("coactbench"))
        return names

    assert project_imports(root / "lti.py") == set()
    for path in (root / "analysis").glob("*.py"):
        outside = {name for name in project_imports(path) if name.startswith(("..", "coactbench"))}
        assert outside <= {"..lti", "coactbench.lti"}, (path.name, outside)


# ---- T(s) as text ---------------------------------------------------------------------------------


@pytest.mark.parametrize(
    "num, den, delay",
    [
        ([179.2, 41386.0], [1.0, 240.4, 43170.0], 0.007),
        ([1.0], [1.0, 1.0], 0.0),
        ([-2.5, 0.0, 3.0], [2.0, 0.0, 1.0, 4.0], 0.0125),
    ],
)
def test_format_and_parse_round_trip(num, den, delay):
    text = lti.format_tf(num, den, delay)
    got_num, got_den, got_delay = lti.parse_tf(text)
    assert got_num == pytest.approx(num) and got_den == pytest.approx(den)
    assert (got_delay or 0.0) == pytest.approx(delay)


def test_parse_reads_the_coefficient_lists_and_the_reports_unicode():
    assert lti.parse_tf("179.2 41386 / 1 240.4 43170") == ([179.2, 41386.0], [1.0, 240.4, 43170.0], None)
    assert lti.parse_tf("179.2, 41386 / 1, 240.4, 43170")[1] == [1.0, 240.4, 43170.0]
    num, den, delay = lti.parse_tf("e^(−0.007 s)·(179.2 s + 41386) / (s² + 240.4 s + 43170)")
    assert (num, den, delay) == ([179.2, 41386.0], [1.0, 240.4, 43170.0], 0.007)
    for bad in ("1 2 3", "(s + ) / (s + 1)", "(1) / (s + x)"):
        with pytest.raises(ValueError):
            lti.parse_tf(bad)


@pytest.mark.parametrize(
    "num, den",
    [
        ([179.2, 41386.0], [1.0, 240.4, 43170.0]),
        ([2.0, 3.0, 4.0], [2.0, 5.0, 1.0]),
        ([5.0], [1.0, 2.0]),
        ([1.0], [3.0]),
        ([1.0, 2.0], [1.0, 3.0, 3.0, 1.0]),
    ],
)
def test_tf2ss_is_scipys_realisation(num, den):
    for got, want in zip(lti.tf2ss(num, den), signal.tf2ss(num, den)):
        assert got.shape == want.shape
        np.testing.assert_allclose(got, want, rtol=1e-15, atol=1e-15)


def test_expm_of_a_badly_scaled_stiff_matrix_matches_an_ode_solution():
    """The z-width loop's Van Loan matrix: 1-norm 1e9 (a stiff contact beside a slow link) with
    eigenvalues below 30. Plain scaling and squaring loses every digit on it; balanced it does not."""
    from scipy.integrate import solve_ivp

    m = np.zeros((5, 5))
    m[0, :] = [-4.808e-01, -8.634e01, 0.0, 0.0, 2.0e-03]
    m[1, 0] = m[2, 3] = 2.0e-03
    m[3, :] = [4.314e06, 9.944e08, -2.409e04, -2.600e-01, 4.314e01]
    exact = np.column_stack(
        [
            solve_ivp(lambda _t, x: m @ x, (0.0, 1.0), np.eye(5)[:, j], method="Radau", rtol=1e-12, atol=1e-14).y[:, -1]
            for j in range(5)
        ]
    )
    np.testing.assert_allclose(lti.expm(m), exact, rtol=0, atol=1e-9 * np.max(np.abs(exact)))
