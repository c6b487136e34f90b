"""yamlio: YAML with line numbers, so that every problem reads `file:line: field: what`."""

from __future__ import annotations

import pytest
from pydantic import BaseModel, ConfigDict, Field

from coactbench.errors import InputErrors
from coactbench.yamlio import load_model, parse_yaml_text, read_yaml_file

TEXT = """\
# a comment
top: 1
nested:
  inner: 2

  deeper:
    leaf: x
items:
  - 10
  - {a: 1}
flow: {p: 1, q: [1, 2]}
"""


def _problems(text: str, source: str = "f.yaml") -> list[str]:
    with pytest.raises(InputErrors) as info:
        parse_yaml_text(text, source)
    return info.value.problems


def test_line_of_each_key_and_item():
    doc = parse_yaml_text(TEXT, "f.yaml")
    assert doc.data["nested"]["deeper"]["leaf"] == "x"
    assert doc.line_of(("top",)) == 2
    assert doc.line_of(("nested",)) == 3
    assert doc.line_of(("nested", "inner")) == 4
    assert doc.line_of(("nested", "deeper", "leaf")) == 7
    assert doc.line_of(("items", 0)) == 9
    assert doc.line_of(("items", 1, "a")) == 10
    assert doc.line_of(("flow", "q", 1)) == 11


def test_line_of_falls_back_to_the_deepest_known_prefix():
    doc = parse_yaml_text(TEXT, "f.yaml")
    assert doc.line_of(("nested", "deeper", "missing")) == 6
    assert doc.line_of(("nowhere",)) == 2  # the document's mapping starts at its first key
    assert doc.line_of(()) == 2


def test_duplicate_keys_are_reported_at_the_second():
    problems = _problems("a: 1\nb:\n  c: 1\n  c: 2\na: 3\n")
    assert problems == ["f.yaml:4: b.c: duplicate key", "f.yaml:5: a: duplicate key"]


@pytest.mark.parametrize(
    "text, line, what",
    [
        ("- a\n- b\n", 1, "expected a mapping of keys, got a list"),
        ("# c\njust text\n", 2, "expected a mapping of keys, got 'just text'"),
        ("42\n", 1, "expected a mapping of keys, got 42"),
        ("", 1, "the file is empty"),
        ("# only a comment\n", 1, "the file is empty"),
    ],
)
def test_non_mapping_document(text, line, what):
    assert _problems(text) == [
        f"f.yaml:{line}: (document): {what}"
        if what != "the file is empty"
        else f"f.yaml:{line}: (document): the file is empty; expected a mapping of keys"
    ]


@pytest.mark.parametrize(
    "text, line, words",
    [
        ("a: [1, 2\nb: 3\n", 2, "flow sequence that starts on line 1"),
        ("a:\n\tb: 1\n", 2, "a tab character"),
        ("a: 'open\n", 2, "quoted scalar that starts on line 1"),
        ("a: 1\n---\nb: 2\n", 2, "a second document"),
        ("a: 1\n b: 2\n", 2, "mapping values are not allowed here"),
    ],
)
def test_syntax_errors_name_the_line(text, line, words):
    (problem,) = _problems(text)
    assert problem.startswith(f"f.yaml:{line}: (document): invalid YAML: ")
    assert words in problem and "\n" not in problem


def test_keys_that_are_not_names():
    assert _problems("on: 1\nb:\n  2: x\n") == [
        "f.yaml:1: (document): key 'on' reads as a boolean, not a name; quote it or fix it",
        "f.yaml:3: b: key '2' reads as a number, not a name; quote it or fix it",
    ]
    assert parse_yaml_text("'on': 1\n", "f.yaml").data == {"on": 1}


def test_read_yaml_file(tmp_path):
    path = tmp_path / "x.yaml"
    with pytest.raises(InputErrors) as info:
        read_yaml_file(path)
    assert info.value.problems == [f"{path}:1: (file): no such file"]
    path.write_bytes(b"a: \xff\xfe\n")
    with pytest.raises(InputErrors) as info:
        read_yaml_file(path)
    assert info.value.problems == [f"{path}:1: (file): byte 0xff at column 4 is not UTF-8 text"]
    path.write_text("a: 1\n", encoding="utf-8")
    assert read_yaml_file(path).data == {"a": 1}


class _Inner(BaseModel):
    model_config = ConfigDict(extra="forbid")
    speed: float = Field(gt=0)


