"""The simulated USM's rotor and encoders (devices/sim/usm.py, decision 0010), one effect at a time.

Each test drives the rotor behind a first-order plant (y' = 100 (u - y), in degrees) or the
World, with every other nonlinearity off, and checks the effect against its own arithmetic.
"""

from __future__ import annotations

import math

import numpy as np
import pytest
from scipy import signal

from coactbench.devices.sim.hand import Hand
from coactbench.devices.sim.usm import Rotor
from coactbench.devices.sim.world import World
from coactbench.rig import EncoderPhysics, UsmPhysics, load_rig

DT = 1e-4
A, B, C = np.array([[-100.0]]), np.array([100.0]), [1.0]


def rotor(**physics) -> Rotor:
    r = Rotor(UsmPhysics(**{"speed_limit_rpm": 1e6, **physics}), A, B, C, DT)
    r.reset(0.0)
    return r


def drive(r: Rotor, u_of_t, seconds: float, load_n_m: float = 0.0, x0: float = 0.0):
    """(rotor, plant output) per step; u_of_t(t) the plant's input."""
    x = [x0]
    out = []
    for i in range(int(round(seconds / DT))):
        out.append((r.step(x, u_of_t(i * DT), load_n_m), x[0]))
    return np.array(out)


def test_without_nonlinearities_the_rotor_is_exactly_the_plant():
    u = lambda t: 2.0 if t > 0.01 else 0.0  # noqa: E731
    got = drive(rotor(), u, 0.1)
    np.testing.assert_allclose(got[:, 0], got[:, 1], atol=1e-12)
    # the plant against scipy's own ZOH of y' = 100 (u - y): each step returns the state after it
    ad, bd, cd, dd, _ = signal.cont2discrete((A, B.reshape(1, 1), np.array([C]), np.zeros((1, 1))), DT, "zoh")
    inputs = np.array([u(i * DT) for i in range(got.shape[0] + 1)])
    _, want, _ = signal.dlsim((ad, bd, cd, dd, DT), inputs)
    np.testing.assert_allclose(got[:, 0], want[1:, 0], atol=1e-12)


def test_the_world_with_a_neutral_rotor_moves_as_the_linear_world():
    rig = load_rig("paper-usm-linear").config
    neutral = rig.model_copy(update={"sim": rig.sim.model_copy(update={"usm": UsmPhysics(speed_limit_rpm=1e6)})})
    worlds = [World(r, Hand(), 0) for r in (rig, neutral)]
    for w in worlds:
        w.set_enabled(True)
    trace = []
    for k in range(1, 400):
        for w in worlds:
            w.set_setpoint(3.0 * math.sin(k / 40.0))
            w.advance_to(k * 1e-3)
        trace.append([w.constraint_rad for w in worlds])
    a = np.degrees(np.array(trace))
    assert np.max(np.abs(a[:, 0] - a[:, 1])) < 1e-9
    assert np.max(np.abs(a[:, 0])) > 2.0


def test_the_rotor_never_turns_faster_than_its_rated_speed():
    r = rotor(speed_limit_rpm=120)
    got = drive(r, lambda t: 20.0, 0.1)
    speed = np.diff(got[:, 0]) / DT
    assert np.max(speed) == pytest.approx(720.0, rel=1e-9)  # 120 rpm
    assert got[-1, 0] == pytest.approx(20.0, abs=0.01)  # it gets there, later


def test_a_rotor_at_rest_sticks_until_the_lag_frees_it_then_stops_within_the_dead_band():
    tau = 0.03
    stuck = drive(rotor(stiction_deg=0.2, dead_band_deg=0.05, position_loop_time_constant_s=tau), lambda t: 0.0, 0.01)
    assert np.all(stuck[:, 0] == 0.0)
    # a setpoint far below the stiction: the plant moves, the rotor does not (demand < 0.2 deg / 30 ms)
    small = drive(rotor(stiction_deg=0.2, dead_band_deg=0.05, position_loop_time_constant_s=tau), lambda t: 0.02, 0.2)
    assert np.all(small[:, 0] == 0.0) and small[-1, 1] == pytest.approx(0.02, rel=1e-6)
    big = drive(rotor(stiction_deg=0.2, dead_band_deg=0.05, position_loop_time_constant_s=tau), lambda t: 1.0, 0.5)
    assert big[-1, 0] != 1.0 and abs(big[-1, 0] - 1.0) <= 0.05 + 1e-9  # stopped within the dead band
    assert np.all(np.diff(big[-500:, 0]) == 0.0)  # and stays stuck


