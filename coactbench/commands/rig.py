"""`coactbench rig check`: connect to every device of the rig, identify it, read each sensor once.

One line per device: what it is and what it reads, or what is missing. Exit 1 when any
device is missing or does not answer, 0 when all do.
"""

from __future__ import annotations

from pathlib import Path

import typer
from rich.console import Console

from ..backends import DeviceName
from ..errors import DeviceError

rig_app = typer.Typer(name="rig", help="Check the rig's devices.", no_args_is_help=True)
out = Console(highlight=False, soft_wrap=True)


def register(app: typer.Typer) -> None:
    app.add_typer(rig_app, name="rig")


@rig_app.command("check")
def check(
    rig_file: Path | None = typer.Option(
        None, "--rig", metavar="RIG.yaml", help="Rig file (default: the built-in paper rig)."
    ),
) -> None:
    """Open every device in the rig's connection, print identity and firmware, read each sensor once."""
    from ..rig import load_rig
    from ..rig_check import check_rig

    result = check_rig(load_rig(rig_file))
    for line in result.lines:
        out.print(line, markup=False)
    if result.problems:
        raise DeviceError("\n".join(result.problems))
    out.print("rig check: every device answered", markup=False)


@rig_app.command("tare")
def tare(
    rig_file: Path = typer.Option(..., "--rig", metavar="RIG.yaml", help="The rig file to record the zero in."),
    device: DeviceName = typer.Option(
        "serial", "--device", metavar="{sim,serial}", help="serial (the real rig) or sim (the simulated one)."
    ),
    operator: str = typer.Option("", "--operator", metavar="NAME", help="Who took the zero (recorded)."),
    seed: int | None = typer.Option(None, "--seed", help="Seed of the simulated rig (default: the rig's)."),
) -> None:
    """Measure the force sensor's zero with nobody at the link and record it in RIG.yaml (calibration.force_tare_n)."""
    from datetime import UTC, datetime

    from ..backends import open_idle_devices
    from ..rig import load_rig
    from ..storage import write_text_atomic
    from ..tare import recorded_zero_text, tare_problem

    rig = load_rig(rig_file)
    cfg = rig.config
    devices = open_idle_devices(device, rig, cfg.sim.seed if seed is None else seed)
    try:
        reading = devices.force_sensor.measure_zero(cfg.calibration.tare_window_s)
    finally:
        devices.close()
    # only the noise is judged: the zero itself is what is being recorded anew
    unmoved = cfg.model_copy(
        update={"calibration": cfg.calibration.model_copy(update={"force_tare_n": reading.mean_n})}
    )
    problem = tare_problem(reading, unmoved)
    if problem:
        raise DeviceError(f"tare not recorded: {problem}")
    date = datetime.now(UTC).date().isoformat()
    write_text_atomic(rig_file, recorded_zero_text(rig.text, reading, date, operator))
    fx, fy, fz = reading.mean_n
    out.print(
        f"force zero Fx {fx:+.4f} N, Fy {fy:+.4f} N, Fz {fz:+.4f} N (sd {max(reading.sd_n):.4f} N over "
        f"{reading.samples} frames) recorded in {rig_file}",
        markup=False,
    )