class _Outer(BaseModel):
    model_config = ConfigDict(extra="forbid")
    name: str
    count: int
    inner: _Inner
    values: list[float] = []


def test_validation_problems_name_line_and_field():
    text = "count: 1.5\ninner:\n  speed: -2\n  extra: 1\nvalues: [1, x]\n"
    with pytest.raises(InputErrors) as info:
        load_model(_Outer, parse_yaml_text(text, "m.yaml"))
    assert sorted(info.value.problems) == sorted(
        [
            "m.yaml:1: name: required key is missing",
            "m.yaml:1: count: must be a whole number, got 1.5",
            "m.yaml:3: inner.speed: must be greater than 0, got -2",
            "m.yaml:4: inner.extra: unknown key",
            "m.yaml:5: values[1]: must be a number, got 'x'",
        ]
    )


def test_validation_problem_for_a_nested_non_mapping():
    with pytest.raises(InputErrors) as info:
        load_model(_Outer, parse_yaml_text("name: n\ncount: 1\ninner: [1]\n", "m.yaml"))
    assert info.value.problems == ["m.yaml:3: inner: expected a mapping of keys, got a list"]


def test_an_alias_bomb_a_huge_list_and_deep_nesting_are_refused_at_once():
    bomb = "a: &a [x, x, x, x, x, x, x, x, x, x]\n" + "".join(
        f"{c}: &{c} [*{p}, *{p}, *{p}, *{p}, *{p}, *{p}, *{p}, *{p}, *{p}, *{p}]\n"
        for p, c in zip("abcdefgh", "bcdefghi")
    )
    for text, words in (
        (bomb, "more than 100000 values"),
        ("k: [" + "1, " * 200_000 + "1]\n", "more than 100000 values"),
        ("k: " + "[" * 60 + "]" * 60 + "\n", "nested more than 50 levels deep"),
        ("k: " + "[" * 5000 + "]" * 5000 + "\n", "nested"),
    ):
        with pytest.raises(InputErrors) as info:
            parse_yaml_text(text, "p.yaml")
        (problem,) = info.value.problems
        assert problem.startswith("p.yaml:") and words in problem, problem


def test_a_file_too_large_to_be_settings_is_refused_without_reading_it_all(tmp_path):
    big = tmp_path / "big.yaml"
    big.write_text("# " + "x" * 2_000_000 + "\nkind: step\n")
    with pytest.raises(InputErrors) as info:
        read_yaml_file(big)
    assert info.value.problems == [
        f"{big}:1: (file): larger than 1000 kB; a protocol, rig or campaign file is a few kB"
    ]
    with pytest.raises(InputErrors) as info:
        read_yaml_file("/dev/zero")
    assert "larger than 1000 kB" in info.value.problems[0]


def test_a_byte_that_is_not_utf8_is_reported_at_its_line_and_column(tmp_path):
    path = tmp_path / "p.yaml"
    path.write_bytes(b"kind: step\nname: s\namplitudes_deg: [1]\nhold_s: 0.3 # \xff\xfe\n")
    with pytest.raises(InputErrors) as info:
        read_yaml_file(path)
    assert info.value.problems == [f"{path}:4: (file): byte 0xff at column 15 is not UTF-8 text"]


def test_an_unknown_key_near_a_known_one_says_which_in_rig_and_campaign_files():
    """The near-miss hint follows the schema into nested models and mappings, and stays quiet when nothing is near."""
    from coactbench.calibration.campaign import CampaignModel
    from coactbench.rig import RigConfig, builtin_rig_text

    rig = builtin_rig_text().replace("geometry:", "geometri:", 1).replace("  command_hz_max:", "  comand_hz_max:", 1)
    with pytest.raises(InputErrors) as exc:
        load_model(RigConfig, parse_yaml_text(rig, "rig.yaml"))
    problems = " | ".join(exc.value.problems)
    assert "geometri: unknown key; did you mean 'geometry'?" in problems
    assert "usm.comand_hz_max: unknown key; did you mean 'command_hz_max'?" in problems
    campaign = "name: c\nprotocols:\n  - protocol: p.yaml\n    repats: 3\nxyzzy: 1\n"
    with pytest.raises(InputErrors) as exc:
        load_model(CampaignModel, parse_yaml_text(campaign, "c.yaml"))
    problems = " | ".join(exc.value.problems)
    assert "protocols[0].repats: unknown key; did you mean 'repeats'?" in problems
    assert "xyzzy: unknown key |" in problems + " |"  # nothing near: no guess
