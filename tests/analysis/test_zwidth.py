"""The Z-width measures (oscillation, passivity observer, the grid's boundary) and the predicted loop,
checked against independent code: a scipy discretisation of the same loop and a direct simulation."""

from __future__ import annotations

import math

import numpy as np
import pytest
from scipy import signal

from coactbench.analysis.zwidth import (
    ContactLimits,
    HandModel,
    LoopModel,
    Press,
    RotorModel,
    StickSlip,
    closed_loop_poles,
    continuous_model,
    dominant_frequency_hz,
    grid_boundary,
    limit_cycle,
    oscillation,
    passivity_observer,
    point_verdict,
    poles_verdict,
    predicted_boundary,
    rotor_describing_function,
)

LOOP = LoopModel(
    plant_num=(179.2, 41386.0),
    plant_den=(1.0, 240.4, 43170.0),
    plant_delay_s=0.007,
    command_period_s=0.01,
    measurement_delay_s=0.001,
    link_mass_kg=1693.63e-6 / 0.16**2,
    viscous_n_s_per_m=0.6,
    contact_stiffness_n_per_m=2.0e6,
    contact_damping_n_s_per_m=20.0,
)
LIGHT = HandModel(0.1, 1.0, 1.0)
FIRM = HandModel(0.3, 3.0, 3.0)


def test_oscillation_amplitude_growth_and_frequency_of_a_known_signal():
    fs = 1000.0
    t = np.arange(0, 1.2, 1 / fs)
    rng = np.random.default_rng(1)
    # a 27.3 Hz oscillation of 0.2 N on a slow trend, plus noise: the trend is no oscillation
    force = 2.0 + 0.3 * t + 0.2 * np.sin(2 * np.pi * 27.3 * t) + rng.normal(0, 0.005, t.size)
    osc = oscillation(force, force / 3.0, force, fs, (5.0, 55.0))
    assert osc.amplitude_n == pytest.approx(0.2, rel=0.03)
    assert osc.growth_ratio == pytest.approx(1.0, abs=0.05)
    assert osc.frequency_hz == pytest.approx(27.3, rel=0.01)
    growing = 2.0 + 0.02 * np.exp(3.0 * t) * np.sin(2 * np.pi * 20 * t)
    assert oscillation(growing, growing, growing, fs, (5.0, 55.0)).growth_ratio > 5


def test_no_peak_in_the_band_is_no_frequency():
    t = np.arange(0, 1.0, 1e-3)
    assert dominant_frequency_hz(np.sin(2 * np.pi * 1.0 * t) * t, 1000.0, (5.0, 55.0)) is None


def test_passivity_observer_of_a_spring_and_of_an_energy_source():
    t = np.linspace(0, 1, 2001)
    y = 1.0 - np.cos(2 * np.pi * t)  # in and out again (mm)
    spring = passivity_observer(2.0 * y, y)  # F = k·y: stores and returns the energy
    assert spring.min() >= -1e-9 and spring.max() == pytest.approx(4.0, rel=1e-3)  # ½·k·y²: k=2, y=2
    assert spring[-1] == pytest.approx(0.0, abs=1e-6)
    # a force leading the motion pushes the hand out: energy flows out at the port
    v = np.gradient(y, t)
    source = passivity_observer(-0.5 * v, y)
    assert source.min() < -0.1


def test_grid_boundary_brackets():
    b = grid_boundary(0.0, [0.5, 1.0, 2.0, 4.0], [False, False, True, True], [30.0, 28.0, None, None])
    assert (b.max_unstable_k_n_per_mm, b.min_stable_k_n_per_mm, b.frequency_hz) == (1.0, 2.0, 28.0)
    assert b.estimate_n_per_mm == pytest.approx(math.sqrt(2.0))
    # a stable point below an unstable one does not count: the boundary is above every unstable K
    b = grid_boundary(0.0, [0.5, 1.0, 2.0], [True, False, True], [None, 30.0, None])
    assert b.min_stable_k_n_per_mm == 2.0
    assert grid_boundary(0.0, [1.0, 2.0], [True, True], [None, None]).estimate_n_per_mm is None


