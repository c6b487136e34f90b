"""Excitation signals: maximal length sequences (MLS) and their design checks (paper III.B).

A held MLS with shift period Δ has the power spectral envelope Δ·sinc²(ωΔ/2) (the spectrum
of a random binary signal held for Δ).
`mls_design` puts numbers on it so a protocol can be judged before it is run: the
paper's own rule 1/(3Δ) > f_max (Eq. 1) is where the envelope is 1.65 dB down, and its
Δ = 20 ms leaves the rig's cut-off (≈ 54 Hz) 23 dB down, i.e. barely excited.
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np

# Feedback taps of maximal-length Fibonacci LFSRs (bit numbers, 1-based), one per register length.
_MLS_TAPS: dict[int, tuple[int, ...]] = {
    2: (2, 1),
    3: (3, 2),
    4: (4, 3),
    5: (5, 3),
    6: (6, 5),
    7: (7, 6),
    8: (8, 6, 5, 4),
    9: (9, 5),
    10: (10, 7),
    11: (11, 9),
    12: (12, 11, 10, 4),
    13: (13, 12, 11, 8),
    14: (14, 13, 12, 2),
    15: (15, 14),
    16: (16, 15, 13, 4),
}
MLS_BITS_RANGE = (min(_MLS_TAPS), max(_MLS_TAPS))

# sinc²(π x) = 1/2 at x = 0.4429: the half-power frequency of the envelope is 0.443/Δ.
_HALF_POWER_FACTOR = 0.442946470689452

# Below this envelope level a frequency of interest counts as "barely excited" (a factor 10 in power).
_WEAK_EXCITATION_DB = -10.0
_NULL_DB = -60.0


def mls_sequence(bits: int) -> np.ndarray:
    """One period of an MLS of length N = 2**bits - 1, as values in {-1, +1}."""
    if bits not in _MLS_TAPS:
        raise ValueError(f"bits must be in {MLS_BITS_RANGE[0]}..{MLS_BITS_RANGE[1]}, got {bits}")
    taps = _MLS_TAPS[bits]
    state = [1] * bits
    out = np.empty(2**bits - 1)
    for i in range(out.size):
        out[i] = 1.0 if state[-1] else -1.0
        feedback = 0
        for tap in taps:
            feedback ^= state[tap - 1]
        state = [feedback] + state[:-1]
    return out


def mls_envelope_db(frequency_hz: float | np.ndarray, shift_period_s: float) -> float | np.ndarray:
    """Spectral envelope Δ·sinc²(ωΔ/2) of a held MLS, in dB relative to its value at DC.

    Returns -inf at the envelope's nulls (multiples of 1/Δ).
    """
    if shift_period_s <= 0:
        raise ValueError(f"shift_period_s must be > 0, got {shift_period_s}")
    # np.sinc(x) = sin(πx)/(πx), and ωΔ/2 = π·f·Δ
    power = np.sinc(np.asarray(frequency_hz, dtype=float) * shift_period_s) ** 2
    with np.errstate(divide="ignore"):
        db = 10.0 * np.log10(power)
    return float(db) if np.ndim(db) == 0 else db


@dataclass(frozen=True)
class EnvelopePoint:
    """The MLS envelope at one named frequency."""

    name: str
    frequency_hz: float
    envelope_db: float


@dataclass(frozen=True, eq=False)
class MlsDesign:
    """An MLS excitation and what its spectrum can and cannot excite.

    `sequence_deg` is one period of the sequence scaled to ±amplitude_deg, one value per
    shift period (hold each value for shift_period_s).
    """

    bits: int
    length: int
    shift_period_s: float
    amplitude_deg: float
    duration_s: float
    band_rule_hz: float
    half_power_hz: float
    envelope: tuple[EnvelopePoint, ...]
    warnings: tuple[str, ...]
    sequence_deg: np.ndarray

    def envelope_db_at(self, name: str) -> float:
        for point in self.envelope:
            if point.name == name:
                return point.envelope_db
        raise KeyError(f"no envelope point named {name!r}; have {[p.name for p in self.envelope]}")


def _weak_excitation_warnings(envelope: tuple[EnvelopePoint, ...]) -> list[str]:
    """A warning for the natural frequency or the cut-off where the envelope is below -10 dB."""
    warnings = []
    for point in envelope:
        if point.name in ("natural_frequency", "cutoff") and point.envelope_db < _WEAK_EXCITATION_DB:
            label = "natural frequency" if point.name == "natural_frequency" else "cut-off"
            level = "at a null (a multiple of 1/Δ)" if point.envelope_db < _NULL_DB else f"{point.envelope_db:.1f} dB"
            warnings.append(
                f"the MLS envelope is {level} at the {label} {point.frequency_hz:.3g} Hz: "
                f"the input barely excites the dynamics there"
            )
    return warnings


def eq1_shift_period_advice(
    cutoff_hz: float,
    command_hz: float | None = None,
    sample_hz: float | None = None,
    command_hz_max: float | None = None,
) -> str:
    """What shift period would satisfy Eq. 1 (1/(3Δ) > cutoff_hz), as advice a protocol can take.

    With command_hz the shift period must be a whole number k of command periods, so the
    advice is the largest such k. When even one period is too long, it is the slowest command
    rate that allows one, which must divide sample_hz and not exceed the driver's
    command_hz_max, as a protocol's must; or, when there is none, that Eq. 1 cannot be met.
    """
    longest_s = 1.0 / (3.0 * cutoff_hz)  # Eq. 1 holds for Δ strictly below this
    if command_hz is None:
        return f"a shift period below {longest_s * 1e3:.3g} ms would satisfy it"
    step_s = 1.0 / command_hz
    whole = math.ceil(longest_s * command_hz - 1e-9) - 1  # the largest k with k·step < longest
    if whole >= 1:
        plural = "s" if whole > 1 else ""
        return f"shift_period_s: {whole * step_s:.9g} ({whole} command period{plural} at {command_hz:g} Hz) would satisfy it"
    needed = f"no whole number of {step_s * 1e3:g} ms command periods is short enough (Δ < {longest_s * 1e3:.3g} ms)"
    if sample_hz is None:
        faster_hz = float(math.floor(3.0 * cutoff_hz) + 1)
    else:
        divisor = math.ceil(sample_hz * longest_s - 1e-9) - 1  # command_hz = sample_hz / divisor > 3·cutoff
        if divisor < 1:
            return f"{needed}, and no command rate that divides sample_hz {sample_hz:g} Hz is fast enough"
        # the slowest whole-hertz rate that is fast enough reads best (200 Hz, not 166.667 Hz)
        whole_hz = [n for n in range(divisor, 0, -1) if float(sample_hz / n).is_integer()]
        faster_hz = sample_hz / (whole_hz[0] if whole_hz else divisor)
    if command_hz_max is not None and faster_hz > command_hz_max:
        return (
            f"{needed}, and a command rate fast enough ({faster_hz:.6g} Hz) exceeds the driver's "
            f"{command_hz_max:g} Hz: Eq. 1 cannot be met on this rig"
        )
    return f"{needed}: command_hz: {faster_hz:.9g} with shift_period_s: {1.0 / faster_hz:.9g} would"


def mls_design(
    bits: int,
    shift_period_s: float,
    amplitude_deg: float,
    cutoff_hz: float | None = None,
    natural_frequency_hz: float | None = None,
    *,
    settling_time_s: float | None = None,
    command_hz: float | None = None,
    sample_hz: float | None = None,
    command_hz_max: float | None = None,
) -> MlsDesign:
    """Check an MLS design against Eq. 1 and Eq. 2 and report its spectral envelope.

    cutoff_hz is the system's -3 dB frequency (f_max of Eq. 1), natural_frequency_hz its
    resonance; settling_time_s is t_s of Eq. 2 (N·Δ must exceed it). With command_hz, Δ must
    be a whole number of command periods (a protocol's shift period is, or it is refused), and
    the advice on Eq. 1 names only shift periods that are.
    """
    if amplitude_deg <= 0:
        raise ValueError(f"amplitude_deg must be > 0, got {amplitude_deg}")
    sequence = mls_sequence(bits)
    length = sequence.size
    if shift_period_s <= 0:
        raise ValueError(f"shift_period_s must be > 0, got {shift_period_s}")
    band_rule_hz = 1.0 / (3.0 * shift_period_s)
    half_power_hz = _HALF_POWER_FACTOR / shift_period_s

    named = [("band_rule", band_rule_hz), ("half_power", half_power_hz)]
    if natural_frequency_hz is not None:
        named.append(("natural_frequency", natural_frequency_hz))
    if cutoff_hz is not None:
        named.append(("cutoff", cutoff_hz))
    envelope = tuple(EnvelopePoint(name, f, float(mls_envelope_db(f, shift_period_s))) for name, f in named)

    warnings: list[str] = []
    if command_hz is not None:
        if not command_hz > 0:
            raise ValueError(f"command_hz must be > 0, got {command_hz}")
        periods = shift_period_s * command_hz
        if abs(periods - round(periods)) > 1e-6 or round(periods) < 1:
            warnings.append(
                f"Δ = {shift_period_s * 1e3:g} ms is not a whole number of {1e3 / command_hz:g} ms command "
                f"periods ({command_hz:g} Hz): a protocol with it is refused"
            )
    if cutoff_hz is not None and band_rule_hz <= cutoff_hz:
        warnings.append(
            f"1/(3Δ) = {band_rule_hz:.1f} Hz does not exceed the cut-off {cutoff_hz:.3g} Hz (Eq. 1); "
            + eq1_shift_period_advice(cutoff_hz, command_hz, sample_hz, command_hz_max)
        )
    warnings += _weak_excitation_warnings(envelope)
    duration_s = length * shift_period_s
    if settling_time_s is not None and duration_s <= settling_time_s:
        warnings.append(
            f"N·Δ = {length}·{shift_period_s:g} s = {duration_s:g} s does not exceed the settling time "
            f"{settling_time_s:g} s (Eq. 2)"
        )
    return MlsDesign(
        bits=bits,
        length=length,
        shift_period_s=shift_period_s,
        amplitude_deg=amplitude_deg,
        duration_s=duration_s,
        band_rule_hz=band_rule_hz,
        half_power_hz=half_power_hz,
        envelope=envelope,
        warnings=tuple(warnings),
        sequence_deg=amplitude_deg * sequence,
    )


def held_sequence(values: np.ndarray, hold_s: float, sample_period_s: float, periods: int = 1) -> np.ndarray:
    """Repeat `values` `periods` times, each value held for hold_s, sampled every sample_period_s.

    hold_s must be a whole number of samples (the rig samples the held command exactly).
    """
    ratio = hold_s / sample_period_s
    samples_per_value = int(round(ratio))
    if samples_per_value < 1 or not math.isclose(ratio, samples_per_value, rel_tol=1e-9, abs_tol=1e-9):
        raise ValueError(f"hold_s = {hold_s} is not a whole number of samples of {sample_period_s} s")
    return np.repeat(np.tile(np.asarray(values, dtype=float), periods), samples_per_value)
