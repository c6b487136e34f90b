"""The z_width kind: its protocol, its grid of points, its admittance law with damping, its hand's grip."""

from __future__ import annotations

import math
from pathlib import Path

import pytest

from coactbench import kinds
from coactbench.devices.sim.hand import Hand
from coactbench.devices.sim.world import World
from coactbench.errors import InputError
from coactbench.kinds.virtual_wall import VirtualWallProtocol, WallLaw
from coactbench.kinds.z_width import ZWidthHand, ZWidthLaw, ZWidthProtocol, point_label
from coactbench.protocol import load_protocol

REPO = Path(__file__).resolve().parents[2]
EXAMPLE = REPO / "protocols" / "z_width.yaml"


def test_the_example_is_the_packaged_one_and_expands_into_its_grid(paper_rig):
    assert EXAMPLE.read_text() == (REPO / "coactbench" / "protocols" / "z_width.yaml").read_text()
    loaded = load_protocol(EXAMPLE, paper_rig.config)
    model = loaded.model
    points = kinds.get("z_width").points(model)
    n = len(model.stiffness_n_per_mm) * len(model.damping_n_s_per_m) * len(model.grips) + (
        len(model.grips) if model.rigid else 0
    )
    assert len(points) == n
    assert [p.index for p in points] == list(range(n))
    assert len({p.label for p in points}) == n
    # a point is a protocol of its own, which does not expand again
    assert all(kinds.get("z_width").points(p.model) is None for p in points)
    assert points[0].model.point.stiffness_n_per_mm == model.stiffness_n_per_mm[0]


def _write(tmp_path, text: str) -> Path:
    path = tmp_path / "zw.yaml"
    path.write_text(text)
    return path


BASE = "kind: z_width\nname: zw\nwall_deg: 2\n"


@pytest.mark.parametrize(
    ("extra", "where", "what"),
    [
        ("stiffness_n_per_mm: [2, 1]\n", "4", "increasing order"),
        ("stiffness_n_per_mm: [1, 0]\n", "4", "stiffness"),
        ("stiffness_n_per_mm: [1]\noperator: {press_force_n: 5}\n", "5", "what the USM holds"),
        ("stiffness_n_per_mm: [1]\ngrips: {light: {mass_kg: 0.1, stiffness_n_per_mm: 1}}\n", "5", "damping_n_s_per_m"),
    ],
)
def test_bad_protocols_name_file_line_and_field(tmp_path, paper_rig, extra, where, what):
    path = _write(tmp_path, BASE + extra)
    with pytest.raises(InputError) as err:
        load_protocol(path, paper_rig.config)
    assert f"{path}:{where}" in str(err.value) and what in str(err.value)


def _model(paper_rig, **keys) -> ZWidthProtocol:
    data = {"kind": "z_width", "name": "zw", "wall_deg": 2.0, "stiffness_n_per_mm": [1.0], **keys}
    return ZWidthProtocol.model_validate(data)


def test_without_damping_the_law_is_the_virtual_walls_admittance(paper_rig):
    rig = paper_rig.config
    model = _model(paper_rig, point={"index": 0, "stiffness_n_per_mm": 1.5, "damping_n_s_per_m": 0.0, "grip": "light"})
    wall = VirtualWallProtocol.model_validate(
        {"kind": "virtual_wall", "name": "w", "wall_deg": 2.0, "virtual_stiffness_n_per_mm": 1.5}
    )
    ours, theirs = ZWidthLaw(model, rig), WallLaw(wall, rig)
    for force in (0.0, 0.4, 1.7, 2.2):
        f = (0.0, 0.0, force)
        assert ours.desired(0, 0.0, 5.0, 0.0, f) == pytest.approx(theirs.desired(0, 0.0, 5.0, 0.0, f), abs=1e-12)


def test_with_damping_the_stop_follows_backward_euler(paper_rig):
    rig = paper_rig.config
    k, b = 2.0, 10.0
    model = _model(paper_rig, point={"index": 0, "stiffness_n_per_mm": k, "damping_n_s_per_m": b, "grip": "light"})
    law = ZWidthLaw(model, rig)
    t = 1.0 / model.command_hz
    stop0 = law.stop_deg
    x_m, force = 0.0, 2.0
    for _ in range(30):
        setpoint, _mode = law.desired(0, 0.0, 5.0, 0.0, (0.0, 0.0, force))
        x_m = (b / t * x_m + force) / (k * 1000.0 + b / t)  # B·dx/dt + K·x = F, implicit
        assert setpoint - stop0 == pytest.approx(math.degrees(x_m / rig.geometry.link_radius_m), rel=1e-12)
    # it settles at F/K with the time constant B/K
    assert x_m == pytest.approx(force / (k * 1000.0), rel=1e-3)