def _poles_by_scipy(loop: LoopModel, hand: HandModel, k_n_per_mm: float, b_n_s_per_m: float, sub: int = 10):
    """The same loop discretised independently: scipy's ZOH at T/sub, the delay as whole sub-steps of a
    shift register, the law at each command tick; the period's map built column by column, its eigenvalues."""
    a, b, c = continuous_model(loop, hand)
    h = loop.command_period_s / sub
    phi, gam, *_ = signal.cont2discrete((a, b[:, None], c[None, :], np.zeros((1, 1))), h, method="zoh")
    delay = int(round((loop.plant_delay_s + loop.measurement_delay_s) / h))
    n = a.shape[0]
    kk, bt = k_n_per_mm * 1000.0, b_n_s_per_m / loop.command_period_s

    def one_period(state: np.ndarray) -> np.ndarray:
        x, hist, x_adm = state[:n].copy(), list(state[n : n + delay]), state[-1]
        x_adm = (bt * x_adm + float(c @ x)) / (kk + bt)  # F = c·x at the tick (its age is in the delay)
        for _ in range(sub):
            hist = [x_adm, *hist]  # this sub-step's (held) input ...
            x = phi @ x + gam[:, 0] * hist[delay]  # ... and the one the plant sees, `delay` sub-steps old
            hist = hist[:delay]
        return np.concatenate((x, hist, [x_adm]))

    size = n + delay + 1
    period = np.column_stack([one_period(np.eye(size)[:, j]) for j in range(size)])
    return np.linalg.eigvals(period)


@pytest.mark.parametrize("delay_s", [0.007, 0.014])
@pytest.mark.parametrize(("hand", "k", "b"), [(LIGHT, 0.8, 0.0), (LIGHT, 2.0, 3.0), (FIRM, 3.0, 0.0)])
def test_the_closed_loop_poles_match_an_independent_discretisation(delay_s, hand, k, b):
    loop = LOOP.with_delay(delay_s)
    ours = poles_verdict(closed_loop_poles(loop, hand, k, b), loop.command_period_s)
    theirs = _poles_by_scipy(loop, hand, k, b)
    assert ours.spectral_radius == pytest.approx(float(np.max(np.abs(theirs))), rel=1e-6)
    dominant = theirs[np.argmax(np.abs(theirs))]
    assert ours.frequency_hz == pytest.approx(abs(np.angle(dominant)) / (2 * np.pi * 0.01), rel=1e-6)


def _simulated_growth_per_s(loop: LoopModel, hand: HandModel, k_n_per_mm: float, b_n_s_per_m: float) -> float:
    """A direct simulation of the sampled-data loop (fine steps of the continuous part, the law at
    each command tick on a force as old as the model says): the decay or growth of an initial push."""
    from scipy.linalg import expm

    a, b, c = continuous_model(loop, hand)
    dt, t_cmd = 1e-4, loop.command_period_s
    n_cmd, delay = int(round(t_cmd / dt)), int(round((loop.plant_delay_s + loop.measurement_delay_s) / dt))
    # each fine step exact for its held input (explicit Euler would pump the stiff contact's mode)
    m = np.zeros((a.shape[0] + 1, a.shape[0] + 1))
    m[:-1, :-1], m[:-1, -1] = a, b
    e = expm(m * dt)
    ad, bd = e[:-1, :-1], e[:-1, -1]
    x = np.zeros(a.shape[0])
    x[-2] = 1e-4  # the link pushed in by 0.1 mm
    k, bt = k_n_per_mm * 1000.0, b_n_s_per_m / t_cmd
    history, x_adm, u, peaks = [0.0] * delay, 0.0, 0.0, []
    for tick in range(60):
        x_adm = (bt * x_adm + float(c @ x)) / (k + bt)
        u = x_adm
        for _ in range(n_cmd):
            history.append(u)
            x = ad @ x + bd * history.pop(0)
        peaks.append(abs(float(c @ x)))
        del tick
    early, late = max(peaks[10:30]), max(peaks[40:60])
    return math.log(late / early) / (30 * t_cmd)


