"""The figures as drawn: text sizes, what each figure shows (issue 13), and the Fig. 5 phase lag explained.

The phase-lag tests are the experiment of decision 0016 on the simulator, whose /truth holds
the noise-free constraint: the lag of the measured response behind T(jω) is half a sample of
the *sample* rate (the recorded command is a staircase on the sample grid), not the command
hold, not the runner's read order, and the figure's correction removes it.
"""

from __future__ import annotations

import re

import numpy as np
import pytest
from scipy import signal

from coactbench import kinds
from coactbench.backends import open_devices
from coactbench.kinds.mls import held_sample_correction
from coactbench.lti import discretise_zoh, frequency_response, simulate
from coactbench.protocol import load_protocol
from coactbench.report.build import load_report_run, run_context
from coactbench.report.plotting import MIN_TEXT_PT
from coactbench.runner import run_protocol
from coactbench.storage import read_run
from tests.conftest import PROTOCOLS

from .conftest import ORDER

PLANT = ([179.2, 41386.0], [1.0, 240.4, 43170.0], 0.007)  # paper-usm-linear's sim.plant
_FONT = re.compile(r"font-size:\s*([0-9.]+)px|font:\s*(?:[a-z]+\s+)*([0-9.]+)px")


def _contexts(analyzed_runs) -> dict[str, dict]:
    return {name: run_context(i, load_report_run(analyzed_runs[name])) for i, name in enumerate(ORDER)}


@pytest.fixture(scope="module")
def contexts(analyzed_runs):
    return _contexts(analyzed_runs)


def test_every_figure_is_drawn_with_no_text_under_9_pt(contexts):
    for name, ctx in contexts.items():
        for figure in ctx["figures"]:
            svg = str(figure["svg"])
            sizes = [float(a or b) for a, b in _FONT.findall(svg)]
            assert sizes, (name, figure["id"])
            assert min(sizes) >= MIN_TEXT_PT, (name, figure["id"], min(sizes))
            # 7 in wide, so that at most 1.5x (the page's max-width) the text stays <= 13.5 px
            assert re.search(r'<svg[^>]*\bwidth="504pt"', svg), figure["id"]


def test_fig3_band_is_around_the_settled_value_and_states_it(contexts):
    step = contexts["step"]["figures"]
    overlay = next(f for f in step if f["id"].endswith("-overlay"))
    svg = str(overlay["svg"])
    # the legend names the band, the 10/90 % lines, and each step (colour by size, dashed when negative)
    for text in ("±2 % of the settled value", "10 % and 90 % (rise time)", "+0.5°", "−8°", "median delay"):
        assert text in svg, text
    assert "The settled values are" in overlay["caption"] and "median" in overlay["caption"]
    assert "response / its settled value" in svg


def test_fig5_axis_ends_at_the_command_rate_and_the_hold_is_stated(contexts):
    mls = contexts["mls"]
    bode = next(f for f in mls["figures"] if f["id"].endswith("-bode"))
    svg, caption = str(bode["svg"]), bode["caption"]
    assert "above the command Nyquist (50 Hz)" in svg
    assert "the sampled hold's 0.5 ms removed" in svg
    assert "half a sample (0.5 ms at 1000 Hz)" in caption and "decision 0016" in caption
    assert ">200<" not in svg  # no tick at 200 Hz: the axis ends at 100 Hz
    # after the correction, what is left of the lag is a fraction of a millisecond
    lag = re.search(r"(lags|leads) the model by ([0-9.]+) ms", caption)
    assert lag and float(lag.group(2)) < 0.3, caption


def test_fig6c_measured_and_predicted_collisions_are_told_apart(contexts):
    fit = next(f for f in contexts["sweep"]["figures"] if f["id"].endswith("-fit"))
    svg = str(fit["svg"])
    assert "collision, measured" in svg and "collision, predicted (Eq. 5–9)" in svg


def test_times_under_a_second_are_shown_in_ms(contexts):
    rows = {r.name: r for r in contexts["step"]["rows"]}
    assert rows["delay_s"].unit == "ms" and 5 < float(rows["delay_s"].value) < 10
    assert rows["delay_s"].limit.startswith("≤ 10 ms")
    sweep = {r.name: r for r in contexts["sweep"]["rows"]}
    assert sweep["first_contact_t_s"].unit == "s"  # an instant, not a duration


def test_device_rig_and_calibration_are_in_every_run(contexts):
    for ctx in contexts.values():
        assert ctx["device"] == {
            "code": "sim",
            "label": "simulated",
            "css": "sim",
            "meaning": ctx["device"]["meaning"],
        }
        rig = dict(ctx["rig_rows"])
        assert "0.16 m" in rig["geometry"] and "1.62" in rig["geometry"]
        assert "GTUSM-60" in rig["USM"] and "s² + 240.4 s + 43170" in rig["USM model T(s)"]
        assert "simulated plant" in rig
        calibration = {label: (text, state) for label, text, state in ctx["calibration_rows"]}
        assert calibration["rig calibration"] == ("never recorded in the rig file", "warn")
        assert "no calibration due date" in calibration["force sensor"][0]


# ----------------------------------------------------------------------------- the phase lag (decision 0016)


