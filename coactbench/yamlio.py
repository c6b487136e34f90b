"""YAML loading with line numbers, so that schema errors can name `file:line: field`.

Protocol and rig files are loaded with the safe loader; the composed node tree is kept to
map a pydantic error location (a tuple of keys and indices) back to the line it came from.
"""

from __future__ import annotations

import collections.abc
import difflib
import re
import typing
from collections.abc import Iterable
from dataclasses import dataclass
from pathlib import Path
from typing import Any, TypeVar

import yaml
from pydantic import BaseModel, ConfigDict, ValidationError
from pydantic_core import ErrorDetails

from .errors import InputErrors


class StrictModel(BaseModel):
    """The base of every file schema: unknown keys are errors, and a loaded model never changes."""

    # NaN and infinity pass every range check pydantic makes (nan > 0 is False, so is nan <= 60):
    # refused here, for every number of every file
    model_config = ConfigDict(extra="forbid", frozen=True, allow_inf_nan=False)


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


MAX_FILE_BYTES = 1_000_000  # a protocol, rig or campaign file is a few kB
MAX_VALUES = 100_000  # values in a document, aliases counted as the copies they stand for
MAX_DEPTH = 50  # levels of nesting


def _check_size(root: yaml.Node, source: str) -> None:
    """Refuse a document too large or too deep to be a settings file (an alias bomb, a 2-million-item list)."""
    count = 0
    stack: list[tuple[yaml.Node, int]] = [(root, 0)]
    while stack:
        node, depth = stack.pop()
        count += 1
        line = node.start_mark.line + 1
        if count > MAX_VALUES:
            raise InputErrors(
                [
                    f"{source}:{line}: (document): more than {MAX_VALUES} values (YAML aliases count as "
                    f"the copies they make); a settings file holds a few hundred"
                ]
            )
        if depth > MAX_DEPTH:
            raise InputErrors([f"{source}:{line}: (document): nested more than {MAX_DEPTH} levels deep"])
        if isinstance(node, yaml.MappingNode):
            stack.extend((child, depth + 1) for pair in node.value for child in pair)
        elif isinstance(node, yaml.SequenceNode):
            stack.extend((child, depth + 1) for child in node.value)


def _index(node: yaml.Node, path: tuple, lines: dict[tuple, int], problems: list[str], source: str) -> None:
    lines.setdefault(path, node.start_mark.line + 1)
    if isinstance(node, yaml.MappingNode):
        seen: set = set()
        for key_node, value_node in node.value:
            key = key_node.value
            if not (isinstance(key_node, yaml.ScalarNode) and key_node.tag == "tag:yaml.org,2002:str"):
                # e.g. `on:` (YAML 1.1 reads it as true) or `1:`; the schema only has names
                shown = repr(key) if isinstance(key, str) else "a collection"
                read_as = _TAG_NAMES.get(key_node.tag, "something other than text")
                problems.append(
                    f"{source}:{key_node.start_mark.line + 1}: {dotted(path)}: "
                    f"key {shown} reads as {read_as}, not a name; quote it or fix it"
                )
                continue
            if key in seen:
                problems.append(f"{source}:{key_node.start_mark.line + 1}: {dotted(path + (key,))}: duplicate key")
            seen.add(key)
            lines[path + (key,)] = key_node.start_mark.line + 1
            _index(value_node, path + (key,), lines, problems, source)
    elif isinstance(node, yaml.SequenceNode):
        for i, item in enumerate(node.value):
            lines[path + (i,)] = item.start_mark.line + 1
            _index(item, path + (i,), lines, problems, source)


_TAG_NAMES = {
    "tag:yaml.org,2002:bool": "a boolean",
    "tag:yaml.org,2002:int": "a number",
    "tag:yaml.org,2002:float": "a number",
    "tag:yaml.org,2002:null": "null",
    "tag:yaml.org,2002:seq": "a list",
    "tag:yaml.org,2002:map": "a mapping",
}


_PLAIN_KEY = re.compile(r"^[A-Za-z0-9_\-]+$")


def dotted(path: tuple) -> str:
    out = ""
    for part in path:
        if isinstance(part, int):
            out += f"[{part}]"
            continue
        # a key with spaces, dots or control characters is quoted so the message stays one line
        name = str(part) if _PLAIN_KEY.match(str(part)) else repr(str(part))
        out += f".{name}" if out else name
    return out or "(document)"


# libyaml's parser when PyYAML was built with it: 1 ms for the rig file against 15 ms, and every
# command parses the rig and the protocol (the run summary parses them again from the run file)
_FAST_LOADER = getattr(yaml, "CSafeLoader", yaml.SafeLoader)


def safe_load(text: str) -> Any:
    """yaml.safe_load with libyaml's parser when there is one (the same data, a tenth of the time)."""
    return yaml.load(text, Loader=_FAST_LOADER)  # a SafeLoader, libyaml or Python


