"""Z-width: stability and passivity of an admittance wall with a hand on it, measured and predicted.

Measured, per point of a grid (arrays of one contact in, a frozen dataclass out):

- `oscillation`: the force's oscillation within a band (above the operator's own motion, up
  to the command loop's Nyquist frequency): amplitude sqrt(2)·rms in the hold's first and last
  halves, their ratio as the growth, and the dominant frequency over the whole contact from a
  Hann-windowed, zero-padded spectrum with a parabolic peak;
- `passivity_observer` (Hannaford & Ryu 2002): the energy that flowed in at the hand port,
  E[n] = Σ F·Δy (N·mm = mJ, trapezoidal), from the contact on. A passive wall never gives
  back more than it took, so the running minimum of E stays at or above zero (less a
  tolerance for the force noise and the encoder's counts).

Predicted (`LoopModel`, `HandModel`): the sampled-data loop of the co-actuation wall. The
admittance law x[n] = (B/T·x[n-1] + F[n])/(K + B/T) runs at the command period T; its
output is held (ZOH) and reaches the USM's T(s) after its delay; the constraint pushes the
link (mass J/r² plus the hand's) through the stiff contact; the force sensor reads the grip,
F = -k_h·y - b_h·dy/dt about the operating point, one sample period old when the law reads
it. The continuous part with its whole delay is discretised exactly (coactbench.lti, a
fractional delay included), the loop is closed with python-control (imported in the
function: it is slow to import) and its poles say whether a point is stable; the boundary
K_min(B) is where the largest pole modulus crosses 1 (bisection in log K).

The USM rotor's stick-slip (`RotorModel`, `StickSlip`): a rotor that sticks until its lag
passes the stiction passes only part of a small oscillation, so a wall the linear loop calls
unstable can stand still. `rotor_describing_function` gives that part, N(A, f), numerically;
`point_verdict` closes the loop with the rotor's gain |N| at the amplitude the excitation (a
force perturbation, `StickSlip.excitation_n`) asks of the driver at the loop's phase
crossing. Left out (decision 0013): the Coulomb friction (it acts on the link, not on the
measured force while the contact holds), loss of contact and the USM's slip (the
nonlinearities that bound an unstable point's oscillation), and N's phase (2-7 degrees).
"""

from __future__ import annotations

import functools
import math
from collections.abc import Sequence
from dataclasses import dataclass

import numpy as np

from .. import lti


# ---- measured ------------------------------------------------------------------------------
@dataclass(frozen=True)
class Oscillation:
    """The force's oscillation in a hold window."""

    amplitude_n: float  # sqrt(2) x rms about the linear trend, last half of the window
    first_amplitude_n: float  # the same over the first half
    link_amplitude_mm: float  # the link's (at the tip), last half
    frequency_hz: float | None  # the dominant frequency above the floor (None: too short a window)

    @property
    def growth_ratio(self) -> float:
        return self.amplitude_n / self.first_amplitude_n if self.first_amplitude_n > 0 else math.inf


def _detrended(y: np.ndarray) -> np.ndarray:
    if y.size < 3:
        return y - np.mean(y) if y.size else y
    x = np.arange(y.size, dtype=float)
    return y - np.polyval(np.polyfit(x, y, 1), x)


def band_limited(y: np.ndarray, sample_hz: float, band_hz: tuple[float, float]) -> np.ndarray:
    """y about its linear trend with only the frequencies within band_hz kept (an FFT mask)."""
    y = _detrended(np.asarray(y, float))
    if y.size < 8:
        return y
    spectrum = np.fft.rfft(y)
    freqs = np.fft.rfftfreq(y.size, 1.0 / sample_hz)
    spectrum[(freqs < band_hz[0]) | (freqs > band_hz[1])] = 0.0
    return np.fft.irfft(spectrum, y.size)


def _amplitude(y: np.ndarray, sample_hz: float, band_hz: tuple[float, float]) -> float:
    return float(math.sqrt(2.0) * np.std(band_limited(y, sample_hz, band_hz))) if y.size >= 8 else 0.0


