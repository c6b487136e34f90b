"""`coactbench sim serve`: the simulated rig on two pseudo-terminals, for the serial drivers.

Thin: build the Emulator (devices/serial/emulator.py) from the rig and protocol, self-test
it, write the rig file pointing at its ptys, print what it sees until Ctrl-C.
"""

from __future__ import annotations

import time
from pathlib import Path

import typer
from rich.console import Console

from ..devices.clock import rt_priority_problems
from ..errors import DeviceError, InputError
from ..interrupts import StopRequests

sim_app = typer.Typer(
    name="sim", help="The simulated rig behind serial ports (pseudo-terminals).", no_args_is_help=True
)
out = Console(highlight=False, soft_wrap=True)


def register(app: typer.Typer) -> None:
    app.add_typer(sim_app, name="sim")


@sim_app.command("serve")
def serve(
    rig_file: Path | None = typer.Option(
        None, "--rig", metavar="RIG.yaml", help="Rig whose physics to serve (default: the built-in paper rig)."
    ),
    protocol_file: Path | None = typer.Option(
        None,
        "--protocol",
        metavar="PROTOCOL.yaml",
        help="The simulated hand plays this protocol's operator script from each EN 1 (a Z-width grid: its points "
        "in turn; default: hands off).",
    ),
    campaign_file: Path | None = typer.Option(
        None,
        "--campaign",
        metavar="CAMPAIGN.yaml",
        help="The simulated hand plays this calibration campaign's runs in turn, one from each EN 1 (instead of "
        "--protocol), to practise `calibrate --device serial`.",
    ),
    write_rig: Path | None = typer.Option(
        None,
        "--write-rig",
        metavar="FILE",
        help="Write the rig with its connection on the ptys here (once both answer).",
    ),
    baud: int = typer.Option(
        921600,
        "--baud",
        help="Baud rate written into the rig file (ptys carry any; it sets the rate limit the runner checks).",
    ),
    latency_ms: float = typer.Option(0.0, "--latency-ms", metavar="X", help="Delay every reply by X ms."),
    drop_rate: float = typer.Option(
        0.0, "--drop-rate", metavar="P", help="Probability that a USM reply line or a force frame is dropped."
    ),
    corrupt_rate: float = typer.Option(
        0.0,
        "--corrupt-rate",
        metavar="P",
        help="Probability that a USM reply line or a force frame has a byte flipped.",
    ),
    disconnect_after: float | None = typer.Option(
        None, "--disconnect-after", metavar="S", help="Close the ports S seconds after the host first talks to them."
    ),
    disconnect_only: str = typer.Option(
        "both",
        "--disconnect-only",
        metavar="DEVICE",
        help="Which ports --disconnect-after closes: both, usm or force_sensor.",
    ),
    seed: int | None = typer.Option(None, "--seed", help="Seed of the physics (default: the rig's)."),
    rt_priority: int = typer.Option(
        0,
        "--rt-priority",
        metavar="N",
        help="Serve under SCHED_FIFO at priority N (1-99) where the system permits; 0 (the default): normal "
        "priority (beside a SCHED_FIFO run on two cores it would starve the kernel's own pty work).",
    ),
    quiet: bool = typer.Option(
        False, "--quiet", "-q", help="Print only the ports and the rig file, not the board's events."
    ),
) -> None:
    """Serve the simulated rig on two ptys (coact-usm/1 and SRI M8128) until Ctrl-C."""
    from ..devices.serial.emulator import Emulator, Faults
    from ..kinds import HandsInTurn
    from ..protocol import load_protocol
    from ..rig import load_rig

    if protocol_file is not None and campaign_file is not None:
        raise InputError("give --protocol or --campaign, not both: the hand plays one of them")
    rig = load_rig(rig_file)
    from ..backends import check_seed

    emulator_seed = check_seed(rig.config.sim.seed if seed is None else seed)
    hand_script = None
    if protocol_file is not None:
        hand_script = HandsInTurn.of(load_protocol(protocol_file, rig.config).model, rig.config, emulator_seed)
    elif campaign_file is not None:
        from ..calibration.campaign import load_campaign

        hand_script = load_campaign(campaign_file, rig.config).hands(rig.config)
    faults = Faults(
        latency_s=latency_ms / 1000.0,
        drop_rate=drop_rate,
        corrupt_rate=corrupt_rate,
        disconnect_after_s=disconnect_after,
        disconnect=disconnect_only,
    )
    problems = faults.problems()
    if baud <= 0:
        problems.append(f"--baud: {baud} must be a positive number of bits per second")
    problems += rt_priority_problems(rt_priority)
    if problems:
        raise InputError("\n".join(problems))
    if write_rig is not None and (write_rig.is_dir() or not write_rig.parent.is_dir()):
        raise InputError(f"--write-rig: {write_rig} is not a file in an existing folder")

    def show(event) -> None:
        if not quiet:
            out.print(str(event), markup=False)

    emulator = Emulator(rig.config, hand_script, seed=seed, faults=faults, on_event=show, rt_priority=rt_priority)
    what = hand_script.describe() if hand_script is not None else "the hand is off"
    _serve_until_stopped(emulator, write_rig, baud, what)
    if not quiet:
        heard = ", ".join(f"{k} x{v}" for k, v in sorted(emulator.received.items())) or "nothing"
        out.print(f"stopped; the board received: {heard}", markup=False)


def _serve_until_stopped(emulator, write_rig: Path | None, baud: int, what: str) -> None:
    """Start and self-test the emulator, say where it serves, and serve until Ctrl-C or SIGTERM."""
    # Ctrl-C and SIGTERM stop serving, also when started in the background of a script
    # (which ignores SIGINT)
    with StopRequests() as stops:
        try:
            emulator.start()
            try:
                emulator.self_test()
            except DeviceError as exc:
                raise DeviceError(f"the emulator's self-test failed: {exc}") from None
            emulator.arm_faults()
            out.print(f"usm (coact-usm/1): {emulator.usm_port}", markup=False)
            out.print(f"force_sensor (sri-m8128): {emulator.force_port}", markup=False)
            if write_rig is not None:
                emulator.write_rig(write_rig, baud=baud)
                out.print(f"rig file: {write_rig}", markup=False)
            out.print(f"serving ({what}; scheduling {emulator.scheduling}); Ctrl-C to stop", markup=False)
            while emulator.alive and stops.reason is None:
                time.sleep(0.1)
            if stops.reason is None:
                raise DeviceError(f"the emulator stopped: {emulator.error}")
        except KeyboardInterrupt:
            pass
        finally:
            emulator.stop()
