"""`coactbench protocol validate|new|show`, and what `run` does with a malformed protocol."""

from __future__ import annotations

import json
import re
import subprocess
import sys
from importlib import resources
from pathlib import Path

import pytest

from coactbench.cli import main
from coactbench.kinds import BUILTIN as KINDS
from coactbench.rig import builtin_rig_text

ROOT = Path(__file__).resolve().parents[2]
EXAMPLES = ROOT / "protocols"
BAD = ROOT / "tests" / "data" / "bad_protocols"

# file -> (rig, [(line, field, a few words of the message), ...]); every problem reported, in any order.
# rig "fast" is the built-in rig with a driver that takes 1000 Hz, so that only Eq. 2 fails.
CASES: dict[str, tuple[str, list[tuple[int, str, str]]]] = {
    "yaml_syntax.yaml": ("builtin", [(5, "(document)", "flow sequence that starts on line 4")]),
    "tab_indent.yaml": ("builtin", [(6, "(document)", "tab character")]),
    "top_level_list.yaml": ("builtin", [(2, "(document)", "expected a mapping of keys, got a list")]),
    "empty.yaml": ("builtin", [(1, "(document)", "the file is empty")]),
    "comments_only.yaml": ("builtin", [(1, "(document)", "the file is empty")]),
    "two_documents.yaml": ("builtin", [(6, "(document)", "a second document")]),
    "key_not_a_name.yaml": ("builtin", [(6, "operator", "key 'on' reads as a boolean")]),
    "unknown_top_key.yaml": ("builtin", [(6, "colour", "unknown key")]),
    "unknown_nested_key.yaml": ("builtin", [(8, "operator.max_force", "unknown key")]),
    "wrong_type.yaml": ("builtin", [(5, "hold_s", "must be a number, got 'long'")]),
    "wrong_type_nested.yaml": ("builtin", [(5, "operator", "expected a mapping of keys, got 'fast'")]),
    "limits_not_a_mapping.yaml": ("builtin", [(6, "limits", "expected a mapping of keys, got a list")]),
    "missing_required.yaml": ("builtin", [(2, "hold_s", "required key is missing")]),
    "missing_kind.yaml": ("builtin", [(2, "kind", "required key is missing")]),
    "kind_near_miss.yaml": ("builtin", [(2, "kind", "unknown kind 'virtual_wal'; did you mean 'virtual_wall'?")]),
    "key_near_miss.yaml": (
        "builtin",
        [
            (5, "hodl_s", "unknown key; did you mean 'hold_s'?"),
            (2, "hold_s", "required key is missing"),
            (7, "limits.delay_s.mx", "unknown key; did you mean 'max'?"),
        ],
    ),
    "unknown_kind.yaml": (
        "builtin",
        [(3, "kind", "unknown kind 'sine'; did you mean 'multisine'? (expected one of step, mls, free_space")],
    ),
    "bad_name.yaml": ("builtin", [(3, "name", "must match the pattern")]),
    "mls_bits_too_small.yaml": ("builtin", [(6, "bits", "greater than or equal to 2, got 1")]),
    "mls_bits_not_integer.yaml": ("builtin", [(6, "bits", "must be a whole number, got 4.5")]),
    "mls_eq2_fast_rig.yaml": ("fast", [(9, "bits", "Eq. 2 fails")]),
    "mls_eq2_and_shift.yaml": (
        "builtin",
        [(6, "bits", "Eq. 2 fails"), (5, "shift_period_s", "whole number of command periods")],
    ),
    "mls_model_zeros.yaml": ("builtin", [(8, "model", "zeros (2) must be fewer than poles (2)")]),
    "wall_outside_range.yaml": ("builtin", [(5, "wall_deg", "outside the link range")]),
    "wall_inside_clearance.yaml": ("builtin", [(4, "wall_deg", "within the max clearance")]),
    "wall_side_sign.yaml": ("builtin", [(4, "wall_deg", "not on the positive side")]),
    "wall_force_over_safety.yaml": ("builtin", [(6, "operator.max_force_n", "exceeds the rig's safety limit")]),
    "wall_negative_operator_hold.yaml": ("builtin", [(7, "operator.hold_s", "greater than or equal to 0, got -1")]),
    "sample_not_multiple.yaml": ("builtin", [(5, "sample_hz", "whole multiple of command_hz")]),
    "command_hz_over_driver.yaml": ("builtin", [(4, "command_hz", "exceeds the driver's maximum of 100 Hz")]),
    "negative_hold.yaml": ("builtin", [(5, "hold_s", "greater than 0, got -0.3")]),
    "duplicate_key.yaml": ("builtin", [(6, "name", "duplicate key")]),
    "safety_loosens_rig.yaml": ("builtin", [(8, "safety.max_force_n", "loosens the rig's limit 30")]),
    "operator_speed_over_rig.yaml": ("builtin", [(7, "operator.max_speed_rpm", "exceeds the rig's 120 rpm")]),
    "limit_min_above_max.yaml": ("builtin", [(9, "limits.fit_percent.max", "below min (90)")]),
    "limit_without_bound.yaml": ("builtin", [(7, "limits.delay_s", "needs min, max or both")]),
    "limit_unknown_result.yaml": ("builtin", [(6, "limits.stifness_n_per_mm", "has no result called")]),
    "sweep_stop_below_start.yaml": ("builtin", [(7, "amplitudes_deg.stop", "below start (40)")]),
    "sweep_too_fast.yaml": ("builtin", [(5, "frequency_hz", "above the rig's 720 deg/s")]),
    "step_amplitude_outside_range.yaml": (
        "builtin",
        [(6, "amplitudes_deg[1]", "outside the link range"), (6, "amplitudes_deg[1]", "following-error limit 15 deg")],
    ),
    "step_zero_amplitude.yaml": ("builtin", [(4, "amplitudes_deg", "moves nothing")]),
    "free_target_outside_clearance.yaml": ("builtin", [(5, "target_clearance_deg", "not inside the max clearance")]),
    "several_problems.yaml": (
        "builtin",
        [(5, "hold_s", "greater than 0"), (6, "return_to_zero", "true or false"), (7, "speed", "unknown key")],
    ),
}