def dominant_frequency_hz(y: np.ndarray, sample_hz: float, band_hz: tuple[float, float]) -> float | None:
    """The largest spectral peak within band_hz (Hann window, 8x zero padding, parabolic peak on log |Y|)."""
    if y.size < 8:
        return None
    w = _detrended(np.asarray(y, float)) * np.hanning(y.size)
    n = 8 * y.size
    mag = np.abs(np.fft.rfft(w, n))
    freqs = np.fft.rfftfreq(n, 1.0 / sample_hz)
    band = np.nonzero((freqs >= band_hz[0]) & (freqs <= band_hz[1]))[0]
    if band.size < 3:
        return None
    i = int(band[np.argmax(mag[band])])
    if i in (band[0], band[-1]):
        return None  # the largest content lies at the band's edge: no peak within it
    if 0 < i < mag.size - 1:
        a, b, c = np.log(mag[i - 1 : i + 2] + 1e-300)
        curvature = a - 2 * b + c
        shift = 0.5 * (a - c) / curvature if curvature < 0 else 0.0
        return float((i + shift) * sample_hz / n)
    return float(freqs[i])


def oscillation(
    hold_force_n: np.ndarray,
    hold_position_mm: np.ndarray,
    contact_force_n: np.ndarray,
    sample_hz: float,
    band_hz: tuple[float, float],
) -> Oscillation:
    """The oscillation within band_hz: amplitudes over the hold's halves, the frequency over the whole contact.

    The band leaves out the operator's own slow motion below it and, above it, the stiff
    contact's ringing, which the command loop (its Nyquist frequency is the band's top) cannot drive.
    """
    f, y = np.asarray(hold_force_n, float), np.asarray(hold_position_mm, float)
    half = f.size // 2
    return Oscillation(
        _amplitude(f[half:], sample_hz, band_hz),
        _amplitude(f[:half], sample_hz, band_hz),
        _amplitude(y[half:], sample_hz, band_hz),
        dominant_frequency_hz(contact_force_n, sample_hz, band_hz),
    )


def passivity_observer(force_n: np.ndarray, position_mm: np.ndarray) -> np.ndarray:
    """E[n], the energy (mJ) that flowed in at the hand port up to sample n: Σ (F[i]+F[i-1])/2·(y[i]-y[i-1]).

    Force positive into the wall, position positive into the wall, from the contact on.
    """
    f, y = np.asarray(force_n, float), np.asarray(position_mm, float)
    if f.size < 2:
        return np.zeros(f.size)
    steps = 0.5 * (f[1:] + f[:-1]) * np.diff(y)
    return np.concatenate(([0.0], np.cumsum(steps)))


# ---- the grid's boundary -------------------------------------------------------------------
@dataclass(frozen=True)
class BoundaryPoint:
    """K_min at one damping: the smallest stable K above every unstable one on the grid."""

    damping_n_s_per_m: float
    min_stable_k_n_per_mm: float | None  # None: no K on the grid is stable
    max_unstable_k_n_per_mm: float | None  # None: every K on the grid is stable
    frequency_hz: float | None = None  # the oscillation at the largest unstable K

    @property
    def estimate_n_per_mm(self) -> float | None:
        """The boundary between the bracketing grid points (geometric mean); None if not bracketed."""
        if self.min_stable_k_n_per_mm is None or self.max_unstable_k_n_per_mm is None:
            return None
        return math.sqrt(self.min_stable_k_n_per_mm * self.max_unstable_k_n_per_mm)


def grid_boundary(
    damping_n_s_per_m: float,
    stiffness_n_per_mm: Sequence[float],
    stable: Sequence[bool],
    frequency_hz: Sequence[float | None],
) -> BoundaryPoint:
    """The measured boundary along one damping's K values (in increasing order)."""
    unstable = [i for i, ok in enumerate(stable) if not ok]
    top = max(unstable) if unstable else None
    above = [i for i, ok in enumerate(stable) if ok and (top is None or i > top)]
    return BoundaryPoint(
        damping_n_s_per_m,
        stiffness_n_per_mm[above[0]] if above else None,
        stiffness_n_per_mm[top] if top is not None else None,
        frequency_hz[top] if top is not None else None,
    )


