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
5 ms against 0.1 ms steps), one step at a time (`step`), or a command period at a time
(`follow`, decision 0019): without a load, step's recurrence over the plant's outputs of the
whole period in plain floats, and a stuck rotor that the period's demand never frees held at once.
"""

from __future__ import annotations

import math

import numpy as np

from ...lti import zoh
from ...rig import UsmPhysics

# the bandwidth factor is rounded to this before its discretisation is computed (and cached)
_FACTOR_STEP = 1e-4
# plant_powers compounds the first powers step by step (a command period's 100 steps, as the
# per-tick path does) and the rest by doubling: a run_periods block's 1000 would take 3 ms a rate
_STEPPED_POWERS = 128
# block_map's cache holds at most this many (rate, length, changes): a few per rate in the examples
_BLOCK_MAPS = 512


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
        # a stuck rotor stays stuck while its demand is within this (follow's screen); the plant's step powers per rate
        self.hold_deg_s = max(self.breakaway_deg_s, self.dead_zone_deg_s)
        self._powers: dict[float, tuple[np.ndarray, np.ndarray, np.ndarray, np.ndarray, np.ndarray, np.ndarray]] = {}
        self._gain_shapes: dict[tuple[int, ...], np.ndarray] = {}
        self._block_maps: dict[tuple[float, int, tuple[int, ...]], np.ndarray] = {}

    def _discretised(self, rate: float) -> tuple[list[list[float]], list[float]]:
        cached = self._cache.get(rate)
        if cached is None:
            phi, gamma = zoh(self.a * rate, self.b * rate, self.dt)
            cached = ([list(map(float, row)) for row in phi], [float(v) for v in gamma])
            self._cache[rate] = cached
        return cached

    def drift_at(self, t_s: float) -> tuple[float, float]:
        """The thermal (gain, bandwidth factor) after t_s of running, the factor rounded as cached."""
        p = self.p
        warm = 1.0 - math.exp(-t_s / p.thermal_time_constant_s)
        gain = 1.0 - p.thermal_gain_drift_percent / 100.0 * warm
        rate = 1.0 - p.thermal_bandwidth_drift_percent / 100.0 * warm
        return gain, round(rate / _FACTOR_STEP) * _FACTOR_STEP

    def warm_to(self, t_s: float) -> None:
        """The thermal drift after t_s of running (constant over a sample tick: it is minutes slow)."""
        self.gain, rate = self.drift_at(t_s)
        if rate != self.rate:
            self.rate = rate
            self.phi, self.gamma = self._discretised(rate)

    def step_gains(self, first_step: int, ticks: list[int]) -> np.ndarray:
        """The gain of every physics step of these ticks from first_step: each tick's drift_at gain
        at its start, as warm_to gives it, g(t) = (1 - d) + d e^(-t/T) with e^(-t/T) factored
        into the first tick's and the (cached) ones of the block's shape."""
        key = tuple(ticks)
        shape = self._gain_shapes.get(key)
        if shape is None:
            starts = np.cumsum([0, *ticks[:-1]]) * self.dt
            shape = np.repeat(np.exp(-starts / self.p.thermal_time_constant_s), ticks)
            self._gain_shapes[key] = shape
        d = self.p.thermal_gain_drift_percent / 100.0
        return (1.0 - d) + (d * math.exp(-first_step * self.dt / self.p.thermal_time_constant_s)) * shape

    def plant_powers(
        self, length: int
    ) -> tuple[np.ndarray, np.ndarray, np.ndarray, np.ndarray, np.ndarray, np.ndarray]:
        """For the current rate, j = 0..length: Phi^j, Gamma_j (the sum of Phi^i Gamma, i < j), and
        their outputs c Phi^j, c Gamma_j, so that x[j] = Phi^j x[0] + Gamma_j u for a held u; and
        [Phi^j Gamma_j] and [c Phi^j  c Gamma_j], which take [x[0], u] at once."""
        table = self._powers.get(self.rate)
        if table is None or len(table[0]) <= length:
            n = max(length, 2 * (len(table[0]) - 1) if table is not None else 0, _STEPPED_POWERS)
            phi, gamma = np.array(self.phi), np.array(self.gamma)
            p = np.empty((n + 1, *phi.shape))
            g = np.empty((n + 1, gamma.size))
            if table is None:
                p[0], g[0] = np.eye(gamma.size), 0.0
                m = 0
            else:  # a longer table for a run_periods block: the powers already made are kept as they are
                m = len(table[0]) - 1
                p[: m + 1], g[: m + 1] = table[0], table[1]
            for j in range(m, min(n, _STEPPED_POWERS)):  # the powers as the steps compound them
                p[j + 1] = phi @ p[j]
                g[j + 1] = phi @ g[j] + gamma
            m = max(m, min(n, _STEPPED_POWERS))
            while m < n:  # beyond, by doubling: Phi^(m+i) = Phi^m Phi^i, Gamma_(m+i) = Gamma_m + Phi^m Gamma_i
                k = min(m, n - m)
                p[m + 1 : m + k + 1] = p[m] @ p[1 : k + 1]
                g[m + 1 : m + k + 1] = g[1 : k + 1] @ p[m].T + g[m]
                m += k
            c = np.array(self.c)
            cp, cg = p.transpose(0, 2, 1) @ c, g @ c
            table = (p, g, cp, cg, np.concatenate([p, g[:, :, None]], axis=2), np.column_stack([cp, cg]))
            self._powers[self.rate] = table
        return table

    def block_map(self, length: int, changes: tuple[int, ...] = ()) -> np.ndarray:
        """For the current rate: the matrix that takes [x[0], u, du_1 .. du_m] (u held from step 0, and
        moved by du_i from step changes[i] on) to the plant's outputs after steps 1 .. length and its
        state after the last: [c Phi^j  c Gamma_j] stacked on [Phi^length  Gamma_length], and for a
        move at step c the step response from c, c Gamma_(j-c), over Gamma_(length-c) (linearity).
        One product per block (cached: a block's changes fall at the same steps, the setpoint's
        delay after each command tick)."""
        key = (self.rate, length, changes)
        m = self._block_maps.get(key)
        if m is None:
            _, g, _, cg, pu, cpu = self.plant_powers(length)
            m = np.zeros((length + g.shape[1], pu.shape[2] + len(changes)))
            m[:length, : pu.shape[2]] = cpu[1 : length + 1]
            m[length:, : pu.shape[2]] = pu[length]
            for i, c in enumerate(changes):
                m[c:length, pu.shape[2] + i] = cg[1 : length - c + 1]
                m[length:, pu.shape[2] + i] = g[length - c]
            if len(self._block_maps) >= _BLOCK_MAPS:
                self._block_maps.clear()
            self._block_maps[key] = m
        return m

    def follow(self, y_deg: np.ndarray) -> list[float]:
        """The rotor over len(y_deg) - 1 steps with no load, given the plant's output y_ref after
        every step (y_deg[0] is the output before the first, as step keeps it); the rotor after
        every step is returned (element 0: where it starts) and becomes the state.

        step's recurrence with no load, in plain floats: a command period is ~100 steps, and a
        numpy call on them costs as much as a dozen steps in Python (a closed form per regime run
        took 20-40 us a block in 2-4 runs, this 18-24 us). A stuck rotor whose demand stays within
        the hold over the whole block is found with one numpy screen and held at once.
        """
        dt, inv_tau, dz, vmax, brk = self.dt, self.inv_tau, self.dead_zone_deg_s, self.v_max_deg_s, self.breakaway_deg_s
        up, down = self.up, self.down
        r, stuck, v = self.rotor_deg, self.stuck, self.speed_deg_s
        if stuck:
            v_ref = (y_deg[1:] - y_deg[:-1]) / dt
            kv = v_ref * np.where(v_ref > 0.0, up, down)
            lag = y_deg[:-1] - r
            demand = kv + lag * inv_tau
            # stuck, it stays stuck while |demand| <= max(breakaway, dead band) (step: v = 0, magnitude <= 0)
            if demand.max() <= self.hold_deg_s and demand.min() >= -self.hold_deg_s:
                self.y_ref_deg, self.speed_deg_s = float(y_deg[-1]), 0.0
                return [r] * len(y_deg)
        ys = y_deg.tolist()
        out = [r]
        append = out.append
        prev, v_min = ys[0], -vmax
        for y in ys[1:]:
            v_ref = (y - prev) / dt
            if v_ref > 0.0:
                demand = v_ref * up + (prev - r) * inv_tau
            else:
                demand = v_ref * down + (prev - r) * inv_tau
            prev = y
            # step's |demand| - dead band and its sign, written out for each sign (the same floats)
            if demand > 0.0:
                if stuck and demand <= brk:
                    v = 0.0
                else:
                    v = demand - dz
                    if v <= 0.0:
                        stuck, v = True, 0.0
                    else:
                        stuck = False
                        if v > vmax:
                            v = vmax
            elif stuck and demand >= -brk:
                v = 0.0
            else:
                v = demand + dz
                if v >= 0.0:
                    stuck, v = True, 0.0
                else:
                    stuck = False
                    if v < v_min:
                        v = v_min
            r += v * dt
            append(r)
        self.rotor_deg, self.y_ref_deg, self.speed_deg_s, self.stuck = r, prev, v, stuck
        return out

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
