"""The USM's transfer function T(s) = num(s)/den(s)·e^(-s·delay): what it is and what it does.

One module for the rules every user of T(s) shares: the analysis (identification, the
clearance model), the simulated rig and the protocol checks. It is the bottom layer of the
package and imports nothing else from coactbench.

- `Lti`: a frozen (num, den, delay_s), descending powers, with its DC gain, natural frequency
  and damping (second order), poles, and the python-control `TransferFunction` it stands for.
- `frequency_response`: T(j2πf), delay included, as complex numbers.
- ZOH discretisation with any delay, also a fraction of a sample: `split_delay`, `expm`,
  `zoh` (Φ and Γ of x' = Ax + Bu over a held step), `zoh_delayed` (the pair of input
  matrices a sub-sample delay needs), `Companion` (a well-scaled state-space form of a
  denominator), `HeldFilter` (lfilter coefficients of any numerator over one denominator),
  `discretise_zoh`, `discretise_foh` and `simulate`.
- `step_response` (exact at any times), `first_reach_s` (when a step first reaches its
  final value) and `cutoff_hz` (the -3 dB frequency).

Convention of the held input with a delay τ = d·Ts + f (0 <= f < Ts): the input held over
[kTs, (k+1)Ts) reaches the plant over [kTs + τ, (k+1)Ts + τ), so
x[k+1] = Φx[k] + Γ₀u[k-d] + Γ₁u[k-d-1] with Φ = e^(A·Ts), Γ₀ = ∫₀^(Ts-f) e^(Aη)dη·B and
Γ₁ = e^(A(Ts-f)) ∫₀^f e^(Aη)dη·B (Franklin, Powell & Workman, Digital Control, §4.3.3).

python-control (`control`) is imported only where it is used (`Lti.to_control`): it costs
about half a second to import, which `protocol validate` and `analyze` should not pay.
"""

from __future__ import annotations

import math
import re
from collections.abc import Sequence
from dataclasses import dataclass
from typing import TYPE_CHECKING

import numpy as np

if TYPE_CHECKING:  # pragma: no cover
    import control

ArrayLike = np.ndarray | Sequence[float]

# Below this relative sub-sample part, a delay counts as a whole number of samples.
WHOLE_SAMPLE_TOL = 1e-9


# ----------------------------------------------------------------------------- the model


def dc_gain(num: ArrayLike, den: ArrayLike) -> float:
    """T(0) = num[-1]/den[-1] (inf for a pole at 0)."""
    return float(num[-1] / den[-1]) if den[-1] != 0 else math.inf


def natural_frequency_and_damping(den: ArrayLike) -> tuple[float | None, float | None]:
    """ω_n (Hz) and ζ of a second-order denominator s² + 2ζω_n s + ω_n²; (None, None) otherwise."""
    den = np.asarray(den, dtype=float)
    if den.size != 3 or den[0] == 0:
        return None, None
    a1, a2 = den[1] / den[0], den[2] / den[0]
    if a2 <= 0:
        return None, None
    wn = math.sqrt(a2)
    return wn / (2 * math.pi), a1 / (2 * wn)


def frequency_response(num: ArrayLike, den: ArrayLike, delay_s: float, freq_hz: float | ArrayLike) -> np.ndarray:
    """T(j2πf) = num(s)/den(s)·e^(-s·delay) at s = j2πf, complex, the shape of freq_hz."""
    s = 2j * np.pi * np.asarray(freq_hz, dtype=float)
    return np.polyval(np.asarray(num, float), s) / np.polyval(np.asarray(den, float), s) * np.exp(-s * delay_s)


