"""`coactbench model clearance|inertia|mls`: the paper's design models, computed for a rig or a T(s)."""

from __future__ import annotations

import json
import math
from pathlib import Path

import typer
from pydantic import ValidationError
from rich.console import Console
from rich.table import Table

from ..errors import InputError
from ..rig import TransferFunction, load_rig

console = Console(highlight=False)
model_app = typer.Typer(
    help="Design models of the paper: clearance (Eq. 5-9), inertia (Table I), MLS (Eq. 1-2).", no_args_is_help=True
)

# Eq. 8: omega <= 2 pi / 5 rad/s, i.e. 0.2 Hz
EQ8_FREQ_MAX_HZ = 0.2


def register(app: typer.Typer) -> None:
    app.add_typer(model_app, name="model")


def parse_tf(text: str, delay_s: float | None) -> TransferFunction:
    """--tf as lti.parse_tf reads it; --delay, when given, overrides a delay the text writes."""
    from ..lti import parse_tf as parse

    try:
        num, den, written_delay = parse(text)
        delay = delay_s if delay_s is not None else (written_delay or 0.0)
        return TransferFunction(num=num, den=den, delay_s=delay)
    except ValueError as exc:
        if isinstance(exc, ValidationError):
            raise InputError(f"--tf {text!r}: {exc.errors()[0]['msg'].removeprefix('Value error, ')}") from None
        raise InputError(
            f'--tf {text!r}: {exc}; e.g. --tf "179.2 41386 / 1 240.4 43170" or the model `coactbench analyze` prints'
        ) from None


def _emit(data: dict, as_json: bool) -> bool:
    if as_json:
        print(json.dumps(data, indent=2, allow_nan=False))
    return as_json


