"""Protocol schema and physics checks, at the library level."""

from __future__ import annotations

import hashlib
from pathlib import Path

import pytest

from coactbench import kinds
from coactbench.errors import InputErrors
from coactbench.kinds.clearance_sweep import ClearanceSweepProtocol
from coactbench.kinds.mls import MlsProtocol, rig_cutoff_hz, rig_settling_time_s
from coactbench.kinds.virtual_wall import VirtualWallProtocol
from coactbench.protocol import (
    load_protocol,
    protocol_from_text,
)
from coactbench.rig import builtin_rig_text, load_rig, rig_from_text

EXAMPLES = Path(__file__).resolve().parents[1] / "protocols"


@pytest.fixture(scope="module")
def rig():
    return load_rig().config


def _problems(text: str, rig, source: str = "p.yaml") -> list[str]:
    with pytest.raises(InputErrors) as info:
        protocol_from_text(text, rig, source)
    return info.value.problems


@pytest.mark.parametrize(
    "name, kind, duration_s",
    [
        ("step", "step", 0.2 + 5 * 2 * 0.3),
        ("mls", "mls", 0.2 + 15 * 0.02 * 20),
        ("free", "free_space", 0.2 + 30.0),
        ("sweep", "clearance_sweep", 0.2 + 12 * 1 / 0.2),
    ],
)
def test_examples_load(rig, name, kind, duration_s):
    loaded = load_protocol(EXAMPLES / f"{name}.yaml", rig)
    assert loaded.model.kind == kind
    assert loaded.schedule.duration_s == pytest.approx(duration_s)
    assert loaded.sha256 == hashlib.sha256((EXAMPLES / f"{name}.yaml").read_bytes()).hexdigest()
    assert bool(loaded.warnings) == (name == "mls")


def test_wall_example(rig):
    loaded = load_protocol(EXAMPLES / "wall.yaml", rig)
    wall = loaded.model
    assert isinstance(wall, VirtualWallProtocol)
    assert wall.sign == 1.0 and wall.virtual_stiffness_n_per_mm is None
    assert loaded.schedule.duration_s == pytest.approx(
        wall.settle_s + wall.approach_s + wall.push_s + wall.operator.hold_s + 1.0
    )


def test_mls_example_warns_about_eq1(rig):
    loaded = load_protocol(EXAMPLES / "mls.yaml", rig)
    assert isinstance(loaded.model, MlsProtocol) and loaded.model.length == 15
    (warning,) = loaded.warnings
    assert warning.startswith(f"{EXAMPLES / 'mls.yaml'}:11: shift_period_s: Eq. 1 fails")
    assert "16.7 Hz" in warning and f"cut-off {rig_cutoff_hz(rig):.1f} Hz" in warning


def test_rig_dynamics_numbers(rig):
    assert 40 < rig_cutoff_hz(rig) < 70
    assert 0.007 < rig_settling_time_s(rig) < 0.03


MLS = "kind: mls\nname: m\namplitude_deg: 2.2\nperiods: 2\n"


def test_eq2_is_an_error_at_bits(rig):
    fast = rig_from_text(builtin_rig_text().replace("command_hz_max: 100 ", "command_hz_max: 1000 "), "fast").config
    text = MLS + "command_hz: 1000\nsample_hz: 1000\nshift_period_s: 0.001\nbits: 2\n"
    (problem,) = _problems(text, fast)
    assert problem.startswith("p.yaml:8: bits: Eq. 2 fails: N*shift_period = 3*0.001 s")
    # a longer sequence passes Eq. 2 on the same rig (and 1/(3*1 ms) = 333 Hz is above the cut-off: no warning)
    ok = protocol_from_text(text.replace("bits: 2", "bits: 5"), fast)
    assert ok.model.length == 31 and ok.warnings == ()


@pytest.mark.parametrize(
    "bits, words",
    [
        ("1", "greater than or equal to 2, got 1"),
        ("17", "less than or equal to 16"),
        ("4.5", "whole number, got 4.5"),
        ("four", "whole number, got 'four'"),
    ],
)
def test_bits(rig, bits, words):
    (problem,) = _problems(MLS + f"shift_period_s: 0.02\nbits: {bits}\n", rig)
    assert problem.startswith("p.yaml:6: bits: ") and words in problem


