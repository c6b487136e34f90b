"""The simulated USM's rotor: the nonlinear motor behind the driver's linear T(s) (decision 0010).

A travelling-wave USM turns by friction between its vibrating stator and the rotor, so its
speed is not proportional to its drive: it sticks at low speed, loses speed under load,
turns faster one way than the other, saturates at its rated speed, and its resonance moves
as it warms. The driver closes a position loop around it, and for small, slow motions the
whole behaves like the identified T(s) (Eq. 3). The model keeps exactly that split:

- the **linear part** is the rig's `sim.plant` T(s) (state x, driven by the delayed setpoint),
  whose time scale is stretched by the thermal bandwidth drift and whose output is scaled by
  the thermal gain drift: its output is the position the driver asks for, y_ref, and its
  rate the speed it asks for;
- the **rotor** follows: the driver feeds the plant's rate forward, through the motor's
  direction-dependent gain (1 +/- g), and wins back the rotor's lag with its position loop,
  v_demand = (1 +/- g) dy_ref/dt + (y_ref - rotor)/tau_loop. The rotor turns at
  v = characteristic(v_demand): zero while stuck (a rotor at rest moves once |v_demand|
  exceeds stiction/tau_loop, i.e. once the lag alone exceeds the stiction angle),
  |v_demand| - dead_band/tau_loop while moving (it sticks again when that reaches zero),
  times (1 - load/stall torque) when the load opposes the motion, clamped at the rated speed.

With every nonlinearity at zero the rotor is exactly the linear part's output (its lag obeys
de/dt = -e/tau_loop from e = 0), so the linear part is the plant whatever tau_loop is;
`sim.usm: linear` skips the rotor altogether. Stepped explicitly at physics_hz (tau_loop =
5 ms against 0.1 ms steps).
"""

from __future__ import annotations

import math

import numpy as np

from ...lti import zoh
from ...rig import UsmPhysics

# the bandwidth factor is rounded to this before its discretisation is computed (and cached)
_FACTOR_STEP = 1e-4


class Rotor:
    """The rotor's state and its step; the plant's state x is the World's, advanced here too."""

    def __init__(self, physics: UsmPhysics, a: np.ndarray, b: np.ndarray, c: list[float], dt: float):
        self.p = physics
        self.a, self.b, self.dt = a, b, dt
        self.c = c
        self.inv_tau = 1.0 / physics.position_loop_time_constant_s
        self.breakaway_deg_s = physics.stiction_deg * self.inv_tau
        self.dead_zone_deg_s = physics.dead_band_deg * self.inv_tau
        self.v_max_deg_s = physics.speed_limit_rpm * 6.0  # 1 rpm = 6 deg/s
        self.up = 1.0 + physics.direction_gain_percent / 100.0
        self.down = 1.0 - physics.direction_gain_percent / 100.0
        self.stall = physics.stall_torque_n_m or math.inf
        self.rotor_deg = 0.0
        self.y_ref_deg = 0.0  # the plant's output at the last step
        self.speed_deg_s = 0.0
        self.stuck = True
        self.gain = 1.0
        self.rate = 1.0
        self._cache: dict[float, tuple[list[list[float]], list[float]]] = {}
        self.phi, self.gamma = self._discretised(1.0)

    def _discretised(self, rate: float) -> tuple[list[list[float]], list[float]]:
        cached = self._cache.get(rate)
        if cached is None:
            phi, gamma = zoh(self.a * rate, self.b * rate, self.dt)
            cached = ([list(map(float, row)) for row in phi], [float(v) for v in gamma])
            self._cache[rate] = cached
        return cached

    def warm_to(self, t_s: float) -> None:
        """The thermal drift after t_s of running (constant over a sample tick: it is minutes slow)."""
        p = self.p
        warm = 1.0 - math.exp(-t_s / p.thermal_time_constant_s)
        self.gain = 1.0 - p.thermal_gain_drift_percent / 100.0 * warm
        rate = 1.0 - p.thermal_bandwidth_drift_percent / 100.0 * warm
        rate = round(rate / _FACTOR_STEP) * _FACTOR_STEP
        if rate != self.rate:
            self.rate = rate
            self.phi, self.gamma = self._discretised(rate)

    def reset(self, output_deg: float) -> None:
        self.rotor_deg = self.y_ref_deg = output_deg
        self.speed_deg_s = 0.0
        self.stuck = True

    def step(self, x: list[float], u: float, load_n_m: float) -> float:
        """One physics step of the plant state x (in place) and the rotor; the rotor angle in deg.

        load_n_m: the torque the constraint bears from the link (positive pushes it positive).
        """
        phi, gamma, c = self.phi, self.gamma, self.c
        if len(x) == 2:  # the paper's plant: written out, as the step runs 10 000 times a simulated second
            x0, x1 = x
            x[0] = phi[0][0] * x0 + phi[0][1] * x1 + gamma[0] * u
            x[1] = phi[1][0] * x0 + phi[1][1] * x1 + gamma[1] * u
            y_ref = self.gain * (c[0] * x[0] + c[1] * x[1])
        else:
            x[:] = [sum(row[k] * xk for k, xk in enumerate(x)) + g * u for row, g in zip(phi, gamma)]
            y_ref = self.gain * sum(ck * xk for ck, xk in zip(c, x))
        v_ref = (y_ref - self.y_ref_deg) / self.dt  # the plant's own move this step, as a speed
        # the lag is the one the step starts from: the plant's own move this step is fed forward
        demand = v_ref * (self.up if v_ref > 0.0 else self.down) + (self.y_ref_deg - self.rotor_deg) * self.inv_tau
        if self.stuck and abs(demand) <= self.breakaway_deg_s:
            v = 0.0
        else:
            magnitude = abs(demand) - self.dead_zone_deg_s
            self.stuck = magnitude <= 0.0
            v = 0.0 if self.stuck else math.copysign(magnitude, demand)
        if v * load_n_m < 0.0:  # the load opposes the motion: the speed-torque line droops
            v *= max(0.0, 1.0 - abs(load_n_m) / self.stall)
        v = min(max(v, -self.v_max_deg_s), self.v_max_deg_s)
        self.speed_deg_s = v
        self.rotor_deg += v * self.dt  # a rotor that turns as asked (v = v_ref) stays exactly on y_ref
        self.y_ref_deg = y_ref
        return self.rotor_deg