@model_app.command("clearance")
def clearance(
    rig_file: Path | None = typer.Option(
        None, "--rig", metavar="RIG.yaml", help="Use this rig's T(s) (default: the built-in)."
    ),
    tf: str | None = typer.Option(None, "--tf", metavar='"NUM / DEN"', help="A T(s) instead of the rig's."),
    delay_s: float | None = typer.Option(
        None, "--delay", metavar="S", help="Input delay of --tf, in s (default: the one it writes, else 0)."
    ),
    freq_max_hz: float = typer.Option(
        EQ8_FREQ_MAX_HZ, "--freq-max", metavar="HZ", help="Top of the grid (Eq. 8: 0.2 Hz)."
    ),
    command_hz: float | None = typer.Option(
        None, "--command-hz", metavar="HZ", help="Include the command loop's sample-and-hold at this rate."
    ),
    points: int = typer.Option(41, "--points", help="Grid points from 0 to --freq-max."),
    as_json: bool = typer.Option(False, "--json", help="Print one JSON object and nothing else."),
) -> None:
    """Clearance per unit amplitude (Eq. 5-9): max over t of e(t)/A, over a frequency grid."""
    from ..analysis.clearance import clearance_model

    if tf is not None and rig_file is not None:
        raise InputError("give --rig or --tf, not both")
    if freq_max_hz <= 0:
        raise InputError(f"--freq-max: must be > 0 Hz, got {freq_max_hz:g}")
    if delay_s is not None and delay_s < 0:
        raise InputError(f"--delay: must be >= 0 s, got {delay_s:g}")
    if points < 2:
        raise InputError(f"--points: need at least 2, got {points}")
    model_tf = parse_tf(tf, delay_s) if tf is not None else load_rig(rig_file).config.usm.transfer_function
    m = clearance_model(
        model_tf.num, model_tf.den, model_tf.delay_s, freq_max_hz, command_hz=command_hz, n_points=points
    )
    data = {
        "coefficient": m.coefficient,
        "freq_max_hz": m.freq_max_hz,
        "frequency_at_max_hz": m.frequency_at_max_hz,
        "command_hz": m.command_hz,
        "transfer_function": {"num": list(model_tf.num), "den": list(model_tf.den), "delay_s": model_tf.delay_s},
        "curve": [{"freq_hz": f, "coefficient": c} for f, c in m.curve],
        "steady_state_curve": [{"freq_hz": f, "coefficient": c} for f, c in m.steady_state_curve],
    }
    if _emit(data, as_json):
        return
    table = Table(title="clearance per unit amplitude (deg/deg)", title_justify="left")
    for col in ("frequency (Hz)", "from rest", "steady state"):
        table.add_column(col, justify="right")
    step = max(1, len(m.curve) // 10)
    for (f, c), (_, ss) in list(zip(m.curve, m.steady_state_curve))[::step]:
        table.add_row(f"{f:.4g}", f"{c:.4f}", f"{ss:.4f}")
    console.print(table)
    console.print(
        f"coefficient {m.coefficient:.4f} (max up to {m.freq_max_hz:g} Hz, at {m.frequency_at_max_hz:.3g} Hz): "
        f"max clearance = {m.coefficient:.4f} x A; paper's Eq. 9: 0.0416 x A",
        markup=False,
    )


@model_app.command("inertia")
def inertia(
    rig_file: Path | None = typer.Option(
        None, "--rig", metavar="RIG.yaml", help="Rig file (default: the built-in paper rig)."
    ),
    as_json: bool = typer.Option(False, "--json", help="Print one JSON object and nothing else."),
) -> None:
    """J1/J2 (paper II, Table I): the inertia the hand feels with and without co-actuation."""
    from ..analysis.inertia import apparent_mass_kg, inertia_comparison

    rig = load_rig(rig_file).config
    i = rig.inertia
    c = inertia_comparison(i.link_kg_mm2, i.motor_kg_mm2, i.gear_kg_mm2, i.gear_ratio)
    data = {
        "j1_kg_mm2": c.j1_kg_mm2,
        "j2_kg_mm2": c.j2_kg_mm2,
        "ratio_percent": c.ratio_percent,
        "tip_mass_kg": apparent_mass_kg(c.j1_kg_mm2, rig.geometry.link_radius_m),
    }
    if _emit(data, as_json):
        return
    console.print(f"J1 = J_link = {c.j1_kg_mm2:.2f} kg*mm^2 (co-actuation)", markup=False)
    console.print(f"J2 = J_link + J_gear + J_motor*R^2 = {c.j2_kg_mm2:.2f} kg*mm^2 (motor on the link)", markup=False)
    console.print(
        f"J1/J2 = {c.ratio_percent:.1f} % (paper: 16.8 %); J1 is {data['tip_mass_kg']:.4f} kg at the tip", markup=False
    )


@model_app.command("mls")
def mls(
    bits: int = typer.Option(..., "--bits", metavar="N", help="Register length: N = 2^bits - 1."),
    shift_period_s: float = typer.Option(..., "--shift-period", metavar="S", help="Shift period Δ in s."),
    amplitude_deg: float = typer.Option(
        ..., "--amplitude", metavar="DEG", help="MLS amplitude in deg (the ±level of the signal)."
    ),
    cutoff_hz: float | None = typer.Option(
        None, "--cutoff", metavar="HZ", help="f_max of Eq. 1 (default: the rig's cut-off)."
    ),
    command_hz: float = typer.Option(
        100.0, "--command-hz", metavar="HZ", help="The protocol's command_hz: Δ must be a whole number of its periods."
    ),
    sample_hz: float = typer.Option(
        1000.0, "--sample-hz", metavar="HZ", help="The protocol's sample_hz (a whole multiple of command_hz)."
    ),
    rig_file: Path | None = typer.Option(
        None, "--rig", metavar="RIG.yaml", help="Rig file (default: the built-in paper rig)."
    ),
    as_json: bool = typer.Option(False, "--json", help="Print one JSON object and nothing else."),
) -> None:
    """Check an MLS design against Eq. 1 and Eq. 2 and show its spectral envelope."""
    from ..analysis.signals import MLS_BITS_RANGE, mls_design
    from ..kinds.mls import rig_cutoff_hz, rig_settling_time_s

    if not MLS_BITS_RANGE[0] <= bits <= MLS_BITS_RANGE[1]:
        raise InputError(f"--bits: must be within {MLS_BITS_RANGE[0]}..{MLS_BITS_RANGE[1]}, got {bits}")
    if shift_period_s <= 0:
        raise InputError(f"--shift-period: must be > 0 s, got {shift_period_s:g}")
    if amplitude_deg <= 0:
        raise InputError(f"--amplitude: must be > 0 deg, got {amplitude_deg:g}")
    if not 1.0 <= command_hz <= 10_000.0:
        raise InputError(f"--command-hz: must be within 1..10000 Hz, got {command_hz:g}")
    if not 1.0 <= sample_hz <= 20_000.0 or abs(sample_hz / command_hz - round(sample_hz / command_hz)) > 1e-9:
        raise InputError(f"--sample-hz: must be a whole multiple of --command-hz within 1..20000 Hz, got {sample_hz:g}")
    rig = load_rig(rig_file).config
    tf = rig.usm.transfer_function
    natural_hz = math.sqrt(tf.den[-1] / tf.den[0]) / (2 * math.pi) if len(tf.den) == 3 else None
    d = mls_design(
        bits,
        shift_period_s,
        amplitude_deg,
        cutoff_hz if cutoff_hz is not None else rig_cutoff_hz(rig),
        natural_hz,
        settling_time_s=rig_settling_time_s(rig),
        command_hz=command_hz,
        sample_hz=sample_hz,
        command_hz_max=rig.usm.command_hz_max,
    )
    data = {
        "length": d.length,
        "duration_s": d.duration_s,
        "band_rule_hz": d.band_rule_hz,
        "half_power_hz": d.half_power_hz,
        "envelope_db": {p.name: p.envelope_db for p in d.envelope},
        "envelope_frequency_hz": {p.name: p.frequency_hz for p in d.envelope},
        "warnings": list(d.warnings),
        "sequence": [float(v) for v in d.sequence_deg],
    }
    if _emit(data, as_json):
        return
    console.print(
        f"N = 2^{bits} - 1 = {d.length}; one period N*Δ = {d.duration_s:g} s; 1/(3Δ) = {d.band_rule_hz:.1f} Hz; "
        f"-3 dB at {d.half_power_hz:.1f} Hz",
        markup=False,
    )
    table = Table(title="spectral envelope Δ·sinc²(ωΔ/2), relative to DC", title_justify="left")
    for col in ("at", "frequency (Hz)", "envelope (dB)"):
        table.add_column(col, justify="left" if col == "at" else "right")
    for p in d.envelope:
        table.add_row(p.name.replace("_", " "), f"{p.frequency_hz:.3g}", f"{p.envelope_db:.2f}")
    console.print(table)
    for w in d.warnings:
        console.print(f"warning: {w}", markup=False, style="yellow")
