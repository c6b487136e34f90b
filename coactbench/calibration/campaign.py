"""Calibration campaign files: which protocols to run, how often, and what each result must meet.

A campaign is YAML, checked like a protocol (every problem as `file:line: field: what`):

    name: paper-usm
    decision_rule: guarded          # simple | guarded (ILAC-G8), the default of every limit
    seed: 100                       # repeat k of entry i runs with seed + 100*i + k
    environment: "22 °C, bench 3"   # optional notes for the certificate
    protocols:
      - protocol: ../protocols/mls.yaml   # relative to the campaign file
        repeats: 3
        limits:
          dc_gain: {min: 0.93, max: 0.99}
          delay_s: {max: 0.010, rule: simple}

Every protocol is validated against the rig the campaign runs on, and every limit must name
a result its kind reports.
"""

from __future__ import annotations

import hashlib
from dataclasses import dataclass
from pathlib import Path
from typing import TYPE_CHECKING, Literal

from pydantic import Field

from ..errors import InputErrors
from ..kinds.base import Bounds
from ..protocol import LoadedProtocol, load_protocol
from ..rig import RigConfig
from ..yamlio import LoadedYaml, StrictModel, dotted, load_model, read_yaml_file

if TYPE_CHECKING:
    from ..kinds import HandsInTurn

Rule = Literal["simple", "guarded"]


class CampaignLimit(Bounds):
    """A campaign's acceptance limit on a result, and the decision rule it is judged by."""

    rule: Rule | None = None  # the campaign's decision_rule when not given


class CampaignEntry(StrictModel):
    protocol: str = Field(min_length=1)
    repeats: int = Field(3, ge=1, le=100)
    limits: dict[str, CampaignLimit] = Field(default_factory=dict)


class CampaignModel(StrictModel):
    name: str = Field(pattern=r"^[a-z0-9_-]+$", max_length=64)
    description: str = ""
    decision_rule: Rule = "guarded"
    seed: int = Field(0, ge=0, le=2**31 - 1)
    environment: str = ""
    protocols: list[CampaignEntry] = Field(min_length=1, max_length=50)


@dataclass(frozen=True)
class PlannedRun:
    """One run of a campaign: which entry, which repeat, its seed and its file name in the folder."""

    entry: int
    repeat: int
    seed: int
    file: str


@dataclass(frozen=True)
class Campaign:
    model: CampaignModel
    source: str
    text: str
    protocols: tuple[LoadedProtocol, ...]

    @property
    def sha256(self) -> str:
        return hashlib.sha256(self.text.encode("utf-8")).hexdigest()

    def rule(self, entry: int, result: str) -> str:
        return self.model.protocols[entry].limits[result].rule or self.model.decision_rule

    def planned_runs(self) -> list[PlannedRun]:
        runs = []
        for i, (entry, loaded) in enumerate(zip(self.model.protocols, self.protocols)):
            for k in range(entry.repeats):
                runs.append(
                    PlannedRun(i, k, self.model.seed + 100 * i + k, f"{i + 1:02d}-{loaded.model.name}-r{k + 1}.h5")
                )
        return runs

    def hands(self, rig: RigConfig) -> HandsInTurn:
        """The emulator's operator for this campaign over serial: each planned run's hand, with its seed, in the
        campaign's order (a run is one EN 1), so that a practice on the emulated rig plays every protocol's own."""
        from ..kinds import HandsInTurn, Take

        runs = self.planned_runs()
        takes = [
            Take(self.protocols[r.entry].model, r.seed, f"run {n + 1} of {len(runs)}, {r.file}")
            for n, r in enumerate(runs)
        ]
        return HandsInTurn(
            takes,
            rig,
            f"the hand plays the {len(runs)} runs of campaign {self.model.name!r} in turn, one from each EN 1",
        )


def load_campaign(path: Path | str, rig: RigConfig) -> Campaign:
    """Load and check a campaign file and every protocol it names; InputErrors lists every problem."""
    doc = read_yaml_file(path)
    model = load_model(CampaignModel, doc)
    assert isinstance(model, CampaignModel)
    errors: list[str] = []
    protocols: list[LoadedProtocol] = []
    for i, entry in enumerate(model.protocols):
        loaded = _entry_protocol(doc, i, entry, rig, errors)
        if loaded is not None:
            protocols.append(loaded)
            errors += _limit_problems(doc, i, entry, loaded)
    if errors:
        raise InputErrors(errors)
    return Campaign(model, doc.source, doc.text, tuple(protocols))


def _at(doc: LoadedYaml, path: tuple, text: str) -> str:
    return f"{doc.source}:{doc.line_of(path)}: {dotted(path)}: {text}"


def _entry_protocol(
    doc: LoadedYaml, i: int, entry: CampaignEntry, rig: RigConfig, errors: list[str]
) -> LoadedProtocol | None:
    path = (
        (Path(doc.source).parent / entry.protocol) if not Path(entry.protocol).is_absolute() else Path(entry.protocol)
    )
    if not path.is_file():
        errors.append(
            _at(
                doc,
                ("protocols", i, "protocol"),
                f"{entry.protocol}: no such protocol file (paths are relative to the campaign file)",
            )
        )
        return None
    try:
        return load_protocol(path, rig)
    except InputErrors as exc:
        errors.append(
            _at(
                doc,
                ("protocols", i, "protocol"),
                f"{entry.protocol} is not a valid protocol "
                f"({len(exc.problems)} problem(s); the first: {exc.problems[0]})",
            )
        )
        return None


def _limit_problems(doc: LoadedYaml, i: int, entry: CampaignEntry, loaded: LoadedProtocol) -> list[str]:
    kind = loaded.kind
    return [
        _at(
            doc,
            ("protocols", i, "limits", name),
            f"{kind.name} has no result called {name!r}; it reports " + ", ".join(kind.limitable),
        )
        for name in entry.limits
        if name not in kind.limitable
    ]