def test_a_rigid_point_holds_the_constraint_at_the_wall(paper_rig):
    rig = paper_rig.config
    model = _model(paper_rig, point={"index": 0, "stiffness_n_per_mm": None, "damping_n_s_per_m": 0.0, "grip": "light"})
    law = ZWidthLaw(model, rig)
    assert law.desired(0, 0.0, 5.0, 0.0, (0.0, 0.0, 3.0))[0] == pytest.approx(2.0 - rig.geometry.max_clearance_deg)


def test_the_hand_brings_its_grip_into_the_world_and_takes_it_away(paper_rig):
    rig = paper_rig.config
    model = _model(paper_rig)
    grip = model.grips["firm"]
    r = rig.geometry.link_radius_m
    world = World(rig, ZWidthHand(model, grip, r), seed=0)
    assert world.k_hand == pytest.approx(grip.stiffness_n_per_mm * 1000.0 * r * r)
    assert world.b_hand == pytest.approx(grip.damping_n_s_per_m * r * r)
    assert world.inertia == pytest.approx(rig.link_inertia_kg_m2 + grip.mass_kg * r * r)
    plain = World(rig, Hand(), seed=0)
    assert plain.k_hand == rig.sim.hand_stiffness_n_per_mm * 1000.0 * r * r
    assert plain.inertia == rig.link_inertia_kg_m2
    world.set_enabled(True)
    world.set_enabled(False)  # the run is over: the hand lets go, its mass with it
    assert world.inertia == rig.link_inertia_kg_m2


def _pressing(hand: ZWidthHand, link_rad, seconds: float):
    """Drive the hand at 1 ms ticks from its contact on; link_rad(t_s, place_rad) says where the link is."""
    tick, t, place = 1e-3, hand.start_s, 0.0
    out = hand.target(t, 0.0, True)  # the contact, at the rest place
    for _ in range(round(seconds / tick)):
        t += tick
        out = hand.target(t, link_rad(t, out.position_rad), True)
        place = out.position_rad
    return t, place


def test_the_hand_presses_to_a_force_and_follows_a_wall_that_gave_way(paper_rig):
    """The simulated person pushes from beyond the contact by F over the grip's and the wall's stiffness in
    series; where the wall has moved further (a slip), their slow force loop (PERSON_TAU_S) brings the grip's
    stretch back to the force they mean, instead of pressing to a place."""
    from coactbench.kinds.z_width import PERSON_TAU_S

    rig = paper_rig.config
    point = {"index": 0, "stiffness_n_per_mm": 4.0, "damping_n_s_per_m": 0.0, "grip": "light"}
    model = _model(paper_rig, point=point)
    grip, r = model.grips["light"], rig.geometry.link_radius_m
    k_grip_n_per_rad = grip.stiffness_n_per_mm * 1000.0 * r  # N at the tip per rad of stretch
    press_n = model.operator.press_force_n

    def on_the_wall(slip_rad):  # the link where a K = 4 N/mm wall, slipped by slip_rad, balances the grip
        k_wall_n_per_rad = 4.0 * 1000.0 * r

        def link(t_s, place_rad):  # k_wall·(link - slip) = k_grip·(place - link)
            return (k_grip_n_per_rad * place_rad + k_wall_n_per_rad * slip_rad) / (k_grip_n_per_rad + k_wall_n_per_rad)

        return link

    hand = ZWidthHand(model, grip, r)
    _, place = _pressing(hand, on_the_wall(0.0), 1.0)
    link = on_the_wall(0.0)(0.0, place)
    assert k_grip_n_per_rad * (place - link) == pytest.approx(press_n, rel=1e-3)  # the planned press, as planned
    assert abs(hand.correction_rad) < 1e-3 * place
    slipped = math.radians(0.5)  # the wall gave way by 0.5 deg (1.4 mm): pressing to a place would lose 1.4 N
    hand = ZWidthHand(model, grip, r)
    hold_ends_s = model.push_s + model.operator.hold_s
    assert hold_ends_s > 6 * PERSON_TAU_S  # the hand's loop settles within the hold (its time constant: 1.25 τ)
    _, place = _pressing(hand, on_the_wall(slipped), hold_ends_s - 0.05)
    link = on_the_wall(slipped)(0.0, place)
    assert k_grip_n_per_rad * (place - link) == pytest.approx(press_n, rel=0.02)


