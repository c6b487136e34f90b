"""The import-linter contracts list every module they should: a new module cannot slip past the layers."""

from __future__ import annotations

import pkgutil
import tomllib
from pathlib import Path

import coactbench
from coactbench.commands import MODULES

REPO = Path(__file__).resolve().parents[1]


def _contracts() -> dict[str, dict]:
    config = tomllib.loads((REPO / "pyproject.toml").read_text(encoding="utf-8"))
    return {c["name"]: c for c in config["tool"]["importlinter"]["contracts"]}


def test_every_library_module_is_held_to_the_layers():
    above = {"coactbench.entry", "coactbench.cli", "coactbench.commands"}  # the program, above the library
    top = {f"coactbench.{m.name}" for m in pkgutil.iter_modules(coactbench.__path__)} - above - {"coactbench.__main__"}
    contracts = _contracts()
    assert set(contracts["the library does not import commands or cli"]["source_modules"]) == top
    analysis = set(contracts["analysis imports no project module but lti"]["forbidden_modules"])
    assert analysis == (top | above) - {"coactbench.analysis", "coactbench.lti"}
    lti = set(contracts["lti imports no project module"]["forbidden_modules"])
    assert lti == (top | above) - {"coactbench.lti"}


def test_every_command_is_independent_of_the_others():
    modules = _contracts()["commands do not import one another (the shared commands._render is not a command)"]
    assert set(modules["modules"]) == {f"coactbench.commands.{m}" for m in MODULES}