def _mls_run(tmp_path, rig, sample_hz: int):
    text = (PROTOCOLS / "mls.yaml").read_text(encoding="utf-8").replace("sample_hz: 1000", f"sample_hz: {sample_hz}")
    protocol = tmp_path / f"mls{sample_hz}.yaml"
    protocol.write_text(text, encoding="utf-8")
    loaded = load_protocol(protocol, rig.config)
    path = tmp_path / f"mls{sample_hz}.h5"
    run_protocol(loaded, rig, open_devices("sim", rig, loaded.model, 0), path, seed=0)
    return read_run(path, with_truth=True)


def _steady_periods(run, period: int) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """Command, truth and recorded constraint over whole MLS periods, the first (transient) one left out."""
    s = run.samples
    span = np.nonzero(s["mode"] == 2)[0]
    start = int(span[0]) + period
    n = ((int(span[-1]) + 1 - start) // period) * period
    sl = slice(start, start + n)
    return s["command"][sl], run.truth["constraint"][sl], s["constraint"][sl]


@pytest.mark.parametrize("sample_hz", [500, 1000])
def test_the_measured_response_lags_t_of_s_by_half_a_sample_and_the_correction_removes_it(
    tmp_path, paper_rig, sample_hz
):
    run = _mls_run(tmp_path, paper_rig, sample_hz)
    ts = 1.0 / sample_hz
    # the read order: the exact ZOH response of the true plant to the recorded command IS the truth,
    # sample for sample, with no shift (a one-sample shift is wrong by a quarter of a degree)
    y_sim = simulate(*PLANT, run.samples["command"], ts)
    assert np.max(np.abs(y_sim - run.truth["constraint"])) < 1e-9
    assert np.sqrt(np.mean((np.roll(y_sim, 1) - run.truth["constraint"])[10:] ** 2)) > 0.1
    # one MLS period per segment, a rectangular window: no leakage between the MLS's lines
    period = int(round(15 * 0.02 / ts))
    u, y_true, _ = _steady_periods(run, period)
    f, p_uu = signal.welch(u, fs=sample_hz, nperseg=period, window="boxcar", noverlap=0)
    _, p_uy = signal.csd(u, y_true, fs=sample_hz, nperseg=period, window="boxcar", noverlap=0)
    keep = (f > 0) & (f <= 45) & (p_uu > 1e-6 * p_uu.max())
    h = p_uy[keep] / p_uu[keep]
    w = 2 * np.pi * f[keep]
    # the estimate is the sampled-data system: the exact ZOH equivalent at the sample rate ...
    b, a = discretise_zoh(*PLANT, ts)
    z = np.exp(-1j * w * ts)
    g = np.polyval(b[::-1], z) / np.polyval(a[::-1], z)
    np.testing.assert_allclose(h, g, rtol=1e-6, atol=1e-9)
    # ... which lags T(jω) by half a sample (not the 5 ms of the 100 Hz command hold)
    t_jw = frequency_response(*PLANT, f[keep])
    lag_ms = -np.angle(h / t_jw) / w * 1000.0
    assert np.all(np.abs(lag_ms - ts * 500) < 0.03 * ts * 1000), lag_ms
    # and the figure's correction puts it back on T(jω), to within the hold's aliasing (under 2.5 % of
    # a sample: 0.025 ms at 1 kHz) at every frequency
    corrected = h / held_sample_correction(f[keep], ts)
    assert np.max(np.abs(np.angle(corrected / t_jw) / w * 1000.0)) < 0.025 * ts * 1000
    assert np.max(np.abs(20 * np.log10(np.abs(corrected / t_jw)))) < 0.1


def test_held_sample_correction_is_half_a_sample_and_the_holds_sinc():
    f = np.array([1.0, 10.0, 50.0])
    c = held_sample_correction(f, 1e-3)
    np.testing.assert_allclose(-np.angle(c) / (2 * np.pi * f), 0.5e-3)
    np.testing.assert_allclose(np.abs(c), np.sinc(f * 1e-3))


def test_the_registry_draws_the_figures_this_module_checks():
    assert {"step", "mls", "clearance_sweep", "free_space", "virtual_wall"} <= set(kinds.names())


@pytest.mark.parametrize("name", ORDER)
def test_figures_of_a_run_read_a_block_at_a_time_are_those_of_the_whole_run(analyzed_runs, monkeypatch, name):
    """Each kind's figures drawn from a run read with its channels on demand (the report's way), its
    envelopes and kinematics taken a few thousand rows at a time, are the whole arrays' byte for byte."""
    from coactbench.analysis import backdrive
    from coactbench.report import build, plotting

    path = analyzed_runs[name]
    whole = build.ReportRun(path, read_run(path, with_truth=False), build.read_analysis_file(path))
    drawn_whole = [f["svg"] for f in run_context(0, whole)["figures"]]
    monkeypatch.setattr(plotting, "READ_ROWS", 3000)
    monkeypatch.setattr(backdrive, "BLOCK_ROWS", 3000)
    lazy = load_report_run(path)
    assert lazy.run.scan_later is not None  # read a block at a time
    assert [f["svg"] for f in run_context(0, lazy)["figures"]] == drawn_whole