def cutoff_hz(num: ArrayLike, den: ArrayLike, *, f_max_hz: float = 1e5) -> float | None:
    """Lowest frequency where |T(jω)| falls 3 dB (1/√2) below |T(0)|; None if it never does.

    The delay does not change |T(jω)|. python-control's `bandwidth` computes the same, but
    importing control costs about 0.5 s, its default drop is 10^(-3/20) rather than 1/√2,
    and it never finds the drop of a negative DC gain; so it is done here (and checked
    against control.bandwidth in tests/test_lti.py).
    """
    num = np.asarray(num, dtype=float)
    den = np.asarray(den, dtype=float)
    k0 = abs(dc_gain(num, den))
    if not math.isfinite(k0) or k0 == 0:
        return None
    level = k0 / math.sqrt(2.0)

    def excess(f_hz: float | np.ndarray) -> float | np.ndarray:
        return np.abs(frequency_response(num, den, 0.0, f_hz)) - level

    grid = np.geomspace(1e-4, f_max_hz, 2000)
    below = np.nonzero(np.asarray(excess(grid)) < 0)[0]
    if below.size == 0:
        return None
    i = below[0]
    if i == 0:
        return float(grid[0])
    from scipy import optimize

    return float(optimize.brentq(excess, grid[i - 1], grid[i], xtol=1e-10, rtol=1e-12))


@dataclass(frozen=True)
class Lti:
    """T(s) = num(s)/den(s)·e^(-s·delay_s), descending powers of s, delay in seconds."""

    num: tuple[float, ...]
    den: tuple[float, ...]
    delay_s: float = 0.0

    def __post_init__(self) -> None:
        num = tuple(float(v) for v in np.atleast_1d(np.asarray(self.num, dtype=float)))
        den = tuple(float(v) for v in np.atleast_1d(np.asarray(self.den, dtype=float)))
        if not den or den[0] == 0:
            raise ValueError("the leading denominator coefficient must not be 0")
        if len(np.trim_zeros(np.asarray(num), "f")) > len(den):
            raise ValueError("the transfer function must be proper")
        if not self.delay_s >= 0:
            raise ValueError(f"delay_s must be >= 0, got {self.delay_s}")
        object.__setattr__(self, "num", num)
        object.__setattr__(self, "den", den)
        object.__setattr__(self, "delay_s", float(self.delay_s))

    @property
    def dc_gain(self) -> float:
        return dc_gain(self.num, self.den)

    @property
    def natural_frequency_hz(self) -> float | None:
        return natural_frequency_and_damping(self.den)[0]

    @property
    def damping_ratio(self) -> float | None:
        return natural_frequency_and_damping(self.den)[1]

    @property
    def poles(self) -> np.ndarray:
        return np.roots(self.den)

    @property
    def is_stable(self) -> bool:
        return bool(np.all(np.real(self.poles) < 0))

    def frequency_response(self, freq_hz: float | ArrayLike) -> np.ndarray:
        return frequency_response(self.num, self.den, self.delay_s, freq_hz)

    def cutoff_hz(self) -> float | None:
        return cutoff_hz(self.num, self.den)

    def step_response(self, t_s: ArrayLike) -> np.ndarray:
        return step_response(self.num, self.den, self.delay_s, t_s)

    def first_reach_s(self, horizon_s: float = 1.0) -> float:
        return first_reach_s(self.num, self.den, self.delay_s, horizon_s=horizon_s)

    def simulate(self, u: ArrayLike, sample_period_s: float) -> np.ndarray:
        return simulate(self.num, self.den, self.delay_s, u, sample_period_s)

    def discretise(self, sample_period_s: float) -> tuple[np.ndarray, np.ndarray]:
        return discretise_zoh(self.num, self.den, self.delay_s, sample_period_s)

    def to_control(self, pade_order: int | None = None) -> control.TransferFunction:
        """num/den as a python-control TransferFunction; the delay as a Padé approximant of
        pade_order if one is given, otherwise left out (control has no exact delay)."""
        import control

        rational = control.tf(list(self.num), list(self.den))
        if pade_order is None or self.delay_s == 0:
            return rational
        return rational * control.tf(*control.pade(self.delay_s, pade_order))

    @classmethod
    def from_control(cls, system: control.TransferFunction, delay_s: float = 0.0) -> Lti:
        """A SISO python-control TransferFunction with a delay."""
        num, den = system.num[0][0], system.den[0][0]
        return cls(tuple(num), tuple(den), delay_s)


