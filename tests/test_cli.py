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


def test_a_command_imports_only_its_own_module_and_version_none():
    """Start-up pays only for what the command line needs (a fresh interpreter, as the console script)."""
    import subprocess
    import sys

    probe = (
        "import sys; from coactbench.cli import main; code = main(sys.argv[1:]); "
        "mods = sorted(m for m in sys.modules if m.startswith('coactbench.commands.')); "
        "print(code, 'numpy' in sys.modules, ' '.join(mods))"
    )

    def loaded(*args: str) -> tuple[str, str, set[str]]:
        out = subprocess.run([sys.executable, "-c", probe, *args], capture_output=True, text=True, check=True)
        code, numpy, *mods = out.stdout.strip().splitlines()[-1].split(" ")
        return code, numpy, set(mods)

    code, numpy, mods = loaded("--version")
    assert (code, numpy, mods) == ("0", "False", set())
    code, _, mods = loaded("recover", "--help")
    assert code == "0" and mods == {"coactbench.commands.recover", "coactbench.commands._help"}
    code, _, mods = loaded("--help")  # the root's help lists every command
    assert code == "0" and "coactbench.commands.run" in mods and "coactbench.commands.compare" in mods


def test_a_ctrl_c_while_an_interrupted_run_is_reported_keeps_its_exit_code(monkeypatch, capsys):
    """An impatient user's second Ctrl-C can land after the run stopped cleanly, while its error is printed:
    the exit code stays the interruption's (130), with no traceback."""
    from coactbench import cli
    from coactbench.errors import Interrupted

    def interrupted(*args, **kwargs):
        raise Interrupted("interrupted by the user (Ctrl-C); run saved to x.h5 (status aborted)")

    def pressed_again(*args, **kwargs):
        raise KeyboardInterrupt

    monkeypatch.setattr(type(cli.app), "__call__", interrupted)  # the command itself ends interrupted
    monkeypatch.setattr(cli.err_console, "print", pressed_again)
    assert main(["run", "step.yaml"]) == 130


def test_a_ctrl_c_before_a_run_takes_it_over_is_one_line(monkeypatch, capsys):
    """Typer answers a KeyboardInterrupt inside a command with a silent exit 130: while `run` loads its rig,
    before the run's own handler is installed, the user still reads that it was interrupted."""
    from coactbench.commands import run as run_command

    def pressed(*args, **kwargs):
        raise KeyboardInterrupt

    main(["run", "--help"])  # registered, so that its module is the one patched
    capsys.readouterr()
    monkeypatch.setattr(run_command, "load_rig", pressed)
    assert main(["run", "protocols/step.yaml"]) == 130
    assert capsys.readouterr().err.strip() == "interrupted"


def test_a_ctrl_c_at_a_sweeps_start_is_one_line_from_every_process(tmp_path):
    """A terminal's Ctrl-C goes to the whole process group: the command and the pool's fork server, which
    is importing its preload while the command imports its own. Sent as soon as the server exists,
    wherever either stands then (the command may still be starting it, its SIGINT ignored): the
    command's one line, exit 130, and no traceback from anyone."""
    import sys
    from pathlib import Path

    from tests._process import interrupt_as_the_fork_server_appears

    example = Path(__file__).resolve().parents[1] / "protocols" / "z_width.yaml"
    cmd = [sys.executable, "-m", "coactbench.cli", "run", str(example), "-q", "-o", str(tmp_path / "zw")]
    code, err = interrupt_as_the_fork_server_appears(cmd)
    assert code == 130, err
    assert "Traceback" not in err and "KeyboardInterrupt" not in err, err
    assert err.strip() == "interrupted" or err.startswith("error: sweep stopped: interrupted by the user"), err