# ---- predicted -----------------------------------------------------------------------------
@dataclass(frozen=True)
class HandModel:
    """The grip at the tip."""

    mass_kg: float
    stiffness_n_per_mm: float
    damping_n_s_per_m: float


@dataclass(frozen=True)
class LoopModel:
    """The continuous part of the wall's loop, in tip units (m, N, kg), and its sampling."""

    plant_num: tuple[float, ...]  # the USM + driver T(s), constraint angle per setpoint angle
    plant_den: tuple[float, ...]
    plant_delay_s: float
    command_period_s: float  # T: the admittance law's period and the setpoint's hold
    measurement_delay_s: float  # how old the force is when the law reads it (one sample period)
    link_mass_kg: float  # J/r²
    viscous_n_s_per_m: float
    contact_stiffness_n_per_m: float
    contact_damping_n_s_per_m: float

    def with_delay(self, plant_delay_s: float) -> LoopModel:
        from dataclasses import replace

        return replace(self, plant_delay_s=plant_delay_s)


def continuous_model(loop: LoopModel, hand: HandModel) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """(A, B, C) from the delayed, held setpoint (m at the tip) to the force deviation (N).

    State: the plant's companion state, then the link's position and speed. The plant's
    output c drives the link through the contact spring and damper (so dc/dt enters too).
    """
    num = np.asarray(loop.plant_num, float) / loop.plant_den[0]
    den = np.asarray(loop.plant_den, float) / loop.plant_den[0]
    n = den.size - 1
    num = np.concatenate((np.zeros(n + 1 - num.size), num))
    if abs(num[0]) > 0:
        raise ValueError("the USM model must be strictly proper")
    a_p = np.zeros((n, n))
    a_p[0, :] = -den[1:]
    a_p[1:, :-1] = np.eye(n - 1)
    b_p = np.zeros(n)
    b_p[0] = 1.0
    c_p = num[1:]
    m = loop.link_mass_kg + hand.mass_kg
    k_h, b_h = hand.stiffness_n_per_mm * 1000.0, hand.damping_n_s_per_m
    k_c, b_c = loop.contact_stiffness_n_per_m, loop.contact_damping_n_s_per_m
    a = np.zeros((n + 2, n + 2))
    b = np.zeros(n + 2)
    a[:n, :n], b[:n] = a_p, b_p
    a[n, n + 1] = 1.0
    # m·dv/dt = -(k_h + k_c)·y - (b_h + b_v + b_c)·v + k_c·c + b_c·dc/dt, dc/dt = c_p·(A_p x + B_p u)
    a[n + 1, :n] = (k_c * c_p + b_c * (c_p @ a_p)) / m
    a[n + 1, n] = -(k_h + k_c) / m
    a[n + 1, n + 1] = -(b_h + loop.viscous_n_s_per_m + b_c) / m
    b[n + 1] = b_c * float(c_p @ b_p) / m
    c = np.zeros(n + 2)
    c[n], c[n + 1] = -k_h, -b_h
    return a, b, c


def discrete_loop(loop: LoopModel, hand: HandModel) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """The open loop at the command period: z-domain (Φ, Γ, C) from u[k] to F[k], the delay as extra states.

    x[k+1] = Φx[k] + Γ₀u[k-d] + Γ₁u[k-d-1] (coactbench.lti.zoh_delayed, exact for any delay),
    with u[k-1] ... u[k-d-1] appended to the state.
    """
    a, b, c = continuous_model(loop, hand)
    delay_s = loop.plant_delay_s + loop.measurement_delay_s
    dz = lti.zoh_delayed(a, b[:, None], loop.command_period_s, delay_s)
    nx, lags = a.shape[0], dz.whole_samples + 1  # u[k-1] ... u[k-d-1]
    phi = np.zeros((nx + lags, nx + lags))
    gamma = np.zeros(nx + lags)
    phi[:nx, :nx] = dz.phi
    g0, g1 = dz.gamma0[:, 0], dz.gamma1[:, 0]
    # u[k-d] is the input itself when d = 0, else the lag state d-1; u[k-d-1] is the lag state d
    if dz.whole_samples == 0:
        gamma[:nx] = g0
    else:
        phi[:nx, nx + dz.whole_samples - 1] = g0
    phi[:nx, nx + dz.whole_samples] = g1
    gamma[nx] = 1.0  # the newest lag is this u
    for j in range(1, lags):
        phi[nx + j, nx + j - 1] = 1.0
    c_out = np.concatenate((c, np.zeros(lags)))
    return phi, gamma, c_out