@pytest.mark.parametrize(("hand", "k", "b"), [(LIGHT, 0.7, 0.0), (LIGHT, 1.4, 0.0), (FIRM, 2.5, 3.0), (FIRM, 4.5, 3.0)])
def test_the_poles_say_what_a_direct_simulation_does(hand, k, b):
    verdict = poles_verdict(closed_loop_poles(LOOP, hand, k, b), LOOP.command_period_s)
    growth = _simulated_growth_per_s(LOOP, hand, k, b)
    assert (growth < 0) == verdict.stable
    assert growth == pytest.approx(verdict.growth_per_s, abs=0.25 * abs(verdict.growth_per_s) + 2.0)


def test_the_predicted_boundary_is_where_the_poles_cross_the_unit_circle():
    pb = predicted_boundary(LOOP, FIRM, 0.0, (0.05, 50.0))
    assert pb.min_stable_k_n_per_mm is not None and not pb.below_range
    above = poles_verdict(closed_loop_poles(LOOP, FIRM, pb.min_stable_k_n_per_mm * 1.001, 0.0), 0.01)
    below = poles_verdict(closed_loop_poles(LOOP, FIRM, pb.min_stable_k_n_per_mm * 0.999, 0.0), 0.01)
    assert above.stable and not below.stable
    assert pb.frequency_hz == pytest.approx(below.frequency_hz, rel=1e-3)
    # damping widens the range; twice the delay narrows it
    assert predicted_boundary(LOOP, FIRM, 3.0, (0.05, 50.0)).min_stable_k_n_per_mm < pb.min_stable_k_n_per_mm
    slow = predicted_boundary(LOOP.with_delay(0.014), FIRM, 0.0, (0.05, 50.0))
    assert slow.min_stable_k_n_per_mm > pb.min_stable_k_n_per_mm
    # a wall stable down to the range's low end says so
    assert predicted_boundary(LOOP, LIGHT, 30.0, (0.05, 50.0)).below_range


# the built-in rig's rotor (rigs/paper-usm.yaml sim.usm) at the 0.16 m tip
TIP_M_PER_DEG = math.radians(1.0) * 0.16
PAPER_ROTOR = RotorModel(0.2 * TIP_M_PER_DEG, 0.05 * TIP_M_PER_DEG, 0.03, 0.10)


def test_a_rotor_without_stick_slip_passes_every_oscillation_whole():
    free = RotorModel(0.0, 0.0, 0.03, 0.0)
    n = rotor_describing_function(free, np.array([1e-5, 1e-3]), np.array([7.0, 31.0, 48.0]))
    np.testing.assert_allclose(n, 1.0, rtol=0, atol=1e-9)


def _simulators_rotor_fundamental(amplitude_deg: float, frequency_hz: float) -> complex:
    """The simulator's own rotor (devices/sim/usm.Rotor, written apart from the analysis) behind an
    integrator plant fed so that its output is exactly A·sin(2πft): the rotor's fundamental over it."""
    from coactbench.devices.sim.usm import Rotor
    from coactbench.rig import load_rig

    physics = load_rig().config.sim.usm
    dt = 1e-4
    rotor = Rotor(physics, np.zeros((1, 1)), np.ones(1), [1.0], dt)
    rotor.reset(0.0)
    x = [0.0]
    w = 2 * math.pi * frequency_hz
    n = int(math.ceil(4 / frequency_hz / dt))
    start = n * dt - 3 / frequency_hz
    acc_r = acc_y = 0j
    for i in range(1, n + 1):
        t = i * dt
        y = amplitude_deg * math.sin(w * t)
        position = rotor.step(x, (y - x[0]) / dt, 0.0)
        if t > start:
            e = complex(math.cos(w * t), -math.sin(w * t))
            acc_r += position * e
            acc_y += y * e
    return acc_r / acc_y


@pytest.mark.parametrize(("amplitude_deg", "frequency_hz"), [(0.02, 30.0), (0.05, 30.0), (0.3, 12.0), (1.0, 40.0)])
def test_the_describing_function_is_the_simulators_rotor(amplitude_deg, frequency_hz):
    ours = rotor_describing_function(PAPER_ROTOR, np.array([amplitude_deg * TIP_M_PER_DEG]), np.array([frequency_hz]))[
        0, 0
    ]
    theirs = _simulators_rotor_fundamental(amplitude_deg, frequency_hz)
    assert abs(ours - theirs) < 1e-6


