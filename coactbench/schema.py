"""JSON Schemas of the files a user writes: protocols (all kinds, or one), rigs and campaigns.

They are made from the same pydantic models that validate the files, so an editor's YAML
support (yaml-language-server, for one) flags the same unknown keys, types and ranges while
the file is typed. What a schema cannot say — rules across fields (a limit's min below its
max, sample_hz a whole multiple of command_hz) and the physics against a rig — only
`coactbench protocol validate` checks. The repository's `schemas/` holds them as files,
which the example files name in their modeline (a test keeps both current).
"""

from __future__ import annotations

from typing import Any

from pydantic import TypeAdapter

from . import kinds

DIALECT = "https://json-schema.org/draft/2020-12/schema"

# the file each schema is kept in under schemas/, and the modeline that points an editor at it
FILES = {"protocol": "protocol.schema.json", "rig": "rig.schema.json", "campaign": "campaign.schema.json"}


def _titled(schema: dict[str, Any], title: str, description: str) -> dict[str, Any]:
    return {"$schema": DIALECT, **schema, "title": title, "description": description}


def protocol_schema(kind: str | None = None) -> dict[str, Any]:
    """A protocol file's schema: any registered kind (told apart by `kind`), or only `kind`'s."""
    if kind is None:
        return _titled(
            TypeAdapter(kinds.protocol_union()).json_schema(),
            "coactbench protocol",
            "A coactbench protocol file, of any kind: " + ", ".join(kinds.names()) + ".",
        )
    registered = kinds.get(kind)
    if registered is None:
        from .errors import InputError

        raise InputError(f"KIND: {kinds.unknown(kind)}; rig and campaign give those files' schemas")
    return _titled(
        registered.model.model_json_schema(), f"coactbench {kind} protocol", f"A coactbench protocol of kind {kind}."
    )


def rig_schema() -> dict[str, Any]:
    from .rig import RigConfig

    return _titled(RigConfig.model_json_schema(), "coactbench rig", "A coactbench rig file.")


def campaign_schema() -> dict[str, Any]:
    from .calibration.campaign import CampaignModel

    return _titled(CampaignModel.model_json_schema(), "coactbench campaign", "A coactbench calibration campaign.")


def schema_for(name: str | None) -> dict[str, Any]:
    """`protocol schema [NAME]`: every kind's protocols (None), one kind's, the rig's or the campaign's."""
    if name == "rig":
        return rig_schema()
    if name == "campaign":
        return campaign_schema()
    return protocol_schema(name)


MODELINE = "# yaml-language-server: $schema="


def modeline(file_kind: str, schemas_dir: str = "") -> str:
    """The first line that tells yaml-language-server which schema a file follows (in schemas_dir, or beside it)."""
    return MODELINE + (f"{schemas_dir}/" if schemas_dir else "") + FILES[file_kind]
