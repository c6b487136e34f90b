"""The block-stepped loop (decision 0019) against the per-tick loop: the same run file, sample for sample.

Each example protocol runs twice on the built-in simulated rig with the same seed, tick by
tick and a command period at a time. The readings (encoder counts, command, mode, time) must
be identical, the force and the /truth channels equal to TRUTH_TOL (the closed forms of the
block path round differently from the step-by-step recurrence: ~1e-13 deg measured), and the
events, the status and the zero measured after the run the same. A stop inside a block (a
limit, the sweep's first contact) must leave the rig where the per-tick loop leaves it.
"""

from __future__ import annotations

import h5py
import numpy as np
import pytest
import yaml

from coactbench.backends import open_devices
from coactbench.protocol import protocol_from_text
from coactbench.rig import load_rig
from coactbench.runner import run_protocol
from coactbench.storage import read_run
from tests.conftest import PROTOCOLS

TRUTH_TOL = 1e-9  # deg, deg/s, N: far below a count (0.022 deg) and the force noise (0.01 N)
EXAMPLES = ("step", "mls", "free", "sweep", "wall", "multisine")
# the root attributes that name the run itself, not what it measured
OWN = {"run_id", "created_utc", "started_utc", "ended_utc", "samples_sha256"}


@pytest.fixture(scope="module")
def builtin_rig():
    """The built-in rig: the nonlinear rotor, a jittering USM encoder, its seeded scatter (0010)."""
    return load_rig()


def _run_both(tmp_path, rig, text: str, name: str, seed: int = 0):
    loaded = protocol_from_text(text, rig.config, source=f"{name}.yaml")
    out = []
    for block in (False, True):
        devices = open_devices("sim", rig, loaded.model, seed)
        path = tmp_path / f"{name}-{'block' if block else 'tick'}.h5"
        result = run_protocol(loaded, rig, devices, path, seed=seed, block_stepping=block)
        out.append((result, path, devices))
    return out


def _datasets(path):
    names = []
    with h5py.File(path, "r") as f:
        f.visititems(lambda name, obj: names.append(name) if isinstance(obj, h5py.Dataset) else None)
        return {name: f[name][()] for name in names if name.startswith(("samples/", "truth/"))}


def _assert_same_run(tick, block):
    (r_tick, p_tick, _), (r_block, p_block, _) = tick, block
    assert (r_block.status, r_block.reason, r_block.samples) == (r_tick.status, r_tick.reason, r_tick.samples)
    a, b = _datasets(p_tick), _datasets(p_block)
    assert a.keys() == b.keys()
    for name in a:
        assert a[name].shape == b[name].shape, name
        if name.startswith("truth/") or name == "samples/force":
            np.testing.assert_allclose(b[name], a[name], rtol=0, atol=TRUTH_TOL, err_msg=name)
        else:  # counts, the command, the mode, the time: identical
            np.testing.assert_array_equal(b[name], a[name], err_msg=name)
    run_a, run_b = read_run(p_tick), read_run(p_block)
    assert [(e.t, e.code, e.level) for e in run_b.events] == [(e.t, e.code, e.level) for e in run_a.events]
    for ea, eb in zip(run_a.events, run_b.events):
        assert eb.values.keys() == ea.values.keys()
        for key, value in ea.values.items():
            assert eb.values[key] == pytest.approx(value, abs=TRUTH_TOL), (ea.code, key)
    for key, value in run_a.attrs.items():
        if key not in OWN:
            assert run_b.attrs[key] == pytest.approx(value, abs=TRUTH_TOL) if isinstance(value, float) else True, key


@pytest.mark.parametrize("name", EXAMPLES)
def test_a_block_stepped_run_writes_the_per_tick_runs_file(tmp_path, builtin_rig, name):
    text = (PROTOCOLS / f"{name}.yaml").read_text()
    tick, block = _run_both(tmp_path, builtin_rig, text, name, seed=3)
    _assert_same_run(tick, block)
    if name == "sweep":  # the sweep stops at its first contact, inside a block
        assert tick[0].reason and tick[0].samples < protocol_from_text(text, builtin_rig.config).schedule.n_ticks


