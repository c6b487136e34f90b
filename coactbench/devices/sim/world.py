"""The simulated rig's physics (DESIGN 5), stepped at `sim.physics_hz` under the sample ticks.

- USM + driver: the rig's T(s), exact ZOH discretisation at the physics step, its delay as a
  whole number of physics steps (rounded: at 10 kHz the delay is exact to 50 us), fed the
  latest setpoint; the constraint angle is its output plus any slip.
- Holding torque: when the contact torque exceeds it, the constraint is back-driven (slips)
  so the torque stays at the holding torque. Disabled, the USM is self-locking.
- Link: J*dw/dt = tau_hand + tau_contact - tau_friction; Coulomb friction is applied
  implicitly (stick when the step's impulse cannot overcome it), so it never chatters.
- Contact: a spring-damper at the tip when |link - constraint| exceeds the max clearance.
- Hand: an impedance pulling the link towards the script's target (devices/sim/hand.py).
- Sensors: quantised encoders; the force sensor (hand-link force at the tip on the rig's
  axis) with white noise, a 0.5 % FS bow and saturation at its range.

Everything is in SI inside (rad, rad/s, N*m); the plant works in degrees as the driver does.
The hot loop uses plain floats: at 10 kHz, numpy scalars would cost more than the physics.
"""

from __future__ import annotations

import math
from collections import deque

import numpy as np
from scipy import linalg, signal

from ...rig import RigConfig
from .hand import Hand

DEG = math.pi / 180.0