def admittance_filter(
    stiffness_n_per_mm: float, damping_n_s_per_m: float, period_s: float
) -> tuple[list[float], list[float]]:
    """x/F of the backward-Euler admittance in z: z / ((K + B/T)·z - B/T), as (num, den) in m/N."""
    k, b = stiffness_n_per_mm * 1000.0, damping_n_s_per_m / period_s
    return [1.0, 0.0], [k + b, -b]


def closed_loop_poles(
    loop: LoopModel,
    hand: HandModel,
    stiffness_n_per_mm: float,
    damping_n_s_per_m: float,
    *,
    rotor_gain: float = 1.0,
) -> np.ndarray:
    """The poles of the sampled-data wall loop, closed with python-control (positive feedback of F).

    rotor_gain: the rotor's equivalent gain in the loop (`equivalent_rotor_gain`; 1 for a rotor
    that follows its driver exactly)."""
    import control

    phi, gamma, c = discrete_loop(loop, hand)
    t = loop.command_period_s
    plant = control.ss(phi, gamma[:, None], rotor_gain * c[None, :], np.zeros((1, 1)), t)
    law = control.tf(*admittance_filter(stiffness_n_per_mm, damping_n_s_per_m, t), t)
    # F is the force with which the hand pushes into the wall: more push moves the stop out (u = +x)
    closed = control.feedback(plant, law, sign=+1)
    return np.asarray(control.poles(closed), dtype=complex)


@dataclass(frozen=True)
class PolesVerdict:
    stable: bool
    spectral_radius: float
    frequency_hz: float  # the frequency of the pole of largest modulus
    growth_per_s: float  # ln|p|/T of that pole (> 0: grows)


def poles_verdict(poles: np.ndarray, period_s: float) -> PolesVerdict:
    i = int(np.argmax(np.abs(poles)))
    p = poles[i]
    radius = float(abs(p))
    return PolesVerdict(
        radius < 1.0, radius, abs(float(np.angle(p))) / (2 * math.pi * period_s), math.log(radius) / period_s
    )


@dataclass(frozen=True)
class PredictedBoundary:
    damping_n_s_per_m: float
    min_stable_k_n_per_mm: float | None  # None: unstable over the whole range searched
    frequency_hz: float | None  # the loop's oscillation at the boundary
    below_range: bool = False  # stable down to the range's low end: K_min is below it


def predicted_boundary(
    loop: LoopModel,
    hand: HandModel,
    damping_n_s_per_m: float,
    k_range_n_per_mm: tuple[float, float],
    *,
    rtol: float = 1e-4,
    stick: StickSlip | None = None,
) -> PredictedBoundary:
    """K_min(B): bisection in log K of the largest pole modulus crossing 1 within the range.

    With `stick`, each K's loop carries the rotor's equivalent gain at the excitation's amplitude
    (`point_verdict`); without, the rotor follows its driver (gain 1)."""

    def verdict(k: float) -> PolesVerdict:
        return point_verdict(loop, hand, k, damping_n_s_per_m, stick)

    lo, hi = k_range_n_per_mm
    v_lo, v_hi = verdict(lo), verdict(hi)
    if v_lo.stable:
        return PredictedBoundary(damping_n_s_per_m, lo, None, below_range=True)
    if not v_hi.stable:
        return PredictedBoundary(damping_n_s_per_m, None, None)
    while hi / lo > 1 + rtol:
        mid = math.sqrt(lo * hi)
        if verdict(mid).stable:
            hi = mid
        else:
            lo = mid
    return PredictedBoundary(damping_n_s_per_m, hi, verdict(lo).frequency_hz)


