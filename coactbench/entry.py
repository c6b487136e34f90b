"""The `coactbench` console script: the program's modules imported inside a Ctrl-C guard, with BLAS
single-threaded.

A Ctrl-C pressed while the command line's modules load (typer, rich, the command's own: 0.1-0.3 s on a
busy machine) arrives as a KeyboardInterrupt before cli.main's handlers exist; the user reads one line,
"interrupted", and the exit code is 130, as for a Ctrl-C anywhere later.

BLAS is asked for one thread (pool.ONE_THREAD, where the user's environment does not set them), as the
pools' workers already are: the matrices are small (2x2 to 5x5 in the simulator, 600 000 x 5 at most in
an identification), and an idle OpenBLAS thread spins on the other core. Measured on 2 cores:
`analyze --jobs 1` of 20 runs 7.9-8.5 s against 8.5-8.7 s, `estimate_tf` on 600 000 samples 1.22-1.26 s
against 1.32-1.55 s, the results the same to the bit. numpy reads the variables when it loads, so they are
set before the program's modules are imported (pool imports only the standard library).
"""

from __future__ import annotations

import os
import sys


def main() -> int:
    try:
        from .pool import ONE_THREAD

        for name in ONE_THREAD:
            os.environ.setdefault(name, "1")
        from .cli import main as cli_main
    except KeyboardInterrupt:
        sys.stderr.write("interrupted\n")
        return 130
    return cli_main()
