"""The virtual operator: a hand that pulls the link along a protocol's scripted motion.

The hand is an impedance (the rig's `sim.hand_stiffness_n_per_mm` and damping, at the tip)
between the link and a target the script moves. Scripts follow the protocol's kind:
hands off (step, mls), band-limited random motion (free_space), growing sinusoids
(clearance_sweep), approach-and-push (virtual_wall).
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np

from ...protocol import (
    ClearanceSweepProtocol,
    FreeSpaceProtocol,
    MlsProtocol,
    StepProtocol,
    VirtualWallProtocol,
)


@dataclass
class HandTarget:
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
    """Band-limited random motion: a few sinusoids below max_freq_hz, faded in, scaled to amplitude."""

    link_attached = True

    def __init__(self, protocol: FreeSpaceProtocol, seed: int):
        op = protocol.operator
        rng = np.random.default_rng(seed)
        n = 6
        self.freqs_hz = rng.uniform(0.25 * op.max_freq_hz, op.max_freq_hz, n)
        self.phases = rng.uniform(0, 2 * math.pi, n)
        weights = rng.uniform(0.5, 1.0, n)
        self._w = (2 * math.pi * self.freqs_hz).tolist()
        self.start_s = protocol.settle_s
        self.fade_s = min(2.0, protocol.duration_s / 4)
        self.end_s = protocol.settle_s + protocol.duration_s
        t = np.linspace(0, protocol.duration_s, max(2000, int(protocol.duration_s * 200)))
        raw = self._raw(t, weights, 1.0)[0]
        peak = float(np.max(np.abs(raw))) or 1.0
        self.weights = weights * math.radians(op.amplitude_deg) / peak
        # cap the speed at the operator's max_speed_rpm (1 rpm = 6 deg/s)
        speed = np.abs(self._raw(t, self.weights, 1.0)[1])
        limit = math.radians(op.max_speed_rpm * 6.0)
        if speed.max() > limit:
            self.weights = self.weights * (limit / speed.max())
        self._phases, self._weights = self.phases.tolist(), self.weights.tolist()

    def _raw(self, t, weights, _):
        w = 2 * math.pi * self.freqs_hz
        arg = np.multiply.outer(np.atleast_1d(t), w) + self.phases
        # subtract the value at t = 0 so the motion starts from home
        pos = (np.sin(arg) - np.sin(self.phases)) @ weights
        vel = (np.cos(arg) * w) @ weights
        fade = np.clip(np.atleast_1d(t) / self.fade_s, 0, 1)
        env = 0.5 - 0.5 * np.cos(math.pi * fade)
        denv = np.where(fade < 1, 0.5 * math.pi / self.fade_s * np.sin(math.pi * fade), 0.0)
        return pos * env, vel * env + pos * denv

    def target(self, t_s, link_rad, contact):
        tau = min(max(t_s - self.start_s, 0.0), self.end_s - self.start_s)
        pos = vel = 0.0
        # plain floats: this runs at every sample tick
        for wi, ph, a in zip(self._w, self._phases, self._weights):
            pos += a * (math.sin(wi * tau + ph) - math.sin(ph))
            vel += a * wi * math.cos(wi * tau + ph)
        fade = min(tau / self.fade_s, 1.0)
        env = 0.5 - 0.5 * math.cos(math.pi * fade)
        denv = 0.5 * math.pi / self.fade_s * math.sin(math.pi * fade) if fade < 1 else 0.0
        if t_s >= self.end_s or t_s < self.start_s:
            return HandTarget(pos * env, 0.0)
        return HandTarget(pos * env, vel * env + pos * denv)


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
