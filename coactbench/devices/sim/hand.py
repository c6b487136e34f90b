"""The virtual operator: a hand that pulls the link along a protocol's scripted motion.

The hand is an impedance (the rig's `sim.hand_stiffness_n_per_mm` and damping, at the tip)
between the link and a target the script moves. Scripts follow the protocol's kind:
hands off (step, mls), band-limited random motion (free_space), growing sinusoids
(clearance_sweep), approach-and-push (virtual_wall).
"""

from __future__ import annotations

import math
from typing import NamedTuple

import numpy as np

from ...protocol import (
    ClearanceSweepProtocol,
    FreeSpaceProtocol,
    MlsProtocol,
    StepProtocol,
    VirtualWallProtocol,
)


class HandTarget(NamedTuple):
    """Where the hand pulls the link (rad) and how fast that point moves (rad/s)."""

    position_rad: float
    velocity_rad_s: float


class Hand:
    """Base script for the excitation kinds (step, mls): the link is taken off, or held clear of
    the constraint, so the constraint moves on its own and never strikes it."""

    link_attached = False

    def target(self, t_s: float, link_rad: float, contact: bool) -> HandTarget | None:
        return None


class RandomMotionHand(Hand):
    """Band-limited random motion: a few sinusoids below max_freq_hz, faded in, scaled to the
    operator's amplitude and capped at their speed. The motion is tabulated once (position and
    velocity) and read back by cubic Hermite interpolation: exact to well below an encoder count
    at 50 table points per period of the highest frequency, and cheap at every tick."""

    link_attached = True

    def __init__(self, protocol: FreeSpaceProtocol, seed: int):
        op = protocol.operator
        rng = np.random.default_rng(seed)
        n = 6
        freqs_hz = rng.uniform(0.25 * op.max_freq_hz, op.max_freq_hz, n)
        phases = rng.uniform(0, 2 * math.pi, n)
        weights = rng.uniform(0.5, 1.0, n)
        self.start_s = protocol.settle_s
        self.duration_s = protocol.duration_s
        self.step_s = 1.0 / max(50.0 * op.max_freq_hz, 100.0)
        tau = np.arange(0.0, protocol.duration_s + 2 * self.step_s, self.step_s)
        w = 2 * math.pi * freqs_hz
        arg = np.multiply.outer(tau, w) + phases
        # zero-mean, so the link wanders to both sides of home; the raised-cosine fade-in
        # starts it from home at rest
        pos = np.sin(arg) @ weights
        vel = (np.cos(arg) * w) @ weights
        fade_s = min(2.0, protocol.duration_s / 4)
        x = np.clip(tau / fade_s, 0, 1)
        env = 0.5 - 0.5 * np.cos(math.pi * x)
        denv = np.where(x < 1, 0.5 * math.pi / fade_s * np.sin(math.pi * x), 0.0)
        pos, vel = pos * env, vel * env + pos * denv
        scale = math.radians(op.amplitude_deg) / (float(np.max(np.abs(pos))) or 1.0)
        limit = math.radians(op.max_speed_rpm * 6.0)  # 1 rpm = 6 deg/s
        scale = min(scale, limit / (float(np.max(np.abs(vel))) or 1.0))
        self.pos, self.vel = (pos * scale).tolist(), (vel * scale).tolist()

    def target(self, t_s, link_rad, contact):
        tau = t_s - self.start_s
        if tau <= 0.0:
            return HandTarget(0.0, 0.0)
        if tau >= self.duration_s:
            tau, moving = self.duration_s, False
        else:
            moving = True
        h = self.step_s
        i = int(tau / h)
        u = tau / h - i
        p0, p1, v0, v1 = self.pos[i], self.pos[i + 1], self.vel[i] * h, self.vel[i + 1] * h
        u2, u3 = u * u, u * u * u
        pos = (2 * u3 - 3 * u2 + 1) * p0 + (u3 - 2 * u2 + u) * v0 + (-2 * u3 + 3 * u2) * p1 + (u3 - u2) * v1
        if not moving:
            return HandTarget(pos, 0.0)
        vel = ((6 * u2 - 6 * u) * p0 + (3 * u2 - 4 * u + 1) * v0 + (-6 * u2 + 6 * u) * p1 + (3 * u2 - 2 * u) * v1) / h
        return HandTarget(pos, vel)