class World:
    """The physics of one simulated rig; advanced by the clock, read by the simulated devices."""

    def __init__(self, rig: RigConfig, hand: Hand, seed: int):
        sim = rig.sim
        self.rig = rig
        self.hand = hand
        self.dt = 1.0 / sim.physics_hz
        self.rng = np.random.default_rng(seed)
        r = rig.geometry.link_radius_m
        self.radius_m = r
        self.inertia = rig.link_inertia_kg_m2
        # tip quantities -> joint quantities: k_rot = k_tip * r^2, torque = force * r
        self.friction_n_m = sim.coulomb_friction_n * r
        self.viscous_n_m_s = sim.viscous_damping_n_s_per_m * r * r
        self.k_contact = sim.contact_stiffness_n_per_mm * 1000.0 * r * r
        self.b_contact = sim.contact_damping_n_s_per_m * r * r
        self.k_hand = sim.hand_stiffness_n_per_mm * 1000.0 * r * r
        self.b_hand = sim.hand_damping_n_s_per_m * r * r
        self.clearance_rad = rig.geometry.max_clearance_deg * DEG
        self.holding_n_m = rig.usm.holding_torque_n_m
        self.usm_res_deg = rig.usm.encoder_resolution_deg
        self.link_res_deg = rig.link_encoder.resolution_deg
        fs = rig.force_sensor
        self.force_axis = fs.axis_index
        self.force_range_n = fs.range_n
        self.force_bow_n = fs.nonlinearity_percent_fs / 100.0 * fs.range_n
        self.force_noise_n = sim.force_noise_n

        # USM + driver plant, state space in degrees
        a, b, c, d = signal.tf2ss(sim.plant.num, sim.plant.den)
        n = a.shape[0]
        big = np.zeros((n + 1, n + 1))
        big[:n, :n], big[:n, n:] = a * self.dt, b * self.dt
        e = linalg.expm(big)
        self.phi = [list(map(float, row)) for row in e[:n, :n]]
        self.gamma = [float(v) for v in e[:n, n]]
        self.c = [float(v) for v in c[0]]
        self.d = float(d[0, 0])
        self.n = n
        self.x = [0.0] * n
        self.delay_steps = int(round(sim.plant.delay_s / self.dt))
        self.u_queue: deque[float] = deque([0.0] * self.delay_steps)

        # state
        self.t_s = 0.0
        self.steps = 0
        self.setpoint_deg = 0.0
        self.enabled = False
        self.link_rad = 0.0
        self.link_w = 0.0
        self.plant_deg = 0.0
        self.slip_rad = 0.0
        self.constraint_rad = 0.0
        self.constraint_w = 0.0
        self.hand_force_n = 0.0
        self.contact_force_n = 0.0
        self.contact = False
        self.slipping = False
        self.slip_latch = False
        self.usm_zero_deg = 0.0
        self.link_zero_deg = 0.0
        self._noise: list[list[float]] = []
        self._noise_i = 0

    # ---- driven by the devices -------------------------------------------------------------
    def set_setpoint(self, setpoint_deg: float) -> None:
        self.setpoint_deg = setpoint_deg + self.usm_zero_deg

    def set_enabled(self, on: bool) -> None:
        if on and not self.enabled:
            # the driver takes over from where the (self-locked) constraint stands
            self._reset_plant(self.constraint_rad / DEG - self.slip_rad / DEG)
            self.setpoint_deg = self.constraint_rad / DEG
        self.enabled = on

    def zero(self) -> None:
        self.usm_zero_deg = self.constraint_rad / DEG
        self.link_zero_deg = self.link_rad / DEG

    def _reset_plant(self, output_deg: float) -> None:
        # steady state of the plant at this output: x = -A^-1 B u with u = output / dc_gain
        num, den = self.rig.sim.plant.num, self.rig.sim.plant.den
        dc = num[-1] / den[-1]
        u = output_deg / dc if dc else 0.0
        a, b, _, _ = signal.tf2ss(num, den)
        self.x = [float(v) for v in -np.linalg.solve(a, b[:, 0] * u)]
        self.u_queue = deque([u] * self.delay_steps)

    # ---- physics ---------------------------------------------------------------------------
    def advance_to(self, t_s: float) -> None:
        """Step the physics until t_s (s since the start)."""
        n_steps = int(round(t_s / self.dt)) - self.steps
        if n_steps <= 0:
            return
        target = self.hand.target(self.steps * self.dt, self.link_rad, self.contact)
        self._step_many(n_steps, target)

    def _step_many(self, n_steps: int, target) -> None:
        dt, inv_j = self.dt, 1.0 / self.inertia
        phi, gamma, c, x, nx = self.phi, self.gamma, self.c, self.x, self.n
        q = self.u_queue
        clr, kc, bc = self.clearance_rad, self.k_contact, self.b_contact
        kh, bh = self.k_hand, self.b_hand
        hold, fric_imp = self.holding_n_m, self.friction_n_m * dt * inv_j
        visc = 1.0 / (1.0 + dt * self.viscous_n_m_s * inv_j)
        th, w = self.link_rad, self.link_w
        slip = self.slip_rad
        c_prev = self.constraint_rad
        enabled = self.enabled
        u_now = self.setpoint_deg
        tgt_p = target.position_rad if target is not None else 0.0
        tgt_v = target.velocity_rad_s if target is not None else 0.0
        holding_hand = target is not None
        tau_h = tau_c = 0.0
        contact = slipping = False
        for i in range(n_steps):
            # USM + driver plant (self-locked when disabled: the state stays put)
            if enabled:
                if q:
                    q.append(u_now)
                    u = q.popleft()
                else:
                    u = u_now
                if nx == 2:
                    x0, x1 = x
                    x[0] = phi[0][0] * x0 + phi[0][1] * x1 + gamma[0] * u
                    x[1] = phi[1][0] * x0 + phi[1][1] * x1 + gamma[1] * u
                else:
                    old = list(x)
                    for r_ in range(nx):
                        acc = gamma[r_] * u
                        row = phi[r_]
                        for k in range(nx):
                            acc += row[k] * old[k]
                        x[r_] = acc
                plant_deg = c[0] * x[0] + (c[1] * x[1] if nx > 1 else 0.0)
                if nx > 2:
                    plant_deg = sum(ck * xk for ck, xk in zip(c, x))
                plant_rad = plant_deg * DEG
            else:
                plant_rad = c_prev - slip
            cons = plant_rad + slip
            cons_w = (cons - c_prev) / dt
            c_prev = cons
            # contact over the clearance, compressive only
            gap = th - cons
            tau_c = 0.0
            if gap > clr:
                tau_c = -(kc * (gap - clr) + bc * (w - cons_w))
                if tau_c > 0.0:
                    tau_c = 0.0
            elif gap < -clr:
                tau_c = -(kc * (gap + clr) + bc * (w - cons_w))
                if tau_c < 0.0:
                    tau_c = 0.0
            if tau_c != 0.0:
                contact = True
                if tau_c > hold or tau_c < -hold:
                    # the USM is back-driven: the constraint gives way so the torque stays at hold
                    lim = hold if tau_c > 0 else -hold
                    excess = (tau_c - lim) / kc
                    slip -= excess
                    cons -= excess
                    c_prev = cons
                    tau_c = lim
                    slipping = True
            # the hand
            if holding_hand:
                tau_h = kh * (tgt_p + tgt_v * (i * dt) - th) + bh * (tgt_v - w)
            # link: explicit forces, implicit viscous and Coulomb friction
            w_free = (w + dt * inv_j * (tau_h + tau_c)) * visc
            if w_free > fric_imp:
                w = w_free - fric_imp
            elif w_free < -fric_imp:
                w = w_free + fric_imp
            else:
                w = 0.0
            th += w * dt
        self.x = x
        self.link_rad, self.link_w = th, w
        self.slip_rad = slip
        self.constraint_w = (c_prev - self.constraint_rad) / (n_steps * dt)
        self.constraint_rad = c_prev
        self.hand_force_n = tau_h / self.radius_m
        self.contact_force_n = -tau_c / self.radius_m
        self.contact = contact
        self.slipping = slipping
        self.slip_latch = self.slip_latch or slipping
        self.steps += n_steps
        self.t_s = self.steps * dt

    # ---- sensors ---------------------------------------------------------------------------
    def usm_deg(self) -> float:
        res = self.usm_res_deg
        return round((self.constraint_rad / DEG - self.usm_zero_deg) / res) * res

    def link_deg(self) -> float:
        res = self.link_res_deg
        return round((self.link_rad / DEG - self.link_zero_deg) / res) * res

    def force_n(self) -> tuple[float, float, float]:
        """The hand-link force at the tip on the sensor's axis, as the sensor reports it."""
        if self._noise_i >= len(self._noise):
            # drawing noise in blocks: one rng call per sample would cost more than the physics
            self._noise = self.rng.normal(0.0, self.force_noise_n, (4096, 3)).tolist()
            self._noise_i = 0
        noise = self._noise[self._noise_i]
        self._noise_i += 1
        true = self.hand_force_n
        rng_n = self.force_range_n
        # a symmetric bow that peaks at the non-linearity spec at half range
        x = min(abs(true) / rng_n, 1.0)
        bowed = true + math.copysign(4.0 * self.force_bow_n * x * (1.0 - x), true)
        out = list(noise)
        out[self.force_axis] += bowed
        return tuple(min(max(v, -rng_n), rng_n) for v in out)  # type: ignore[return-value]

    def take_slip(self) -> bool:
        """Whether the USM slipped since the last call (the board's overload flag)."""
        s, self.slip_latch = self.slip_latch, False
        return s

    TRUTH = {
        "link": "deg", "constraint": "deg", "link_velocity": "deg/s", "hand_force": "N",
        "contact_force": "N", "slip": "deg", "setpoint": "deg",
    }

    def truth(self) -> tuple[float, ...]:
        return (self.link_rad / DEG - self.link_zero_deg, self.constraint_rad / DEG - self.usm_zero_deg, self.link_w / DEG, self.hand_force_n,
                self.contact_force_n, self.slip_rad / DEG, self.setpoint_deg)
