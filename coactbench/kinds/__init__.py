"""The kinds registry: every experiment kind, by name, and what is built from all of them.

The built-in kinds are the modules named in BUILTIN; `register` adds one more (a lab's own
kind, or a test's). The protocol schema's discriminated union, `protocol new`, the analysis
dispatch, the import table, the report's figures and the `--kind` help are all made from
what is registered, so adding a kind is a new module and one line here.
"""

from __future__ import annotations

import importlib
from collections.abc import Sequence
from dataclasses import dataclass
from typing import Annotated, Any, Union

from pydantic import Field

from .base import Kind

BUILTIN = ("step", "mls", "free_space", "clearance_sweep", "virtual_wall", "multisine", "z_width")

_registry: dict[str, Kind] = {}
_union_cache: dict[tuple[str, ...], Any] = {}


def register(kind: Kind) -> Kind:
    """Add a kind (replacing one of the same name); returns it."""
    _registry[kind.name] = kind
    _union_cache.clear()
    return kind


def unregister(name: str) -> None:
    """Remove a registered kind that is not built in (tests register and remove their own)."""
    if name in BUILTIN:
        raise ValueError(f"{name} is a built-in kind")
    _registry.pop(name, None)
    _union_cache.clear()


def _load_builtins() -> None:
    for module in BUILTIN:
        if module not in _registry:
            importlib.import_module(f"{__name__}.{module}")


def all_kinds() -> dict[str, Kind]:
    """Every registered kind by name, the built-in ones first."""
    _load_builtins()
    ordered = {name: _registry[name] for name in BUILTIN if name in _registry}
    return {**ordered, **{name: kind for name, kind in _registry.items() if name not in ordered}}


def names() -> tuple[str, ...]:
    return tuple(all_kinds())


def get(name: str) -> Kind | None:
    return all_kinds().get(name)


def unknown(name: object) -> str:
    """What to say of a kind name that is not registered: the near miss if there is one, and the kinds."""
    from ..yamlio import did_you_mean

    known = names()
    near = did_you_mean(str(name), known)
    listed = ", ".join(known)
    return (
        f"unknown kind {name!r}{near} (expected one of {listed})"
        if near
        else f"unknown kind {name!r}; expected one of {listed}"
    )


def kind_of(model: Any) -> Kind:
    """The kind of a validated protocol model."""
    kind = get(model.kind)
    if kind is None:
        raise KeyError(f"no kind {model.kind!r} is registered")
    return kind


def protocol_union() -> Any:
    """The pydantic type of a protocol: the registered kinds' models, told apart by `kind`."""
    kinds = all_kinds()
    key = tuple(kinds)
    if key not in _union_cache:
        models = tuple(k.model for k in kinds.values())
        _union_cache[key] = Annotated[Union[models], Field(discriminator="kind")]  # noqa: UP007
    return _union_cache[key]


def make_hand(model: Any, rig: Any, seed: int) -> Any:
    """The simulated operator's hand for a protocol on a rig (a fresh one each call)."""
    return kind_of(model).hand(model, rig, seed)


@dataclass(frozen=True)
class Take:
    """One take of the emulator's operator (an EN 1 starts it): a protocol's hand, with the seed its run gives it."""

    model: Any
    seed: int
    label: str | None = None  # what the take plays, named in the emulator's log (a sweep's point, a campaign's run)


class HandsInTurn:
    """The emulator's operator, take after take: the takes' hands in their order, then the first again.

    `of(model)` plays a protocol's hand at every take, or a sweep's (Kind.points) its points' hands in turn, as
    a sweep over serial runs them one after the other, each with its own EN 1 (a point's seed: seed + index);
    a calibration campaign gives its planned runs' (calibration.campaign.Campaign.hands)."""

    def __init__(self, takes: Sequence[Take], rig: Any, what: str):
        if not takes:
            raise ValueError("an operator needs at least one take")
        self.takes, self.rig, self.what = list(takes), rig, what
        self.taken = 0
        self.playing: str | None = None  # what the latest take plays (its label)

    @classmethod
    def of(cls, model: Any, rig: Any, seed: int) -> HandsInTurn:
        points = kind_of(model).points(model)
        if not points:
            return cls([Take(model, seed)], rig, f"the hand plays {model.name!r} from each EN 1")
        takes = [Take(p.model, seed + p.index, f"point {p.index + 1} of {len(points)}, {p.label}") for p in points]
        return cls(takes, rig, f"the hand plays the {len(points)} points of {model.name!r} in turn, one from each EN 1")

    def __call__(self) -> Any:
        take = self.takes[self.taken % len(self.takes)]
        self.taken += 1
        self.playing = take.label
        return make_hand(take.model, self.rig, take.seed)

    def describe(self) -> str:
        """What the hand plays, for `sim serve`'s banner."""
        return self.what


def paper_values() -> dict[tuple[str, str], Any]:
    """Every result's value in the paper, keyed by (kind, result name)."""
    return {
        (kind.name, spec.name): spec.paper
        for kind in all_kinds().values()
        for spec in kind.results
        if spec.paper is not None
    }
