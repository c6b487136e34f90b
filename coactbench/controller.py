"""The co-actuation control law (DESIGN 6), evaluated at command_hz.

- Free space: setpoint = link (+ target clearance), so the constraint stays centred.
- Rigid wall at theta_w: setpoint = min(link, theta_w - max clearance) on the positive side.
- Admittance wall (virtual stiffness K): the stop moves out by F*r/K as an angle.
- Step / MLS: setpoint = the excitation; the link is not involved.
- `compensation: integral` adds an outer loop on the constraint encoder (with anti-windup)
  that removes the driver's ~4 % steady-state error; `none` is the paper's controller.
"""

from __future__ import annotations

import functools
import math
from dataclasses import dataclass

import numpy as np

from .analysis.signals import mls_sequence
from .protocol import (
    ClearanceSweepProtocol,
    FreeSpaceProtocol,
    MlsProtocol,
    StepProtocol,
    VirtualWallProtocol,
)
from .rig import RigConfig
from .storage import MODE_CONSTRAINED, MODE_EXCITATION, MODE_FREE

# the integral term never corrects more than this: a stuck constraint must not wind it up
INTEGRAL_LIMIT_DEG = 3.0


@dataclass(frozen=True)
class Command:
    setpoint_deg: float
    mode: int


def excitation_deg(protocol, t_s: float) -> float | None:
    """The step or MLS setpoint at time t (None for kinds without an excitation)."""
    tau = t_s - protocol.settle_s
    if isinstance(protocol, StepProtocol):
        if tau < 0:
            return 0.0
        per = 2 * protocol.hold_s if protocol.return_to_zero else protocol.hold_s
        k = int(tau // per)
        if k >= len(protocol.amplitudes_deg):
            return 0.0 if protocol.return_to_zero else protocol.amplitudes_deg[-1]
        if protocol.return_to_zero and tau - k * per >= protocol.hold_s:
            return 0.0
        return protocol.amplitudes_deg[k]
    if isinstance(protocol, MlsProtocol):
        if tau < 0:
            return 0.0
        k = int(tau // protocol.shift_period_s + 1e-9)
        if k >= protocol.length * protocol.periods:
            return 0.0
        return protocol.amplitude_deg * _mls(protocol.bits)[k % protocol.length]
    return None


@functools.lru_cache(maxsize=None)
def _mls(bits: int) -> np.ndarray:
    # the excitation is read at every command tick: generate each sequence once
    return mls_sequence(bits)


class Controller:
    """Computes the setpoint at each command tick from the latest sensor readings."""

    def __init__(self, protocol, rig: RigConfig):
        self.protocol = protocol
        self.clearance_deg = rig.geometry.max_clearance_deg
        self.radius_m = rig.geometry.link_radius_m
        self.force_axis = rig.force_sensor.axis_index
        self.dt_s = 1.0 / protocol.command_hz
        self.integral = protocol.controller.compensation == "integral"
        self.ki = protocol.controller.integral_gain_per_s
        self.correction_deg = 0.0
        self._last_desired: float | None = None

    def update(self, t_s: float, link_deg: float, constraint_deg: float, force_n: tuple[float, float, float]) -> Command:
        p = self.protocol
        exc = excitation_deg(p, t_s)
        if exc is not None:
            mode = MODE_EXCITATION if t_s >= p.settle_s else MODE_FREE
            return Command(self._compensated(exc, constraint_deg), mode)
        if isinstance(p, VirtualWallProtocol):
            s = p.sign
            stop = p.wall_deg - s * self.clearance_deg
            if p.virtual_stiffness_n_per_mm is not None:
                push_n = max(s * force_n[self.force_axis], 0.0)
                stop += s * math.degrees(push_n / p.virtual_stiffness_n_per_mm / 1000.0 / self.radius_m)
            if s * link_deg >= s * stop:
                return Command(self._compensated(stop, constraint_deg), MODE_CONSTRAINED)
            return Command(self._compensated(link_deg, constraint_deg), MODE_FREE)
        if isinstance(p, FreeSpaceProtocol):
            return Command(self._compensated(link_deg + p.target_clearance_deg, constraint_deg), MODE_FREE)
        if isinstance(p, ClearanceSweepProtocol):
            return Command(self._compensated(link_deg, constraint_deg), MODE_FREE)
        raise TypeError(f"no control law for {type(p).__name__}")

    def _compensated(self, desired_deg: float, constraint_deg: float) -> float:
        if not self.integral:
            return desired_deg
        # integrate the error of where the constraint is against where the last command wanted it
        if self._last_desired is not None:
            error = self._last_desired - constraint_deg
            c = self.correction_deg + self.ki * error * self.dt_s
            self.correction_deg = min(max(c, -INTEGRAL_LIMIT_DEG), INTEGRAL_LIMIT_DEG)
        self._last_desired = desired_deg
        return desired_deg + self.correction_deg
