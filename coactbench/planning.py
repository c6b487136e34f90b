"""A protocol's plan before it runs (`protocol show`, `run --dry-run`) and a kind's template (`protocol new`).

The plan is plain JSON-able data: timing, the kind's parameters and derived figures, the
schedule's segments (the same ticks the runner plays), limits, and the safety limits the
supervisor will enforce.
"""

from __future__ import annotations

from typing import Any

import yaml

from . import kinds
from .errors import InputError
from .kinds.base import SAFETY_KEYS, CommonProtocol, ControllerConfig
from .protocol import LoadedProtocol
from .rig import Rig, RigConfig, load_rig
from .runner import EffectiveSafety

# keys every kind has; the plan lists the rest as the kind's parameters
COMMON_KEYS = frozenset(CommonProtocol.model_fields)


def plan(loaded: LoadedProtocol, rig: Rig) -> dict[str, Any]:
    """The plan of a validated protocol on a rig."""
    m = loaded.model
    dumped = m.model_dump(mode="json")
    schedule = loaded.schedule
    effective = EffectiveSafety.of(rig, m)
    return {
        "file": loaded.source,
        "sha256": loaded.sha256,
        "rig": rig.config.rig_id,
        "kind": m.kind,
        "name": m.name,
        "description": m.description,
        "duration_s": schedule.duration_s,
        "samples": schedule.n_ticks,
        "command_hz": m.command_hz,
        "sample_hz": m.sample_hz,
        "samples_per_command": m.samples_per_command,
        "settle_s": m.settle_s,
        "parameters": {k: v for k, v in dumped.items() if k not in COMMON_KEYS},
        "derived": loaded.kind.plan(m, rig.config),
        "segments": [
            {
                "start_s": schedule.seconds(s.start_tick),
                "end_s": schedule.seconds(s.end_tick),
                "start_tick": s.start_tick,
                "end_tick": s.end_tick,
                "what": s.what,
            }
            for s in schedule.segments
        ],
        "operator": dumped["operator"],
        "controller": dumped["controller"],
        "limits": dumped["limits"],
        "safety": {
            key: {
                "rig": getattr(rig.config.safety, key),
                "protocol": getattr(m.safety, key),
                "effective": getattr(effective, key),
            }
            for key in SAFETY_KEYS
        },
        "warnings": list(loaded.warnings) + real_rig_warnings(loaded, rig),
    }


def real_rig_warnings(loaded: LoadedProtocol, rig: Rig) -> list[str]:
    """What a rig file with serial ports (a real rig) says about the protocol before it is wired:
    whether its links carry the sample rate, with the numbers."""
    from .devices.serial import has_ports
    from .protocol import serial_link_problem

    if not has_ports(rig.config):
        return []
    problem = serial_link_problem(loaded, rig.config)
    return [problem] if problem else []


def template_text(kind_name: str) -> str:
    """The commented template of a kind: its example protocol plus the optional common keys it leaves out."""
    kind = kinds.get(kind_name)
    if kind is None:
        raise InputError(kinds.unknown(kind_name))
    text = kind.template_text()
    from .schema import FILES, MODELINE, modeline

    if text.startswith(MODELINE):
        # the example's schema path is the repository's; a new file's schema lies beside it
        text = (
            f"# For an editor's YAML support: coactbench protocol schema > {FILES['protocol']}\n"
            + modeline("protocol")
            + "\n"
            + text.split("\n", 1)[1]
        )
    present = set(yaml.safe_load(text))
    return text.rstrip("\n") + "\n" + _optional_keys_block(load_rig().config, present)


def _optional_keys_block(rig: RigConfig, present: set[str]) -> str:
    """The optional keys the example does not set, commented, with their defaults."""
    settle = CommonProtocol.model_fields["settle_s"].default
    ctrl = ControllerConfig()
    s = rig.safety
    blocks = {
        "settle_s": [f"# settle_s: {settle:g}                 # s at rest before the first motion"],
        "controller": [
            "# controller:",
            f"#   compensation: {ctrl.compensation}           # none | integral",
            f"#   integral_gain_per_s: {ctrl.integral_gain_per_s:g}",
        ],
        "safety": [
            f"# safety:                       # may only tighten the rig's limits ({rig.rig_id}'s shown)",
            *(f"#   {key}: {getattr(s, key):g}" for key in SAFETY_KEYS),
        ],
    }
    lines = [line for key, block in blocks.items() if key not in present for line in block]
    return "\n# Optional keys of every kind, with their defaults; uncomment to change.\n" + "\n".join(lines) + "\n"
