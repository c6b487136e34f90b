"""World.run_block against the per-tick physics, at the level of the USM's state (decision 0019).

The runner-level equivalence is in tests/test_runner_block.py; here the rotor is driven through
each of its regimes on purpose (held, moving either way, at the rated speed, breaking away,
sticking again), with setpoint changes that land inside a block, and its state compared after
every block with the per-tick path's (Rotor.step, one physics step at a time).
"""

from __future__ import annotations

import math

import numpy as np
import pytest

from coactbench.devices.sim.hand import Hand
from coactbench.devices.sim.world import World
from coactbench.rig import load_rig

TOL_DEG = 1e-9


def _world() -> World:
    world = World(load_rig().config, Hand(), 0)
    world.set_enabled(True)
    return world


def _setpoints(n_blocks: int) -> list[float]:
    """Large steps (the rated speed), small ones (stick-slip), holds, slow ramps."""
    rng = np.random.default_rng(7)
    out, sp = [], 0.0
    for b in range(n_blocks):
        phase = (b // 40) % 4
        if phase == 0 and b % 8 == 0:
            sp = 8.0 if sp <= 0.0 else -8.0  # 16 deg at once: the rated speed for some ms
        elif phase == 1:
            sp += float(rng.normal(0.0, 0.02))
        elif phase == 3:
            sp += 0.05 * (1 if (b // 10) % 2 else -1)
        out.append(sp)
    return out


def test_the_usm_stepped_a_block_at_a_time_follows_the_step_by_step_recurrence():
    per_tick, blocks = _world(), _world()
    seen = {"hold": 0, "move": 0, "limit": 0}
    v_max = per_tick.rotor.v_max_deg_s
    for b, sp in enumerate(_setpoints(320)):
        for m in range(10):
            k = b * 10 + m
            per_tick.advance_to(k / 1000.0)
            if m == 0:
                per_tick.set_setpoint(sp)
            rotor = per_tick.rotor
            seen["hold" if rotor.stuck else "limit" if abs(rotor.speed_deg_s) == v_max else "move"] += 1
        blocks.run_block(b * 10, 10, 1000.0, sp)
        a, z = per_tick.rotor, blocks.rotor
        assert z.rotor_deg == pytest.approx(a.rotor_deg, abs=TOL_DEG), b
        assert z.y_ref_deg == pytest.approx(a.y_ref_deg, abs=TOL_DEG), b
        assert z.stuck == a.stuck, b
        assert blocks.x == pytest.approx(per_tick.x, abs=TOL_DEG)
        assert blocks.constraint_rad == pytest.approx(per_tick.constraint_rad, abs=TOL_DEG)
        assert (z.gain, z.rate) == pytest.approx((a.gain, a.rate), abs=1e-15)
    assert all(n > 30 for n in seen.values()), seen  # every regime was driven through


def test_the_readings_of_a_block_are_the_per_tick_reads():
    """The jittering USM encoder and the force noise: the same draws in the same order."""
    per_tick, blocks = _world(), _world()
    for b, sp in enumerate(_setpoints(500)):  # 5000 ticks: the 4096-draw blocks refill inside one
        rows = []
        for m in range(10):
            per_tick.advance_to((b * 10 + m) / 1000.0)
            if m == 0:
                per_tick.set_setpoint(sp)
            usm, _, link, force = per_tick.usm_deg(), per_tick.link_deg(), per_tick.link_deg(), per_tick.force_n()
            rows.append((usm, link, force, per_tick.truth()))
        r = blocks.run_block(b * 10, 10, 1000.0, sp)
        assert r.usm_deg == [row[0] for row in rows], b
        assert r.link_deg == [row[1] for row in rows], b
        assert r.force_n == [row[2] for row in rows], b
        np.testing.assert_allclose(r.truth, [row[3] for row in rows], rtol=0, atol=TOL_DEG)


def test_keep_takes_a_block_back_to_its_first_ticks():
    reference, blocks = _world(), _world()
    for b, sp in enumerate(_setpoints(30)):
        reference.run_block(b * 10, 10, 1000.0, sp)
        blocks.run_block(b * 10, 10, 1000.0, sp)
    reference.run_block(300, 4, 1000.0, 3.0)
    blocks.run_block(300, 10, 1000.0, 3.0)
    blocks.keep(4)
    assert blocks.steps == reference.steps
    assert blocks.rotor.rotor_deg == reference.rotor.rotor_deg
    assert blocks.x == reference.x and list(blocks.pending) == list(reference.pending)
    assert (blocks._noise_i, blocks._jitter_i) == (reference._noise_i, reference._jitter_i)
    assert blocks.force_n() == reference.force_n() and blocks.usm_deg() == reference.usm_deg()


def test_follow_is_the_steps_recurrence_exactly_given_the_plants_output():
    """Rotor.follow on the plant's outputs that Rotor.step computed: the same rotor at every step,
    bit for bit, through every regime (and the stuck rotor's screen that holds a block at once)."""
    world = _world()
    stepped, followed = world.rotor, _world().rotor
    x, u, seen = list(world.x), 0.0, set()
    for b, sp in enumerate(_setpoints(320)):
        u = sp if b % 3 else u  # some blocks hold their input: the rotor settles and sticks
        start = (stepped.rotor_deg, stepped.y_ref_deg, stepped.speed_deg_s, stepped.stuck)
        followed.rotor_deg, followed.y_ref_deg, followed.speed_deg_s, followed.stuck = start
        y, r = [stepped.y_ref_deg], [stepped.rotor_deg]
        for _ in range(100):
            r.append(stepped.step(x, u, 0.0))
            y.append(stepped.y_ref_deg)
        assert followed.follow(np.array(y)) == r, b
        after = (followed.rotor_deg, followed.y_ref_deg, followed.speed_deg_s, followed.stuck)
        assert after == (stepped.rotor_deg, stepped.y_ref_deg, stepped.speed_deg_s, stepped.stuck), b
        seen.add("held" if start[3] and len(set(r)) == 1 else "moved")
    assert seen == {"held", "moved"}


def test_several_periods_at_once_are_the_periods_one_by_one():
    """World.run_periods (a law that reads nothing of the rig): the readings of run_block period by
    period, the same draws in the same order, the USM's state within TOL_DEG after each block."""
    one, many = _world(), _world()
    setpoints = _setpoints(400)
    for b0 in range(0, 400, 10):
        periods = [(10, sp) for sp in setpoints[b0 : b0 + 10]]
        rows = [one.run_block((b0 + m) * 10, 10, 1000.0, sp) for m, (_, sp) in enumerate(periods)]
        r = many.run_periods(b0 * 10, periods, 1000.0)
        assert r.usm_deg == [v for row in rows for v in row.usm_deg], b0
        assert r.link_deg == [v for row in rows for v in row.link_deg], b0
        assert r.force_n == [v for row in rows for v in row.force_n], b0
        assert r.slip == [v for row in rows for v in row.slip], b0
        np.testing.assert_allclose(r.truth, [v for row in rows for v in row.truth], rtol=0, atol=TOL_DEG)
        assert many.rotor.rotor_deg == pytest.approx(one.rotor.rotor_deg, abs=TOL_DEG), b0
        assert many.rotor.stuck == one.rotor.stuck, b0
        assert many.x == pytest.approx(one.x, abs=TOL_DEG)
        assert list(many.pending) == list(one.pending) and many.steps == one.steps


def test_keep_takes_several_periods_back_to_a_tick_inside_them():
    reference, blocks = _world(), _world()
    setpoints = _setpoints(40)
    for b, sp in enumerate(setpoints[:30]):
        reference.run_block(b * 10, 10, 1000.0, sp)
        blocks.run_block(b * 10, 10, 1000.0, sp)
    for m, sp in enumerate(setpoints[30:34]):
        reference.run_block(300 + m * 10, 10, 1000.0, sp)
    reference.run_block(340, 7, 1000.0, setpoints[34])
    blocks.run_periods(300, [(10, sp) for sp in setpoints[30:40]], 1000.0)
    blocks.keep(47)
    assert blocks.steps == reference.steps
    assert blocks.rotor.rotor_deg == pytest.approx(reference.rotor.rotor_deg, abs=TOL_DEG)
    assert blocks.x == pytest.approx(reference.x, abs=TOL_DEG)
    assert list(blocks.pending) == list(reference.pending)
    assert (blocks._noise_i, blocks._jitter_i) == (reference._noise_i, reference._jitter_i)
    assert blocks.force_n() == reference.force_n() and blocks.usm_deg() == reference.usm_deg()


class _PressingHand(Hand):
    """Holds the link and pushes it into the constraint, harder and harder: contact, then slip."""

    link_attached = True

    def target(self, t_s, link_rad, contact):
        from coactbench.devices.sim.hand import HandTarget

        return HandTarget(0.02 + 0.4 * t_s, 0.4)


def test_the_fine_steps_with_the_rotor_written_out_are_the_generic_ones_bit_for_bit():
    """World._step_fine_rotor (Rotor.step in the loop) against _step_fine_any calling Rotor.step."""
    rig = load_rig().config
    fast, generic = World(rig, _PressingHand(), 0), World(rig, _PressingHand(), 0)
    generic._step_fine_rotor = lambda n, target: World._step_fine_any(generic, n, target)
    for w in (fast, generic):
        w.set_enabled(True)
    fine = 0
    for k in range(1, 1500):
        for w in (fast, generic):
            w.advance_to(k / 1000.0)
            if k % 10 == 0:
                w.set_setpoint(0.5 * math.sin(k / 200.0))
        fine += fast.contact
        assert (fast.link_rad, fast.link_w, fast.constraint_rad, fast.slip_rad) == (
            generic.link_rad,
            generic.link_w,
            generic.constraint_rad,
            generic.slip_rad,
        ), k
        a, b = fast.rotor, generic.rotor
        assert fast.x == generic.x, k
        assert (a.rotor_deg, a.y_ref_deg, a.speed_deg_s, a.stuck) == (b.rotor_deg, b.y_ref_deg, b.speed_deg_s, b.stuck)
        assert (fast.hand_force_n, fast.contact_force_n, fast.slip_latch) == (
            generic.hand_force_n,
            generic.contact_force_n,
            generic.slip_latch,
        )
    assert fine > 100 and fast.slip_rad != 0.0  # it pressed, and the USM was back-driven