# ----------------------------------------------------------------------------- discretisation


def split_delay(delay_s: float, sample_period_s: float) -> tuple[int, float]:
    """τ = d·Ts + f with 0 <= f < Ts (f = 0 within WHOLE_SAMPLE_TOL of a whole sample)."""
    if delay_s < 0:
        raise ValueError(f"delay_s must be >= 0, got {delay_s}")
    ratio = delay_s / sample_period_s
    d = int(math.floor(ratio + WHOLE_SAMPLE_TOL))
    f = delay_s - d * sample_period_s
    if f < WHOLE_SAMPLE_TOL * sample_period_s:
        f = 0.0
    return d, f


# Higham's Padé degrees and the 1-norms up to which each is accurate to double precision
# (N. J. Higham, "The scaling and squaring method for the matrix exponential revisited",
# SIAM J. Matrix Anal. Appl. 26(4), 2005, Table 2.3), with the Padé numerator coefficients.
_PADE_THETA = ((3, 1.495585217958292e-2), (5, 2.539398330063230e-1), (7, 9.504178996162932e-1), (9, 2.097847961257068))
_PADE_THETA_13 = 5.371920351148152
_PADE_B = {
    3: (120.0, 60.0, 12.0, 1.0),
    5: (30240.0, 15120.0, 3360.0, 420.0, 30.0, 1.0),
    7: (17297280.0, 8648640.0, 1995840.0, 277200.0, 25200.0, 1512.0, 56.0, 1.0),
    9: (17643225600.0, 8821612800.0, 2075673600.0, 302702400.0, 30270240.0, 2162160.0, 110880.0, 3960.0, 90.0, 1.0),
    13: (
        64764752532480000.0,
        32382376266240000.0,
        7771770303897600.0,
        1187353796428800.0,
        129060195264000.0,
        10559470521600.0,
        670442572800.0,
        33522128640.0,
        1323241920.0,
        40840800.0,
        960960.0,
        16380.0,
        182.0,
        1.0,
    ),
}


def expm(m: np.ndarray) -> np.ndarray:
    """Matrix exponential: Higham's (2005) scaling and squaring with a Padé approximant.

    scipy.linalg.expm uses its successor (Al-Mohy & Higham, 2009); tests compare the two.
    It is written in numpy so that the simulator, which discretises its plant and link with
    it when a run starts, does not import scipy.linalg: that import is 0.2 s, a third of a
    short `run` (issue 14). benchmarks/bench_lti.py times both on the sizes used here.
    """
    a = np.asarray(m, dtype=float)
    n = a.shape[0]
    eye = np.eye(n)
    if n == 0:
        return eye
    norm = float(np.max(np.sum(np.abs(a), axis=0)))
    if not math.isfinite(norm):
        raise ValueError("expm of a matrix with a non-finite entry")
    a2 = a @ a
    for degree, theta in _PADE_THETA:
        if norm <= theta:
            b = _PADE_B[degree]
            powers = [eye, a2]
            while len(powers) <= degree // 2:
                powers.append(powers[-1] @ a2)
            u = a @ sum(b[2 * j + 1] * powers[j] for j in range(len(powers)))
            v = sum(b[2 * j] * powers[j] for j in range(len(powers)))
            return np.linalg.solve(v - u, v + u)
    # a badly scaled matrix (a stiff contact beside a slow link: 1-norm 1e9, eigenvalues below 30)
    # would take ~28 squarings, which lose all accuracy: balanced, it needs two or three
    balanced, d = _balance(a)
    balanced_norm = float(np.max(np.sum(np.abs(balanced), axis=0)))
    if balanced_norm < norm / 4.0:
        return d[:, None] * expm(balanced) / d[None, :]
    squarings = max(0, math.ceil(math.log2(norm / _PADE_THETA_13)))
    scale = 2.0**-squarings
    a, a2 = a * scale, a2 * (scale * scale)
    a4 = a2 @ a2
    a6 = a4 @ a2
    b = _PADE_B[13]
    u = a @ (a6 @ (b[13] * a6 + b[11] * a4 + b[9] * a2) + b[7] * a6 + b[5] * a4 + b[3] * a2 + b[1] * eye)
    v = a6 @ (b[12] * a6 + b[10] * a4 + b[8] * a2) + b[6] * a6 + b[4] * a4 + b[2] * a2 + b[0] * eye
    r = np.linalg.solve(v - u, v + u)
    for _ in range(squarings):
        r = r @ r
    return r