@pytest.fixture(scope="module")
def fast_rig(tmp_path_factory) -> Path:
    text = builtin_rig_text()
    assert "command_hz_max: 100 " in text
    path = tmp_path_factory.mktemp("rig") / "fast-driver.yaml"
    path.write_text(text.replace("command_hz_max: 100 ", "command_hz_max: 1000 "), encoding="utf-8")
    return path


def _rig_args(rig: str, fast_rig: Path) -> list[str]:
    return ["--rig", str(fast_rig)] if rig == "fast" else []


def _problems(text: str, path: Path) -> list[tuple[int, str, str]]:
    """Parse `path:line: field: what` lines; fail on any other line."""
    pattern = re.compile(rf"^{re.escape(str(path))}:(\d+): (\S+): (.+)$")
    found = []
    for line in text.splitlines():
        m = pattern.match(line)
        assert m, f"not a `file:line: field: what` line: {line!r}"
        found.append((int(m.group(1)), m.group(2), m.group(3)))
    return found


def test_every_bad_file_is_in_the_table():
    assert sorted(p.name for p in BAD.glob("*.yaml")) == sorted(CASES)
    assert len(CASES) >= 20


@pytest.mark.parametrize("name", sorted(CASES))
def test_validate_reports_each_problem_with_line_and_field(name, capsys, fast_rig):
    rig, expected = CASES[name]
    path = BAD / name
    assert main(["protocol", "validate", str(path), *_rig_args(rig, fast_rig)]) == 2
    captured = capsys.readouterr()
    assert captured.out == ""
    found = _problems(captured.err, path)
    assert sorted((line, field) for line, field, _ in found) == sorted((line, field) for line, field, _ in expected)
    for line, field, words in expected:  # one field may have several problems: each is said by one of them
        said = [w for ln, f, w in found if (ln, f) == (line, field)]
        assert any(words in w for w in said), f"{name}:{line}: {field}: {said!r} do not say {words!r}"


def test_console_script_prints_no_traceback(fast_rig):
    """The real console script: one line per problem on stderr, exit 2, nothing else."""
    script = Path(sys.executable).with_name("coactbench")
    files = [BAD / "yaml_syntax.yaml", BAD / "several_problems.yaml", BAD / "empty.yaml", EXAMPLES / "step.yaml"]
    proc = subprocess.run(
        [str(script), "protocol", "validate", *map(str, files)], capture_output=True, text=True, timeout=60, cwd=ROOT
    )
    assert proc.returncode == 2
    assert "Traceback" not in proc.stderr
    assert proc.stdout.strip() == f"{EXAMPLES / 'step.yaml'}: ok"
    lines = proc.stderr.splitlines()
    assert len(lines) == 5
    assert all(re.match(r"^\S+\.yaml:\d+: \S+: ", line) for line in lines), lines


def test_console_script_bad_rig_and_missing_file(tmp_path):
    script = Path(sys.executable).with_name("coactbench")
    proc = subprocess.run(
        [str(script), "protocol", "show", str(tmp_path / "nope.yaml")], capture_output=True, text=True, timeout=60
    )
    assert proc.returncode == 2
    assert proc.stdout == ""
    assert proc.stderr == f"error: {tmp_path / 'nope.yaml'}:1: (file): no such file\n"


