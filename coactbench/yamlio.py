"""YAML loading with line numbers, so that schema errors can name `file:line: field`.

Protocol and rig files are loaded with the safe loader; the composed node tree is kept to
map a pydantic error location (a tuple of keys and indices) back to the line it came from.
"""

from __future__ import annotations

from dataclasses import dataclass
from pathlib import Path
from typing import Any

import yaml
from pydantic import BaseModel, ValidationError

from .errors import InputErrors


@dataclass(frozen=True)
class LoadedYaml:
    """A YAML document: its data, its text, and where each key path starts (1-based lines)."""

    source: str
    text: str
    data: Any
    lines: dict[tuple, int]

    def line_of(self, path: tuple) -> int:
        """The line of the deepest known prefix of `path` (1 when nothing matches)."""
        for cut in range(len(path), -1, -1):
            line = self.lines.get(tuple(path[:cut]))
            if line is not None:
                return line
        return 1


def _index(node: yaml.Node, path: tuple, lines: dict[tuple, int], problems: list[str], source: str) -> None:
    lines.setdefault(path, node.start_mark.line + 1)
    if isinstance(node, yaml.MappingNode):
        seen: set = set()
        for key_node, value_node in node.value:
            key = key_node.value
            if key in seen:
                problems.append(f"{source}:{key_node.start_mark.line + 1}: {_dotted(path + (key,))}: duplicate key")
            seen.add(key)
            lines[path + (key,)] = key_node.start_mark.line + 1
            _index(value_node, path + (key,), lines, problems, source)
    elif isinstance(node, yaml.SequenceNode):
        for i, item in enumerate(node.value):
            lines[path + (i,)] = item.start_mark.line + 1
            _index(item, path + (i,), lines, problems, source)


def _dotted(path: tuple) -> str:
    out = ""
    for part in path:
        out += f"[{part}]" if isinstance(part, int) else (f".{part}" if out else str(part))
    return out or "(document)"


def parse_yaml_text(text: str, source: str) -> LoadedYaml:
    """Parse YAML text safely; raise InputErrors naming file and line on any syntax problem."""
    try:
        node = yaml.compose(text, Loader=yaml.SafeLoader)
        data = yaml.safe_load(text)
    except yaml.MarkedYAMLError as exc:
        mark = exc.problem_mark or exc.context_mark
        line = mark.line + 1 if mark else 1
        what = (exc.problem or exc.context or "invalid YAML").strip()
        raise InputErrors([f"{source}:{line}: (document): invalid YAML: {what}"]) from None
    except yaml.YAMLError as exc:
        raise InputErrors([f"{source}:1: (document): invalid YAML: {exc}"]) from None
    lines: dict[tuple, int] = {}
    problems: list[str] = []
    if node is not None:
        _index(node, (), lines, problems, source)
    if problems:
        raise InputErrors(problems)
    if not isinstance(data, dict):
        raise InputErrors([f"{source}:1: (document): expected a mapping of keys, got {type(data).__name__}"])
    return LoadedYaml(source=source, text=text, data=data, lines=lines)


def read_yaml_file(path: Path | str) -> LoadedYaml:
    """Read and parse a YAML file; an unreadable file is an input error naming it."""
    path = Path(path)
    try:
        text = path.read_text(encoding="utf-8")
    except FileNotFoundError:
        raise InputErrors([f"{path}:1: (file): no such file"]) from None
    except (OSError, UnicodeDecodeError) as exc:
        raise InputErrors([f"{path}:1: (file): cannot read it ({exc.__class__.__name__})"]) from None
    return parse_yaml_text(text, str(path))


def validation_problems(exc: ValidationError, doc: LoadedYaml) -> list[str]:
    """Turn a pydantic ValidationError into `file:line: field: what is wrong` lines."""
    problems = []
    for err in exc.errors(include_url=False):
        # pydantic adds the tag of a discriminated union or a validator name to the location; drop
        # parts that are not keys of the document so the field reads as the user wrote it.
        loc = tuple(p for p in err["loc"] if not (isinstance(p, str) and p.startswith("function-")))
        loc = _strip_union_tags(loc, doc)
        msg = err["msg"]
        if err["type"] == "extra_forbidden":
            msg = "unknown key"
        elif err["type"] == "missing":
            msg = "required key is missing"
        msg = msg.removeprefix("Value error, ")
        problems.append(f"{doc.source}:{doc.line_of(loc)}: {_dotted(loc)}: {msg}")
    return problems


def _strip_union_tags(loc: tuple, doc: LoadedYaml) -> tuple:
    """Drop the parts pydantic adds for union members (a kind's model name, 'float', ...)."""
    out: list = []
    for i, part in enumerate(loc):
        in_doc = (tuple(out) + (part,)) in doc.lines
        last = i == len(loc) - 1
        if isinstance(part, str) and not in_doc and (not last or part in _TAGS or "[" in part):
            continue
        out.append(part)
    return tuple(out)


_TAGS = {"float", "int", "str", "bool", "dict", "list", "none", "function-after", "function-plain"}


def load_model(model: type[BaseModel], doc: LoadedYaml) -> BaseModel:
    """Validate a loaded document against a pydantic model, raising every problem with lines."""
    try:
        return model.model_validate(doc.data)
    except ValidationError as exc:
        raise InputErrors(validation_problems(exc, doc)) from None
