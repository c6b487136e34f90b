"""The MLS delay over the serial path, uncorrected and on the USM board's clock, against the direct simulation.

For each rig (the linear built-in rig, whose simulated plant's delay is exactly the truth, and
the built-in paper rig with its nonlinear rotor) this runs protocols/mls.yaml as written
(1 kHz) `--repeats` times over the emulator (`coactbench sim serve --rig R --protocol`, its
own process, as a board would be; `coactbench run --device serial`, another process) and
once on the simulated rig directly, with the same seed. Each serial run is analysed twice:
at the nominal tick times (the analysis before decision 0021: the file's `usm_board_t`
channel left out) and on the board's clock (the analysis as it is). Prints the delay, the
fit and the tick lateness of each, beside the direct run's and the simulator's plant delay.
Nothing is asserted.

    python benchmarks/bench_serial_mls_delay.py [--repeats 3] [--rigs paper-usm-linear,paper-usm]
"""

from __future__ import annotations

import argparse
import os
import subprocess
import sys
import tempfile
from pathlib import Path

import numpy as np
from _emulator import emulator, run_direct

REPO = Path(__file__).resolve().parents[1]
PROTOCOL = REPO / "protocols" / "mls.yaml"


def _serial_run(rig_name: str, out: Path, tmp: Path) -> subprocess.CompletedProcess:
    rig_path = tmp / f"{out.stem}-rig.yaml"
    with emulator(rig_path, "--rig", rig_name, "--protocol", str(PROTOCOL)):
        return subprocess.run(
            [sys.executable, "-m", "coactbench.cli", "run", str(PROTOCOL), "--rig", str(rig_path)]
            + ["--device", "serial", "-o", str(out), "-q"],
            capture_output=True,
            text=True,
        )


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--repeats", type=int, default=3, help="serial runs per rig")
    parser.add_argument("--rigs", default="paper-usm-linear,paper-usm", help="built-in rigs, comma-separated")
    args = parser.parse_args()

    from coactbench.analyze import analyze_run
    from coactbench.protocol import load_protocol
    from coactbench.rig import load_rig
    from coactbench.storage import read_run

    def delay_and_fit(run) -> tuple[float, float]:
        results = analyze_run(run).results
        return results["delay_s"].value * 1e3, results["fit_percent"].value

    print(
        f"MLS delay over serial ({os.cpu_count()} cores, load {os.getloadavg()[0]:.2f}); {PROTOCOL.name} at 1 kHz, "
        f"{args.repeats} serial runs a rig"
    )
    with tempfile.TemporaryDirectory() as tmp_name:
        tmp = Path(tmp_name)
        for rig_name in args.rigs.split(","):
            rig = load_rig(rig_name)
            loaded = load_protocol(PROTOCOL, rig.config)
            direct_path = run_direct(rig, loaded, tmp / f"{rig_name}-direct.h5")
            direct_ms, direct_fit = delay_and_fit(read_run(direct_path, with_truth=False))
            plant_ms = rig.config.sim.plant.delay_s * 1e3
            print(
                f"\n{rig_name}: the simulated plant's delay {plant_ms:.3f} ms; direct simulation {direct_ms:.3f} ms "
                f"(fit {direct_fit:.2f} %)"
            )
            print(
                f"  {'run':>4}  {'late p50/p99/max ms':>21}  {'uncorrected ms':>14}  {'- direct':>8}  {'fit %':>6}  "
                f"{'board clock ms':>14}  {'- direct':>8}  {'fit %':>6}"
            )
            errors: dict[str, list[float]] = {"uncorrected": [], "corrected": []}
            for i in range(args.repeats):
                out = tmp / f"{rig_name}-serial-{i}.h5"
                proc = _serial_run(rig_name, out, tmp)
                if proc.returncode != 0 or not out.exists():
                    print(f"  {i + 1:4d}  the serial run failed (exit {proc.returncode}): {proc.stderr.strip()[-300:]}")
                    continue
                run = read_run(out, with_truth=False)
                corrected_ms, corrected_fit = delay_and_fit(run)
                del run.samples["usm_board_t"]  # the analysis at the nominal ticks, as before the board's clock
                nominal_ms, nominal_fit = delay_and_fit(run)
                late = run.samples["tick_late"] * 1e3
                errors["uncorrected"].append(nominal_ms - direct_ms)
                errors["corrected"].append(corrected_ms - direct_ms)
                print(
                    f"  {i + 1:4d}  {np.percentile(late, 50):5.2f}/{np.percentile(late, 99):5.2f}/{late.max():6.2f}      "
                    f"{nominal_ms:14.3f}  {nominal_ms - direct_ms:+8.3f}  {nominal_fit:6.2f}  "
                    f"{corrected_ms:14.3f}  {corrected_ms - direct_ms:+8.3f}  {corrected_fit:6.2f}"
                )
            for what, values in errors.items():
                if values:
                    print(
                        f"  {what}: serial - direct {np.mean(values):+.3f} ms on average, "
                        f"{min(values):+.3f} to {max(values):+.3f} ms"
                    )


if __name__ == "__main__":
    main()