# ---- the rotor's stick-slip in the loop (a describing function) -------------------------------------
@dataclass(frozen=True)
class RotorModel:
    """The USM rotor behind its driver (decision 0010), at the tip: it follows the position the driver
    asks for, y_ref, with the speed v = (1 ± g)·dy_ref/dt + (y_ref - rotor)/τ, but stays stuck until
    that speed exceeds stiction/τ and stops again once it falls below dead_band/τ."""

    stiction_m: float
    dead_band_m: float
    loop_time_constant_s: float
    direction_gain: float  # g: positive motion (1 + g) times the asked speed, negative (1 - g)


@dataclass(frozen=True)
class StickSlip:
    """The rotor, and the force perturbation that excites the wall's loop (N at the tip)."""

    rotor: RotorModel
    excitation_n: float


# the amplitudes (relative to the stiction) and frequencies the describing function is tabulated at
_DF_AMPLITUDES = np.geomspace(0.05, 200.0, 40)
_DF_FREQUENCIES_HZ = np.arange(5.0, 51.0, 2.5)
_DF_CYCLES = 3  # the fundamental is taken over the last 3 periods, after at least 1 to settle
_df_cache: dict[RotorModel, np.ndarray] = {}


def rotor_describing_function(
    rotor: RotorModel, amplitude_m: np.ndarray, frequency_hz: np.ndarray, *, step_s: float = 1e-4
) -> np.ndarray:
    """N(A, f): the rotor's fundamental over y_ref's, for y_ref = A·sin(2πft), complex, shape (A, f).

    Found numerically: the rotor's explicit recurrence at step_s (the simulator's own step) driven
    by every (A, f) at once, the Fourier coefficient at f taken over the last whole periods.
    A stuck rotor gives 0; one that breaks free every cycle, |N| < 1 with a phase lag; a large
    oscillation, N -> 1. It is the describing function of a nonlinearity with memory, so it
    depends on f as well as A (the asked speed is 2πf·A).
    """
    amps, freqs = np.meshgrid(np.asarray(amplitude_m, float), np.asarray(frequency_hz, float), indexing="ij")
    w = 2.0 * math.pi * freqs
    # the stuck or slipping rotor repeats itself from the first period on: one settles it
    n_steps = int(math.ceil((1 + _DF_CYCLES) / float(np.min(freqs)) / step_s))
    t_end = n_steps * step_s
    start = t_end - _DF_CYCLES / freqs  # each frequency's window: its last whole periods
    up, down = 1.0 + rotor.direction_gain, 1.0 - rotor.direction_gain
    inv_tau = 1.0 / rotor.loop_time_constant_s
    breakaway, dead = rotor.stiction_m * inv_tau, rotor.dead_band_m * inv_tau
    pos = np.zeros_like(amps)
    y_prev = np.zeros_like(amps)
    stuck = np.ones(amps.shape, dtype=bool)
    acc_rotor = np.zeros(amps.shape, dtype=complex)
    acc_ref = np.zeros(amps.shape, dtype=complex)
    for i in range(1, n_steps + 1):
        t = i * step_s
        y = amps * np.sin(w * t)
        v_ref = (y - y_prev) / step_s
        demand = v_ref * np.where(v_ref > 0.0, up, down) + (y_prev - pos) * inv_tau
        magnitude = np.abs(demand) - dead
        moving = ~(stuck & (np.abs(demand) <= breakaway)) & (magnitude > 0.0)
        stuck = ~moving
        pos = pos + np.where(moving, np.copysign(magnitude, demand), 0.0) * step_s
        y_prev = y
        weight = np.where(t > start, np.exp(-1j * w * t), 0.0)
        acc_rotor += pos * weight
        acc_ref += y * weight
    return acc_rotor / acc_ref


def _df_table(rotor: RotorModel) -> np.ndarray:
    table = _df_cache.get(rotor)
    if table is None:
        table = rotor_describing_function(rotor, _DF_AMPLITUDES * rotor.stiction_m, _DF_FREQUENCIES_HZ)
        _df_cache[rotor] = table
    return table


