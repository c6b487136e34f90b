"""The paper's published values, shown in the report beside ours (reference/usm-co-actuation-paper.txt).

One table, keyed by (kind, result name). `value` is in the unit of our result of that name;
`where` names the section, equation or figure; `text` is how the paper states it (so an
approximate or bounding statement is not shown as an exact number); `note` says where the
paper itself is off.
"""

from __future__ import annotations

import math
from dataclasses import dataclass


@dataclass(frozen=True)
class PaperValue:
    value: float
    text: str
    where: str
    note: str = ""


# T(s) of Eq. 3: e^(-0.007 s) (179.2 s + 41386) / (s^2 + 240.4 s + 43170)
PAPER_TF = {"num": [179.2, 41386.0], "den": [1.0, 240.4, 43170.0], "delay_s": 0.007}
_WN = math.sqrt(43170.0)

PAPER_VALUES: dict[tuple[str, str], PaperValue] = {
    ("step", "delay_s"): PaperValue(0.007, "7 ms", "III.A, Fig. 3"),
    ("step", "time_to_final_s"): PaperValue(0.018, "≈ 18 ms (target reached)", "III.A, Fig. 3"),
    ("step", "settling_time_s"): PaperValue(0.018, "≈ 18 ms (target reached)", "III.A, Fig. 3",
                                            "the paper gives the time to reach the target, not a ±2 % settling time"),
    ("mls", "fit_percent"): PaperValue(81.94, "81.94 %", "III.C, Eq. 3"),
    ("mls", "dc_gain"): PaperValue(41386.0 / 43170.0, "0.9587 (41386/43170)", "Eq. 3"),
    ("mls", "delay_s"): PaperValue(0.007, "7 ms", "Eq. 3"),
    ("mls", "natural_frequency_hz"): PaperValue(_WN / (2 * math.pi), f"{_WN / (2 * math.pi):.2f} Hz (√43170/2π)",
                                                "Eq. 3 (derived)"),
    ("mls", "damping_ratio"): PaperValue(240.4 / (2 * _WN), f"{240.4 / (2 * _WN):.4f} (240.4/(2·√43170))",
                                         "Eq. 3 (derived)"),
    ("mls", "cutoff_hz"): PaperValue(50.0, "≈ 50 Hz", "III.C, Fig. 5"),
    ("free_space", "back_driving_force_max_n"): PaperValue(0.4, "< 0.4 N", "V.B, Fig. 7"),
    ("clearance_sweep", "clearance_slope"): PaperValue(0.0464, "0.0464", "V.A, Eq. 10"),
    ("clearance_sweep", "clearance_intercept_deg"): PaperValue(-0.0379, "−0.0379°", "V.A, Eq. 10"),
    ("clearance_sweep", "r_squared"): PaperValue(0.9799, "0.9799", "V.A, Eq. 10"),
    ("clearance_sweep", "model_slope"): PaperValue(
        0.0416, "0.0416", "IV, Eq. 9",
        "the paper's model leaves out the 100 Hz command hold that ours includes"),
    ("clearance_sweep", "model_slope_paper"): PaperValue(0.0416, "0.0416", "IV, Eq. 9"),
    ("clearance_sweep", "slope_error_percent"): PaperValue(10.3, "10.3 %", "V.A (Eq. 9 against Eq. 10)"),
    ("virtual_wall", "stiffness_resolution_bound_n_per_mm"): PaperValue(
        61.5, "61.5 N/mm", "V.C, Eq. 11",
        "Eq. 11 uses 0.065 mm for one count; the exact tip resolution is 0.0614 mm, "
        "so 4 N / 0.0614 mm = 65.1 N/mm"),
    ("virtual_wall", "tip_resolution_mm"): PaperValue(
        0.065, "0.065 mm", "V.C", "0.022° at 0.16 m is 0.0614 mm"),
    ("virtual_wall", "zero_penetration_force_n"): PaperValue(4.0, "≈ 4 N", "V.C, Fig. 8"),
    ("virtual_wall", "breakthrough_force_n"): PaperValue(4.0, "≈ 4 N (0.64 N·m)", "V.C, Fig. 8"),
}


def paper_value(kind: str, name: str) -> PaperValue | None:
    return PAPER_VALUES.get((kind, name))
