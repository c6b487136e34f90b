"""The documentation in docs/ against the code: the glossary, the guides' commands, the troubleshooting messages.

- Every result of every registered kind (its `ResultSpec`s) has a row in docs/glossary.md, under
  the kind's heading, with the code's unit.
- Every `coactbench ...` line in a code block of docs/guide/*.md names a command that exists, and
  every `--option` on it is one of that command's options.
- Every message quoted in docs/guide/troubleshooting.md's tables is a message the code can print:
  its literal parts (between `<placeholders>` and `…`) are made of the package's strings, in runs
  of whole words (f-strings and implicitly joined literals taken whole, as the parser sees them).
"""

from __future__ import annotations

import ast
import re
import shlex
from functools import cache
from pathlib import Path
from typing import Any

import pytest
import typer

from coactbench import kinds

ROOT = Path(__file__).resolve().parent.parent
DOCS = ROOT / "docs"
GUIDES = sorted((DOCS / "guide").glob("*.md"))
HOLE = "\x00"  # where an f-string's value goes
NO_UNIT = "—"  # the glossary's "no unit"


# ---- the glossary ------------------------------------------------------------------------------
def glossary_sections() -> dict[str, dict[str, str]]:
    """The glossary's `## \\`kind\\`` sections: result name -> unit, from the tables' rows."""
    sections: dict[str, dict[str, str]] = {}
    current: dict[str, str] | None = None
    for line in (DOCS / "glossary.md").read_text(encoding="utf-8").splitlines():
        heading = re.fullmatch(r"## `([a-z0-9_]+)`\s*", line)
        if heading:
            current = sections.setdefault(heading.group(1), {})
            continue
        if line.startswith("## "):
            current = None
            continue
        row = re.match(r"\|\s*`([A-Za-z0-9_]+)`\s*\|\s*([^|]*?)\s*\|", line)
        if row and current is not None:
            current[row.group(1)] = row.group(2)
    return sections


def test_every_kinds_result_has_a_glossary_entry_with_its_unit():
    sections = glossary_sections()
    missing, wrong_unit = [], []
    for kind in kinds.all_kinds().values():
        entries = sections.get(kind.name)
        if entries is None:
            missing.append(f"{kind.name}: no '## `{kind.name}`' section")
            continue
        for spec in kind.results:
            if spec.name not in entries:
                missing.append(f"{kind.name}.{spec.name}")
            elif entries[spec.name] != (spec.unit or NO_UNIT):
                wrong_unit.append(f"{kind.name}.{spec.name}: glossary {entries[spec.name]!r}, code {spec.unit!r}")
    assert not missing, "results without a glossary entry: " + ", ".join(missing)
    assert not wrong_unit, "glossary units that differ from the code's: " + "; ".join(wrong_unit)


def test_the_glossary_names_no_result_that_no_kind_reports():
    sections = glossary_sections()
    registered = kinds.all_kinds()
    stale = [
        f"{name}.{result}"
        for name, entries in sections.items()
        if name in registered
        for result in entries
        if result not in {spec.name for spec in registered[name].results}
    ]
    assert not stale, "glossary rows for results no kind reports: " + ", ".join(stale)


def test_the_glossary_check_sees_a_missing_entry():
    sections = glossary_sections()
    assert "wall_deg_nonsense" not in sections["virtual_wall"]
    assert sections["virtual_wall"]["stiffness_resolution_bound_n_per_mm"] == "N/mm"
    assert sections["mls"]["model"] == NO_UNIT


# ---- the guides' commands ------------------------------------------------------------------------
@cache
def command_tree() -> Any:
    """The root click group (typer's own copy of click: groups are told apart by their `commands`)."""
    from coactbench import cli

    cli._register([])  # no command named: every command module is registered
    group = typer.main.get_command(cli.app)
    assert hasattr(group, "commands")
    return group


def code_blocks(text: str) -> list[str]:
    return re.findall(r"^```[a-z]*\n(.*?)^```", text, flags=re.S | re.M)


def command_lines(text: str) -> list[str]:
    """Each `coactbench ...` command in the text's code blocks (continuations joined, comments cut)."""
    out = []
    for block in code_blocks(text):
        for line in block.replace("\\\n", " ").splitlines():
            line = line.strip()
            if line.startswith("$ "):
                line = line[2:]
            # several commands on a line: a; b && c | d &
            for part in re.split(r"\s(?:&&|\|\||;|\||&)(?:\s|$)", line):
                part = part.strip()
                if part.startswith("coactbench "):
                    out.append(part)
    return out


def tokens_of(line: str) -> list[str]:
    try:
        words = shlex.split(line, comments=True)
    except ValueError:
        words = line.split()
    return [w for w in words[1:] if w not in (">", "2>", "2>&1", "&")]