def test_every_problem_is_reported(rig):
    text = "kind: step\nname: Bad Name\namplitudes_deg: [1, 0]\nhold_s: 0\nextra: 1\n"
    assert [p.split(": ")[1] for p in _problems(text, rig)] == ["name", "amplitudes_deg", "hold_s", "extra"]


def test_unknown_and_missing_kind(rig):
    (problem,) = _problems("name: x\nkind: Step\n", rig)
    assert (
        problem
        == f"p.yaml:2: kind: unknown kind 'Step'; did you mean 'step'? (expected one of {', '.join(kinds.names())})"
    )
    (problem,) = _problems("name: x\nkind: impedance\n", rig)
    assert problem == f"p.yaml:2: kind: unknown kind 'impedance'; expected one of {', '.join(kinds.names())}"
    assert _problems("name: x\n", rig) == ["p.yaml:1: kind: required key is missing"]


def test_sample_rate_check_on_a_default(rig):
    text = "kind: free_space\nname: f\nduration_s: 1\ncommand_hz: 30\n"
    (problem,) = _problems(text, rig)
    assert problem.startswith("p.yaml:1: sample_hz: 1000 Hz must be a whole multiple of command_hz (30 Hz)")
    assert "not in the file" in problem
    ok = protocol_from_text(text + "sample_hz: 990\n", rig).model
    assert ok.samples_per_command == 33


def test_walls_on_either_side(rig):
    neg = protocol_from_text("kind: virtual_wall\nname: w\nside: negative\nwall_deg: -10\n", rig).model
    assert neg.sign == -1.0
    (problem,) = _problems("kind: virtual_wall\nname: w\nwall_deg: 10\nside: negative\n", rig)
    assert problem.startswith("p.yaml:3: wall_deg: 10 deg is not on the negative side")
    (problem,) = _problems("kind: virtual_wall\nname: w\nwall_deg: -10\n", rig)
    assert problem.startswith("p.yaml:3: wall_deg: -10 deg is not on the positive side")


SWEEP = "kind: clearance_sweep\nname: s\nfrequency_hz: 0.2\n"


def test_sweep_amplitudes_as_list_or_range(rig):
    rng = protocol_from_text(SWEEP + "amplitudes_deg: {start: 1, stop: 2, step: 0.5}\n", rig).model
    assert isinstance(rng, ClearanceSweepProtocol) and rng.amplitude_list_deg == [1.0, 1.5, 2.0]
    lst = protocol_from_text(SWEEP + "amplitudes_deg: [3, 1]\n", rig).model
    assert lst.amplitude_list_deg == [3.0, 1.0]


@pytest.mark.parametrize(
    "value, field, words",
    [
        ("{start: 4, stop: 8}", "amplitudes_deg.step", "required key is missing"),
        ("{start: 4, stop: 2, step: 1}", "amplitudes_deg.stop", "2 is below start (4)"),
        ("[4, -1]", "amplitudes_deg[1]", "greater than 0, got -1"),
        ("lots", "amplitudes_deg", "got 'lots'"),
        ("[4, 60]", "amplitudes_deg", "60 deg is outside the link range"),
    ],
)
def test_sweep_amplitude_problems_name_one_member(rig, value, field, words):
    (problem,) = _problems(SWEEP + f"amplitudes_deg: {value}\n", rig)
    assert problem.startswith(f"p.yaml:4: {field}: ") and words in problem


@pytest.mark.parametrize(
    "limit, field, words",
    [
        ("{min: 2, max: 1}", "limits.x.max", "1 is below min (2)"),
        ("{marginal: 1}", "limits.x", "needs min, max or both"),
        ("{min: 1, marginal: -1}", "limits.x.marginal", "greater than or equal to 0"),
        ("{min: 1, typo: 2}", "limits.x.typo", "unknown key"),
    ],
)
def test_limits(rig, limit, field, words):
    (problem,) = _problems(f"kind: step\nname: s\namplitudes_deg: [1]\nhold_s: 1\nlimits:\n  x: {limit}\n", rig)
    assert problem.startswith(f"p.yaml:6: {field}: ") and words in problem