@pytest.mark.parametrize("name", ["step", "wall"])
def test_the_linear_rig_too(tmp_path, paper_rig, name):
    """paper-usm-linear has no rotor: its blocks step tick by tick, its readings still come in blocks."""
    _assert_same_run(*_run_both(tmp_path, paper_rig, (PROTOCOLS / f"{name}.yaml").read_text(), name))


def test_a_limit_inside_a_block_stops_both_loops_at_the_same_tick(tmp_path, builtin_rig):
    doc = yaml.safe_load((PROTOCOLS / "wall.yaml").read_text())
    doc.setdefault("safety", {})["max_force_n"] = 2.5  # the press passes it inside a command period
    tick, block = _run_both(tmp_path, builtin_rig, yaml.safe_dump(doc), "wall-limit")
    assert tick[0].status == "aborted" and "force" in tick[0].reason
    assert tick[0].samples % 10 not in (0, 1)  # inside a block, not at its edge (6186 rows with seed 0)
    _assert_same_run(tick, block)
    # the rig after the stop: where the per-tick loop left it (the zero after the run reads the same noise)
    world_tick, world_block = tick[2].blocks.world, block[2].blocks.world
    assert world_block.steps == world_tick.steps
    assert world_block.link_rad == pytest.approx(world_tick.link_rad, abs=TRUTH_TOL)
    assert world_block._noise_i == world_tick._noise_i


@pytest.mark.parametrize("stamps", [False, True])
def test_a_block_of_rows_writes_what_its_rows_one_by_one_write(tmp_path, stamps):
    """RunWriter.append_rows (the calm blocks' rows) against append row by row, across chunk flushes."""
    from coactbench.storage import RunWriter

    truth_names = {"a": "deg", "b": "N"}
    rng = np.random.default_rng(5)
    paths = []
    for by_block in (False, True):
        path = tmp_path / f"{'block' if by_block else 'row'}-{stamps}.h5"
        w = RunWriter(
            path, attrs={}, protocol_yaml="", rig_yaml="", truth_names=truth_names, chunk_rows=64, stamps=stamps
        )
        rng = np.random.default_rng(5)
        for k0 in range(0, 300, 10):
            t = [k / 1000 for k in range(k0, k0 + 10)]
            cons, link = rng.normal(size=10).tolist(), rng.normal(size=10).tolist()
            force = [tuple(f) for f in rng.normal(size=(10, 3)).tolist()]
            truth = [tuple(v) for v in rng.normal(size=(10, 2)).tolist()]
            late = float(rng.uniform())
            if by_block:
                w.append_rows(t, 0.5 * k0, cons, link, force, k0 % 3, late, truth)
            else:
                for j in range(10):
                    w.append(t[j], 0.5 * k0, cons[j], link[j], force[j], k0 % 3, late if j == 0 else 0.0, truth[j])
        w.close("complete")
        paths.append(path)
    p_row, p_block = paths
    with h5py.File(p_row, "r") as f_row, h5py.File(p_block, "r") as f_block:
        assert f_block.attrs["samples_sha256"] == f_row.attrs["samples_sha256"]
    a, b = _datasets(p_row), _datasets(p_block)
    assert a.keys() == b.keys() and len(a["samples/t"]) == 300
    for name in a:
        np.testing.assert_array_equal(b[name], a[name], err_msg=name)


