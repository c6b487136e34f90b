"""Rig files: the built-in paper rig, and a bad rig reported as `file:line: field: what`."""

from __future__ import annotations

import math
import re

import pytest

from coactbench.errors import InputErrors
from coactbench.rig import BUILTIN_RIG, builtin_rig_text, load_rig, rig_from_text


def test_builtin_rig_is_the_paper_prototype():
    rig = load_rig()
    c = rig.config
    assert rig.source == f"<built-in {BUILTIN_RIG}.yaml>"
    assert c.geometry.link_radius_m == 0.16
    assert c.geometry.max_clearance_deg == 1.62
    assert c.geometry.link_range_deg == 52.0
    assert c.usm.command_hz_max == 100
    assert c.usm.transfer_function.delay_s == 0.007
    assert c.usm.transfer_function.dc_gain == pytest.approx(41386 / 43170)
    assert c.force_sensor.axis_index == 2
    # one link-encoder count at the tip: 0.0614 mm (the paper's 0.065 mm is a slip)
    assert c.tip_resolution_mm == pytest.approx(0.0614, abs=1e-4)
    assert c.link_inertia_kg_m2 == pytest.approx(1693.63e-6)


def test_resolved_yaml_reloads_to_the_same_rig():
    rig = load_rig()
    again = rig_from_text(rig.resolved_yaml(), "<resolved>")
    assert again.config == rig.config


def test_rig_file_loads(tmp_path):
    path = tmp_path / "rig.yaml"
    path.write_text(builtin_rig_text(), encoding="utf-8")
    assert load_rig(path).config == load_rig().config
    assert load_rig(str(path)).source == str(path)


def _line_of(text: str, needle: str) -> int:
    return next(i for i, line in enumerate(text.splitlines(), 1) if needle in line)


# (text to replace, its replacement, field, words) -- the line is where the replacement lands
BAD_RIGS = [
    ("link_radius_m: 0.16", "link_radius_m: -0.16", "geometry.link_radius_m", "greater than 0, got -0.16"),
    ("  rated_speed_rpm: 120\n", "  rated_speed_rpm: 120\n  colour: red\n", "usm.colour", "unknown key"),
    (
        "den: [1.0, 240.4, 43170.0], delay_s: 0.007}\n  command",
        "den: [0.0, 240.4, 43170.0], delay_s: 0.007}\n  command",
        "usm.transfer_function",
        "leading denominator",
    ),
    ("axis: z ", "axis: w ", "force_sensor.axis", "'x', 'y' or 'z', got 'w'"),
    ("protocol: coact-usm/1", "protocol: coact-usm/2", "connection.usm", "unsupported protocol 'coact-usm/2'"),
    ("rig_id: paper-usm-prototype", "rig_id: paper usm", "rig_id", "must match the pattern"),
    ("  max_force_n: 30.0", "  max_force_n: lots", "safety.max_force_n", "must be a number, got 'lots'"),
]


@pytest.mark.parametrize("old, new, field, words", BAD_RIGS)
def test_bad_rig_is_reported_with_line_and_field(tmp_path, old, new, field, words):
    text = builtin_rig_text()
    assert text.count(old) == 1
    bad = text.replace(old, new)
    path = tmp_path / "bad-rig.yaml"
    path.write_text(bad, encoding="utf-8")
    with pytest.raises(InputErrors) as info:
        load_rig(path)
    (problem,) = info.value.problems
    line = _line_of(bad, next(part for part in new.splitlines() if part not in old))
    assert problem.startswith(f"{path}:{line}: {field}: "), problem
    assert words in problem


def test_missing_section_and_missing_file(tmp_path):
    text = builtin_rig_text()
    start = text.index("inertia:")
    bad = text[:start] + text[text.index("safety:") :]
    with pytest.raises(InputErrors) as info:
        rig_from_text(bad, "r.yaml")
    assert info.value.problems == ["r.yaml:3: inertia: required key is missing"]
    with pytest.raises(InputErrors) as info:
        load_rig(tmp_path / "none.yaml")
    assert re.fullmatch(r".*none\.yaml:1: \(file\): no such file", info.value.problems[0])


def test_bad_rig_yaml(tmp_path):
    path = tmp_path / "r.yaml"
    path.write_text("rig_id: x\ngeometry:\n\tlink_radius_m: 1\n", encoding="utf-8")
    with pytest.raises(InputErrors) as info:
        load_rig(path)
    assert info.value.problems == [
        f"{path}:3: (document): invalid YAML: a tab character; YAML indents with spaces only"
    ]
    assert math.isfinite(load_rig().config.sim.physics_hz)


@pytest.mark.parametrize(
    "den, words",
    [
        ("[1.0, -240.4, 43170.0]", "pole at 120.2+169.5j"),  # unstable: the simulated USM would run away
        ("[1.0, 240.4, 0.0]", "pole at 0+0j"),  # an integrator: no steady state (the DC gain divided by 0)
        ("[0.0, 0.0, 1.0]", "leading denominator coefficient must not be 0"),
    ],
)
def test_a_plant_that_is_not_stable_is_refused_at_its_line(den, words):
    for key in ("usm.transfer_function", "sim.plant"):
        text = builtin_rig_text()
        at = text.index(
            "den: [1.0, 240.4, 43170.0]", text.index("plant:" if key == "sim.plant" else "transfer_function")
        )
        bad = text[:at] + f"den: {den}" + text[at + len("den: [1.0, 240.4, 43170.0]") :]
        with pytest.raises(InputErrors) as info:
            rig_from_text(bad, "r.yaml")
        (problem,) = info.value.problems
        assert problem.startswith(f"r.yaml:{text[:at].count(chr(10)) + 1}: {key}: ") and words in problem, problem
