"""`coactbench rig check`: connect to every device of the rig, identify it, read each sensor once.

One line per device: what it is and what it reads, or what is missing. Exit 1 when any
device is missing or does not answer, 0 when all do.
"""

from __future__ import annotations

from pathlib import Path
from typing import Optional

import typer
from rich.console import Console

from ..errors import DeviceError

rig_app = typer.Typer(name="rig", help="Check the rig's devices.", no_args_is_help=True)
out = Console(highlight=False, soft_wrap=True)


def register(app: typer.Typer) -> None:
    app.add_typer(rig_app, name="rig")


@rig_app.command("check")
def check(
    rig_file: Optional[Path] = typer.Option(None, "--rig", metavar="RIG.yaml", help="Rig file (default: the built-in paper rig)."),
) -> None:
    """Open every device in the rig's connection, print identity and firmware, read each sensor once."""
    from ..devices.serial import open_force_sensor, open_usm, port_problems
    from ..rig import load_rig

    rig = load_rig(rig_file)
    cfg = rig.config
    problems: list[str] = []
    missing = port_problems(rig)

    if "usm" in missing:
        problems.append(f"usm: {missing['usm']}")
        problems.append("link_encoder: not read (it is read by the USM board)")
    else:
        usm = None
        try:
            usm = open_usm(cfg)
            i = usm.identify()
            c = cfg.connection.usm
            out.print(f"usm: {i.model} serial {i.serial} firmware {i.firmware} on {c.port} at {c.baud} baud "
                      f"(res {usm.config.res_deg:g} deg, watchdog {usm.config.watchdog_ms:g} ms)", markup=False)
            if abs(usm.config.res_deg - cfg.usm.encoder_resolution_deg) > 1e-12:
                out.print(f"usm: note: the board counts {usm.config.res_deg:g} deg, the rig file says "
                          f"{cfg.usm.encoder_resolution_deg:g} deg (usm.encoder_resolution_deg)", markup=False)
            fb = usm.poll()
            state = "enabled" if fb.enabled else "disabled"
            flags = [name for name, on in (("watchdog tripped", fb.watchdog_tripped), ("slip", fb.slip),
                                           ("encoder fault", fb.encoder_fault)) if on]
            out.print(f"usm: encoder {fb.usm_deg:+.3f} deg, motor {state}" + (f", {', '.join(flags)}" if flags else ""),
                      markup=False)
            out.print(f"link_encoder: {fb.link_deg:+.3f} deg (read by the USM board)", markup=False)
            if fb.encoder_fault:
                problems.append("usm: the board reports an encoder fault")
        except DeviceError as exc:
            problems.append(f"usm: {_strip_role(str(exc), 'usm')}")
            problems.append("link_encoder: not read (it is read by the USM board)")
        finally:
            if usm is not None:
                usm.close()

    if "force_sensor" in missing:
        problems.append(f"force_sensor: {missing['force_sensor']}")
    else:
        force = None
        try:
            force = open_force_sensor(cfg)
            i = force.identify()
            c = cfg.connection.force_sensor
            out.print(f"force_sensor: {i.model} firmware {i.firmware} on {c.port} at {c.baud} baud", markup=False)
            fx, fy, fz = force.read_n()
            out.print(f"force_sensor: Fx {fx:+.3f} N, Fy {fy:+.3f} N, Fz {fz:+.3f} N (untared; the rig uses F{cfg.force_sensor.axis})",
                      markup=False)
        except DeviceError as exc:
            problems.append(f"force_sensor: {_strip_role(str(exc), 'force sensor')}")
        finally:
            if force is not None:
                force.close()

    if problems:
        raise DeviceError("\n".join(problems))
    out.print("rig check: every device answered", markup=False)


def _strip_role(message: str, role: str) -> str:
    """'usm: cannot open X' -> 'cannot open X' (the line already starts with the device)."""
    for prefix in (f"{role}: ", "USM board: ", "force sensor: "):
        if message.startswith(prefix):
            return message[len(prefix):]
    return message
