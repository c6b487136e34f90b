"""The five example protocols at their own 1 kHz over the serial path, against the direct simulation.

The test suite runs them at 200 Hz (tests/devices/serial/test_serial_examples.py), because
a tick 50 ms late trips the board's watchdog and CI machines are shared. This script runs
them as written, on this machine. For each example it starts `coactbench sim serve
--protocol` (the emulator, its own process, its hand playing the protocol), runs
`coactbench run --device serial` against it (another process), runs the same protocol on the
simulated rig directly, analyses both, and prints the key results side by side with the
tick lateness; for the MLS also the delay and fit of the serial run analysed at its nominal
tick times (without the board's clock, decision 0021). Nothing is asserted.

    python benchmarks/bench_serial_examples.py [--only step,mls]
"""

from __future__ import annotations

import argparse
import os
import subprocess
import sys
import tempfile
import time
from pathlib import Path

import numpy as np
from _emulator import emulator, run_direct

REPO = Path(__file__).resolve().parents[1]
COMPARED = {
    "step": ("delay_s", "overshoot_percent", "steady_state_error_percent", "peak_time_s"),
    "mls": ("dc_gain", "natural_frequency_hz", "damping_ratio", "delay_s", "fit_percent"),
    "free": ("back_driving_force_max_n", "back_driving_force_rms_n", "coulomb_friction_n"),
    "sweep": ("clearance_slope", "r_squared", "collision_amplitude_deg"),
    "wall": ("zero_penetration_force_n", "stiffness_resolution_bound_n_per_mm", "contact_link_deg"),
}


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--only", default=",".join(COMPARED), help="examples to run, comma-separated")
    args = parser.parse_args()

    from coactbench.analyze import analyze_run
    from coactbench.protocol import load_protocol
    from coactbench.rig import load_rig
    from coactbench.storage import read_run

    print(f"examples over serial at their own sample rate ({os.cpu_count()} cores, load {os.getloadavg()[0]:.2f})")
    with tempfile.TemporaryDirectory() as tmp:
        tmp = Path(tmp)
        for name in args.only.split(","):
            protocol = REPO / "protocols" / f"{name}.yaml"
            rig_path = tmp / f"{name}-rig.yaml"
            with emulator(rig_path, "--protocol", str(protocol)):
                out = tmp / f"{name}-serial.h5"
                t0 = time.perf_counter()
                proc = subprocess.run(
                    [
                        sys.executable,
                        "-m",
                        "coactbench.cli",
                        "run",
                        str(protocol),
                        "--rig",
                        str(rig_path),
                        "--device",
                        "serial",
                        "-o",
                        str(out),
                        "-q",
                    ],
                    capture_output=True,
                    text=True,
                )
                wall_s = time.perf_counter() - t0
            if proc.returncode != 0 or not out.exists():
                print(f"{name}: the serial run failed (exit {proc.returncode}): {proc.stderr.strip()}")
                continue
            serial = read_run(out, with_truth=False)
            rig = load_rig()  # the rig `sim serve` serves by default
            loaded = load_protocol(protocol, rig.config)
            direct_path = run_direct(rig, loaded, tmp / f"{name}-direct.h5")
            got = analyze_run(serial).results
            want = analyze_run(read_run(direct_path, with_truth=False)).results
            late_ms = serial.samples["tick_late"] * 1000
            print(
                f"\n{name} ({loaded.model.sample_hz:g} Hz, {serial.n} samples, {wall_s:.1f} s wall, status {serial.status}; "
                f"tick lateness p50 {np.percentile(late_ms, 50):.2f} / p99 {np.percentile(late_ms, 99):.2f} / "
                f"max {late_ms.max():.2f} ms; lost {serial.attrs.get('link_usm_lost')} USM replies, "
                f"{serial.attrs.get('link_force_sensor_lost')} force frames)"
            )
            print(f"  {'result':38} {'serial':>12} {'direct':>12} {'difference':>11}")
            for key in COMPARED[name]:
                a, b = got[key].value, want[key].value
                diff = f"{100 * (a - b) / b:+.1f} %" if b else ""
                print(f"  {key:38} {a:12.5g} {b:12.5g} {diff:>11}")
            if "usm_board_t" in serial.samples:
                # the same run analysed at its nominal tick times, as before the board's clock (0021)
                del serial.samples["usm_board_t"]
                nominal = analyze_run(serial).results
                for key in ("delay_s", "fit_percent") if name == "mls" else ():
                    a, b = nominal[key].value, want[key].value
                    print(f"  {key + ' (nominal ticks)':38} {a:12.5g} {b:12.5g} {100 * (a - b) / b:+10.1f} %")


if __name__ == "__main__":
    main()