def safe_dump_for_parsing(data: Any) -> str:
    """YAML text of data that is only parsed again (never stored or shown): libyaml's emitter when there is one."""
    return yaml.dump(data, Dumper=getattr(yaml, "CSafeDumper", yaml.SafeDumper), sort_keys=False)


def _compose_and_construct(text: str, source: str, loader_class: type) -> tuple[Any, Any]:
    """The node tree (for the line numbers) and the data built from that same tree: one parse."""
    loader = loader_class(text)
    try:
        node = loader.get_single_node()
        if node is None:
            return None, None
        _check_size(node, source)  # before anything walks the tree: aliases expand as it is walked
        return node, loader.construct_document(node)
    finally:
        loader.dispose()


def parse_yaml_text(text: str, source: str) -> LoadedYaml:
    """Parse YAML text safely; raise InputErrors naming file and line on any syntax problem."""
    try:
        try:
            node, data = _compose_and_construct(text, source, _FAST_LOADER)
        except yaml.YAMLError:
            # libyaml words its complaints differently: the messages users see are PyYAML's
            node, data = _compose_and_construct(text, source, yaml.SafeLoader)
    except RecursionError:
        raise InputErrors([f"{source}:1: (document): nested too deeply to read"]) from None
    except yaml.MarkedYAMLError as exc:
        raise InputErrors(
            [f"{source}:{_yaml_error_line(exc)}: (document): invalid YAML: {_yaml_error_text(exc)}"]
        ) from None
    except yaml.YAMLError as exc:
        raise InputErrors([f"{source}:1: (document): invalid YAML: {exc}"]) from None
    lines: dict[tuple, int] = {}
    problems: list[str] = []
    if node is not None:
        _index(node, (), lines, problems, source)
    if problems:
        raise InputErrors(problems)
    if data is None:
        raise InputErrors([f"{source}:1: (document): the file is empty; expected a mapping of keys"])
    if not isinstance(data, dict):
        raise InputErrors([f"{source}:{lines.get((), 1)}: (document): expected a mapping of keys, got {_what(data)}"])
    return LoadedYaml(source=source, text=text, data=data, lines=lines)


def _yaml_error_line(exc: yaml.MarkedYAMLError) -> int:
    mark = exc.problem_mark or exc.context_mark
    return mark.line + 1 if mark else 1


def _yaml_error_text(exc: yaml.MarkedYAMLError) -> str:
    """One line: the parser's complaint, plus where the construct it was parsing started."""
    what = " ".join((exc.problem or exc.context or "invalid YAML").split())
    if "'\\t'" in what:
        return "a tab character; YAML indents with spaces only"
    if exc.problem == "but found another document":
        return "a second document (---); the file must hold exactly one"
    ctx, mark = exc.context, exc.context_mark
    if exc.problem and ctx and mark is not None and (exc.problem_mark is None or mark.line != exc.problem_mark.line):
        what += f" ({' '.join(ctx.split())} that starts on line {mark.line + 1})"
    return what


def _what(value: Any) -> str:
    """A value as the user wrote it in YAML, or its kind for a collection."""
    if value is None:
        return "null"
    if isinstance(value, bool):
        return "true" if value else "false"
    if isinstance(value, dict):
        return "a mapping"
    if isinstance(value, (list, tuple)):
        return "a list"
    if isinstance(value, str):
        return repr(value)
    return str(value)


# pydantic error types after which the offending value is worth showing
_SHOW_INPUT = {
    "greater_than",
    "greater_than_equal",
    "less_than",
    "less_than_equal",
    "literal_error",
    "string_pattern_mismatch",
    "float_type",
    "float_parsing",
    "int_type",
    "int_parsing",
    "int_from_float",
    "bool_type",
    "bool_parsing",
    "string_type",
    "list_type",
    "tuple_type",
    "finite_number",
    "string_too_long",
    "string_too_short",
}


def _message(err: ErrorDetails) -> str:
    kind = err["type"]
    if kind == "extra_forbidden":
        return "unknown key"
    if kind == "missing":
        return "required key is missing"
    if kind in ("model_type", "model_attributes_type", "dict_type"):
        return f"expected a mapping of keys, got {_what(err.get('input'))}"
    msg = _PLAIN.get(kind) or err["msg"].removeprefix("Value error, ").replace("Input should be", "must be", 1).replace(
        "String should match pattern", "must match the pattern", 1
    )
    if kind in _SHOW_INPUT:
        msg += f", got {_what(err.get('input'))}"
    return msg


# pydantic messages that read better plainly (the value is appended)
_PLAIN = {
    "float_type": "must be a number",
    "float_parsing": "must be a number",
    "int_type": "must be a whole number",
    "int_parsing": "must be a whole number",
    "int_from_float": "must be a whole number",
    "bool_type": "must be true or false",
    "bool_parsing": "must be true or false",
    "string_type": "must be text",
}


