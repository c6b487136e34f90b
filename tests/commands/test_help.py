"""Every command's `--help`: an example that names real options, help on every parameter, clean usage."""

from __future__ import annotations

import shlex

import pytest
import typer.main

from coactbench.cli import _register, app, main
from coactbench.commands._help import EXAMPLES


def _leaf_commands() -> dict[str, object]:
    _register(["--help"])  # every command module
    root = typer.main.get_command(app)
    leaves: dict[str, object] = {}

    def walk(command, path: list[str]) -> None:
        if hasattr(command, "list_commands"):
            for name in command.list_commands(None):
                walk(command.get_command(None, name), [*path, name])
        else:
            leaves[" ".join(path)] = command

    walk(root, [])
    return leaves


LEAVES = _leaf_commands()


def test_every_command_has_an_example_and_every_example_a_command():
    assert sorted(LEAVES) == sorted(EXAMPLES)


@pytest.mark.parametrize("path", sorted(LEAVES))
def test_help_shows_an_example_and_clean_usage(path, capsys):
    assert main([*path.split(), "--help"]) == 0
    out = capsys.readouterr().out
    assert "Example" in out and f"$ coactbench {path}" in out
    assert "<bool>" not in out and "<list[" not in out  # flags bare, lists by their metavar
    usage = next(line for line in out.splitlines() if "Usage:" in line)
    assert "{" not in usage.replace("{sim,serial}", "") and "[[" not in usage


@pytest.mark.parametrize("path", sorted(LEAVES))
def test_every_parameter_has_help_and_every_example_uses_real_options(path):
    command = LEAVES[path]
    assert [p.name for p in command.params if not getattr(p, "help", None)] == []
    options = {opt for p in command.params for opt in (*p.opts, *p.secondary_opts) if opt.startswith("-")}
    for example in EXAMPLES[path]:
        words = shlex.split(example)
        assert words[: 1 + len(path.split())] == ["coactbench", *path.split()]
        used = {w.split("=")[0] for w in words if w.startswith("-")}
        assert used <= options, f"{example!r} uses {sorted(used - options)}"


def test_device_lists_its_choices_and_refuses_others(capsys):
    assert main(["run", "--help"]) == 0
    assert "--device" in (out := capsys.readouterr().out) and "{sim,serial}" in out
    assert main(["run", "protocols/step.yaml", "--device", "usb"]) == 2
    said = " ".join(capsys.readouterr().err.replace("│", " ").split())  # typer's usage box, unwrapped
    assert "'usb' is not one of 'sim', 'serial'" in said


@pytest.mark.parametrize(("shell", "hook"), [("bash", "complete "), ("zsh", "compdef ")])
def test_completion_is_on(capsys, monkeypatch, shell, hook):
    # with shellingham installed, --show-completion is a flag and the shell is the one found among this
    # process's ancestors: under a test runner that may be none (typer: "Shell ... not supported"), so the
    # shell is the test's to name
    import typer.completion

    monkeypatch.setattr(typer.completion, "_get_shell_name", lambda: shell)
    code = main(["--show-completion"])
    captured = capsys.readouterr()
    assert code == 0, captured.err
    script = captured.out
    assert "_coactbench_completion" in script and hook in script
