"""The `coactbench` console script: the program's modules imported inside a Ctrl-C guard.

A Ctrl-C pressed while the command line's modules load (typer, rich, the command's own: 0.1-0.3 s on a
busy machine) arrives as a KeyboardInterrupt before cli.main's handlers exist; the user reads one line,
"interrupted", and the exit code is 130, as for a Ctrl-C anywhere later.
"""

from __future__ import annotations

import sys


def main() -> int:
    try:
        from .cli import main as cli_main
    except KeyboardInterrupt:
        sys.stderr.write("interrupted\n")
        return 130
    return cli_main()