def test_mls_eq2_fails_on_the_builtin_rig_too(capsys):
    """Without the fast driver the same file also breaks the driver's 100 Hz."""
    path = BAD / "mls_eq2_fast_rig.yaml"
    assert main(["protocol", "validate", str(path)]) == 2
    fields = {(line, field) for line, field, _ in _problems(capsys.readouterr().err, path)}
    assert fields == {(5, "command_hz"), (9, "bits")}


@pytest.mark.parametrize(
    "name",
    [
        "several_problems.yaml",
        "mls_eq2_and_shift.yaml",
        "yaml_syntax.yaml",
        "wall_side_sign.yaml",
        "safety_loosens_rig.yaml",
    ],
)
def test_run_refuses_a_bad_protocol_and_writes_nothing(name, tmp_path, capsys):
    pytest.importorskip("coactbench.commands.run", reason="the run command is not written yet")
    assert main(["run", str(BAD / name), "--out", str(tmp_path)]) == 2
    assert list(tmp_path.rglob("*.h5")) == []
    err = capsys.readouterr().err
    assert str(BAD / name) in err and "Traceback" not in err


# --- the examples ----------------------------------------------------------------------------


def test_examples_validate(capsys):
    files = sorted(EXAMPLES.glob("*.yaml"))
    assert len(files) == 7
    assert main(["protocol", "validate", *map(str, files)]) == 0
    captured = capsys.readouterr()
    assert captured.err == ""
    lines = captured.out.splitlines()
    for f in files:
        assert f"{f}: ok" in lines
    warnings = [line for line in lines if line.startswith("warning: ")]
    assert len(warnings) == 1
    (warning,) = warnings
    assert warning.startswith(f"warning: {EXAMPLES / 'mls.yaml'}:11: shift_period_s: ")
    assert "16.7 Hz" in warning and "cut-off" in warning and "Eq. 1" in warning


def test_validate_mixed_files_reports_both(capsys):
    good, bad = EXAMPLES / "wall.yaml", BAD / "wall_outside_range.yaml"
    assert main(["protocol", "validate", str(good), str(bad)]) == 2
    captured = capsys.readouterr()
    assert captured.out == f"{good}: ok\n"
    assert captured.err.startswith(f"{bad}:5: wall_deg: ")


def test_validate_with_a_bad_rig(tmp_path, capsys):
    rig = tmp_path / "rig.yaml"
    rig.write_text(builtin_rig_text().replace("link_radius_m: 0.16", "link_radius_m: -0.16"), encoding="utf-8")
    assert main(["protocol", "validate", str(EXAMPLES / "step.yaml"), "--rig", str(rig)]) == 2
    err = capsys.readouterr().err
    assert re.match(rf"^error: {re.escape(str(rig))}:\d+: geometry\.link_radius_m: must be greater than 0", err), err


def test_validate_needs_a_file(capsys):
    assert main(["protocol", "validate"]) == 2


# --- new -------------------------------------------------------------------------------------


def test_templates_are_the_examples():
    """The package copies in coactbench/protocols/ stay identical to protocols/*.yaml."""
    shipped = {
        p.name: p.read_bytes() for p in resources.files("coactbench.protocols").iterdir() if p.name.endswith(".yaml")
    }
    examples = {p.name: p.read_bytes() for p in EXAMPLES.glob("*.yaml")}
    assert shipped.keys() == examples.keys()
    for name, data in examples.items():
        assert shipped[name] == data, f"coactbench/protocols/{name} differs from protocols/{name}: copy it again"


@pytest.mark.parametrize("kind", KINDS)
def test_new_prints_a_valid_template(kind, tmp_path, capsys):
    assert main(["protocol", "new", kind]) == 0
    text = capsys.readouterr().out
    assert f"kind: {kind}\n" in text and text.count("#") > 5
    path = tmp_path / f"{kind}.yaml"
    path.write_text(text, encoding="utf-8")
    assert main(["protocol", "validate", str(path)]) == 0
    # the commented optional keys are valid too once uncommented
    block = text[text.index("# Optional keys") :].splitlines()[1:]
    uncommented = text[: text.index("# Optional keys")] + "".join(line[2:] + "\n" for line in block)
    path.write_text(uncommented, encoding="utf-8")
    assert main(["protocol", "validate", str(path)]) == 0
    assert "settle_s" in uncommented and "safety:" in uncommented


