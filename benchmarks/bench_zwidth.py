"""Z-width sweeps: the pool's speed-up, and the measured map against the model's (decision 0013).

Speed: a 24-point grid (6 K x 2 B x 2 grips) on the built-in rig, --workers 1 and --workers 2 in
turn, four times (the best of each, and the median of the pairs: the machine may be busy); the goal
(issue 15) is a ratio >= 1.6 on 2 cores, printed beside what two processes of plain arithmetic gain
on the same machine. Agreement: the example protocol's grid (18 K x 2 B x 2 grips) on the built-in rig, the
linear rig and the linear rig with twice the USM's delay: per grip and B, the measured boundary
(the geometric mean of the bracketing grid points) against the predicted K_min, and the onset
frequency of the unstable points against the model's limit cycle and the poles' frequency.
Printed, never asserted. Usage: python benchmarks/bench_zwidth.py [--speed-only | --agreement-only]
"""

from __future__ import annotations

import argparse
import tempfile
import time
from pathlib import Path

from _machine import machine_ceiling

from coactbench.protocol import load_protocol
from coactbench.rig import load_rig, rig_from_text
from coactbench.sweep import run_sweep

EXAMPLE = Path(__file__).resolve().parents[1] / "protocols" / "z_width.yaml"
GRID_24 = "stiffness_n_per_mm: [0.5, 0.8, 1.2, 2.0, 3.0, 4.5]  # K at the tip"


def speed(pairs: int = 4) -> None:
    """`coactbench run` of the 24-point grid, each a fresh process as a user's: what a worker count costs
    end to end (interpreter, imports, the pool's start, the points, the prediction, the summary).
    --workers 1 and 2 alternate, `pairs` times: the host is shared, and a slow spell then falls on both."""
    import shutil
    import statistics
    import subprocess

    print(f"this machine's ceiling (pure arithmetic, 2 processes against 1): {machine_ceiling(20_000_000, 4):.2f}x")
    exe = shutil.which("coactbench") or "coactbench"
    times: dict[int, list[float]] = {1: [], 2: []}
    with tempfile.TemporaryDirectory() as tmp:
        protocol = Path(tmp) / "z_width_24.yaml"
        text = EXAMPLE.read_text(encoding="utf-8")
        line = next(x for x in text.splitlines() if x.startswith("stiffness_n_per_mm:"))
        protocol.write_text(text.replace(line, GRID_24), encoding="utf-8")
        for attempt in range(pairs):
            for workers in (1, 2):
                out = Path(tmp) / f"w{workers}-{attempt}"
                cmd = [exe, "run", str(protocol), "--workers", str(workers), "-q", "-o", str(out / "zw")]
                t0 = time.perf_counter()
                subprocess.run(cmd, check=True, capture_output=True)
                times[workers].append(time.perf_counter() - t0)
            print(
                f"24 points, coactbench run --workers 1: {times[1][-1]:6.2f} s, --workers 2: {times[2][-1]:6.2f} s "
                f"({times[1][-1] / times[2][-1]:.2f}x)"
            )
    paired = [a / b for a, b in zip(times[1], times[2], strict=True)]
    print(
        f"speed-up --workers 2 / --workers 1: {min(times[1]) / min(times[2]):.2f}x best of {pairs} each, "
        f"{statistics.median(paired):.2f}x the median pair (goal >= 1.6x)"
    )


def agreement(label: str, rig) -> None:
    loaded = load_protocol(EXAMPLE, rig.config)
    with tempfile.TemporaryDirectory() as tmp:
        result = run_sweep(loaded, rig, Path(tmp) / "zw", seed=0, workers=2)
    assert result.status == "complete", result.reason
    rows = result.results["boundary"]["value"]
    print(f"{label}: K_min (N/mm) measured [bracket] vs predicted, agreement")
    for r in rows:
        pred = r["predicted_min_stable_k_n_per_mm"]
        print(
            f"  {r['grip']:5s} B {r['damping_n_s_per_m']:4g}: {r['measured_boundary_k_n_per_mm'] or float('nan'):6.3f} "
            f"[{r['measured_max_unstable_k_n_per_mm']}, {r['measured_min_stable_k_n_per_mm']}] vs "
            f"{pred if pred is not None else float('nan'):6.3f}: {r['agreement_percent'] or float('nan'):+6.1f} %"
        )
    worst = result.results["boundary_agreement_percent"]["value"]
    table = result.results["points"]["value"]
    area = sum(1 for p in table if p["stable"])
    predicted = sum(1 for p in table if p["predicted_stable"])
    print(
        f"  largest |disagreement| {worst:.1f} %; stable points {area} measured, {predicted} predicted, "
        f"of {len(result.points)}"
    )
    outside = [p for p in result.results["points"]["value"] if p["stable"] is False and p["frequency_hz"]]
    for key, what in (
        ("predicted_limit_cycle_hz", "the model's limit cycle"),
        ("predicted_frequency_hz", "the poles'"),
    ):
        errors = [100.0 * (p["frequency_hz"] - p[key]) / p[key] for p in outside if p[key]]
        if errors:
            print(
                f"  onset frequency vs {what}, points measured unstable ({len(errors)}): "
                f"median {sorted(errors)[len(errors) // 2]:+.1f} %, range {min(errors):+.1f} .. {max(errors):+.1f} %"
            )
    for r in rows:
        if r.get("outside_frequency_agreement_percent") is not None:
            print(
                f"  {r['grip']:5s} B {r['damping_n_s_per_m']:4g}, softest K {r['outside_k_n_per_mm']:g}: "
                f"{r['outside_measured_frequency_hz']:.1f} Hz measured vs {r['outside_predicted_frequency_hz']:.1f} Hz "
                f"limit cycle ({r['outside_frequency_agreement_percent']:+.1f} %); poles {r['outside_poles_frequency_hz']:.1f} Hz"
            )


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__)
    parser.add_argument("--speed-only", action="store_true")
    parser.add_argument("--agreement-only", action="store_true")
    args = parser.parse_args()
    if not args.agreement_only:
        speed()
    if not args.speed_only:
        builtin, linear = load_rig(), load_rig("paper-usm-linear")
        agreement("built-in rig (paper-usm)", builtin)
        agreement("built-in rig, twice the delay (14 ms)", rig_from_text(_twice_the_delay(builtin.text)))
        agreement("linear rig (paper-usm-linear)", linear)
        agreement("linear rig, twice the delay (14 ms)", rig_from_text(_twice_the_delay(linear.text)))


def _twice_the_delay(rig_text: str) -> str:
    """The rig with its USM's delay doubled, in the model (usm.transfer_function) and the plant (sim.plant)."""
    assert rig_text.count("delay_s: 0.007") == 2, "the USM's model and the simulator's plant, each 7 ms"
    return rig_text.replace("delay_s: 0.007", "delay_s: 0.014")


if __name__ == "__main__":
    main()