def test_the_direction_gain_leads_the_plant_both_ways_by_g_v_tau():
    g, tau, v = 0.10, 0.01, 50.0  # a ramp of 50 deg/s after the plant's own lag
    for sign in (1.0, -1.0):
        got = drive(
            rotor(direction_gain_percent=100 * g, position_loop_time_constant_s=tau), lambda t, s=sign: s * v * t, 0.3
        )
        lead = got[-1, 0] - got[-1, 1]
        # turning positive the rotor runs ahead, turning negative it lags: rotor - plant is +g|v|tau both ways
        assert lead == pytest.approx(g * v * tau, rel=0.02), sign


def test_a_load_against_the_motion_slows_it_along_the_speed_torque_line():
    def first_move(load_n_m: float) -> float:
        r = rotor(stall_torque_n_m=1.0)
        return drive(r, lambda t: 5.0, DT, load_n_m)[0, 0]

    free = first_move(0.0)
    assert free > 0.0
    assert first_move(-0.5) == pytest.approx(0.5 * free, rel=1e-12)  # half the stall torque against it: half
    assert first_move(-1.5) == 0.0  # beyond the stall torque it stops
    assert first_move(+0.5) == pytest.approx(free, rel=1e-12)  # a load along the motion takes nothing


def test_warming_up_lowers_the_gain_and_the_bandwidth():
    r = rotor(thermal_gain_drift_percent=3, thermal_bandwidth_drift_percent=5, thermal_time_constant_s=600)
    r.warm_to(600.0)
    warm = 1.0 - math.exp(-1.0)
    assert r.gain == pytest.approx(1.0 - 0.03 * warm, rel=1e-12)
    assert r.rate == pytest.approx(1.0 - 0.05 * warm, abs=1e-4)  # rounded to 1e-4 for its cache
    # the plant's steady state at u = 1 is y = 1: the warm driver asks for (and gets) the lower gain
    r.reset(r.gain)
    got = drive(r, lambda t: 1.0, 0.01, x0=1.0)
    assert got[-1, 0] == pytest.approx(1.0 - 0.03 * warm, abs=1e-9)


def _world_with(encoder: EncoderPhysics) -> World:
    rig = load_rig("paper-usm-linear").config
    sim = rig.sim.model_copy(update={"usm_encoder": encoder, "link_encoder": encoder})
    return World(rig.model_copy(update={"sim": sim}), Hand(), 3)


def test_jitter_dithers_the_reading_around_the_true_angle():
    w = _world_with(EncoderPhysics(jitter_counts=0.5))
    q = w.usm_res_deg
    w.constraint_rad = math.radians(0.3 * q)  # a third of a count: a plain quantiser reads 0 for ever
    readings = np.array([w.usm_deg() for _ in range(20000)])
    assert set(np.round(readings / q).astype(int)) >= {-1, 0, 1}
    assert readings.mean() == pytest.approx(0.3 * q, abs=0.02 * q)  # dithered: the mean is the truth
    assert readings.std() == pytest.approx(math.sqrt(0.25 + 1 / 12) * q, rel=0.05)  # jitter and rounding
    assert np.all(np.abs(np.diff(readings[:2000])) <= 3 * q + 1e-12)


def test_eccentricity_is_a_once_per_revolution_error():
    ecc = EncoderPhysics(eccentricity_deg=0.1, eccentricity_phase_deg=30.0)
    w = _world_with(ecc)
    angles = np.radians(np.arange(0.0, 360.0, 7.5))
    errors = []
    for a in angles:
        w.link_rad = float(a)
        errors.append(w.link_deg() - math.degrees(a))
    want = 0.1 * np.sin(angles + math.radians(30.0))
    assert np.max(np.abs(np.array(errors) - want)) <= w.link_res_deg / 2 + 1e-9