def rotor_gain_at(rotor: RotorModel, amplitude_m: float, frequency_hz: float) -> float:
    """|N(A, f)| from the tabulated describing function (linear in log A and in f; clamped to the table)."""
    table = np.abs(_df_table(rotor))
    la = np.log(np.clip(amplitude_m / rotor.stiction_m, _DF_AMPLITUDES[0], _DF_AMPLITUDES[-1]))
    f = float(np.clip(frequency_hz, _DF_FREQUENCIES_HZ[0], _DF_FREQUENCIES_HZ[-1]))
    per_f = np.array([np.interp(la, np.log(_DF_AMPLITUDES), table[:, j]) for j in range(table.shape[1])])
    return float(np.interp(f, _DF_FREQUENCIES_HZ, per_f))


@functools.lru_cache(maxsize=32)
def _plant_response(loop: LoopModel, hand: HandModel, frequencies_hz: tuple[float, ...]) -> tuple[np.ndarray, ...]:
    """F/u and y_ref/u of the discretised loop at each frequency; the same for every K and B of a grip."""
    phi, gamma, c = discrete_loop(loop, hand)
    n_plant = len(loop.plant_den) - 1
    num = np.asarray(loop.plant_num, float) / loop.plant_den[0]
    c_ref = np.zeros_like(c)
    c_ref[:n_plant] = np.concatenate((np.zeros(n_plant + 1 - num.size), num))[1:]
    z = np.exp(2j * math.pi * np.asarray(frequencies_hz) * loop.command_period_s)
    eye = np.eye(phi.shape[0])
    x_per_u = np.array([np.linalg.solve(zi * eye - phi, gamma) for zi in z])
    return z, x_per_u @ c, x_per_u @ c_ref


def loop_response(
    loop: LoopModel,
    hand: HandModel,
    stiffness_n_per_mm: float,
    damping_n_s_per_m: float,
    frequency_hz: Sequence[float],
) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """At each frequency: the open loop L (law times plant, F back to F), the law x/F (m/N) and the
    driver's asked position per setpoint, y_ref/u (the plant's output before the rotor), all complex."""
    z, force_per_u, y_per_u = _plant_response(loop, hand, tuple(float(f) for f in frequency_hz))
    lnum, lden = admittance_filter(stiffness_n_per_mm, damping_n_s_per_m, loop.command_period_s)
    law = (lnum[0] * z + lnum[1]) / (lden[0] * z + lden[1])
    return law * force_per_u, law, y_per_u


def equivalent_rotor_gain(
    loop: LoopModel, hand: HandModel, stiffness_n_per_mm: float, damping_n_s_per_m: float, stick: StickSlip
) -> tuple[float, float]:
    """The rotor's gain in the loop at the excitation's amplitude, and the frequency it is taken at.

    The loop oscillates, if at all, where its phase crosses zero (positive feedback of the force);
    there a force perturbation of excitation_n asks the driver for y_ref = F·|x/F|·|y_ref/u| and the
    rotor passes |N(y_ref, f)| of it: 0 while that stays within the stiction, 1 far beyond it.
    """
    freqs = tuple(np.linspace(_DF_FREQUENCIES_HZ[0], loop.command_period_s**-1 / 2.0, 451))
    open_loop, law, y_per_u = loop_response(loop, hand, stiffness_n_per_mm, damping_n_s_per_m, freqs)
    phase = np.angle(open_loop)
    crossings = np.nonzero((np.sign(phase[:-1]) != np.sign(phase[1:])) & (np.abs(phase[:-1]) < 1.0))[0]
    if crossings.size == 0:
        return 1.0, math.nan  # no frequency at which the loop can sustain an oscillation
    i = int(crossings[np.argmax(np.abs(open_loop[crossings]))])
    amplitude_m = stick.excitation_n * abs(law[i]) * abs(y_per_u[i])
    return rotor_gain_at(stick.rotor, amplitude_m, float(freqs[i])), float(freqs[i])


