"""Fixtures for the serial tests: emulators of the paper rig on real ptys."""

from __future__ import annotations

import pytest

from coactbench.devices.serial.emulator import Emulator, Faults
from coactbench.rig import load_rig


@pytest.fixture
def paper_config():
    """The built-in paper rig's configuration."""
    return load_rig().config


@pytest.fixture
def emulator(paper_config):
    """A hands-off emulator of the paper rig, self-tested, faults off."""
    emu = Emulator(paper_config).start()
    emu.self_test()
    emu.arm_faults()
    yield emu
    emu.stop()


@pytest.fixture
def make_emulator():
    """A factory: make_emulator(rig_config, protocol=None, **faults) -> a started, self-tested, armed Emulator."""
    made: list[Emulator] = []

    def make(rig_config, protocol=None, **faults) -> Emulator:
        emu = Emulator(rig_config, protocol, faults=Faults(**faults)).start()
        made.append(emu)
        emu.self_test()
        emu.arm_faults()
        return emu

    yield make
    for emu in made:
        emu.stop()