def test_new_writes_a_file_and_does_not_overwrite(tmp_path, capsys):
    path = tmp_path / "wall.yaml"
    assert main(["protocol", "new", "virtual_wall", "-o", str(path)]) == 0
    assert capsys.readouterr().out == f"wrote {path}\n"
    first, modeline, third = path.read_text(encoding="utf-8").splitlines()[:3]
    # the template names a schema beside it, and says how to write it
    assert "coactbench protocol schema > protocol.schema.json" in first
    assert modeline == "# yaml-language-server: $schema=protocol.schema.json" and third.startswith("# Paper V.C")
    path.write_text("mine", encoding="utf-8")
    assert main(["protocol", "new", "virtual_wall", "-o", str(path)]) == 2
    assert "already exists" in capsys.readouterr().err
    assert path.read_text(encoding="utf-8") == "mine"
    assert main(["protocol", "new", "step", "-o", str(path), "--force"]) == 0
    assert "kind: step" in path.read_text(encoding="utf-8")


def test_new_unknown_kind_names_the_kinds(capsys):
    assert main(["protocol", "new", "sine"]) == 2
    captured = capsys.readouterr()
    assert captured.out == ""
    assert captured.err.count("\n") == 1
    assert "'sine'" in captured.err and all(kind in captured.err for kind in KINDS)


# --- show ------------------------------------------------------------------------------------


def test_show_prints_the_plan(capsys):
    assert main(["protocol", "show", str(EXAMPLES / "mls.yaml")]) == 0
    out = capsys.readouterr().out
    for words in (
        "mls-identification",
        "6.2 s",
        "100 Hz",
        "1000 Hz",
        "shift_period_s",
        "fit_percent",
        "Safety limits",
        "max_force_n",
        "effective",
        "16.7 Hz",
    ):
        assert words in out, words


def test_a_sweeps_plan_gives_its_length_a_point_and_in_all(capsys):
    assert main(["protocol", "show", str(EXAMPLES / "z_width.yaml")]) == 0
    out = capsys.readouterr().out
    assert "4.1 s a point, 72 points: 295.2 s of runs" in out


@pytest.mark.parametrize("name", ["step.yaml", "mls.yaml", "free.yaml", "sweep.yaml", "wall.yaml"])
def test_show_json_is_one_object(name, capsys):
    assert main(["protocol", "show", str(EXAMPLES / name), "--json"]) == 0
    captured = capsys.readouterr()
    plan = json.loads(captured.out)
    assert captured.err == ""
    assert plan["kind"] in KINDS and plan["duration_s"] > 0
    assert plan["command_hz"] == 100 and plan["sample_hz"] == 1000 and plan["samples_per_command"] == 10
    assert set(plan["safety"]) == {"max_force_n", "max_speed_deg_s", "angle_range_deg", "max_following_error_deg"}
    assert plan["limits"] and plan["parameters"]
    assert bool(plan["warnings"]) == (name == "mls.yaml")


def test_show_json_details(tmp_path, capsys):
    path = tmp_path / "tight.yaml"
    path.write_text(
        (EXAMPLES / "sweep.yaml").read_text(encoding="utf-8") + "safety: {max_force_n: 10}\n", encoding="utf-8"
    )
    assert main(["protocol", "show", str(path), "--json"]) == 0
    plan = json.loads(capsys.readouterr().out)
    assert plan["safety"]["max_force_n"] == {"rig": 30.0, "protocol": 10.0, "effective": 10.0}
    assert plan["safety"]["max_speed_deg_s"] == {"rig": 720.0, "protocol": None, "effective": 720.0}
    assert plan["derived"]["amplitude_list_deg"] == [4.0 * i for i in range(1, 13)]
    assert plan["duration_s"] == pytest.approx(0.2 + 12 / 0.2)

    assert main(["protocol", "show", str(EXAMPLES / "mls.yaml"), "--json"]) == 0
    plan = json.loads(capsys.readouterr().out)
    assert plan["derived"]["length"] == 15
    assert plan["derived"]["band_rule_hz"] == pytest.approx(1 / 0.06)
    assert plan["parameters"]["bits"] == 4


def test_show_bad_protocol(capsys):
    assert main(["protocol", "show", str(BAD / "several_problems.yaml"), "--json"]) == 2
    captured = capsys.readouterr()
    assert captured.out == ""
    assert len(captured.err.splitlines()) == 3


def test_show_json_is_strict_json_for_every_example(capsys):
    """No NaN or Infinity tokens: a figure that is not finite is null (Python's json would write NaN)."""
    import json

    def refuse(token):
        raise AssertionError(f"{token} in protocol show --json")

    for path in sorted(EXAMPLES.glob("*.yaml")):
        assert main(["protocol", "show", str(path), "--json"]) == 0
        json.loads(capsys.readouterr().out, parse_constant=refuse)
