"""The console script: a Ctrl-C while the program's modules load is one line and exit 130."""

from __future__ import annotations

import os
import subprocess
import sys
from importlib.metadata import entry_points

from coactbench.pool import ONE_THREAD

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


BLAS_THREADS = "import os, sys; from coactbench.entry import main; main(); print(sys.argv[1:], [os.environ.get(n) for n in ('OPENBLAS_NUM_THREADS', 'OMP_NUM_THREADS', 'MKL_NUM_THREADS')])"


def test_the_program_asks_blas_for_one_thread_unless_told_otherwise():
    env = {k: v for k, v in os.environ.items() if k not in ONE_THREAD}
    proc = subprocess.run([sys.executable, "-c", BLAS_THREADS, "--version"], capture_output=True, text=True, env=env)
    assert proc.stdout.splitlines()[-1] == "['--version'] ['1', '1', '1']", proc
    env["OPENBLAS_NUM_THREADS"] = "4"  # the user's own choice stands
    proc = subprocess.run([sys.executable, "-c", BLAS_THREADS, "--version"], capture_output=True, text=True, env=env)
    assert proc.stdout.splitlines()[-1] == "['--version'] ['4', '1', '1']", proc