def point_verdict(
    loop: LoopModel,
    hand: HandModel,
    stiffness_n_per_mm: float,
    damping_n_s_per_m: float,
    stick: StickSlip | None = None,
) -> PolesVerdict:
    """The poles' verdict on one point: the loop as it is, or with the rotor's equivalent gain."""
    gain = 1.0 if stick is None else equivalent_rotor_gain(loop, hand, stiffness_n_per_mm, damping_n_s_per_m, stick)[0]
    poles = closed_loop_poles(loop, hand, stiffness_n_per_mm, damping_n_s_per_m, rotor_gain=gain)
    return poles_verdict(poles, loop.command_period_s)


# ---- the oscillation outside the boundary (a limit cycle, stepped in time) ------------------------
@dataclass(frozen=True)
class ContactLimits:
    """What bounds an unstable point's oscillation once it has grown (decision 0013), at the tip.

    Growing, the oscillation soon pulls the link off the wall every cycle (the contact pushes,
    never pulls), and the USM's speed falls with the load it drives against and tops out; past
    its holding force the constraint is back-driven. The link's dry friction brakes the bounce.
    """

    coulomb_n: float  # the link's dry friction
    holding_n: float  # the contact force past which the constraint slips (inf: never)
    speed_limit_m_per_s: float  # the rotor's top speed (inf: none)
    stall_n: float  # the load at which the rotor's speed against it falls to 0 (inf: none)


@dataclass(frozen=True)
class Press:
    """The operator's press from the contact on: the force ramp and the force held."""

    force_n: float
    ramp_n_per_s: float


@dataclass(frozen=True)
class LimitCycle:
    frequency_hz: float | None  # the force's dominant frequency over the window (None: no peak in the band)
    amplitude_n: float  # sqrt(2)·rms of the force in the band, over the same window


