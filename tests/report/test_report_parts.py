"""The report's building blocks: thinning, number and model formatting, limits, the paper's table."""

from __future__ import annotations

import math

import numpy as np

from coactbench.formatting import fmt_number
from coactbench.kinds import paper_values
from coactbench.kinds.mls import PAPER_TF
from coactbench.report.build import limit_text, model_text, result_rows
from coactbench.report.plotting import MAX_LINE_POINTS, even_pick, thin, to_svg

PAPER_VALUES = paper_values()


def test_thin_keeps_every_series_extremes_and_the_ends():
    t = np.arange(200_000) * 1e-3
    y = np.sin(t)
    z = np.zeros_like(t)
    y[123_457] = 50.0  # a one-sample spike
    z[77_777] = -9.0
    tt, yy, zz = thin(t, y, z)
    assert tt.size <= MAX_LINE_POINTS and np.all(np.diff(tt) > 0)
    assert yy.max() == 50.0 and zz.min() == -9.0 and tt[0] == 0.0 and tt[-1] == t[-1]
    short = np.arange(10.0)
    assert all(np.array_equal(a, b) for a, b in zip(thin(short, short), (short, short)))


def test_even_pick():
    assert even_pick(10).tolist() == list(range(10))
    picked = even_pick(1_000_000, 100)
    assert picked.size == 100 and picked[0] == 0 and picked[-1] == 999_999


def test_numbers_models_and_limits_read_as_a_person_writes_them():
    assert fmt_number(0.0070013) == "0.007001" and fmt_number(-0.0379) == "−0.0379"
    assert fmt_number(3000) == "3000" and fmt_number(None) == "—" and fmt_number(1.5e-7) == "1.5×10^−7"
    assert model_text(PAPER_TF) == "e^(−0.007 s)·(179.2 s + 41386) / (s² + 240.4 s + 43170)"
    assert model_text({"num": [1.0], "den": [1.0, 2.0], "delay_s": 0.0}) == "(1) / (s + 2)"
    assert limit_text({"min": 80, "max": None, "marginal": 2}) == "≥ 80 (marginal within 2)"
    assert limit_text({"min": None, "max": 0.01}) == "≤ 0.01"
    assert limit_text({"min": 1, "max": 2}) == "1 … 2"


def test_result_rows_put_limits_verdicts_and_the_paper_beside_each_result():
    results = {
        "fit_percent": {"value": 81.9, "unit": "%", "ci95": [80.1, 83.0]},
        "model": {"value": PAPER_TF, "unit": ""},
        "cutoff_hz": {"value": None, "unit": "Hz"},
    }
    verdicts = {
        "fit_percent": {"limit": {"min": 80, "max": None, "marginal": 2}, "outcome": "marginal"},
        "dc_gain": {"limit": {"min": 0.9}, "outcome": "fail", "why": "no value to judge"},
    }
    rows = {r.name: r for r in result_rows("mls", results, verdicts)}
    fit = rows["fit_percent"]
    assert (fit.value, fit.unit, fit.ci95, fit.limit, fit.outcome) == (
        "81.9",
        "%",
        "80.1 … 83",
        "≥ 80 % (marginal within 2)",
        "marginal",
    )
    assert fit.paper == "81.94 %" and "Eq. 3" in fit.paper_where
    assert rows["model"].structured and rows["model"].paper.startswith("e^(−0.007 s)")
    assert rows["cutoff_hz"].value == "—" and rows["cutoff_hz"].paper == "≈ 50 Hz"
    assert rows["dc_gain"].outcome == "fail" and rows["dc_gain"].why == "no value to judge"  # a verdict without result


def test_paper_table_states_the_papers_numbers_and_its_slips():
    assert PAPER_VALUES[("mls", "fit_percent")].value == 81.94
    assert math.isclose(PAPER_VALUES[("mls", "dc_gain")].value, 0.9587, abs_tol=1e-4)
    wall = PAPER_VALUES[("virtual_wall", "stiffness_resolution_bound_n_per_mm")]
    assert wall.value == 61.5 and "Eq. 11" in wall.where and "65.1" in wall.note and "0.0614" in wall.note
    sweep = {k[1]: v.value for k, v in PAPER_VALUES.items() if k[0] == "clearance_sweep"}
    assert sweep["clearance_slope"] == 0.0464 and sweep["clearance_intercept_deg"] == -0.0379
    assert sweep["r_squared"] == 0.9799 and sweep["model_slope_paper"] == 0.0416
    assert PAPER_VALUES[("step", "delay_s")].value == 0.007
    assert PAPER_VALUES[("free_space", "back_driving_force_max_n")].text == "< 0.4 N"
    for paper in PAPER_VALUES.values():
        assert paper.where and paper.text


def test_svg_is_inline_ready_and_its_ids_are_the_figures_own():
    from matplotlib.figure import Figure

    fig = Figure(figsize=(3, 2), layout="constrained")
    ax = fig.add_subplot()
    ax.plot([0, 1], [0, 1], marker="o")
    svg = to_svg(fig, "figX")
    assert svg.startswith("<svg") and "<?xml" not in svg and "<!DOCTYPE" not in svg
    assert "<dc:date>" not in svg
    import re

    ids = re.findall(r'\bid="([^"]+)"', svg)
    assert ids and all(i.startswith("figX-") for i in ids)
    for ref in re.findall(r"url\(#([^)]+)\)|href=\"#([^\"]+)\"", svg):
        assert (ref[0] or ref[1]) in ids


def test_device_badges_and_calibration_state():
    from coactbench.report.build import calibration_rows, device_info, display_unit

    assert device_info("sim")["label"] == "simulated" and device_info("serial")["label"] == "real rig"
    assert device_info("import")["css"] == "import" and device_info(None)["label"] == "unknown"
    rig = {
        "calibration": {"date": "2026-01-10", "by": "A. Tech", "force_tare_n": [0.01, 0.0, -0.02]},
        "usm": {"transfer_function": {"num": [1], "den": [1, 1], "provenance": {"source": "calibration X"}}},
        "instruments": {
            "force_sensor": {"serial": "S1", "certificate": "C1", "calibration_due": "2026-06-01"},
            "usm_board": {"serial": "B1", "calibration_due": "2027-01-01"},
            "link_encoder": {"serial": None},
        },
    }
    rows = {label: (text, state) for label, text, state in calibration_rows(rig, {}, "2026-07-01T10:00:00Z")}
    assert rows["rig calibration"] == ("2026-01-10 by A. Tech", "ok")
    assert rows["model T(s) from"] == ("calibration X", "ok")
    assert rows["force sensor"][1] == "bad" and "overdue at the run" in rows["force sensor"][0]
    assert rows["usm board"] == ("serial B1, certificate —; calibration due 2027-01-01", "ok")
    assert rows["link encoder"][1] == "warn"
    assert display_unit("delay_s", "s", 0.007) == ("ms", 1000.0)
    assert display_unit("first_contact_t_s", "s", 0.5) == ("s", 1.0)
    assert display_unit("excitation_start_s", "s", 0.2) == ("s", 1.0)
    assert display_unit("hold_s", "s", 4.0) == ("s", 1.0)
