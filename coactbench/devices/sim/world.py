"""The simulated rig's physics, at `sim.physics_hz` under the sample ticks (decision 0002).

- USM + driver: the rig's T(s), exact ZOH discretisation (coactbench.lti.zoh), its delay
  as a whole number of physics steps (rounded: at 10 kHz the delay is exact to 50 us), fed
  the latest setpoint; the constraint angle is its output plus any slip.
- Holding torque: when the contact torque exceeds it, the constraint is back-driven (slips)
  so the torque stays at the holding torque. Disabled, the USM is self-locking.
- Link: J*dw/dt = tau_hand + tau_contact - tau_friction; Coulomb friction is applied
  implicitly (stick when the step's impulse cannot overcome it), so it never chatters.
- Contact: a spring-damper at the tip when |link - constraint| exceeds the max clearance.
- Hand: an impedance pulling the link towards the script's target (devices/sim/hand.py).
- Sensors: quantised encoders; the force sensor (hand-link force at the tip on the rig's
  axis) with white noise, a 0.5 % FS bow and saturation at its range.

Speed: between sample ticks most of the time nothing is discontinuous (no contact within
reach, the link sliding one way, the delayed setpoint constant). Then the whole tick is one
exact step of the linear dynamics (matrix exponentials computed once), which is the limit
of infinitely fine stepping. Otherwise the tick is stepped at physics_hz. Everything is in SI
(rad, rad/s, N*m) except the plant, which works in degrees as the driver does. The hot loop
uses plain floats: numpy scalars would cost more than the physics.
"""

from __future__ import annotations

import math
from collections import deque
from typing import ClassVar

import numpy as np

from ... import lti
from ...rig import RigConfig
from .hand import Hand
from .usm import Rotor
from .variation import varied

DEG = math.pi / 180.0