def limit_cycle(
    loop: LoopModel,
    hand: HandModel,
    stiffness_n_per_mm: float,
    damping_n_s_per_m: float,
    press: Press,
    limits: ContactLimits,
    stick: StickSlip | None,
    *,
    sample_hz: float,
    band_hz: tuple[float, float],
    window_s: tuple[float, float],
    step_s: float = 1e-4,
) -> LimitCycle:
    """The model's own oscillation at one point: the wall's loop stepped in time from the contact on.

    The loop of `closed_loop_poles` (the admittance law at the command period reading the force
    one sample old, its setpoint held and delayed into the USM's T(s), the rotor, the contact, the
    link with the hand's mass, spring and damper), with what the poles leave out: the one-sided
    contact, the rotor's stick-slip (`stick`), its speed-torque line and top speed, the holding
    force, the link's dry friction (`limits`). The operator presses as the simulated hand plans to: it
    pushes from beyond the contact by the force over the grip's and the wall's stiffness in series
    (the simulated person's slow correction of that press, 0.25 s, is left out: the window is 0.35 s).
    Semi-implicit Euler at step_s (the contact's period is ~20 steps); the force is read at
    sample_hz and its frequency taken over window_s (from the contact) as the measurement takes it.
    Outside the boundary the poles give the growth while the contact holds; this gives the
    frequency the rig settles into once the contact no longer holds.
    """
    num = np.asarray(loop.plant_num, float) / loop.plant_den[0]
    den = np.asarray(loop.plant_den, float) / loop.plant_den[0]
    n = den.size - 1
    num = np.concatenate((np.zeros(n + 1 - num.size), num))[1:]
    a_p = np.zeros((n, n))
    a_p[0, :] = -den[1:]
    a_p[1:, :-1] = np.eye(n - 1)
    b_p = np.zeros(n)
    b_p[0] = 1.0
    phi_np, gamma_np = lti.zoh(a_p, b_p, step_s)
    phi, gamma, c_out = phi_np.tolist(), gamma_np.tolist(), num.tolist()
    if n == 2:
        (p00, p01), (p10, p11) = phi
        (g0, g1), (c0, c1) = gamma, c_out

    m = loop.link_mass_kg + hand.mass_kg
    k_h, b_h = hand.stiffness_n_per_mm * 1000.0, hand.damping_n_s_per_m
    k_c, b_c, b_v = loop.contact_stiffness_n_per_m, loop.contact_damping_n_s_per_m, loop.viscous_n_s_per_m
    k_w, b_per_t = stiffness_n_per_mm * 1000.0, damping_n_s_per_m / loop.command_period_s
    per_command = max(1, round(loop.command_period_s / step_s))
    per_sample = max(1, round(1.0 / (sample_hz * step_s)))
    read_lag = round(loop.measurement_delay_s / step_s)
    delay = [0.0] * round(loop.plant_delay_s / step_s)  # the setpoint's way into the USM: a FIFO of steps
    compliance_m_per_n = 1.0 / k_h + 1.0 / k_w
    push_s = press.force_n / press.ramp_n_per_s
    n_steps = int(math.ceil(window_s[1] / step_s)) + 1
    friction_dv = limits.coulomb_n / m * step_s

    if stick is not None:
        rotor = stick.rotor
        up, down = 1.0 + rotor.direction_gain, 1.0 - rotor.direction_gain
        inv_tau = 1.0 / rotor.loop_time_constant_s
        breakaway, dead = rotor.stiction_m * inv_tau, rotor.dead_band_m * inv_tau
    x = [0.0] * n
    y = v = r = slip = y_ref = law_x = setpoint = load = 0.0
    stuck = True
    force = [0.0] * n_steps
    for i in range(n_steps):
        t = i * step_s
        if t < push_s:
            f_hand, rate = press.ramp_n_per_s * t, press.ramp_n_per_s
        else:
            f_hand, rate = press.force_n, 0.0
        f = k_h * (f_hand * compliance_m_per_n - y) + b_h * (rate * compliance_m_per_n - v)
        force[i] = f
        if i % per_command == 0:
            law_x = max((b_per_t * law_x + force[max(i - read_lag, 0)]) / (k_w + b_per_t), 0.0)
            setpoint = law_x
        delay.append(setpoint)
        u = delay.pop(0)
        if n == 2:  # the paper's T(s), written out: this loop runs 4 000 times a point
            x0, x1 = x
            x = [p00 * x0 + p01 * x1 + g0 * u, p10 * x0 + p11 * x1 + g1 * u]
            y_new = c0 * x[0] + c1 * x[1]
        else:
            x = [sum(p * xk for p, xk in zip(row, x)) + g * u for row, g in zip(phi, gamma)]
            y_new = sum(ck * xk for ck, xk in zip(c_out, x))
        if stick is None:  # the rotor follows its driver (and wins back at once what its limits cost it)
            speed = (y_new - r) / step_s
        else:
            v_ref = (y_new - y_ref) / step_s
            demand = v_ref * (up if v_ref > 0.0 else down) + (y_ref - r) * inv_tau
            if stuck and abs(demand) <= breakaway:
                speed = 0.0
            else:
                magnitude = abs(demand) - dead
                stuck = magnitude <= 0.0
                speed = 0.0 if stuck else math.copysign(magnitude, demand)
        if speed * load < 0.0:  # the load opposes the motion: the speed-torque line droops
            speed *= max(0.0, 1.0 - abs(load) / limits.stall_n)
        speed = min(max(speed, -limits.speed_limit_m_per_s), limits.speed_limit_m_per_s)
        r += speed * step_s
        y_ref = y_new
        overlap = y - (r + slip)
        f_contact = max(0.0, k_c * overlap + b_c * (v - speed)) if overlap > 0.0 else 0.0
        if f_contact > limits.holding_n:  # the constraint is back-driven: the force stays at the holding force
            slip += (f_contact - limits.holding_n) / k_c
            f_contact = limits.holding_n
        load = f_contact
        # the dry friction as an impulse per step: it stops the link rather than turn it round
        v += (f - b_v * v - f_contact) / m * step_s
        v = v - friction_dv if v > friction_dv else v + friction_dv if v < -friction_dv else 0.0
        y += v * step_s
    sampled = np.asarray(force[::per_sample])
    lo, hi = (round(w * sample_hz) for w in window_s)
    window = sampled[lo:hi]
    return LimitCycle(dominant_frequency_hz(window, sample_hz, band_hz), _amplitude(window, sample_hz, band_hz))
