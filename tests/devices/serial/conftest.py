"""Fixtures for the serial tests: emulators of the paper rig on real ptys (see helpers.py for their margins)."""

from __future__ import annotations

import pytest

from coactbench.devices.serial.emulator import Emulator, Faults
from coactbench.kinds import HandsInTurn
from coactbench.rig import load_rig

from .helpers import TEST_WATCHDOG_MS


@pytest.fixture
def paper_config():
    """The paper rig with a linear USM and noise-free encoders: the byte exchanges and readings are exact."""
    return load_rig("paper-usm-linear").config


@pytest.fixture
def emulator(paper_config):
    """A hands-off emulator of the paper rig, self-tested, faults off, with a generous watchdog."""
    emu = Emulator(paper_config, watchdog_ms=TEST_WATCHDOG_MS).start()
    emu.self_test()
    emu.arm_faults()
    yield emu
    emu.stop()


@pytest.fixture
def make_emulator():
    """A factory: make_emulator(rig_config, protocol=None, watchdog_ms=TEST_WATCHDOG_MS, **faults)
    -> a started, self-tested, armed Emulator whose hand plays the protocol's operator script (`protocol` may
    also be the operator itself, a kinds.HandsInTurn: a campaign's)."""
    made: list[Emulator] = []

    def make(rig_config, protocol=None, watchdog_ms: float = TEST_WATCHDOG_MS, **faults) -> Emulator:
        seed = rig_config.sim.seed  # the emulator's physics seed; the hand's too, as on the simulated rig
        hand_script = protocol if protocol is None or isinstance(protocol, HandsInTurn) else None
        if protocol is not None and hand_script is None:
            hand_script = HandsInTurn.of(protocol, rig_config, seed)
        emu = Emulator(rig_config, hand_script, faults=Faults(**faults), watchdog_ms=watchdog_ms).start()
        made.append(emu)
        emu.self_test()
        emu.arm_faults()
        return emu

    yield make
    for emu in made:
        emu.stop()