class World:
    """The physics of one simulated rig; advanced by the clock, read by the simulated devices."""

    def __init__(self, rig: RigConfig, hand: Hand, seed: int):
        # this run's own rig: the nominal one with its seeded scatter (devices/sim/variation.py)
        rig, self.variation = varied(rig, seed)
        sim = rig.sim
        self.rig = rig
        self.hand = hand
        self.dt = 1.0 / sim.physics_hz
        self.rng = np.random.default_rng(seed)
        r = rig.geometry.link_radius_m
        self.radius_m = r
        # tip quantities -> joint quantities: k_rot = k_tip * r^2, torque = force * r
        self.friction_n_m = sim.coulomb_friction_n * r
        self.viscous_n_m_s = sim.viscous_damping_n_s_per_m * r * r
        self.k_contact = sim.contact_stiffness_n_per_mm * 1000.0 * r * r
        self.b_contact = sim.contact_damping_n_s_per_m * r * r
        self._link_cache: dict[tuple[int, bool], tuple] = {}
        self._grip(hand)
        self.clearance_rad = rig.geometry.max_clearance_deg * DEG
        self.holding_n_m = rig.usm.holding_torque_n_m
        self.usm_res_deg = rig.usm.encoder_resolution_deg
        self.link_res_deg = rig.link_encoder.resolution_deg
        self.usm_enc, self.link_enc = sim.usm_encoder, sim.link_encoder
        # the encoders' jitter on a stream of its own: the force noise a seed gives stays the same
        self._jitter_rng = np.random.default_rng([int(seed), 0x0E2C0DE])
        self._jitter: list[list[float]] = [[], []]  # blocks of draws: the USM's encoder, the link's
        self._jitter_i = [0, 0]
        fs = rig.force_sensor
        self.force_axis = fs.axis_index
        self.force_range_n = fs.range_n
        self.force_bow_n = fs.nonlinearity_percent_fs / 100.0 * fs.range_n
        self.force_noise_n = sim.force_noise_n
        self.force_zero_n = list(self.variation.get("force_zero_n", (0.0, 0.0, 0.0)))

        # USM + driver plant, state space in degrees; Phi^k and Gamma_k cached per step count
        a, b, c, _d = lti.tf2ss(sim.plant.num, sim.plant.den)
        self._plant_ab = (a, b[:, 0])
        self.n = a.shape[0]
        self.c = [float(v) for v in c[0]]
        self._plant_cache: dict[int, tuple[list[list[float]], list[float]]] = {}
        self._last_plant_k = -1  # the tick length almost never changes
        self._last_plant: tuple[list[list[float]], list[float]] = ([], [])
        self.x = [0.0] * self.n
        # the nonlinear rotor behind the plant (devices/sim/usm.py), or none: the rotor is the plant's output
        self.rotor = None if sim.usm == "linear" else Rotor(sim.usm, a, b[:, 0], self.c, self.dt)
        self.delay_steps = int(round(sim.plant.delay_s / self.dt))
        self.u_delayed = 0.0  # the setpoint the plant sees now (after the delay)
        self.pending: deque[tuple[int, float]] = deque()  # (step it takes effect, value)

        # state
        self.t_s = 0.0
        self.steps = 0
        self.setpoint_deg = 0.0
        self.enabled = False
        self.link_rad = 0.0
        self.link_w = 0.0
        self.slip_rad = 0.0
        self.constraint_rad = 0.0
        self.constraint_w = 0.0
        self.hand_force_n = 0.0
        self.contact_force_n = 0.0
        self.contact = False
        self.slip_latch = False
        self.usm_zero_deg = 0.0
        self.link_zero_deg = 0.0
        self._noise: list[list[float]] = []
        self._noise_i = 0

    # ---- driven by the devices -------------------------------------------------------------
    def set_setpoint(self, setpoint_deg: float) -> None:
        value = setpoint_deg + self.usm_zero_deg
        if value != self.setpoint_deg:
            self.pending.append((self.steps + self.delay_steps, value))
        self.setpoint_deg = value

    def set_enabled(self, on: bool) -> None:
        if on and not self.enabled:
            # the driver takes over from where the (self-locked) constraint stands
            self._reset_plant(self.constraint_rad / DEG - self.slip_rad / DEG)
            self.setpoint_deg = self.constraint_rad / DEG
        if self.enabled and not on:
            # the run is over: the operator lets go of the link (the zero after the run reads no hand)
            self.hand = Hand()
            self._grip(self.hand)
            self.hand_force_n = 0.0
        self.enabled = on

    def _grip(self, hand: Hand) -> None:
        """The hand's impedance at the joint: its own grip if it brings one (this run's grip scatter
        applied), else the rig's; its mass moves with the link while attached."""
        sim, r = self.rig.sim, self.radius_m
        if hand.stiffness_n_per_mm is None:
            self.k_hand = sim.hand_stiffness_n_per_mm * 1000.0 * r * r
        else:
            scatter = float(self.variation.get("hand_stiffness_factor", 1.0))
            self.k_hand = hand.stiffness_n_per_mm * scatter * 1000.0 * r * r
        damping = sim.hand_damping_n_s_per_m if hand.damping_n_s_per_m is None else hand.damping_n_s_per_m
        self.b_hand = damping * r * r
        self.inertia = self.rig.link_inertia_kg_m2
        if hand.mass_kg is not None and hand.link_attached:
            self.inertia += hand.mass_kg * r * r
        self._link_cache.clear()  # the exact link steps depend on the inertia and the grip

    def zero(self) -> None:
        self.usm_zero_deg = self.constraint_rad / DEG
        self.link_zero_deg = self.link_rad / DEG

    def _reset_plant(self, output_deg: float) -> None:
        # steady state of the plant at this output: x = -A^-1 B u with u = output / dc_gain
        num, den = self.rig.sim.plant.num, self.rig.sim.plant.den
        dc = num[-1] / den[-1]
        u = output_deg / dc if dc else 0.0
        a, b = self._plant_ab
        self.x = [float(v) for v in -np.linalg.solve(a, b * u)]
        self.u_delayed = u
        self.pending.clear()
        if self.rotor is not None:
            self.rotor.reset(output_deg)

    def _plant(self, k: int) -> tuple[list[list[float]], list[float]]:
        if k == self._last_plant_k:
            return self._last_plant
        cached = self._plant_cache.get(k)
        if cached is None:
            phi, gamma = lti.zoh(*self._plant_ab, k * self.dt)
            cached = ([list(map(float, row)) for row in phi], [float(v) for v in gamma])
            self._plant_cache[k] = cached
        self._last_plant_k, self._last_plant = k, cached
        return cached

    def _link_exact(self, k: int, attached_hand: bool) -> tuple:
        """Exact step over k physics steps of the sliding link: x' = A x + B (c + r s)."""
        key = (k, attached_hand)
        cached = self._link_cache.get(key)
        if cached is None:
            j = self.inertia
            kh, bh = (self.k_hand, self.b_hand) if attached_hand else (0.0, 0.0)
            m = np.zeros((4, 4))
            m[0, 1] = 1.0
            m[1, 0], m[1, 1], m[1, 2] = -kh / j, -(bh + self.viscous_n_m_s) / j, 1.0 / j
            m[2, 3] = 1.0
            e = lti.expm(m * k * self.dt)
            cached = tuple(float(v) for v in e[:2, :].ravel())
            self._link_cache[key] = cached
        return cached

    # ---- physics ---------------------------------------------------------------------------
    def advance_to(self, t_s: float) -> None:
        """Step the physics until t_s (s since the start)."""
        n_steps = int(round(t_s / self.dt)) - self.steps
        if n_steps <= 0:
            return
        target = self.hand.target(self.steps * self.dt, self.link_rad, self.contact)
        if self.rotor is not None:
            self.rotor.warm_to(self.t_s)
        if not self._try_exact(n_steps, target):
            self._step_fine(n_steps, target)
        self.steps += n_steps
        self.t_s = self.steps * self.dt

    def _output_deg(self) -> float:
        return sum(ci * xi for ci, xi in zip(self.c, self.x))

    def _try_exact(self, n_steps: int, target) -> bool:
        """One exact step for the whole tick when nothing discontinuous can happen in it."""
        s0 = self.steps
        pending = self.pending
        while pending and pending[0][0] <= s0:
            self.u_delayed = pending.popleft()[1]
        if pending and pending[0][0] < s0 + n_steps:
            return False
        if self.enabled and self.rotor is not None:
            return False  # the rotor's characteristic is not linear: it is stepped finely
        span = n_steps * self.dt
        w0 = self.link_w
        attached = self.hand.link_attached
        if attached:
            # any contact within reach of this tick's motion needs the fine steps
            reach = (abs(w0) + abs(self.constraint_w)) * span * 2.0 + 0.002
            if abs(self.link_rad - self.constraint_rad) + reach >= self.clearance_rad:
                return False
        holding = target is not None
        if w0 == 0.0 and not holding:
            link_next = (self.link_rad, 0.0)  # a free link at rest stays at rest
            tau_h = 0.0
        elif w0 == 0.0:
            return False  # sticking or breaking away: Coulomb friction needs the fine steps
        else:
            sgn = 1.0 if w0 > 0 else -1.0
            e00, e01, e02, e03, e10, e11, e12, e13 = self._link_exact(n_steps, holding)
            p, v = (target.position_rad, target.velocity_rad_s) if holding else (0.0, 0.0)
            kh, bh = self.k_hand, self.b_hand
            const = (kh * p + bh * v if holding else 0.0) - sgn * self.friction_n_m
            ramp = kh * v if holding else 0.0
            th0 = self.link_rad
            th1 = e00 * th0 + e01 * w0 + e02 * const + e03 * ramp
            w1 = e10 * th0 + e11 * w0 + e12 * const + e13 * ramp
            if w1 * sgn <= 0.0:
                return False  # the link stops or turns within the tick
            link_next = (th1, w1)
            tau_h = kh * (p + v * span - th1) + bh * (v - w1) if holding else 0.0
        if self.enabled:
            phi, gamma = self._plant(n_steps)
            x, u, c = self.x, self.u_delayed, self.c
            if self.n == 2:
                x0, x1 = x
                x[0] = phi[0][0] * x0 + phi[0][1] * x1 + gamma[0] * u
                x[1] = phi[1][0] * x0 + phi[1][1] * x1 + gamma[1] * u
                cons = (c[0] * x[0] + c[1] * x[1]) * DEG + self.slip_rad
            else:
                self.x = [sum(row[k] * x[k] for k in range(self.n)) + g * u for row, g in zip(phi, gamma)]
                cons = self._output_deg() * DEG + self.slip_rad
        else:
            cons = self.constraint_rad
        self.constraint_w = (cons - self.constraint_rad) / span
        self.constraint_rad = cons
        self.link_rad, self.link_w = link_next
        self.hand_force_n = tau_h / self.radius_m
        self.contact_force_n = 0.0
        self.contact = False
        return True

    def _step_fine(self, n_steps: int, target) -> None:
        dt, inv_j = self.dt, 1.0 / self.inertia
        (phi, gamma), c, x, nx = self._plant(1), self.c, self.x, self.n
        pending = self.pending
        # a detached link (step, mls) never meets the constraint
        clr = self.clearance_rad if self.hand.link_attached else math.inf
        kc, bc = self.k_contact, self.b_contact
        kh, bh = self.k_hand, self.b_hand
        hold, fric_imp = self.holding_n_m, self.friction_n_m * dt * inv_j
        visc = 1.0 / (1.0 + dt * self.viscous_n_m_s * inv_j)
        th, w = self.link_rad, self.link_w
        slip = self.slip_rad
        c_prev = self.constraint_rad
        enabled = self.enabled
        u = self.u_delayed
        s0 = self.steps
        tgt_p = target.position_rad if target is not None else 0.0
        tgt_v = target.velocity_rad_s if target is not None else 0.0
        holding_hand = target is not None
        tau_h = tau_c = 0.0
        contact = slipping = False
        rotor = self.rotor
        for i in range(n_steps):
            # USM + driver plant (self-locked when disabled: the state stays put)
            if enabled:
                while pending and pending[0][0] <= s0 + i:
                    u = pending.popleft()[1]
                if rotor is not None:
                    # the constraint bears the link's reaction, -tau_c
                    cons = rotor.step(x, u, -tau_c) * DEG + slip
                elif nx == 2:
                    x0, x1 = x
                    x[0] = phi[0][0] * x0 + phi[0][1] * x1 + gamma[0] * u
                    x[1] = phi[1][0] * x0 + phi[1][1] * x1 + gamma[1] * u
                    plant_deg = c[0] * x[0] + c[1] * x[1]
                else:
                    x[:] = [sum(row[k] * x[k] for k in range(nx)) + g * u for row, g in zip(phi, gamma)]
                    plant_deg = sum(ck * xk for ck, xk in zip(c, x))
                if rotor is None:
                    cons = plant_deg * DEG + slip
            else:
                cons = c_prev
            cons_w = (cons - c_prev) / dt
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
                    tau_c = lim
                    slipping = True
            c_prev = cons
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
        self.u_delayed = u
        self.link_rad, self.link_w = th, w
        self.slip_rad = slip
        self.constraint_w = (c_prev - self.constraint_rad) / (n_steps * dt)
        self.constraint_rad = c_prev
        self.hand_force_n = tau_h / self.radius_m
        self.contact_force_n = -tau_c / self.radius_m
        self.contact = contact
        self.slip_latch = self.slip_latch or slipping

    # ---- sensors ---------------------------------------------------------------------------
    def usm_deg(self) -> float:
        return self._encoder(self.constraint_rad, self.usm_zero_deg, self.usm_res_deg, self.usm_enc, 0)

    def link_deg(self) -> float:
        return self._encoder(self.link_rad, self.link_zero_deg, self.link_res_deg, self.link_enc, 1)

    def _encoder(self, angle_rad: float, zero_deg: float, res_deg: float, enc, which: int) -> float:
        """A reading: the angle, its once-per-revolution error and its jitter, counted in whole counts."""
        deg = angle_rad / DEG - zero_deg
        if enc.eccentricity_deg:
            deg += enc.eccentricity_deg * math.sin(angle_rad + enc.eccentricity_phase_deg * DEG)
        if enc.jitter_counts:
            block, i = self._jitter[which], self._jitter_i[which]
            if i >= len(block):
                block = self._jitter[which] = self._jitter_rng.normal(0.0, 1.0, 4096).tolist()
                i = 0
            deg += enc.jitter_counts * res_deg * block[i]
            self._jitter_i[which] = i + 1
        return round(deg / res_deg) * res_deg

    def force_n(self) -> tuple[float, float, float]:
        """The hand-link force at the tip on the sensor's axis, as the sensor reports it."""
        if self._noise_i >= len(self._noise):
            # drawing noise in blocks: one rng call per sample would cost more than the physics
            self._noise = self.rng.normal(0.0, self.force_noise_n, (4096, 3)).tolist()
            self._noise_i = 0
        noise = self._noise[self._noise_i]
        self._noise_i += 1
        zero = self.force_zero_n
        out = [noise[0] + zero[0], noise[1] + zero[1], noise[2] + zero[2]]
        true = self.hand_force_n
        rng_n = self.force_range_n
        # a symmetric bow that peaks at the non-linearity spec at half range
        x = abs(true) / rng_n
        if x > 1.0:
            x = 1.0
        out[self.force_axis] += true + math.copysign(4.0 * self.force_bow_n * x * (1.0 - x), true)
        fx, fy, fz = out
        if -rng_n <= fx <= rng_n and -rng_n <= fy <= rng_n and -rng_n <= fz <= rng_n:
            return (fx, fy, fz)
        return (min(max(fx, -rng_n), rng_n), min(max(fy, -rng_n), rng_n), min(max(fz, -rng_n), rng_n))

    def take_slip(self) -> bool:
        """Whether the USM slipped since the last call (the board's overload flag)."""
        s, self.slip_latch = self.slip_latch, False
        return s

    TRUTH: ClassVar[dict[str, str]] = {
        "link": "deg",
        "constraint": "deg",
        "link_velocity": "deg/s",
        "hand_force": "N",
        "contact_force": "N",
        "slip": "deg",
        "setpoint": "deg",
    }

    def truth(self) -> tuple[float, ...]:
        return (
            self.link_rad / DEG - self.link_zero_deg,
            self.constraint_rad / DEG - self.usm_zero_deg,
            self.link_w / DEG,
            self.hand_force_n,
            self.contact_force_n,
            self.slip_rad / DEG,
            self.setpoint_deg - self.usm_zero_deg,
        )