class SweepHand(Hand):
    """Growing sinusoids: cycles_per_amplitude cycles at each amplitude, at frequency_hz."""

    link_attached = True

    def __init__(self, protocol: ClearanceSweepProtocol):
        self.amplitudes_rad = [math.radians(a) for a in protocol.amplitude_list_deg]
        self.w = 2 * math.pi * protocol.frequency_hz
        self.cycle_s = protocol.cycles_per_amplitude / protocol.frequency_hz
        self.start_s = protocol.settle_s

    def amplitude_at(self, t_s: float) -> float:
        k = int((t_s - self.start_s) // self.cycle_s)
        return self.amplitudes_rad[min(max(k, 0), len(self.amplitudes_rad) - 1)]

    def target(self, t_s, link_rad, contact):
        tau = t_s - self.start_s
        if tau < 0 or tau >= self.cycle_s * len(self.amplitudes_rad):
            return HandTarget(0.0, 0.0)
        a = self.amplitude_at(t_s)
        return HandTarget(a * math.sin(self.w * tau), a * self.w * math.cos(self.w * tau))


class WallHand(Hand):
    """Approach the wall at a steady speed; on contact, press with a force ramp; hold; let go."""

    link_attached = True

    def __init__(self, protocol: VirtualWallProtocol, hand_stiffness_n_m_per_rad: float, radius_m: float):
        op = protocol.operator
        self.sign = protocol.sign
        self.speed_rad_s = math.radians(op.approach_speed_deg_s)
        self.ramp_n_per_s = op.force_ramp_n_per_s
        self.max_force_n = op.max_force_n
        self.hold_s = op.hold_s
        self.start_s = protocol.settle_s
        # the torque per radian of hand-spring stretch, so a force F at the tip needs F*r/k of stretch
        self.rad_per_n = radius_m / hand_stiffness_n_m_per_rad
        self.contact_s: float | None = None
        self.contact_rad = 0.0
        self.release_s = 1.0

    def target(self, t_s, link_rad, contact):
        tau = t_s - self.start_s
        if tau < 0:
            return HandTarget(0.0, 0.0)
        if self.contact_s is None:
            if contact:
                self.contact_s, self.contact_rad = t_s, link_rad
            else:
                return HandTarget(self.sign * self.speed_rad_s * tau, self.sign * self.speed_rad_s)
        dt = t_s - self.contact_s
        push_s = self.max_force_n / self.ramp_n_per_s
        if dt < push_s:
            force, rate = self.ramp_n_per_s * dt, self.ramp_n_per_s
        elif dt < push_s + self.hold_s:
            force, rate = self.max_force_n, 0.0
        else:
            # let go: the target eases back to where contact was, then the hand stays there
            back = min((dt - push_s - self.hold_s) / self.release_s, 1.0)
            force, rate = self.max_force_n * (1 - back), (-self.max_force_n / self.release_s if back < 1 else 0.0)
        return HandTarget(self.contact_rad + self.sign * force * self.rad_per_n,
                          self.sign * rate * self.rad_per_n)


def make_hand(protocol, hand_stiffness_n_m_per_rad: float, radius_m: float, seed: int) -> Hand:
    """The scripted operator for a protocol."""
    if isinstance(protocol, (StepProtocol, MlsProtocol)):
        return Hand()
    if isinstance(protocol, FreeSpaceProtocol):
        return RandomMotionHand(protocol, seed)
    if isinstance(protocol, ClearanceSweepProtocol):
        return SweepHand(protocol)
    if isinstance(protocol, VirtualWallProtocol):
        return WallHand(protocol, hand_stiffness_n_m_per_rad, radius_m)
    raise TypeError(f"no hand script for {type(protocol).__name__}")