def test_point_labels_are_file_names():
    from coactbench.kinds.z_width import ZWidthPoint

    assert point_label(ZWidthPoint(index=3, stiffness_n_per_mm=0.75, damping_n_s_per_m=2.5, grip="firm")) == (
        "p003_K0p75_B2p5_firm"
    )
    assert point_label(ZWidthPoint(index=12, stiffness_n_per_mm=None, damping_n_s_per_m=0.0, grip="a")) == (
        "p012_rigid_B0_a"
    )


def test_on_the_built_in_rig_the_measured_boundary_is_the_stick_slip_models(tmp_path, builtin_rig, paper_rig):
    """Issue 15's must-show on the example's grid (72 points): the linear loop alone put the firm grip's
    K_min 36 % above the measured one (decision 0013); with the rotor's stiction in the loop every row
    is within 20 %."""
    from coactbench.sweep import run_sweep

    loaded = load_protocol(EXAMPLE, builtin_rig.config)
    result = run_sweep(loaded, builtin_rig, tmp_path / "zw", seed=0, workers=2)
    assert result.status == "complete", result.reason
    rows = result.results["boundary"]["value"]
    assert len(rows) == 4
    for row in rows:
        assert row["agreement_percent"] is not None, row
        assert abs(row["agreement_percent"]) <= 20.0, row
    # well outside the boundary (each row's softest K) the rig oscillates at the model's limit cycle; the
    # poles' frequency, which holds only while the contact does, is 60-150 % above it
    for row in rows:
        assert row["outside_measured_frequency_hz"] is not None, row
        assert abs(row["outside_frequency_agreement_percent"]) <= 15.0, row
        assert row["outside_poles_frequency_hz"] > 1.4 * row["outside_measured_frequency_hz"], row
    assert result.results["outside_frequency_agreement_percent"]["value"] <= 15.0
    # the same measurement against the linear loop's prediction (the rig whose rotor follows its driver)
    from coactbench.kinds.z_width import predict

    linear = predict(loaded.model, paper_rig.config).boundaries
    firm = next(r for r in rows if r["grip"] == "firm" and r["damping_n_s_per_m"] == 0)
    k_linear = linear[("firm", 0.0)].min_stable_k_n_per_mm
    assert (firm["measured_boundary_k_n_per_mm"] - k_linear) / k_linear < -0.2


def test_a_point_well_outside_oscillates_at_the_models_limit_cycle(tmp_path, builtin_rig):
    """One point, the light grip on K 0.4 N/mm: measured on the simulated rig, predicted by the model's
    loop stepped in time (kinds.z_width.predict); the two share the rig file's numbers, not their code."""
    from coactbench.kinds.z_width import predict
    from coactbench.sweep import run_sweep

    path = _write(
        tmp_path,
        EXAMPLE.read_text()
        .replace("[0.4, 0.5, 0.6, 0.7, 0.8, 0.9, 1.0, 1.1, 1.2, 1.4, 1.7, 2.0, 2.4, 2.8, 3.2, 3.6, 4.0, 4.5]", "[0.4]")
        .replace("damping_n_s_per_m: [0, 3]", "damping_n_s_per_m: [0]")
        .replace("  firm: {mass_kg: 0.3, stiffness_n_per_mm: 3.0, damping_n_s_per_m: 3.0}\n", ""),
    )
    loaded = load_protocol(path, builtin_rig.config)
    assert len(loaded.model.grid()) == 1
    result = run_sweep(loaded, builtin_rig, tmp_path / "one", seed=0, workers=1)
    point = result.results["points"]["value"][0]
    assert point["stable"] is False and point["predicted_stable"] is False
    cycle = predict(loaded.model, builtin_rig.config).limit_cycles[0]
    assert cycle.frequency_hz == point["predicted_limit_cycle_hz"]
    assert point["frequency_hz"] == pytest.approx(cycle.frequency_hz, rel=0.15)
    assert point["predicted_frequency_hz"] > 1.5 * point["frequency_hz"]  # the poles: 31 Hz


