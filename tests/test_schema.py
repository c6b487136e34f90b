"""The JSON Schemas (`protocol schema`): current in schemas/, named by every example file, and as strict
as the pydantic models on everything a schema can say."""

from __future__ import annotations

import json
from pathlib import Path

import jsonschema
import pytest
import yaml

from coactbench import kinds
from coactbench.cli import main
from coactbench.errors import InputErrors
from coactbench.protocol import _validate
from coactbench.schema import FILES, schema_for
from coactbench.yamlio import read_yaml_file

ROOT = Path(__file__).resolve().parents[1]
SCHEMAS = ROOT / "schemas"
SHIPPED = {
    "protocol": sorted((ROOT / "protocols").glob("*.yaml"))
    + sorted((ROOT / "coactbench" / "protocols").glob("*.yaml")),
    "rig": sorted((ROOT / "coactbench" / "rigs").glob("*.yaml")),
    "campaign": sorted((ROOT / "calibrations").glob("*.yaml")),
}
BAD = ROOT / "tests" / "data" / "bad_protocols"
# the fixtures whose problem relates two values (or items): the models' validators catch them, a
# JSON Schema cannot say them, and `protocol validate` is what reports them
CROSS_FIELD = {
    "limit_min_above_max.yaml",  # min > max
    "mls_model_zeros.yaml",  # as many zeros as poles
    "sample_not_multiple.yaml",  # sample_hz a whole multiple of command_hz
    "step_zero_amplitude.yaml",  # every amplitude zero
    "sweep_stop_below_start.yaml",  # stop < start
    "wall_side_sign.yaml",  # wall_deg's sign against side
}


def _validator(file_kind: str) -> jsonschema.Draft202012Validator:
    schema = json.loads((SCHEMAS / FILES[file_kind]).read_text(encoding="utf-8"))
    jsonschema.Draft202012Validator.check_schema(schema)
    return jsonschema.Draft202012Validator(schema)


@pytest.mark.parametrize("file_kind", sorted(FILES))
def test_the_schema_files_are_current(file_kind):
    """schemas/ is what `protocol schema` prints now (regenerate with it when a model changes)."""
    current = schema_for(None if file_kind == "protocol" else file_kind)
    assert json.loads((SCHEMAS / FILES[file_kind]).read_text(encoding="utf-8")) == current


@pytest.mark.parametrize("file_kind", sorted(SHIPPED))
def test_every_shipped_file_validates_and_names_its_schema(file_kind):
    validator = _validator(file_kind)
    assert SHIPPED[file_kind]
    for path in SHIPPED[file_kind]:
        text = path.read_text(encoding="utf-8")
        errors = [e.message for e in validator.iter_errors(yaml.safe_load(text))]
        assert errors == [], f"{path.name}: {errors}"
        first = text.splitlines()[0]
        assert first.startswith("# yaml-language-server: $schema="), path
        if path.parent.name != "protocols" or path.parent.parent == ROOT:  # the package's copies are templates
            assert (path.parent / first.split("=", 1)[1]).resolve() == (SCHEMAS / FILES[file_kind]).resolve()


def test_the_schema_refuses_what_the_models_refuse_and_takes_what_they_take():
    """Each malformed fixture the models refuse is refused by the schema too, save the cross-field rules;
    a fixture the models take (its problem is physics against the rig) the schema takes."""
    validator = _validator("protocol")
    compared = 0
    for path in sorted(BAD.glob("*.yaml")):
        try:
            doc = read_yaml_file(path)
        except InputErrors:
            continue  # not YAML a schema could see (syntax, duplicate keys, an empty file)
        if not isinstance(doc.data, dict):
            continue
        try:
            _validate(doc)
            models_refuse = False
        except InputErrors:
            models_refuse = True
        schema_refuses = any(True for _ in validator.iter_errors(doc.data))
        expected = models_refuse and path.name not in CROSS_FIELD
        assert schema_refuses == expected, path.name
        compared += 1
    assert compared >= 30


def test_a_kind_schema_takes_only_that_kind():
    step = schema_for("step")
    assert step["properties"]["kind"]["const"] == "step"
    validator = jsonschema.Draft202012Validator(step)
    wall = yaml.safe_load((ROOT / "protocols" / "wall.yaml").read_text(encoding="utf-8"))
    assert any(True for _ in validator.iter_errors(wall))
    assert {s["$ref"].rsplit("/", 1)[1] for s in schema_for(None)["oneOf"]} == {
        k.model.__name__ for k in kinds.all_kinds().values()
    }


def test_the_command_prints_json_and_refuses_an_unknown_name(capsys):
    assert main(["protocol", "schema", "rig"]) == 0
    assert json.loads(capsys.readouterr().out)["title"] == "coactbench rig"
    assert main(["protocol", "schema", "wal"]) == 2
    assert "KIND: unknown kind 'wal'" in capsys.readouterr().err
