"""The `coactbench` entry point: version, help, exit codes."""

from __future__ import annotations

from importlib.metadata import version

from coactbench.cli import main


def test_version_is_the_installed_distributions(capsys):
    assert main(["--version"]) == 0
    assert capsys.readouterr().out == f"coactbench {version('coactbench')}\n"


def test_no_command_shows_the_commands(capsys):
    assert main([]) == 2  # no command is a usage error, with the list of commands
    out = capsys.readouterr()
    text = out.out + out.err
    for command in ("run", "show", "analyze", "report", "import", "protocol", "model", "sim", "rig"):
        assert f" {command} " in text


def test_an_unknown_command_is_a_usage_error(capsys):
    assert main(["frobnicate"]) == 2
    assert "frobnicate" in capsys.readouterr().err