def test_a_limit_inside_several_periods_stepped_at_once_stops_both_loops_at_the_same_tick(
    tmp_path, builtin_rig, monkeypatch
):
    """step plays its schedule: the block loop takes OPEN_LOOP_PERIODS command periods at once
    (run_periods); a limit inside the block's sixth period stops both loops at the same tick."""
    from coactbench.kinds import step
    from coactbench.runner import OPEN_LOOP_PERIODS

    doc = yaml.safe_load((PROTOCOLS / "step.yaml").read_text())
    doc["hold_s"] = 0.33  # the steps fall inside a block of ten periods, not at its first tick
    doc.setdefault("safety", {})["max_following_error_deg"] = 5.0  # the 8 deg step trips it
    # the protocol's check refuses that jump before anything moves (kinds.base.jump_problem); without it, the
    # supervisor, which judges every tick whatever the protocol said, stops the run at the jump
    monkeypatch.setattr(step, "jump_problem", lambda *args: None)
    tick, block = _run_both(tmp_path, builtin_rig, yaml.safe_dump(doc), "step-limit")
    assert tick[0].status == "aborted" and "following error" in tick[0].reason
    spc = 10
    assert tick[0].samples % (spc * OPEN_LOOP_PERIODS) > spc  # not in a block's first period
    _assert_same_run(tick, block)
    world_tick, world_block = tick[2].blocks.world, block[2].blocks.world
    assert world_block.steps == world_tick.steps
    assert world_block.rotor.rotor_deg == pytest.approx(world_tick.rotor.rotor_deg, abs=TRUTH_TOL)
    assert (world_block._noise_i, world_block._jitter_i) == (world_tick._noise_i, world_tick._jitter_i)


def test_an_excitation_kind_is_stepped_several_periods_at_once(tmp_path, builtin_rig, monkeypatch):
    """The loop asks for run_periods under a law that reads nothing of the rig, and not under one that does."""
    from coactbench.devices.sim.devices import SimBlocks

    seen = []
    real = SimBlocks.run_periods

    def spy(self, first_tick, periods, sample_hz):
        seen.append(len(periods))
        return real(self, first_tick, periods, sample_hz)

    monkeypatch.setattr(SimBlocks, "run_periods", spy)
    for name, expect in (("mls", True), ("free", False)):
        seen.clear()
        loaded = protocol_from_text((PROTOCOLS / f"{name}.yaml").read_text(), builtin_rig.config, source=name)
        run_protocol(
            loaded, builtin_rig, open_devices("sim", builtin_rig, loaded.model, 0), tmp_path / f"{name}.h5", seed=0
        )
        assert bool(seen) == expect, name
        if expect:
            assert max(seen) == 10


def test_the_supervisors_screen_of_a_block_is_its_check_at_every_tick():
    """Supervisor.quiet (min and max over the block) against Supervisor.check tick by tick, near every limit."""
    from coactbench.devices.base import UsmFeedback
    from coactbench.runner import EffectiveSafety, SafetyTrip, Supervisor

    limits = EffectiveSafety(max_force_n=5.0, max_speed_deg_s=300.0, angle_range_deg=60.0, max_following_error_deg=2.0)
    rng = np.random.default_rng(2)
    verdicts = set()
    for _ in range(3000):
        scale = rng.choice([0.5, 1.0, 1.02])  # inside, at and just past the limits
        link = (rng.uniform(-1, 1, 10) * 60.0 * scale).tolist()
        cons = (np.array(link) * 0 + rng.uniform(-1, 1) * 60.0 * scale + rng.normal(0, 0.3, 10)).tolist()
        setpoint = cons[0] + float(rng.uniform(-1, 1)) * 2.0 * scale
        force = [tuple(v) for v in (rng.normal(0, 1, (10, 3)) * 2.9 * scale).tolist()]
        screen, ticks = Supervisor(limits, 100.0, None), Supervisor(limits, 100.0, None)
        screen._link_at_last_command = ticks._link_at_last_command = link[0] - float(rng.uniform(-3.1, 3.1))
        quiet = screen.quiet(link, cons, setpoint, force, True, 0.0)
        try:
            for j in range(10):
                ticks.check(link[j], cons[j], setpoint, force[j], 0.0, UsmFeedback(0.0, cons[j], link[j], True), j == 0)
            passed = True
        except SafetyTrip:
            passed = False
        assert quiet == passed
        verdicts.add(quiet)
        if quiet:
            assert screen._link_at_last_command == ticks._link_at_last_command
    assert verdicts == {True, False}