def test_safety_may_only_tighten(rig):
    base = "kind: step\nname: s\namplitudes_deg: [1]\nhold_s: 1\nsafety:\n"
    assert protocol_from_text(base + "  max_force_n: 10\n  angle_range_deg: 20\n", rig).model.safety.max_force_n == 10
    problems = _problems(base + "  max_force_n: 31\n  max_following_error_deg: 16\n", rig)
    assert [p.split(": ")[0:2] for p in problems] == [
        ["p.yaml:6", "safety.max_force_n"],
        ["p.yaml:7", "safety.max_following_error_deg"],
    ]


@pytest.mark.parametrize(
    "text, field",
    [
        ("kind: step\nname: s\namplitudes_deg: [.nan]\nhold_s: 0.3\n", "3: amplitudes_deg[0]"),
        ("kind: step\nname: s\namplitudes_deg: [1]\nhold_s: .inf\n", "4: hold_s"),
        ("kind: virtual_wall\nname: w\nwall_deg: 10\noperator: {max_force_n: .nan}\n", "4: operator.max_force_n"),
        (
            "kind: step\nname: s\namplitudes_deg: [1]\nhold_s: 0.3\nlimits:\n  delay_s: {max: .nan}\n",
            "6: limits.delay_s.max",
        ),
    ],
)
def test_nan_and_infinity_are_refused_with_their_line(rig, text, field):
    (problem,) = _problems(text, rig)
    assert problem.startswith(f"p.yaml:{field}: must be a finite number"), problem


def test_a_rig_number_that_is_not_finite_is_refused():
    text = builtin_rig_text().replace("max_clearance_deg: 1.62", "max_clearance_deg: .nan")
    with pytest.raises(InputErrors) as info:
        rig_from_text(text, "r.yaml")
    assert info.value.problems == ["r.yaml:7: geometry.max_clearance_deg: must be a finite number, got nan"]


@pytest.mark.parametrize(
    "text, start",
    [
        # absurd rates: 1e-320 Hz overflowed the tick count (an internal error)
        ("kind: step\nname: s\ncommand_hz: 1e-320\namplitudes_deg: [1]\nhold_s: 0.3\n", "p.yaml:3: command_hz: "),
        (
            "kind: step\nname: s\nsample_hz: 0.5\ncommand_hz: 0.5\namplitudes_deg: [1]\nhold_s: 1\n",
            "p.yaml:4: command_hz",
        ),
        # a step that makes 4.4 million amplitudes
        (
            "kind: clearance_sweep\nname: c\namplitudes_deg: {start: 4, stop: 48, step: 0.00001}\nfrequency_hz: 0.2\n",
            "p.yaml:3: amplitudes_deg: makes 4400001 amplitudes; at most 1000",
        ),
        # days of run from fields each within its own range
        (
            "kind: step\nname: s\namplitudes_deg: [" + ", ".join(["1"] * 500) + "]\nhold_s: 60\n",
            "p.yaml:1: (duration): ",
        ),
        (
            "kind: clearance_sweep\nname: c\namplitudes_deg: [4, 8]\nfrequency_hz: 0.000001\n",
            "p.yaml:1: (duration): the run would last 1.11e+03 h; a run may last at most 2 h",
        ),
        (
            "kind: virtual_wall\nname: w\nwall_deg: 10\noperator: {approach_speed_deg_s: 0.0000001}\n",
            "p.yaml:1: (duration): ",
        ),
        (
            "kind: mls\nname: m\namplitude_deg: 2.2\nshift_period_s: 1\nbits: 16\nperiods: 10\n",
            "p.yaml:1: (duration): the run would last 182 h",
        ),
    ],
)
def test_rates_counts_and_durations_beyond_reason_are_refused_before_anything_is_built(rig, text, start):
    problems = _problems(text, rig)
    assert problems[0].startswith(start), problems


