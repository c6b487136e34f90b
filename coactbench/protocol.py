"""Protocol files: loading with line numbers, the schema of the registered kinds, the physics checks.

A protocol is validated in two passes: the pydantic schema (types, ranges, unknown keys) of
its kind, then physics against the rig it will run on: the checks every kind shares (limits
name results the kind reports, rates within the driver, the settle fits the command loop, a
protocol only tightens the rig's safety limits) and the kind's own. Every problem is reported
as `file:line: field: what is wrong`.
"""

from __future__ import annotations

import functools
import hashlib
import math
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

from pydantic import create_model

from . import kinds
from .errors import InputErrors
from .kinds.base import SAFETY_KEYS, CommonProtocol, Kind, Schedule, whole_commands_problem
from .rig import RigConfig
from .yamlio import LoadedYaml, StrictModel, dotted, load_model, parse_yaml_text, read_yaml_file


@dataclass(frozen=True)
class LoadedProtocol:
    """A validated protocol, its verbatim text and hash, and the physics warnings it raised."""

    model: Any  # the kind's model, a CommonProtocol
    source: str
    text: str
    warnings: tuple[str, ...] = field(default_factory=tuple)

    @property
    def sha256(self) -> str:
        return hashlib.sha256(self.text.encode("utf-8")).hexdigest()

    @property
    def kind(self) -> Kind:
        return kinds.kind_of(self.model)

    @functools.cached_property
    def schedule(self) -> Schedule:
        return self.kind.schedule(self.model)

    def line_of(self, path: tuple) -> int:
        """The line of the protocol's text where `path` (a tuple of keys) is, or its deepest present parent."""
        return parse_yaml_text(self.text, self.source).line_of(path)


@functools.lru_cache(maxsize=8)
def _document_model(union: Any) -> type[StrictModel]:
    # the user's document is one protocol; wrapping it lets pydantic pick the kind by `kind`
    return create_model("ProtocolDocument", __base__=StrictModel, protocol=(union, ...))


def _validate(doc: LoadedYaml) -> CommonProtocol:
    kind = doc.data.get("kind")
    known = kinds.names()
    if kind not in known:
        what = "required key is missing" if kind is None else kinds.unknown(kind)
        raise InputErrors([f"{doc.source}:{doc.line_of(('kind',))}: kind: {what}"])
    wrapped = LoadedYaml(
        doc.source, doc.text, {"protocol": doc.data}, {("protocol",) + k: v for k, v in doc.lines.items()}
    )
    try:
        # the document model is made at run time (create_model), so its protocol field is unknown to mypy
        return load_model(_document_model(kinds.protocol_union()), wrapped).protocol  # type: ignore[attr-defined]
    except InputErrors as exc:
        # the wrapper key is ours, not the user's: strip it from the field names
        # (a problem of the whole document is located at the kind's model: `protocol.<kind>`)
        raise InputErrors(
            [
                p.replace(f": protocol.{kind}: ", ": (document): ", 1)
                .replace(": protocol.", ": ", 1)
                .replace(": protocol:", ": (document):", 1)
                for p in exc.problems
            ]
        ) from None


# the longest run a protocol may plan: a 60-minute recording and its settle fit with room to spare
MAX_RUN_S = 2 * 3600.0


def physics_problems(model: CommonProtocol, rig: RigConfig, doc: LoadedYaml) -> tuple[list[str], list[str]]:
    """Errors and warnings from the physics of the protocol on this rig: the common checks, then the kind's."""
    kind = kinds.kind_of(model)

    def at(path: tuple, text: str) -> str:
        return f"{doc.source}:{doc.line_of(path)}: {dotted(path)}: {text}"

    try:
        duration_s = kind.duration_s(model)
    except (OverflowError, ValueError):  # a speed of 1e-320 deg/s: a duration no schedule can count
        duration_s = math.inf
    if not duration_s <= MAX_RUN_S:
        # the one problem that has no single field: every duration key adds to it
        lasts = f"{duration_s / 3600:.3g} h" if math.isfinite(duration_s) else "for ever (a rate or speed near zero)"
        return [
            f"{doc.source}:1: (duration): the run would last {lasts}; a run may last at most "
            f"{MAX_RUN_S / 3600:g} h (split it into several runs)"
        ], []
    errors = _common_problems(model, kind, rig, at)
    kind_errors, warnings = kind.physics(model, rig, at)
    return errors + kind_errors, warnings


def _common_problems(model: CommonProtocol, kind: Kind, rig: RigConfig, at) -> list[str]:
    errors = []
    for name in model.limits:
        if name not in kind.limitable:
            errors.append(
                at(
                    ("limits", name),
                    f"{model.kind} has no result called {name!r}; it reports " + ", ".join(kind.limitable),
                )
            )
    if model.command_hz > rig.usm.command_hz_max:
        errors.append(
            at(
                ("command_hz",),
                f"{model.command_hz:g} Hz exceeds the driver's maximum of {rig.usm.command_hz_max:g} Hz",
            )
        )
    problem = whole_commands_problem(model, model.settle_s)
    if problem:
        errors.append(at(("settle_s",), problem))
    for key in SAFETY_KEYS:
        value = getattr(model.safety, key)
        if value is not None and value > getattr(rig.safety, key):
            errors.append(
                at(
                    ("safety", key),
                    f"{value:g} loosens the rig's limit {getattr(rig.safety, key):g}; a protocol may only tighten it",
                )
            )
    return errors


def _finish(doc: LoadedYaml, rig: RigConfig) -> LoadedProtocol:
    model = _validate(doc)
    errors, warnings = physics_problems(model, rig, doc)
    if errors:
        raise InputErrors(errors)
    return LoadedProtocol(model=model, source=doc.source, text=doc.text, warnings=tuple(warnings))


def serial_link_problem(loaded: LoadedProtocol, rig: RigConfig) -> str | None:
    """`file:line: sample_hz: ...` when the rig's serial links cannot carry the protocol's sample rate.

    Known from the rig file alone (its baud rates), so `protocol validate` and `run --dry-run`
    say it before anyone wires the rig; `run --device serial` refuses it.
    """
    from .devices.serial import rig_link_capacity

    limit_hz, reason = rig_link_capacity(rig)
    if loaded.model.sample_hz <= limit_hz:
        return None
    line = loaded.line_of(("sample_hz",))
    return (
        f"{loaded.source}:{line}: sample_hz: {loaded.model.sample_hz:g} Hz is more than the links carry: "
        f"{reason}; on the real rig use sample_hz {_whole_multiple_below(loaded.model.command_hz, limit_hz)} "
        f"or less, or faster baud rates in the rig file"
    )


def _whole_multiple_below(command_hz: float, limit_hz: float) -> str:
    n = int(limit_hz // command_hz)
    return f"{n * command_hz:g}" if n >= 1 else f"{limit_hz:.0f} (with a slower command_hz)"


def load_protocol(path: Path | str, rig: RigConfig) -> LoadedProtocol:
    """Load and validate a protocol file for this rig; raise InputErrors listing every problem."""
    return _finish(read_yaml_file(path), rig)


def protocol_from_text(text: str, rig: RigConfig, source: str = "<protocol>") -> LoadedProtocol:
    return _finish(parse_yaml_text(text, source), rig)
