"""The console script: a Ctrl-C while the program's modules load is one line and exit 130."""

from __future__ import annotations

import subprocess
import sys
from importlib.metadata import entry_points

# A real SIGINT, sent to the process by itself as typer is about to be imported (the first of the command
# line's modules): Python's own handler turns it into a KeyboardInterrupt inside that import, as a Ctrl-C
# pressed at that moment does.
CTRL_C_DURING_IMPORT = """
import os, signal, sys

class CtrlC:
    def find_spec(self, name, path=None, target=None):
        if name == "typer":
            os.kill(os.getpid(), signal.SIGINT)
        return None

sys.meta_path.insert(0, CtrlC())
from coactbench.entry import main
sys.exit(main())
"""


def test_the_console_script_is_the_guarded_entry():
    (script,) = entry_points(group="console_scripts", name="coactbench")
    assert script.value == "coactbench.entry:main"


def test_a_ctrl_c_while_the_modules_load_is_one_line_and_exit_130():
    proc = subprocess.run(
        [sys.executable, "-c", CTRL_C_DURING_IMPORT, "run", "protocols/step.yaml"],
        capture_output=True,
        text=True,
        timeout=60,
    )
    assert (proc.returncode, proc.stderr) == (130, "interrupted\n")


def test_without_a_ctrl_c_the_entry_runs_the_command():
    proc = subprocess.run(
        [sys.executable, "-c", "import sys; from coactbench.entry import main; sys.exit(main())", "--version"],
        capture_output=True,
        text=True,
        timeout=60,
    )
    assert proc.returncode == 0 and proc.stdout.startswith("coactbench "), proc
