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
of infinitely fine stepping (with the nonlinear rotor enabled, the link takes that step beside
the rotor's own fine steps). Otherwise the tick is stepped at physics_hz. run_block takes a
command period at once (decision 0019), run_periods several under a law that reads nothing of
the rig: the plant's outputs in one product of cached powers, the rotor's steps over them
(Rotor.follow), the link tick by tick beside them, the readings over the block, all as the
per-tick path computes them. Everything is in SI (rad, rad/s, N*m) except the plant, which
works in degrees as the driver does. The hot loop uses plain floats: numpy scalars would cost
more than the physics.
"""

from __future__ import annotations

import itertools
import math
from collections import deque
from typing import Any, ClassVar, NamedTuple

import numpy as np

from ... import lti
from ...rig import RigConfig
from .hand import Hand, HandTarget
from .usm import Rotor
from .variation import varied

DEG = math.pi / 180.0
JITTER_BLOCK = NOISE_BLOCK = 4096  # random numbers are drawn this many at a time
# run_block's ticks: the per-tick reads take, each tick, the USM encoder's jitter once and the
# link encoder's twice (the board's feedback, then the link read); (draws, first position in the tick)
_JITTER_TAKES = ((1, 0), (2, 1))


class BlockRecord(NamedTuple):
    """run_block's samples, one per tick: as the per-tick reads give them."""

    usm_deg: list[float]
    link_deg: list[float]
    force_n: list[tuple[float, float, float]]  # less the sensor's zero (run_block's zero_n)
    slip: list[bool]
    truth: list[tuple[float, ...]]  # World.TRUTH's channels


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
        self._jitter_np: list[np.ndarray] = [np.empty(0), np.empty(0)]  # the same blocks, for run_block
        self._jitter_i = [0, 0]
        fs = rig.force_sensor
        self.force_axis = fs.axis_index
        self.force_range_n = fs.range_n
        self.force_bow_n = fs.nonlinearity_percent_fs / 100.0 * fs.range_n
        self.force_noise_n = sim.force_noise_n
        self.force_zero_n = list(self.variation.get("force_zero_n", (0.0, 0.0, 0.0)))
        self._force_zero_np = np.array(self.force_zero_n)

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
        self._noise_np = np.empty((0, 3))  # the same block, for run_block
        self._noise_i = 0
        # run_block's state at the start of the last block (keep takes the block back), and the
        # generators' states before the block drew from them
        self._snap: tuple | None = None
        self._due_s: float | None = None  # where the clock's last wait put the world (defer_to)
        self._zero_n = (0.0, 0.0, 0.0)  # the force sensor's zero, taken off run_block's readings
        self._snap_rng: dict[str, Any] = {}

    # ---- driven by the devices -------------------------------------------------------------
    def set_setpoint(self, setpoint_deg: float) -> None:
        self._queue_setpoint(setpoint_deg, self.steps)

    def _queue_setpoint(self, setpoint_deg: float, at_step: int) -> None:
        """The setpoint sent at physics step at_step: the plant sees it a delay later."""
        value = setpoint_deg + self.usm_zero_deg
        if value != self.setpoint_deg:
            self.pending.append((at_step + self.delay_steps, value))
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
    def defer_to(self, t_s: float) -> None:
        """The clock's wait: the world is due at t_s, and gets there at the next catch_up (or run_block)."""
        self._due_s = t_s

    def catch_up(self) -> None:
        if self._due_s is not None:
            t_s, self._due_s = self._due_s, None
            self.advance_to(t_s)

    def advance_to(self, t_s: float) -> None:
        """Step the physics until t_s (s since the start)."""
        n_steps = int(round(t_s / self.dt)) - self.steps
        if n_steps <= 0:
            return
        self._advance(n_steps)

    def _advance(self, n_steps: int) -> None:
        """One sample tick of n_steps physics steps: exact where it can be, else fine."""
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
        """One exact step for the whole tick when nothing discontinuous can happen in it.

        With the rotor enabled the USM is stepped finely on its own (without contact it bears no
        load), and the link takes its exact step beside it when no contact is within reach of
        the rotor's own excursion over the tick."""
        s0 = self.steps
        pending = self.pending
        while pending and pending[0][0] <= s0:
            self.u_delayed = pending.popleft()[1]
        rotor_on = self.enabled and self.rotor is not None
        if not rotor_on and pending and pending[0][0] < s0 + n_steps:
            return False
        if not rotor_on:
            link = self._link_tick(n_steps, target, abs(self.constraint_w), 0.0)
            if link is None:
                return False
        else:
            # the link alone first: a contact in reach of the link's own motion needs no rotor steps to see
            if self._link_tick(n_steps, target, 0.0, 0.0) is None:
                return False
            saved = self._usm_save()
            r = self._usm_fine(n_steps)
            r0 = r[0]
            link = self._link_tick(n_steps, target, 0.0, max(abs(v - r0) for v in r) * DEG)
            if link is None:
                self._usm_restore(saved)
                return False
        if rotor_on:
            cons = r[-1] * DEG + self.slip_rad
        elif self.enabled:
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
        self._exact_done(n_steps, cons, link)
        return True

    def _exact_done(self, n_steps: int, cons: float, link: tuple[float, float, float]) -> None:
        span = n_steps * self.dt
        self.constraint_w = (cons - self.constraint_rad) / span
        self.constraint_rad = cons
        self.link_rad, self.link_w, tau_h = link
        self.hand_force_n = tau_h / self.radius_m
        self.contact_force_n = 0.0
        self.contact = False

    def _link_tick(
        self, n_steps: int, target, constraint_w_abs: float, constraint_reach_rad: float
    ) -> tuple[float, float, float] | None:
        """The link's exact step over a tick, (angle, speed, hand torque), or None when it needs the
        fine steps: a contact within reach of the tick's motion, sticking, breaking away, stopping.

        The constraint's part of the reach is its speed (constraint_w_abs, over twice the tick)
        or its excursion over the tick as stepped (constraint_reach_rad)."""
        span = n_steps * self.dt
        w0 = self.link_w
        if self.hand.link_attached:
            reach = (abs(w0) + constraint_w_abs) * span * 2.0 + 0.002 + constraint_reach_rad
            if abs(self.link_rad - self.constraint_rad) + reach >= self.clearance_rad:
                return None
        holding = target is not None
        if w0 == 0.0 and not holding:
            return (self.link_rad, 0.0, 0.0)  # a free link at rest stays at rest
        if w0 == 0.0:
            return None  # sticking or breaking away: Coulomb friction needs the fine steps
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
            return None  # the link stops or turns within the tick
        return (th1, w1, kh * (p + v * span - th1) + bh * (v - w1) if holding else 0.0)

    # ---- the USM on its own (no contact, no load) ---------------------------------------------
    def _usm_save(self) -> tuple:
        r = self.rotor
        assert r is not None
        return (list(self.x), self.u_delayed, list(self.pending), r.rotor_deg, r.y_ref_deg, r.speed_deg_s, r.stuck)

    def _usm_restore(self, saved: tuple) -> None:
        r = self.rotor
        assert r is not None
        x, self.u_delayed, pending, r.rotor_deg, r.y_ref_deg, r.speed_deg_s, r.stuck = saved
        self.x = list(x)
        self.pending = deque(pending)

    def _usm_fine(self, n_steps: int) -> list[float]:
        """The plant and the rotor over n_steps physics steps, one at a time; the rotor (deg) before and after each."""
        rotor, x, pending, s0 = self.rotor, self.x, self.pending, self.steps
        assert rotor is not None
        u = self.u_delayed
        out = [rotor.rotor_deg]
        for i in range(n_steps):
            while pending and pending[0][0] <= s0 + i:
                u = pending.popleft()[1]
            out.append(rotor.step(x, u, 0.0))
        self.u_delayed = u
        return out

    def _usm_run(self, ticks: list[int], first_step: int) -> list[float]:
        """The plant and the rotor over these ticks' physics steps from first_step at once
        (Rotor.follow); the rotor (deg) before and after every step. Each tick has the thermal
        drift of its start, as _advance gives it; the USM's state becomes that after the last tick."""
        rotor = self.rotor
        assert rotor is not None
        dt, s0 = self.dt, first_step
        n = sum(ticks)
        rotor.warm_to(s0 * dt)
        # the bandwidth factor falls with time, rounded: the same at both ends is the same throughout
        changes: list[tuple[int, float]] = []  # (step, time) where a tick's factor differs from the last
        if rotor.drift_at((s0 + n - ticks[-1]) * dt)[1] != rotor.rate:
            rate, start = rotor.rate, s0
            for k in ticks[:-1]:
                start += k
                if rotor.drift_at(start * dt)[1] != rate:
                    rate = rotor.drift_at(start * dt)[1]
                    changes.append((start - s0, start * dt))
        changes.append((n, 0.0))
        y = np.empty(n + 1)
        y[0] = rotor.y_ref_deg
        u, pending = self.u_delayed, self.pending
        while pending and pending[0][0] <= s0:
            u = pending.popleft()[1]
        if len(changes) == 1:
            # one discretisation over the block: the output is the held input's response plus,
            # for each change of the delayed setpoint at step c, the step response from c (linearity)
            u0, steps, moves = u, [], []  # where the delayed setpoint changes within the block, and by how much
            while pending and pending[0][0] < s0 + n:
                c, value = pending.popleft()
                steps.append(c - s0)
                moves.append(value - u)
                u = value
            # the outputs after each step and the state after the last, from [x, u, the moves] in one product
            out = rotor.block_map(n, tuple(steps)) @ [*self.x, u0, *moves]
            y[1:] = out[:n]
            x = out[n:]
        else:
            x = self._plant_segments(y, s0, n, changes)
            u = self.u_delayed
        gains = rotor.step_gains(s0, ticks)
        y[1:] *= gains
        self.x = x.tolist()
        self.u_delayed = u
        r = rotor.follow(y)
        rotor.gain = float(gains[-1])
        return r

    def _plant_segments(self, y: np.ndarray, s0: int, n: int, changes: list[tuple[int, float]]) -> np.ndarray:
        """The plant's output (before the gain) into y[1:], segment by segment: a block in which the
        bandwidth factor changes (at the steps in `changes`); the state after, u_delayed updated."""
        rotor = self.rotor
        assert rotor is not None
        x = np.array(self.x)
        u, pending = self.u_delayed, self.pending
        pos = change = 0
        while pos < n:
            if pos == changes[change][0]:
                rotor.warm_to(changes[change][1])
                change += 1
            while pending and pending[0][0] <= s0 + pos:
                u = pending.popleft()[1]
            stop = changes[change][0]
            if pending and pending[0][0] < s0 + stop:
                stop = pending[0][0] - s0
            length = stop - pos
            p, g, cp, cg, _, _ = rotor.plant_powers(length)
            y[pos + 1 : stop + 1] = cp[1 : length + 1] @ x + cg[1 : length + 1] * u
            x = p[length] @ x + g[length] * u
            pos = stop
        self.u_delayed = u
        return x

    def _step_fine(self, n_steps: int, target) -> None:
        """A tick of n_steps physics steps one at a time: the contact, the slip, the link's friction."""
        if self.enabled and self.rotor is not None and self.n == 2:
            self._step_fine_rotor(n_steps, target)
        else:
            self._step_fine_any(n_steps, target)

    def _step_fine_any(self, n_steps: int, target) -> None:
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

    def _step_fine_rotor(self, n_steps: int, target) -> None:
        """_step_fine with the USM enabled, the rotor on and the paper's two-state plant: Rotor.step
        written out in the loop with its state in locals (the same floats in the same order;
        the wall's contact ticks are all fine steps, and the call and attribute traffic was half
        of each step's cost)."""
        dt, inv_j = self.dt, 1.0 / self.inertia
        x = self.x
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
        u = self.u_delayed
        s0 = self.steps
        tgt_p = target.position_rad if target is not None else 0.0
        tgt_v = target.velocity_rad_s if target is not None else 0.0
        holding_hand = target is not None
        tau_h = tau_c = 0.0
        contact = slipping = False
        rotor = self.rotor
        assert rotor is not None and self.n == 2
        (p00, p01), (p10, p11) = rotor.phi
        g0, g1 = rotor.gamma
        c0, c1 = rotor.c
        gain, up, down, inv_tau = rotor.gain, rotor.up, rotor.down, rotor.inv_tau
        breakaway, dead_zone, stall, v_max = (
            rotor.breakaway_deg_s,
            rotor.dead_zone_deg_s,
            rotor.stall,
            rotor.v_max_deg_s,
        )
        copysign = math.copysign
        x0, x1 = x
        r, y_prev, stuck, v = rotor.rotor_deg, rotor.y_ref_deg, rotor.stuck, rotor.speed_deg_s
        for i in range(n_steps):
            while pending and pending[0][0] <= s0 + i:
                u = pending.popleft()[1]
            # Rotor.step(x, u, load) with load = -tau_c, the constraint bearing the link's reaction
            x0, x1 = p00 * x0 + p01 * x1 + g0 * u, p10 * x0 + p11 * x1 + g1 * u
            y_ref = gain * (c0 * x0 + c1 * x1)
            v_ref = (y_ref - y_prev) / dt
            demand = v_ref * (up if v_ref > 0.0 else down) + (y_prev - r) * inv_tau
            if stuck and abs(demand) <= breakaway:
                v = 0.0
            else:
                magnitude = abs(demand) - dead_zone
                stuck = magnitude <= 0.0
                v = 0.0 if stuck else copysign(magnitude, demand)
            load = -tau_c
            if v * load < 0.0:  # the load opposes the motion: the speed-torque line droops
                v *= max(0.0, 1.0 - abs(load) / stall)
            v = min(max(v, -v_max), v_max)
            r += v * dt
            y_prev = y_ref
            cons = r * DEG + slip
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
        x[0], x[1] = x0, x1
        rotor.rotor_deg, rotor.y_ref_deg, rotor.stuck, rotor.speed_deg_s = r, y_prev, stuck, v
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

    # ---- a command period at a time (decision 0019) ------------------------------------------
    def run_block(
        self, first_tick: int, n_ticks: int, sample_hz: float, setpoint_deg: float, zero_n=(0.0, 0.0, 0.0)
    ) -> BlockRecord:
        """What the per-tick loop does over ticks first_tick .. first_tick + n_ticks - 1 with one
        setpoint: advance to the first tick, send the setpoint, read; advance to each next tick,
        read. The USM's steps are taken at once (_usm_run) while the link can step exactly
        beside them; from the first tick it cannot, the ticks are stepped as _advance does."""
        self._begin((first_tick, [(n_ticks, setpoint_deg)], sample_hz, zero_n))
        return self._run_block(first_tick, n_ticks, sample_hz, setpoint_deg)

    def _begin(self, block: tuple) -> None:
        """A block's start: the clock's wait for its first tick (its steps are the block's first),
        and the state keep takes it back to."""
        self._due_s = None
        self._snap = self._snapshot(block)
        self._zero_n = block[3]
        self._snap_rng = {}

    def run_periods(
        self, first_tick: int, periods: list[tuple[int, float]], sample_hz: float, zero_n=(0.0, 0.0, 0.0)
    ) -> BlockRecord:
        """run_block over several command periods in a row, (ticks, setpoint) each, as the per-tick
        loop sends each setpoint at its period's first tick: for a control law that does not read
        the rig (the excitation kinds' setpoints). A still link off the hand (step, MLS,
        multisines) takes the whole at once: the plant's response to every setpoint by
        superposition, the rotor's steps in one run, one set of readings; else period by period."""
        self._begin((first_tick, periods, sample_hz, zero_n))
        n_total = sum(n for n, _ in periods)
        ticks = self._block_ticks(first_tick, n_total, sample_hz)
        if (
            0 not in ticks
            and self.enabled
            and self.rotor is not None
            and not self._contact_near(ticks[0])
            and self._link_still()
        ):
            at, i, setpoints = self.steps, 0, []
            for n, setpoint_deg in periods:
                self._queue_setpoint(setpoint_deg, at + ticks[i])  # after its first tick's steps
                setpoints += [self.setpoint_deg - self.usm_zero_deg] * n
                at += sum(ticks[i : i + n])
                i += n
            return self._still_block(ticks, setpoints)
        parts, tick = [], first_tick
        for n, setpoint_deg in periods:
            parts.append(self._run_block(tick, n, sample_hz, setpoint_deg))
            tick += n
        return BlockRecord(*([v for part in parts for v in getattr(part, f)] for f in BlockRecord._fields))

    def _run_block(self, first_tick: int, n_ticks: int, sample_hz: float, setpoint_deg: float) -> BlockRecord:
        """run_block after its snapshot (_begin)."""
        dt = self.dt
        ticks = self._block_ticks(first_tick, n_ticks, sample_hz)
        # the setpoint goes out after the first tick's steps; it reaches the plant a delay later
        self._queue_setpoint(setpoint_deg, self.steps + ticks[0])
        active = [k for k in ticks if k > 0]
        fast = bool(active) and self.enabled and self.rotor is not None and not self._contact_near(active[0])
        if fast and len(active) == n_ticks and self._link_still():
            return self._still_block(ticks)
        if fast:
            saved, first_step = self._usm_save(), self.steps
            r = self._usm_run(active, first_step)
            reach = self._excursions_rad(r, active) if self.hand.link_attached else [0.0] * len(active)
        rows: list[tuple[float, ...]] = []
        offset = j = 0
        target, have_target = None, False
        if fast and self.hand.link_attached and len(set(ticks)) == 1:
            j, target = self._hand_run(ticks[0], r, reach, rows)
            offset, have_target = j * ticks[0], j < n_ticks
        for k in ticks[j:]:
            if k > 0 and fast:
                if have_target:  # the tick _hand_run stopped at: its target is asked for once
                    have_target = False
                else:
                    target = self.hand.target(self.steps * dt, self.link_rad, self.contact)
                link = self._link_tick(k, target, 0.0, reach[j])
                if link is not None:
                    self._exact_done(k, r[offset + k] * DEG + self.slip_rad, link)
                else:
                    # from here on tick by tick: the USM back to this tick's start
                    fast = False
                    self._usm_restore(saved)
                    if j:
                        self._usm_run(active[:j], first_step)
                    assert self.rotor is not None
                    self.rotor.warm_to(self.t_s)
                    if not self._try_exact(k, target):
                        self._step_fine(k, target)
                self.steps += k
                self.t_s = self.steps * dt
            elif k > 0:
                self._advance(k)
            offset += k
            j += k > 0
            rows.append(
                (
                    self.constraint_rad,
                    self.link_rad,
                    self.link_w,
                    self.hand_force_n,
                    self.contact_force_n,
                    self.slip_rad,
                    self.slip_latch,  # the board's flag, read (and cleared) at every tick
                )
            )
            self.slip_latch = False
        cons, links, w, hand_f, contact_f, slip, flags = (list(c) for c in zip(*rows))
        return self._read_block(cons, links, w, hand_f, contact_f, slip, flags)

    def _hand_run(self, k: int, r_deg: list[float], reach: list[float], rows: list) -> tuple[int, HandTarget | None]:
        """run_block's ticks of k steps with the link in the hand, for as long as each takes the link's
        exact step (_link_tick's arithmetic, written out) beside the USM's run r_deg: their states
        are appended to rows. Returns how many ticks were done, and the target the hand gave for
        the first one that was not (None when all were)."""
        dt, span = self.dt, k * self.dt
        e00, e01, e02, e03, e10, e11, e12, e13 = self._link_exact(k, True)
        kh, bh, friction, clr = self.k_hand, self.b_hand, self.friction_n_m, self.clearance_rad
        slip, radius, target_of = self.slip_rad, self.radius_m, self.hand.target
        th, w, cons_prev, cw = self.link_rad, self.link_w, self.constraint_rad, self.constraint_w
        steps, contact, flag = self.steps, self.contact, self.slip_latch
        ends = r_deg[k::k]
        done, target, hand_force = 0, None, self.hand_force_n
        for m, end in enumerate(ends):
            target = target_of(steps * dt, th, contact)
            if target is None or w == 0.0:
                break
            if abs(th - cons_prev) + (abs(w) * span * 2.0 + 0.002 + reach[m]) >= clr:
                break  # a contact within reach
            sgn = 1.0 if w > 0 else -1.0
            p, v = target
            const = kh * p + bh * v - sgn * friction
            ramp = kh * v
            th1 = e00 * th + e01 * w + e02 * const + e03 * ramp
            w1 = e10 * th + e11 * w + e12 * const + e13 * ramp
            if w1 * sgn <= 0.0:
                break  # the link stops or turns within the tick
            hand_force = (kh * (p + v * span - th1) + bh * (v - w1)) / radius
            cons = end * DEG + slip
            cw = (cons - cons_prev) / span
            th, w, cons_prev, contact = th1, w1, cons, False
            steps += k
            rows.append((cons, th, w, hand_force, 0.0, slip, flag))
            flag = False
            done += 1
        else:
            target = None
        if done:
            self.link_rad, self.link_w, self.constraint_rad, self.constraint_w = th, w, cons_prev, cw
            self.hand_force_n, self.contact_force_n, self.contact = hand_force, 0.0, False
            self.steps, self.slip_latch = steps, False
            self.t_s = steps * dt
        return done, target

    def _link_still(self) -> bool:
        """Whether the link stays where it is through a block: off the hand (a hand whose target is
        the base's None), at rest; its exact step is then the identity (_link_tick)."""
        return not self.hand.link_attached and self.link_w == 0.0 and type(self.hand).target is Hand.target

    def _still_block(self, ticks: list[int], setpoints: list[float] | None = None) -> BlockRecord:
        """run_block with the link still (_link_still) and every tick stepping: the USM's steps at
        once, and each tick's end state as _exact_done leaves it, without a tick loop."""
        first_step = self.steps
        r = self._usm_run(ticks, first_step)
        slip = self.slip_rad
        k = ticks[0]
        ends = r[k::k] if ticks.count(k) == len(ticks) else [r[i] for i in itertools.accumulate(ticks)]
        cons = [v * DEG + slip for v in ends]  # each tick's last step
        last = cons[-2] if len(ticks) > 1 else self.constraint_rad
        self.constraint_w = (cons[-1] - last) / (ticks[-1] * self.dt)
        self.constraint_rad = cons[-1]
        self.hand_force_n = self.contact_force_n = 0.0
        self.contact = False
        self.steps = first_step + sum(ticks)
        self.t_s = self.steps * self.dt
        flags = [self.slip_latch] + [False] * (len(ticks) - 1)
        self.slip_latch = False
        return self._read_block(cons, self.link_rad, 0.0, 0.0, 0.0, self.slip_rad, flags, setpoints)

    def _block_ticks(self, first_tick: int, n_ticks: int, sample_hz: float) -> list[int]:
        """The physics steps of each tick, as advance_to counts them (a tick whose end rounds to a
        step already taken has none)."""
        dt, at = self.dt, self.steps
        last = first_tick + n_ticks - 1
        per_tick = round(1.0 / (sample_hz * dt))
        if (
            abs(1.0 / (sample_hz * dt) - per_tick) < 1e-9
            and int(round(first_tick / sample_hz / dt)) == first_tick * per_tick
            and int(round(last / sample_hz / dt)) == last * per_tick
            and at == (first_tick - 1) * per_tick
        ):
            # a whole number of steps per tick: every tick end is a multiple (the rounding is far below a step)
            return [per_tick] * n_ticks
        ticks = []
        for m in range(n_ticks):
            end = int(round((first_tick + m) / sample_hz / dt))
            ticks.append(max(end - at, 0))
            at = max(at, end)
        return ticks

    def keep(self, n_ticks: int) -> None:
        """Take the last run_block back to the state after its first n_ticks ticks (a stop there):
        the world, the hand and the random streams as the per-tick loop would have left them."""
        assert self._snap is not None
        state, rotor, hand, hand_vars, (first_tick, periods, sample_hz, zero_n) = self._snap
        rng_states = self._snap_rng
        self.__dict__.clear()
        self.__dict__.update(state)
        if rotor is not None and self.rotor is not None:
            self.rotor.__dict__.update(rotor)
        hand.__dict__.clear()
        hand.__dict__.update(hand_vars)
        if "force" in rng_states:
            self.rng.bit_generator.state = rng_states["force"]
        if "jitter" in rng_states:
            self._jitter_rng.bit_generator.state = rng_states["jitter"]
        kept, left = [], n_ticks
        for n, setpoint_deg in periods:  # the periods the stop reached, the last cut at the stop
            if left > 0:
                kept.append((min(n, left), setpoint_deg))
                left -= n
        if len(kept) == 1:
            self.run_block(first_tick, kept[0][0], sample_hz, kept[0][1], zero_n)
        elif kept:
            self.run_periods(first_tick, kept, sample_hz, zero_n)
        self._snap = None

    def _snapshot(self, block: tuple) -> tuple:
        state = dict(self.__dict__)
        state["_snap"] = None
        state["x"] = list(self.x)
        state["pending"] = deque(self.pending)
        state["_jitter"], state["_jitter_np"], state["_jitter_i"] = (
            list(self._jitter),
            list(self._jitter_np),
            list(self._jitter_i),
        )
        rotor = dict(self.rotor.__dict__) if self.rotor is not None else None
        return (state, rotor, self.hand, dict(vars(self.hand)), block)

    def _contact_near(self, n_steps: int) -> bool:
        """Whether the link alone may reach the constraint within a tick (or is at rest in the hand):
        then the block goes tick by tick, as it would fall back to at its first tick anyway."""
        if not self.hand.link_attached:
            return False
        w = self.link_w
        reach = abs(w) * (n_steps * self.dt) * 2.0 + 0.002
        return w == 0.0 or abs(self.link_rad - self.constraint_rad) + reach >= self.clearance_rad

    def _excursions_rad(self, r_deg: list[float], ticks: list[int]) -> list[float]:
        """Per tick, how far the rotor strays from where the tick starts (rad): max |r - r0| over its
        steps, which is at its highest or its lowest step."""
        out, offset = [], 0
        for t in ticks:
            r0, steps = r_deg[offset], r_deg[offset + 1 : offset + t + 1]
            out.append(max(max(steps) - r0, r0 - min(steps)) * DEG)
            offset += t
        return out

    def _read_block(
        self, cons: list[float], link, w, hand_f, contact_f, slip, flags: list[bool], setpoints=None
    ) -> BlockRecord:
        """The sensors over a block's ticks, as usm_deg, link_deg and force_n read them tick by tick
        (the same arithmetic, the same random draws in the same order); the states per tick, as
        lists, or one float for a state that holds over the block. Plain floats: a block is ten
        or so ticks, where a numpy call costs more than the Python loop. setpoints: the truth's
        setpoint at each tick (run_periods), else the one held over the block."""
        n = len(flags)
        jitter = self._jitter_draws(n)
        usm = self._encoder_list(cons, self.usm_zero_deg, self.usm_res_deg, self.usm_enc, jitter[0])
        lz, uz, sp = self.link_zero_deg, self.usm_zero_deg, self.setpoint_deg - self.usm_zero_deg
        link_jitter = jitter[1][1::2] if jitter[1] is not None else None  # the link read is the second
        res, enc = self.link_res_deg, self.link_enc
        if isinstance(link, list):
            link_deg = self._encoder_list(link, lz, res, enc, link_jitter)
        elif link_jitter is None:  # a link that holds over the block reads the same at every tick
            link_deg = self._encoder_list([link], lz, res, enc, None) * n
        else:
            link_deg = self._encoder_list([link] * n, lz, res, enc, link_jitter)
        truth: list[tuple[float, ...]]
        if not any(isinstance(x, list) for x in (link, w, hand_f, contact_f, slip)):
            # the still link: only the constraint moves
            lk, wd, sd = link / DEG - lz, w / DEG, slip / DEG
            if setpoints is None:
                truth = [(lk, c / DEG - uz, wd, hand_f, contact_f, sd, sp) for c in cons]
            else:
                truth = [(lk, c / DEG - uz, wd, hand_f, contact_f, sd, s) for c, s in zip(cons, setpoints)]
        else:
            links = link if isinstance(link, list) else [link] * n
            per_tick = [x if isinstance(x, list) else [x] * n for x in (w, hand_f, contact_f, slip)]
            truth = [
                (lk / DEG - lz, c / DEG - uz, v / DEG, h, f, s / DEG, sp)
                for lk, c, v, h, f, s in zip(links, cons, *per_tick)
            ]
            if setpoints is not None:
                truth = [(*row[:6], s) for row, s in zip(truth, setpoints)]
        return BlockRecord(usm, link_deg, self._force_list(hand_f, n), flags, truth)

    def _jitter_draws(self, n_ticks: int) -> list[list[float] | None]:
        """The encoders' jitter draws over n_ticks ticks, each stream's blocks drawn in the order the
        per-tick reads would draw them."""
        encs = (self.usm_enc, self.link_enc)
        jc0, jc1 = encs[0].jitter_counts, encs[1].jitter_counts
        i0, i1 = self._jitter_i
        if (not jc0 or i0 + n_ticks <= len(self._jitter[0])) and (not jc1 or i1 + 2 * n_ticks <= len(self._jitter[1])):
            # no stream runs out within the block (almost every block): each takes its next draws
            self._jitter_i[0] += n_ticks if jc0 else 0
            self._jitter_i[1] += 2 * n_ticks if jc1 else 0
            return [
                self._jitter[0][i0 : i0 + n_ticks] if jc0 else None,
                self._jitter[1][i1 : i1 + 2 * n_ticks] if jc1 else None,
            ]
        refills = []  # (tick, position in the tick, stream): where a stream runs out of draws
        for which, (per_tick, first) in enumerate(_JITTER_TAKES):
            if encs[which].jitter_counts:
                at = len(self._jitter[which]) - self._jitter_i[which]
                while at < n_ticks * per_tick:
                    refills.append((at // per_tick, first + at % per_tick, which))
                    at += JITTER_BLOCK
        new: list[list[np.ndarray]] = [[], []]
        if refills:
            self._snap_rng.setdefault("jitter", self._jitter_rng.bit_generator.state)
        for _, _, which in sorted(refills):
            new[which].append(self._jitter_rng.normal(0.0, 1.0, JITTER_BLOCK))
        out: list[list[float] | None] = [None, None]
        for which, (per_tick, _) in enumerate(_JITTER_TAKES):
            if not encs[which].jitter_counts:
                continue
            total, i = n_ticks * per_tick, self._jitter_i[which]
            rest = self._jitter[which][i:]
            if new[which]:
                blocks = [b.tolist() for b in new[which]]
                out[which] = [v for b in [rest, *blocks] for v in b][:total]
                self._jitter_np[which] = new[which][-1]
                self._jitter[which] = blocks[-1]
                self._jitter_i[which] = total - len(rest) - JITTER_BLOCK * (len(new[which]) - 1)
            else:
                out[which] = rest[:total]
                self._jitter_i[which] = i + total
        return out

    def _encoder_list(
        self, angles_rad: list[float], zero_deg: float, res_deg: float, enc, draws: list[float] | None
    ) -> list[float]:
        """_encoder over many readings: the same arithmetic, term by term."""
        e, phase, sin = enc.eccentricity_deg, enc.eccentricity_phase_deg * DEG, math.sin
        if enc.jitter_counts:
            assert draws is not None
            j = enc.jitter_counts * res_deg
            if e:
                return [
                    round((a / DEG - zero_deg + e * sin(a + phase) + j * d) / res_deg) * res_deg
                    for a, d in zip(angles_rad, draws)
                ]
            return [round((a / DEG - zero_deg + j * d) / res_deg) * res_deg for a, d in zip(angles_rad, draws)]
        if e:
            return [round((a / DEG - zero_deg + e * sin(a + phase)) / res_deg) * res_deg for a in angles_rad]
        return [round((a / DEG - zero_deg) / res_deg) * res_deg for a in angles_rad]

    def _force_list(self, true, n: int) -> list[tuple[float, float, float]]:
        """force_n over n readings less the sensor's zero, the noise drawn in the same blocks; true:
        the force per reading, or one float for all."""
        rest = self._noise[self._noise_i : self._noise_i + n]
        if len(rest) == n:
            noise = rest
            self._noise_i += n
        else:
            self._snap_rng.setdefault("force", self.rng.bit_generator.state)
            noise = list(rest)
            while len(noise) < n:
                self._noise_np = self.rng.normal(0.0, self.force_noise_n, (NOISE_BLOCK, 3))
                self._noise = self._noise_np.tolist()
                noise += self._noise
            self._noise_i = NOISE_BLOCK - (len(noise) - n)
            noise = noise[:n]
        z0, z1, z2 = self.force_zero_n
        t0, t1, t2 = self._zero_n  # the sensor's zero, as SimForceSensor.read_n takes it off
        rng_n, axis, bow4, copysign = self.force_range_n, self.force_axis, 4.0 * self.force_bow_n, math.copysign
        out: list[tuple[float, float, float]] = []
        append = out.append
        # force_n's bow term, unless no force at all: adding 0.0 + 0.0 changes no reading
        if not isinstance(true, list) and true == 0.0:
            for a, b, c in noise:
                fx, fy, fz = a + z0, b + z1, c + z2
                if not (-rng_n <= fx <= rng_n and -rng_n <= fy <= rng_n and -rng_n <= fz <= rng_n):
                    fx, fy, fz = min(max(fx, -rng_n), rng_n), min(max(fy, -rng_n), rng_n), min(max(fz, -rng_n), rng_n)
                append((fx - t0, fy - t1, fz - t2))
            return out
        trues = true if isinstance(true, list) else [true] * n
        for (a, b, c), f in zip(noise, trues):
            fx, fy, fz = a + z0, b + z1, c + z2
            x = abs(f) / rng_n
            if x > 1.0:
                x = 1.0
            bowed = f + copysign(bow4 * x * (1.0 - x), f)  # on the sensor's axis, as force_n adds it
            if axis == 2:
                fz += bowed
            elif axis == 1:
                fy += bowed
            else:
                fx += bowed
            if not (-rng_n <= fx <= rng_n and -rng_n <= fy <= rng_n and -rng_n <= fz <= rng_n):
                fx, fy, fz = min(max(fx, -rng_n), rng_n), min(max(fy, -rng_n), rng_n), min(max(fz, -rng_n), rng_n)
            append((fx - t0, fy - t1, fz - t2))
        return out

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
                self._jitter_np[which] = self._jitter_rng.normal(0.0, 1.0, JITTER_BLOCK)
                block = self._jitter[which] = self._jitter_np[which].tolist()
                i = 0
            deg += enc.jitter_counts * res_deg * block[i]
            self._jitter_i[which] = i + 1
        return round(deg / res_deg) * res_deg

    def force_n(self) -> tuple[float, float, float]:
        """The hand-link force at the tip on the sensor's axis, as the sensor reports it."""
        if self._noise_i >= len(self._noise):
            # drawing noise in blocks: one rng call per sample would cost more than the physics
            self._noise_np = self.rng.normal(0.0, self.force_noise_n, (NOISE_BLOCK, 3))
            self._noise = self._noise_np.tolist()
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