def _balance(a: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """(D⁻¹AD, d): Parlett & Reinsch's balancing, D = diag(d) of powers of 2 (so exact), which
    evens each state's row and column 1-norms (LAPACK's dgebal without the permutations)."""
    a = a.copy()
    n = a.shape[0]
    d = np.ones(n)
    for _ in range(64):
        converged = True
        for i in range(n):
            col = float(np.sum(np.abs(a[:, i])) - abs(a[i, i]))
            row = float(np.sum(np.abs(a[i, :])) - abs(a[i, i]))
            if col == 0.0 or row == 0.0:
                continue  # an input column or an integrator's row: nothing to even out
            total, f = col + row, 1.0
            while col < row / 2.0:
                col, row, f = col * 2.0, row / 2.0, f * 2.0
            while col >= row * 2.0:
                col, row, f = col / 2.0, row * 2.0, f / 2.0
            if col + row < 0.95 * total:
                converged = False
                d[i] *= f
                a[:, i] *= f
                a[i, :] /= f
        if converged:
            break
    return a, d


def tf2ss(num: Sequence[float], den: Sequence[float]) -> tuple[np.ndarray, np.ndarray, np.ndarray, np.ndarray]:
    """A, B, C, D of num/den in controllable canonical form: scipy.signal.tf2ss's realisation
    (tested against it), without importing scipy.signal (0.6 s) on the simulator's path."""
    den_a = np.atleast_1d(np.asarray(den, dtype=float))
    num_a = np.atleast_1d(np.asarray(num, dtype=float)) / den_a[0]
    den_a = den_a / den_a[0]
    n = den_a.size - 1
    num_a = np.concatenate((np.zeros(n + 1 - num_a.size), num_a))
    d = np.array([[num_a[0]]])
    if n == 0:
        return np.zeros((1, 1)), np.zeros((1, 1)), np.zeros((1, 1)), d  # a static gain, as scipy gives it
    a = np.zeros((n, n))
    a[0, :] = -den_a[1:]
    a[1:, :-1] = np.eye(n - 1)
    b = np.zeros((n, 1))
    b[0, 0] = 1.0
    c = (num_a[1:] - num_a[0] * den_a[1:]).reshape(1, n)
    return a, b, c, d


def zoh(a: np.ndarray, b: np.ndarray, t: float) -> tuple[np.ndarray, np.ndarray]:
    """Φ = e^(A t) and Γ = ∫₀^t e^(Aη) dη · B, from one matrix exponential (Van Loan).

    The exact discretisation over t of x' = Ax + Bu with u held; Γ has the shape of b
    (a vector or a column).
    """
    a = np.asarray(a, dtype=float)
    b = np.asarray(b, dtype=float)
    n = a.shape[0]
    columns = b.reshape(n, -1)
    m = np.zeros((n + columns.shape[1], n + columns.shape[1]))
    m[:n, :n] = a * t
    m[:n, n:] = columns * t
    e = expm(m)
    return e[:n, :n], e[:n, n:].reshape(b.shape)


@dataclass(frozen=True, eq=False)
class DelayedZoh:
    """x[k+1] = Φx[k] + Γ₀u[k-d] + Γ₁u[k-d-1]: a held input delayed by d samples and f seconds."""

    phi: np.ndarray
    gamma0: np.ndarray
    gamma1: np.ndarray
    whole_samples: int
    fraction_s: float


def zoh_delayed(
    a: np.ndarray, b: np.ndarray, sample_period_s: float, delay_s: float, *, rate: float = 1.0
) -> DelayedZoh:
    """Exact discretisation at sample_period_s of x' = Ax + Bu(t - delay_s) with u held.

    `rate` is the time unit of A and B in 1/s (e.g. ω₀ for a `Companion`): the periods are
    multiplied by it before the exponentials. Γ₁ is zero when the delay is whole samples.
    """
    d, f = split_delay(delay_s, sample_period_s)
    phi_rest, gamma0 = zoh(a, b, (sample_period_s - f) * rate)
    if f > 0.0:
        phi_f, gamma_f = zoh(a, b, f * rate)
        return DelayedZoh(phi_rest @ phi_f, gamma0, phi_rest @ gamma_f, d, f)
    return DelayedZoh(phi_rest, gamma0, np.zeros_like(gamma0), d, f)


class Companion:
    """A continuous denominator in companion form, in the time unit 1/ω₀.

    ω₀ is the geometric mean of the pole magnitudes: a companion matrix with coefficients
    like 43170 (or 43170² for a squared denominator) is badly scaled; in units of 1/ω₀ its
    entries are O(1). Numerators are mapped into the same units by `realise`. The state
    equation is dx/dτ = A x + B u with τ = ω₀·t.
    """

    def __init__(self, den: ArrayLike):
        den = np.atleast_1d(np.asarray(den, dtype=float))
        if den.size < 2:
            raise ValueError("the model needs at least one pole")
        if den[0] == 0:
            raise ValueError("the leading denominator coefficient must not be 0")
        self.n = n = den.size - 1
        den = den / den[0]
        w0 = abs(den[-1]) ** (1.0 / n) if den[-1] != 0 else 1.0
        self.w0 = w0 if math.isfinite(w0) and w0 > 0 else 1.0
        self.den_scaled = den / self.w0 ** np.arange(n + 1)
        self.a_mat = np.zeros((n, n))
        self.a_mat[0, :] = -self.den_scaled[1:]
        self.a_mat[1:, :-1] = np.eye(n - 1)
        self.b_vec = np.zeros((n, 1))
        self.b_vec[0, 0] = 1.0

    def realise(self, num: ArrayLike, den_lead: float = 1.0) -> tuple[np.ndarray, float]:
        """C (length n) and D of num/(den_lead·monic den) in the scaled companion form."""
        num = np.atleast_1d(np.asarray(num, dtype=float)) / den_lead
        nonzero = np.flatnonzero(num)
        num = num[nonzero[0] :] if nonzero.size else num[:0]
        n = self.n
        if num.size > n + 1:
            raise ValueError("the transfer function must be proper")
        padded = np.zeros(n + 1)
        if num.size:
            padded[n + 1 - num.size :] = num
        padded = padded / self.w0 ** np.arange(n + 1)
        feedthrough = float(padded[0])
        return padded[1:] - feedthrough * self.den_scaled[1:], feedthrough


def _adjugate_basis(phi: np.ndarray, gamma: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """Characteristic polynomial of Φ and the rows e_jᵀ·adj(zI - Φ)·Γ as polynomials in z.

    Faddeev–LeVerrier: adj(zI - Φ) = Σ z^(n-1-k) M_k with M_0 = I, M_k = Φ M_(k-1) + c_k I.
    Returns (a, Q): a = [1, c_1..c_n]; Q is n × (n+1), descending powers, Q[:, 0] = 0.
    """
    n = phi.shape[0]
    a = np.ones(n + 1)
    q = np.zeros((n, n + 1))
    mk = np.eye(n)
    for k in range(n):
        q[:, 1 + k] = (mk @ gamma)[:, 0]
        prod = phi @ mk
        a[k + 1] = -np.trace(prod) / (k + 1)
        mk = prod + a[k + 1] * np.eye(n)
    return a, q


class HeldFilter:
    """A denominator discretised exactly at one sample period for one way of holding the input.

    hold="zoh": the input is held between samples and delayed by τ = d·Ts + f (see the
    module docstring), y[k] = Cx[k] + D·u(kTs - τ).
    hold="foh": the input is linear between samples (a sampled smooth signal), no delay.
    Any numerator over this denominator then costs only a few multiply-adds (`coefficients`),
    which is what an identification that filters many numerators through one denominator needs.
    """

    def __init__(self, den: ArrayLike, sample_period_s: float, delay_s: float = 0.0, hold: str = "zoh"):
        den = np.atleast_1d(np.asarray(den, dtype=float))
        self.den = Companion(den)
        self.den_lead = float(den[0])
        self.hold = hold
        if hold == "zoh":
            held = zoh_delayed(self.den.a_mat, self.den.b_vec, sample_period_s, delay_s, rate=self.den.w0)
            self.d, self.f = held.whole_samples, held.fraction_s
            self.a, self.q0 = _adjugate_basis(held.phi, held.gamma0)
            self.q1 = _adjugate_basis(held.phi, held.gamma1)[1] if self.f > 0.0 else None
        elif hold == "foh":
            if delay_s != 0.0:
                raise ValueError("the first-order hold filter takes no delay")
            self.d, self.f = 0, 0.0
            self.a, self.q0 = self._foh_basis(sample_period_s * self.den.w0)
            self.q1 = None
        else:
            raise ValueError(f"hold must be 'zoh' or 'foh', got {hold!r}")

    def _foh_basis(self, h: float) -> tuple[np.ndarray, np.ndarray]:
        n, a_mat, b_vec = self.den.n, self.den.a_mat, self.den.b_vec
        m = np.zeros((n + 2, n + 2))
        m[:n, :n] = a_mat * h
        m[:n, n : n + 1] = b_vec * h
        m[n, n + 1] = 1.0
        e = expm(m)
        phi, gamma1, gamma2 = e[:n, :n], e[:n, n : n + 1], e[:n, n + 1 : n + 2]
        # x[k+1] = Φx[k] + (Γ₁ - Γ₂)u[k] + Γ₂u[k+1]; ξ = x - Γ₂u makes it causal:
        # ξ[k+1] = Φξ[k] + (ΦΓ₂ + Γ₁ - Γ₂)u[k], y = Cξ + (D + CΓ₂)u
        a, q = _adjugate_basis(phi, phi @ gamma2 + gamma1 - gamma2)
        return a, q + gamma2 * a  # the CΓ₂·u term, folded into the basis

    def coefficients(self, num: ArrayLike) -> tuple[np.ndarray, np.ndarray]:
        """lfilter coefficients (b, a), in z⁻¹, of num/den under this hold."""
        c_vec, feedthrough = self.den.realise(num, self.den_lead)
        n, d = self.den.n, self.d
        b = np.zeros(d + n + 2)
        b[d : d + n + 1] += c_vec @ self.q0
        if self.q1 is not None:
            b[d + 1 : d + n + 2] += c_vec @ self.q1
        if feedthrough != 0.0:
            # when f > 0 the delayed input at a sample instant is still the previous held value
            start = d + 1 if self.f > 0.0 else d
            b[start : start + n + 1] += feedthrough * self.a
        return b, self.a

    def apply(self, num: ArrayLike, x: np.ndarray) -> np.ndarray:
        b, a = self.coefficients(num)
        from scipy import signal  # heavy to import: only the identification filters

        return signal.lfilter(b, a, x)


def discretise_zoh(
    num: ArrayLike, den: ArrayLike, delay_s: float, sample_period_s: float
) -> tuple[np.ndarray, np.ndarray]:
    """Exact discretisation of e^(-τs)·num/den for a held input: lfilter coefficients (b, a) in z⁻¹.

    τ may be any non-negative delay, also a fraction of a sample.
    """
    return HeldFilter(den, sample_period_s, delay_s, "zoh").coefficients(num)


def discretise_foh(num: ArrayLike, den: ArrayLike, sample_period_s: float) -> tuple[np.ndarray, np.ndarray]:
    """Discretisation of num/den for an input that is linear between samples (first-order hold).

    For sampled *smooth* signals (a measured output), where a hold would add half a sample of lag.
    """
    return HeldFilter(den, sample_period_s, 0.0, "foh").coefficients(num)


def simulate(num: ArrayLike, den: ArrayLike, delay_s: float, u: ArrayLike, sample_period_s: float) -> np.ndarray:
    """Output of e^(-τs)·num/den at the samples, for the held input u, from rest (exact ZOH)."""
    return HeldFilter(den, sample_period_s, delay_s, "zoh").apply(num, np.asarray(u, dtype=float))


# ----------------------------------------------------------------------------- step response


def step_response(num: ArrayLike, den: ArrayLike, delay_s: float, t_s: ArrayLike) -> np.ndarray:
    """The unit-step response y(t) from rest, delay included, exact at any times t >= 0.

    y(t) = C·∫₀^(t-τ) e^(Aη)dη·B + D for t >= τ, else 0. On a uniform grid the state is carried
    from one time to the next by one ZOH pair; otherwise each time costs one exponential.
    """
    t = np.asarray(t_s, dtype=float)
    flat = t.ravel()
    companion = Companion(den)
    c_vec, feedthrough = companion.realise(num, float(np.asarray(den, float)[0]))
    after = flat - delay_s
    y = np.zeros(flat.size)
    on = np.nonzero(after >= 0)[0]
    if on.size == 0:
        return y.reshape(t.shape)
    times = after[on] * companion.w0
    steps = np.diff(times)
    a_mat, b_vec = companion.a_mat, companion.b_vec[:, 0]
    uniform = steps.size > 0 and np.all(steps > 0) and np.ptp(steps) <= 1e-9 * abs(steps[0])
    if uniform:
        phi, gamma = zoh(a_mat, b_vec, float(steps[0]))
        x = zoh(a_mat, b_vec, float(times[0]))[1]
        states = np.empty((times.size, companion.n))
        for k in range(times.size):
            states[k] = x
            x = phi @ x + gamma
    else:
        states = np.array([zoh(a_mat, b_vec, float(tk))[1] for tk in times])
    y[on] = states @ c_vec + feedthrough
    return y.reshape(t.shape)


def first_reach_s(num: ArrayLike, den: ArrayLike, delay_s: float, *, horizon_s: float = 1.0) -> float:
    """When the step response first reaches its final value (T(0)), delay included.

    The response is searched on a grid over horizon_s after the delay (20 points per period
    of the fastest pole, at least 2000 points) and the crossing refined by root finding.
    A response that does not reach the final value within horizon_s (overdamped, or a
    negative gain) gives the time of its largest value, as the grid search would.
    """
    num = np.asarray(num, dtype=float)
    den = np.asarray(den, dtype=float)
    final = dc_gain(num, den)
    fastest = float(np.max(np.abs(np.roots(den)))) if den.size > 1 else 0.0
    n_points = int(min(max(2000, 20 * horizon_s * fastest / (2 * math.pi) + 1), 200_000))
    t = np.linspace(0.0, horizon_s, n_points)
    y = step_response(num, den, 0.0, t)
    reached = np.nonzero(y >= final)[0]
    if reached.size == 0:
        return float(t[np.argmax(y)] + delay_s)
    i = int(reached[0])
    if i == 0:
        return float(delay_s)

    def below(time_s: float) -> float:
        return float(step_response(num, den, 0.0, np.array([time_s]))[0] - final)

    from scipy import optimize

    crossing = optimize.brentq(below, t[i - 1], t[i], xtol=1e-12, rtol=1e-12)
    return float(crossing + delay_s)


# ---- T(s) as text ---------------------------------------------------------------------------------

_SUPERSCRIPTS = str.maketrans(
    {"⁰": "0", "¹": "1", "²": "2", "³": "3", "⁴": "4", "⁵": "5", "⁶": "6", "⁷": "7", "⁸": "8", "⁹": "9"}
)
_TERM = re.compile(r"([+-]?)\s*(\d+(?:\.\d*)?(?:[eE][+-]?\d+)?|\.\d+(?:[eE][+-]?\d+)?)?\s*\*?\s*(s(?:\^(\d+))?)?")


def _poly_text(coefficients: Sequence[float]) -> str:
    n = len(coefficients) - 1
    terms = []
    for k, c in enumerate(coefficients):
        power = n - k
        if c == 0 and len(coefficients) > 1:
            continue
        magnitude = f"{abs(float(c)):.6g}"
        s_part = "" if power == 0 else "s" if power == 1 else f"s^{power}"
        body = s_part if (s_part and magnitude == "1") else (f"{magnitude} {s_part}".strip())
        terms.append(("-" if c < 0 else "+", body))
    if not terms:
        return "0"
    text = ("-" if terms[0][0] == "-" else "") + terms[0][1]
    return text + "".join(f" {sign} {body}" for sign, body in terms[1:])


def format_tf(num: Sequence[float], den: Sequence[float], delay_s: float = 0.0) -> str:
    """T(s) as one line that `parse_tf` reads back: e^(-0.007 s) * (179.2 s + 41386) / (s^2 + 240.4 s + 43170)."""
    head = f"e^(-{delay_s:.6g} s) * " if delay_s else ""
    return f"{head}({_poly_text(num)}) / ({_poly_text(den)})"


def _parse_poly(text: str) -> list[float]:
    """A polynomial in s ('s^2 + 240.4 s + 43170') as coefficients in descending powers."""
    text = text.strip()
    if not text:
        raise ValueError("an empty polynomial")
    terms: dict[int, float] = {}
    pos = 0
    while pos < len(text):
        m = _TERM.match(text, pos)
        if m is None or m.end() == pos or not (m.group(2) or m.group(3)):
            raise ValueError(f"cannot read {text[pos:]!r} as a term of a polynomial in s")
        sign = -1.0 if m.group(1) == "-" else 1.0
        coefficient = float(m.group(2)) if m.group(2) else 1.0
        power = (int(m.group(4)) if m.group(4) else 1) if m.group(3) else 0
        terms[power] = terms.get(power, 0.0) + sign * coefficient
        pos = m.end()
        while pos < len(text) and text[pos] == " ":
            pos += 1
    top = max(terms)
    return [terms.get(p, 0.0) for p in range(top, -1, -1)]


def parse_tf(text: str) -> tuple[list[float], list[float], float | None]:
    """A T(s) from text: 'NUM / DEN' as coefficient lists ('179.2 41386 / 1 240.4 43170'), or the form
    `format_tf` writes (also with ·, −, ² as the report writes them). The delay is None when the text gives none.
    Raises ValueError saying what cannot be read."""
    clean = text.translate(_SUPERSCRIPTS).replace("−", "-").replace("·", "*").replace("×10^", "e").replace("²", "^2")
    clean = re.sub(r"s(\d)", r"s^\1", clean.replace("s^", "s^"))
    delay: float | None = None
    head = re.match(r"\s*e\^\(\s*-\s*([0-9.eE+-]+)\s*\*?\s*s\s*\)\s*\*?\s*", clean)
    if head:
        delay = float(head.group(1))
        clean = clean[head.end() :]
    if clean.count("/") != 1:
        raise ValueError("expected NUM / DEN")
    num_text, den_text = (part.strip() for part in clean.split("/"))
    if "s" in num_text or "s" in den_text or "(" in num_text:
        num = _parse_poly(num_text.strip().removeprefix("(").removesuffix(")"))
        den = _parse_poly(den_text.strip().removeprefix("(").removesuffix(")"))
    else:
        try:
            num = [float(p) for p in re.split(r"[\s,]+", num_text) if p]
            den = [float(p) for p in re.split(r"[\s,]+", den_text) if p]
        except ValueError:
            raise ValueError("a coefficient is not a number") from None
        if not num or not den:
            raise ValueError(f"the {'numerator' if not num else 'denominator'} has no coefficients")
    return num, den, delay