def test_twice_the_delay_shrinks_the_stable_region_measured_and_predicted(tmp_path, paper_rig):
    """Issue 15's must-show: a rig with twice the USM's delay renders a smaller region, as the model says.
    The linear rig (its rotor follows the driver, so the delay is what sets the boundary), the light grip
    at B 3 N·s/m, where the model moves K_min most (0.66 -> 0.83 N/mm); measured: 0.7-0.8 -> 0.85-0.9."""
    from coactbench.rig import rig_from_text
    from coactbench.sweep import run_sweep

    text = (
        EXAMPLE.read_text()
        .replace(
            "[0.4, 0.5, 0.6, 0.7, 0.8, 0.9, 1.0, 1.1, 1.2, 1.4, 1.7, 2.0, 2.4, 2.8, 3.2, 3.6, 4.0, 4.5]",
            "[0.7, 0.75, 0.8, 0.85, 0.9, 0.95]",
        )
        .replace("damping_n_s_per_m: [0, 3]", "damping_n_s_per_m: [3]")
        .replace("  firm: {mass_kg: 0.3, stiffness_n_per_mm: 3.0, damping_n_s_per_m: 3.0}\n", "")
    )
    assert paper_rig.text.count("delay_s: 0.007") == 2  # the USM's model and the simulator's plant
    rows = {}
    for label, rig in (
        ("7 ms", paper_rig),
        ("14 ms", rig_from_text(paper_rig.text.replace("delay_s: 0.007", "delay_s: 0.014"))),
    ):
        loaded = load_protocol(_write(tmp_path, text), rig.config)
        result = run_sweep(loaded, rig, tmp_path / label.replace(" ", ""), seed=0, workers=2)
        assert result.status == "complete", result.reason
        (rows[label],) = result.results["boundary"]["value"]
    slow, fast = rows["14 ms"], rows["7 ms"]
    assert slow["predicted_min_stable_k_n_per_mm"] > 1.15 * fast["predicted_min_stable_k_n_per_mm"]
    assert fast["measured_min_stable_k_n_per_mm"] is not None and slow["measured_min_stable_k_n_per_mm"] is not None
    assert slow["measured_max_unstable_k_n_per_mm"] >= fast["measured_min_stable_k_n_per_mm"], (fast, slow)
    assert slow["measured_boundary_k_n_per_mm"] > 1.1 * fast["measured_boundary_k_n_per_mm"]


def test_what_bounds_the_oscillation_is_the_rig_files(builtin_rig, paper_rig):
    from coactbench.kinds.z_width import contact_limits

    limits = contact_limits(builtin_rig.config)
    assert limits.coulomb_n == builtin_rig.config.sim.coulomb_friction_n
    assert limits.holding_n == pytest.approx(0.64 / 0.16)  # N at the tip
    assert limits.speed_limit_m_per_s == pytest.approx(math.radians(120 * 6.0) * 0.16)  # 120 rpm at 0.16 m
    assert limits.stall_n == pytest.approx(1.0 / 0.16)
    linear = contact_limits(paper_rig.config)  # a rotor that follows its driver has no speed-torque line
    assert linear.speed_limit_m_per_s == math.inf and linear.stall_n == math.inf
    assert linear.holding_n == pytest.approx(0.64 / 0.16)


def test_the_emulators_hands_play_a_sweeps_points_in_turn(paper_rig):
    """kinds.HandsInTurn: over serial a sweep runs its points one after the other, each from its own EN 1, so the
    emulator's operator plays point k's hand (its grip, its wall) at the k-th take, then the first again."""
    model = load_protocol(EXAMPLE, paper_rig.config).model
    points = kinds.get("z_width").points(model)
    hands = kinds.HandsInTurn.of(model, paper_rig.config, seed=7)
    assert hands.describe() == f"the hand plays the {len(points)} points of 'z-width' in turn, one from each EN 1"
    for point in [*points, points[0]]:
        hand = hands()
        grip = model.grips[point.model.point.grip]
        assert isinstance(hand, ZWidthHand)
        assert (hand.mass_kg, hand.stiffness_n_per_mm) == (grip.mass_kg, grip.stiffness_n_per_mm)
        assert vars(hand) == vars(kinds.make_hand(point.model, paper_rig.config, 7 + point.index))
        assert hands.playing == f"point {point.index + 1} of {len(points)}, {point.label}"
    # the firm grip's points come after the light's: the hands differ where the grips do
    assert {model.grips[p.model.point.grip].mass_kg for p in points} == {0.1, 0.3}
    # a protocol that is no sweep: its own hand every take, nothing more to say
    wall = load_protocol(REPO / "protocols" / "wall.yaml", paper_rig.config).model
    one = kinds.HandsInTurn.of(wall, paper_rig.config, seed=7)
    assert type(one()) is type(one()) and one.taken == 2 and one.playing is None
    assert one.describe() == "the hand plays 'wall-10deg' from each EN 1"
