"""Opening a rig's devices: the simulated rig (with the protocol's simulated operator) or the real one.

The runner never knows which: both give a RigDevices behind the same Protocols.
"""

from __future__ import annotations

from typing import Any, Literal, get_args

from . import kinds
from .devices.base import RigDevices
from .errors import InputError
from .rig import Rig

DeviceName = Literal["sim", "serial"]  # what --device takes
DEVICES: tuple[str, ...] = get_args(DeviceName)
SEED_MAX = 2**32 - 1  # what numpy's generators take


def check_seed(seed: int, option: str = "--seed") -> int:
    """A seed the simulated rig can use, or an InputError saying what it may be."""
    if not 0 <= seed <= SEED_MAX:
        raise InputError(f"{option}: {seed} is not a seed; give a whole number from 0 to {SEED_MAX}")
    return seed


def open_devices(device: str, rig: Rig, model: Any, seed: int, *, realtime: bool = False) -> RigDevices:
    """The devices for one run of `model`: `sim` builds a fresh simulated world, `serial` opens the ports."""
    if device == "sim":
        from .devices.sim.devices import build_sim_rig

        check_seed(seed)
        return build_sim_rig(rig.config, kinds.make_hand(model, rig.config, seed), seed, realtime=realtime)
    if device == "serial":
        from .devices.serial import open_serial_rig

        return open_serial_rig(rig)
    raise InputError(f"--device: {device!r} is not a device; use {' or '.join(DEVICES)}")


def open_idle_devices(device: str, rig: Rig, seed: int) -> RigDevices:
    """The devices with nobody at the link (the simulated hand off): for measuring the rig at rest."""
    if device == "sim":
        from .devices.sim.devices import build_sim_rig
        from .devices.sim.hand import Hand

        return build_sim_rig(rig.config, Hand(), check_seed(seed))
    return open_devices(device, rig, None, seed)