def read_yaml_file(path: Path | str) -> LoadedYaml:
    """Read and parse a YAML file; an unreadable file is an input error naming it."""
    path = Path(path)
    try:
        with open(path, "rb") as f:
            raw = f.read(MAX_FILE_BYTES + 1)  # never more: /dev/zero is a file too
        if len(raw) > MAX_FILE_BYTES:
            raise InputErrors(
                [
                    f"{path}:1: (file): larger than {MAX_FILE_BYTES // 1000} kB; a protocol, rig or "
                    f"campaign file is a few kB"
                ]
            )
        text = raw.decode("utf-8")
    except FileNotFoundError:
        raise InputErrors([f"{path}:1: (file): no such file"]) from None
    except UnicodeDecodeError as exc:
        # name the line and column of the first byte that is not UTF-8, not line 1
        line = raw.count(b"\n", 0, exc.start) + 1
        column = exc.start - (raw.rfind(b"\n", 0, exc.start) + 1) + 1
        raise InputErrors(
            [f"{path}:{line}: (file): byte 0x{raw[exc.start]:02x} at column {column} is not UTF-8 text"]
        ) from None
    except OSError as exc:
        raise InputErrors([f"{path}:1: (file): cannot read it ({exc.__class__.__name__})"]) from None
    return parse_yaml_text(text, str(path))


def validation_problems(exc: ValidationError, doc: LoadedYaml, model: Any = None) -> list[str]:
    """Turn a pydantic ValidationError into `file:line: field: what is wrong` lines.

    With the model that was validated, an unknown key that is a near miss of a key the model
    takes says which (`unknown key; did you mean 'hold_s'?`).
    """
    problems = []
    for err in exc.errors(include_url=False):
        # pydantic adds the tag of a discriminated union or a validator name to the location; drop
        # parts that are not keys of the document so the field reads as the user wrote it.
        raw = tuple(p for p in err["loc"] if not (isinstance(p, str) and p.startswith("function-")))
        loc = _strip_union_tags(raw, doc)
        msg = _message(err)
        if err["type"] == "extra_forbidden" and model is not None and raw and isinstance(raw[-1], str):
            msg += did_you_mean(raw[-1], _keys_at(model, raw[:-1]))
        if err["type"] != "missing" and loc and loc not in doc.lines and loc[:-1] in doc.lines:
            # a validator ran on a default: say so, the line is only that of the enclosing mapping
            msg += f" ({loc[-1]} is not in the file: that value is its default)"
        problems.append(f"{doc.source}:{doc.line_of(loc)}: {dotted(loc)}: {msg}")
    return problems


def did_you_mean(word: str, choices: Iterable[str]) -> str:
    """`; did you mean 'x'?` for the closest of choices to a mistyped word, or nothing."""
    close = difflib.get_close_matches(word, list(choices), n=1, cutoff=0.6)
    return f"; did you mean {close[0]!r}?" if close else ""


def _models_in(annotation: Any) -> list[type[BaseModel]]:
    """The pydantic models a field's type can hold (through Optional, Union, Annotated)."""
    if isinstance(annotation, type) and issubclass(annotation, BaseModel):
        return [annotation]
    return [m for arg in typing.get_args(annotation) for m in _models_in(arg)]


def _keys_at(model: Any, loc: tuple) -> list[str]:
    """The keys the model takes at a location of pydantic's (union tags included), or none if unknown."""
    models = _models_in(model)
    mapping = False  # the location's next part is a key the user chose ({result: Limit})
    for part in loc:
        if mapping:
            mapping = False
            continue
        inner: list[type[BaseModel]] = []
        for m in models:
            field = m.model_fields.get(part) if isinstance(part, str) else None
            if field is not None:
                annotation = field.annotation
                if typing.get_origin(annotation) in (dict, collections.abc.Mapping):
                    annotation, mapping = typing.get_args(annotation)[-1], True
                inner += _models_in(annotation)
            elif _is_tag(m, part) or isinstance(part, int):  # a union member by its tag; a list item
                inner.append(m)
        models = inner
    return [] if mapping else sorted({k for m in models for k in m.model_fields})


def _is_tag(model: type[BaseModel], part: Any) -> bool:
    if part == model.__name__:
        return True
    kind = model.model_fields.get("kind")
    return kind is not None and part in typing.get_args(kind.annotation)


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


ModelT = TypeVar("ModelT", bound=BaseModel)


def load_model(model: type[ModelT], doc: LoadedYaml) -> ModelT:
    """Validate a loaded document against a pydantic model, raising every problem with lines."""
    try:
        return model.model_validate(doc.data)
    except ValidationError as exc:
        raise InputErrors(validation_problems(exc, doc, model)) from None