def check_command(line: str) -> str | None:
    """Why `line` is not a command line the CLI takes (a wrong command or option), or None."""
    command = command_tree()
    path = ["coactbench"]
    words = tokens_of(line)
    i = 0
    root_options = {"--debug", "--version", "--help"}
    while hasattr(command, "commands"):
        while i < len(words) and words[i] in root_options:
            i += 1
        if i == len(words):
            return None  # a group alone prints its help
        name = words[i]
        sub = command.commands.get(name)
        if sub is None:
            return f"{' '.join(path)}: no command {name!r} (has {', '.join(sorted(command.commands))})"
        path.append(name)
        command, i = sub, i + 1
    known = {"--help"}
    for param in command.params:
        known.update(param.opts)
        known.update(param.secondary_opts)
    for word in words[i:]:
        if word.startswith("-") and not re.fullmatch(r"-\d.*", word):
            option = word.split("=", 1)[0]
            if option not in known:
                return f"{' '.join(path)}: no option {option!r}"
    return None


def test_the_guides_have_commands_to_check():
    names = {p.name for p in GUIDES}
    assert {"technician.md", "wiring.md", "troubleshooting.md"} <= names
    lines = command_lines((DOCS / "guide" / "technician.md").read_text(encoding="utf-8"))
    assert len(lines) >= 15
    for needed in ("rig check", "rig tare", "protocol validate", "run", "calibrate", "analyze", "report"):
        assert any(line.startswith(f"coactbench {needed}") for line in lines), needed


@pytest.mark.parametrize("guide", GUIDES, ids=lambda p: p.name)
def test_every_command_in_the_guides_exists_with_its_options(guide: Path):
    problems = [
        f"{line}: {why}"
        for line in command_lines(guide.read_text(encoding="utf-8"))
        if (why := check_command(line)) is not None
    ]
    assert not problems, "\n".join(problems)


def test_the_command_check_sees_a_wrong_command_and_option():
    assert check_command("coactbench rig check --rig my-rig.yaml") is None
    assert check_command("coactbench run protocols/wall.yaml --rig r.yaml --device serial -q") is None
    assert "no command 'frobnicate'" in (check_command("coactbench rig frobnicate") or "")
    assert "no option '--nonsense'" in (check_command("coactbench run p.yaml --nonsense") or "")


# ---- the troubleshooting messages ---------------------------------------------------------------
@cache
def source_text() -> str:
    """Every string literal of the package, one after another (f-strings with HOLE for each value)."""
    out: list[str] = []
    for path in sorted((ROOT / "coactbench").rglob("*.py")):
        tree = ast.parse(path.read_text(encoding="utf-8"))
        for node in ast.walk(tree):
            if isinstance(node, ast.JoinedStr):
                out.append("".join(v.value if isinstance(v, ast.Constant) else HOLE for v in node.values))
            elif isinstance(node, ast.Constant) and isinstance(node.value, str):
                out.append(node.value)
    return HOLE.join(out)


def literal_parts(message: str) -> list[str]:
    """The parts of a documented message that are not placeholders (`<port>`, `…`)."""
    parts = re.split(r"<[^<>]*>|…", message)
    return [p.strip() for p in parts if p.strip()]


def in_code(message: str) -> bool:
    """Whether the message's literal parts are made of the code's strings.

    A message is often built from several strings (a prefix where it is raised, a reason from
    below), so each literal part is cut greedily into the longest runs of whole words that occur in
    one of the package's strings; every word must be in such a run (lone punctuation may fall
    between them). An invented word fails.
    """
    text = source_text()
    for part in literal_parts(message):
        tokens = [m.span() for m in re.finditer(r"\w+|[^\w\s]", part)]
        i = 0
        while i < len(tokens):
            j = i
            while j < len(tokens) and part[tokens[i][0] : tokens[j][1]] in text:
                j += 1
            if j == i:  # not even the one token is in the code
                if re.fullmatch(r"\w+", part[tokens[i][0] : tokens[i][1]]):
                    return False
                j = i + 1
            i = j
    return True


def troubleshooting_messages() -> list[str]:
    text = (DOCS / "guide" / "troubleshooting.md").read_text(encoding="utf-8")
    return [m.group(1) for m in re.finditer(r"^\|\s*`([^`]+)`\s*\|", text, flags=re.M)]


def test_troubleshooting_quotes_many_messages():
    assert len(troubleshooting_messages()) >= 40


def test_every_troubleshooting_message_is_one_the_code_prints():
    absent = [m for m in troubleshooting_messages() if not in_code(m)]
    assert not absent, "messages in troubleshooting.md that the code does not print:\n" + "\n".join(absent)


def test_the_message_check_sees_an_invented_message():
    assert in_code("the USM board on <port> did not answer <request> within <timeout> s (<n> attempts)")
    assert not in_code("the USM board on <port> exploded in a shower of sparks")
    assert not in_code("limit: link at <deg> deg is outside the galaxy")
