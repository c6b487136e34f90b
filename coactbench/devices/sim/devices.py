"""Simulated devices over one World, behind the same Protocols as the serial devices.

The clock drives the physics: waiting until a tick advances the world to it, either as
fast as possible (VirtualClock) or paced at wall-clock speed (PacedClock, `--realtime`).
In virtual time the runner may instead step the world a command period at a time
(SimBlocks, decision 0019): the same ticks, the same readings, in numpy blocks.
"""

from __future__ import annotations

from ...rig import RigConfig
from ..base import BlockSamples, DeviceIdentity, RigDevices, UsmFeedback, ZeroReading, zero_reading
from ..clock import WallClock
from .hand import Hand
from .world import World


class SimUsm:
    def __init__(self, world: World):
        self.world = world

    def identify(self) -> DeviceIdentity:
        return DeviceIdentity("usm", "coact-usm-sim", "SIM-0001", "sim-1")

    def enable(self) -> None:
        self.world.catch_up()
        self.world.set_enabled(True)

    def disable(self) -> None:
        self.world.catch_up()
        self.world.set_enabled(False)

    def zero(self) -> None:
        self.world.catch_up()
        self.world.zero()

    def _feedback(self) -> UsmFeedback:
        w = self.world
        return UsmFeedback(w.t_s, w.usm_deg(), w.link_deg(), w.enabled, False, w.take_slip(), False)

    def set_point(self, setpoint_deg: float) -> UsmFeedback:
        self.world.catch_up()
        self.world.set_setpoint(setpoint_deg)
        return self._feedback()

    def poll(self) -> UsmFeedback:
        self.world.catch_up()
        return self._feedback()

    def close(self) -> None:
        self.world.catch_up()
        self.world.set_enabled(False)


class SimLinkEncoder:
    def __init__(self, world: World):
        self.world = world

    def read_deg(self) -> float:
        self.world.catch_up()
        return self.world.link_deg()


class SimForceSensor:
    def __init__(self, world: World):
        self.world = world
        self.tare_n = (0.0, 0.0, 0.0)

    def identify(self) -> DeviceIdentity:
        return DeviceIdentity("force_sensor", "SRI M3701 (sim)", "SIM-0002", "sim-1")

    def measure_zero(self, window_s: float) -> ZeroReading:
        # the world stands still while the runner waits: a frame per millisecond of the window
        self.world.catch_up()
        return zero_reading([self.world.force_n() for _ in range(max(2, int(round(window_s * 1000))))])

    def set_zero(self, zero_n: tuple[float, float, float]) -> None:
        self.tare_n = zero_n

    def start(self, sample_hz: float) -> None:
        pass

    def read_n(self) -> tuple[float, float, float]:
        self.world.catch_up()
        f = self.world.force_n()
        t = self.tare_n
        return (f[0] - t[0], f[1] - t[1], f[2] - t[2])

    def stop(self) -> None:
        pass

    def close(self) -> None:
        pass


class VirtualClock:
    """Simulated time, as fast as the physics can go; never late.

    Waiting only says where the world is due: it is stepped there when a device is next used
    (World.catch_up), so that SimBlocks can take the tick's steps together with its block's."""

    def __init__(self, world: World):
        self.world = world

    def start(self) -> None:
        pass

    def wait_until(self, t_s: float) -> float:
        self.world.defer_to(t_s)
        return 0.0

    def now_s(self) -> float:
        self.world.catch_up()
        return self.world.t_s


class PacedClock(WallClock):
    """Simulated time paced at wall-clock speed; lateness is measured against the wall clock."""

    def __init__(self, world: World):
        super().__init__()
        self.world = world

    def wait_until(self, t_s: float) -> float:
        late = super().wait_until(t_s)
        self.world.advance_to(t_s)
        return late


class SimTruth:
    def __init__(self, world: World):
        self.world = world

    def truth_names(self) -> dict[str, str]:
        return dict(World.TRUTH)

    def truth_sample(self) -> tuple[float, ...]:
        self.world.catch_up()
        return self.world.truth()


class SimBlocks:
    """The world a command period at a time (implements BlockSource), read through the force sensor's zero."""

    def __init__(self, world: World, force: SimForceSensor):
        self.world, self.force = world, force

    def run_block(self, first_tick: int, n_ticks: int, sample_hz: float, setpoint_deg: float) -> BlockSamples:
        r = self.world.run_block(first_tick, n_ticks, sample_hz, setpoint_deg, self.force.tare_n)
        return BlockSamples(r.usm_deg, r.link_deg, r.force_n, r.slip, self.world.enabled, r.truth)

    def run_periods(self, first_tick: int, periods: list[tuple[int, float]], sample_hz: float) -> BlockSamples:
        r = self.world.run_periods(first_tick, periods, sample_hz, self.force.tare_n)
        return BlockSamples(r.usm_deg, r.link_deg, r.force_n, r.slip, self.world.enabled, r.truth)

    def keep(self, n_ticks: int) -> None:
        self.world.keep(n_ticks)


def build_sim_rig(rig: RigConfig, hand: Hand, seed: int, realtime: bool = False) -> RigDevices:
    """The simulated rig for one run: devices, clock and truth over a fresh world whose hand plays `hand`."""
    world = World(rig, hand, seed)
    usm, force = SimUsm(world), SimForceSensor(world)
    clock = PacedClock(world) if realtime else VirtualClock(world)
    return RigDevices(
        device="sim",
        usm=usm,
        link_encoder=SimLinkEncoder(world),
        force_sensor=force,
        clock=clock,
        truth=SimTruth(world),
        identities=[usm.identify(), force.identify()],
        # the simulated physics waits for the loop: a late tick (paced runs on a busy machine) only lags
        max_tick_late_s=None,
        simulated=dict(world.variation),
        # paced runs wait on the wall clock tick by tick
        blocks=None if realtime else SimBlocks(world, force),
    )