def test_a_long_run_within_the_cap_is_accepted(rig):
    loaded = protocol_from_text("kind: free_space\nname: f\nduration_s: 3600\n", rig)
    assert loaded.kind.duration_s(loaded.model) == pytest.approx(3600 + loaded.model.settle_s)
    for name in ("step", "mls", "multisine", "sweep", "wall"):
        example = load_protocol(EXAMPLES / f"{name}.yaml", rig)
        # each kind's arithmetic is its schedule's
        assert example.kind.duration_s(example.model) == pytest.approx(example.schedule.duration_s), name


JUMP = "the setpoint jump {jump} deg, more than the following-error limit {limit} deg (safety.max_following_error_deg)"


def test_a_setpoint_jump_past_the_following_error_limit_is_refused_where_it_is(rig):
    """The supervisor stops a run whose constraint is further than max_following_error_deg (15 deg on the built-in
    rig) from its setpoint, and at a jump the constraint starts the whole jump behind: refused before anything
    moves, at the amplitude that makes it."""
    step = "kind: step\nname: s\nhold_s: 0.3\n"
    (problem,) = _problems(step + "amplitudes_deg: [8, 20]\n", rig)
    assert problem.startswith(
        "p.yaml:4: amplitudes_deg[1]: the step from 0 to 20 deg makes " + JUMP.format(jump=20, limit=15)
    )
    # without the return to zero a step starts from the one before: 10 to -10 is a jump of 20
    (problem,) = _problems(step + "return_to_zero: false\namplitudes_deg: [10, -10]\n", rig)
    assert problem.startswith("p.yaml:5: amplitudes_deg[1]: the step from 10 to -10 deg makes ")
    # the protocol's own, tighter limit counts
    (problem,) = _problems(step + "amplitudes_deg: [4]\nsafety: {max_following_error_deg: 3}\n", rig)
    assert problem.startswith("p.yaml:4: amplitudes_deg[0]: ") and JUMP.format(jump=4, limit=3) in problem
    # an MLS switches from -A to +A
    mls = "kind: mls\nname: m\nshift_period_s: 0.02\nbits: 9\nperiods: 2\n"
    problems = _problems(mls + "amplitude_deg: 8\n", rig)
    assert [p for p in problems if "following-error" in p] == [
        "p.yaml:6: amplitude_deg: switching between +/-8 deg makes "
        + JUMP.format(jump=16, limit=15)
        + ": the constraint starts that far behind, so the run would stop there"
    ]
    assert protocol_from_text(step + "amplitudes_deg: [8, 15]\n", rig)  # at the limit: allowed


def test_a_step_under_the_following_error_limit_runs_and_one_past_it_stops_at_the_jump(tmp_path, rig):
    """What the refusal saves: run on the simulated rig with the protocol's check bypassed, a 20 deg step stops
    at its first sample with the supervisor's following-error trip; a 14 deg step completes."""
    from coactbench.backends import open_devices
    from coactbench.kinds.step import Step
    from coactbench.rig import load_rig as load
    from coactbench.runner import run_protocol
    from coactbench.storage import read_run

    built_in = load()
    for amplitude, status in ((14, "complete"), (20, "aborted")):
        text = f"kind: step\nname: s\nhold_s: 0.3\namplitudes_deg: [{amplitude}]\n"
        with pytest.MonkeyPatch.context() as mp:
            mp.setattr(Step, "physics", lambda self, model, rig, at: ([], []))
            loaded = protocol_from_text(text, built_in.config)
        path = tmp_path / f"step-{amplitude}.h5"
        run_protocol(loaded, built_in, open_devices("sim", built_in, loaded.model, 0), path, seed=0)
        run = read_run(path)
        assert run.status == status, run.attrs.get("status_reason")
        if status == "aborted":
            assert run.attrs["status_reason"].startswith("limit: following error 20")
            assert run.samples["t"][-1] == pytest.approx(0.2, abs=0.002)  # at the jump, after the 0.2 s settle