def test_the_describing_function_is_zero_while_stuck_and_one_far_beyond_the_stiction():
    n = rotor_describing_function(PAPER_ROTOR, PAPER_ROTOR.stiction_m * np.array([0.05, 200.0]), np.array([6.0]))
    assert abs(n[0, 0]) < 1e-9  # a slow, small motion never breaks the rotor free
    assert abs(n[1, 0]) == pytest.approx(1.0, abs=0.01)


def test_stiction_holds_walls_the_linear_loop_cannot_and_a_large_excitation_undoes_it():
    linear = predicted_boundary(LOOP, FIRM, 0.0, (0.05, 50.0)).min_stable_k_n_per_mm
    held = predicted_boundary(LOOP, FIRM, 0.0, (0.05, 50.0), stick=StickSlip(PAPER_ROTOR, 0.3))
    harder = predicted_boundary(LOOP, FIRM, 0.0, (0.05, 50.0), stick=StickSlip(PAPER_ROTOR, 0.6))
    assert held.min_stable_k_n_per_mm < harder.min_stable_k_n_per_mm < linear
    huge = predicted_boundary(LOOP, FIRM, 0.0, (0.05, 50.0), stick=StickSlip(PAPER_ROTOR, 1000.0))
    assert huge.min_stable_k_n_per_mm == pytest.approx(linear, rel=0.01)
    # a point the linear loop calls unstable, held by the rotor's stiction at 0.3 N
    k = 0.5 * (held.min_stable_k_n_per_mm + linear)
    assert not point_verdict(LOOP, FIRM, k, 0.0).stable
    assert point_verdict(LOOP, FIRM, k, 0.0, StickSlip(PAPER_ROTOR, 0.3)).stable


# ---- the model's limit cycle ------------------------------------------------------------------------
UNBOUNDED = ContactLimits(coulomb_n=0.0, holding_n=math.inf, speed_limit_m_per_s=math.inf, stall_n=math.inf)
# the built-in rig's (coactbench/rigs/paper-usm.yaml), at the 0.16 m tip
PAPER_LIMITS = ContactLimits(
    coulomb_n=0.28, holding_n=0.64 / 0.16, speed_limit_m_per_s=math.radians(720.0) * 0.16, stall_n=1.0 / 0.16
)


def _cycle(hand, k, b, limits, stick=None, window_s=(0.05, 0.35)):
    """The model's cycle under the example's press (2 N at 10 N/s), read at 1 kHz in the kind's band."""
    return limit_cycle(
        LOOP, hand, k, b, Press(2.0, 10.0), limits, stick, sample_hz=1000, band_hz=(5, 55), window_s=window_s
    )


def test_inside_the_boundary_the_model_rests_on_the_wall():
    k_min = predicted_boundary(LOOP, FIRM, 3.0, (0.05, 50.0)).min_stable_k_n_per_mm
    assert k_min is not None
    assert _cycle(FIRM, 2.0 * k_min, 3.0, PAPER_LIMITS, window_s=(0.6, 1.6)).amplitude_n < 0.01


def test_far_outside_lost_contacts_bound_the_oscillation_below_the_poles_frequency():
    """The light grip on K 0.4 N/mm: the poles say 31 Hz and growth of 40/s, but the wall outruns the
    link within a cycle and the link bounces between it and the hand: a bounded cycle between the
    hand-and-link resonance, sqrt(k_h/m)/2pi = 12.4 Hz, and the poles' frequency."""
    verdict = point_verdict(LOOP, LIGHT, 0.4, 0.0)
    stick = StickSlip(PAPER_ROTOR, 0.3)
    cycle = _cycle(LIGHT, 0.4, 0.0, PAPER_LIMITS, stick)
    resonance_hz = math.sqrt(LIGHT.stiffness_n_per_mm * 1000.0 / (LIGHT.mass_kg + LOOP.link_mass_kg)) / (2 * math.pi)
    assert cycle.frequency_hz is not None
    assert resonance_hz < cycle.frequency_hz < 0.75 * verdict.frequency_hz
    assert 0.3 < cycle.amplitude_n < 4.0  # bounded by the holding force, not growing without end
    unbounded = _cycle(LIGHT, 0.4, 0.0, UNBOUNDED)
    assert unbounded.amplitude_n > 10 * cycle.amplitude_n  # without the USM's limits nothing bounds it
