"""Start-up: `coactbench --version`, one command's `--help` and `run protocols/step.yaml`, beside
`python -c pass` (issue 14).

Each figure is the median of 7 fresh processes. Goals on this machine: `--version` under 0.15 s,
`run protocols/step.yaml` end to end under 0.6 s (with its summary; `-q` prints only the path).
Also printed: the modules a simulated run imports that it should not (scipy, matplotlib, control).
"""

from __future__ import annotations

import itertools
import shutil
import statistics
import subprocess
import sys
import tempfile
import time
from pathlib import Path

STEP = Path(__file__).resolve().parents[1] / "protocols" / "step.yaml"


def median_s(cmd, n: int = 7) -> float:
    """cmd: the argument list, or a function giving a fresh one per process (a run needs a new file)."""
    times = []
    for _ in range(n):
        args = cmd() if callable(cmd) else cmd
        t0 = time.perf_counter()
        subprocess.run(args, capture_output=True, check=True)
        times.append(time.perf_counter() - t0)
    return statistics.median(times)


def main() -> None:
    exe = shutil.which("coactbench") or "coactbench"
    rows = [
        ("python -c pass", [sys.executable, "-c", "pass"]),
        ("coactbench --version", [exe, "--version"]),
        ("coactbench recover --help", [exe, "recover", "--help"]),
        ("coactbench --help (every command)", [exe, "--help"]),
    ]
    with tempfile.TemporaryDirectory() as tmp:
        out = Path(tmp)
        count = itertools.count()

        def run_step(*extra: str) -> list[str]:
            return [exe, "run", str(STEP), "-o", str(out / f"step-{next(count)}.h5"), *extra]

        rows += [
            ("coactbench run protocols/step.yaml", run_step),
            ("coactbench run protocols/step.yaml -q", lambda: run_step("-q")),
        ]
        for label, cmd in rows:
            print(f"{label:40s} {median_s(cmd) * 1000:7.0f} ms")
        probe = (
            "import sys; from coactbench.cli import main\n"
            "try: main()\nexcept SystemExit: pass\n"
            "print(' '.join(sorted({m.split('.')[0] for m in sys.modules} & {'scipy', 'matplotlib', 'control'})))"
        )
        argv = ["coactbench", "run", str(STEP), "-q", "-o", str(out / "probe.h5")]
        heavy = subprocess.run(
            [sys.executable, "-c", f"import sys; sys.argv = {argv!r}\n{probe}"], capture_output=True, text=True
        ).stdout.split()
        print(f"{'heavy modules a simulated run imports':40s} {' '.join(heavy[1:]) if len(heavy) > 1 else 'none'}")


if __name__ == "__main__":
    main()
