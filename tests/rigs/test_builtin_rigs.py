"""The built-in rigs reproduce the paper's observations together (decision 0010).

The default rig's USM is nonlinear, so its figures are ranges around the paper's, measured from
runs of the example protocols; the linear rig keeps the paper's T(s) exactly (its exact
figures are checked against scipy in tests/devices/sim/test_physics.py).
"""

from __future__ import annotations

import numpy as np
import pytest

from coactbench.analysis.bla import sampled_response
from coactbench.analyze import analyze_run
from coactbench.kinds.multisine import bla_levels
from coactbench.rig import load_rig
from coactbench.storage import read_run


@pytest.fixture(scope="module")
def analysed(builtin_run):
    made: dict[str, object] = {}

    def get(name: str):
        if name not in made:
            made[name] = analyze_run(read_run(builtin_run(name)))
        return made[name]

    return get


def value(analysis, name: str) -> float:
    return analysis.results[name].value


def test_the_default_rig_is_nonlinear_and_the_linear_one_is_not():
    assert load_rig().config.sim.usm != "linear"
    assert load_rig("paper-usm-linear").config.sim.usm == "linear"
    assert load_rig("paper-usm-linear").config.sim.usm_encoder.jitter_counts == 0.0


def test_mls_fit_is_the_papers_and_the_residual_tests_say_the_linear_model_is_not_enough(analysed):
    mls = analysed("mls")
    assert 76.0 <= value(mls, "fit_percent") <= 88.0  # paper 81.94 %
    assert value(mls, "residual_test") > 1.0  # the worst lag over its whole-test bound
    assert not mls.results["residual_worst_lag"].value["passed"]
    assert any("is not adequate for these data" in w for w in mls.warnings)
    # the T(s) it fits is still the paper's, roughly: DC gain and delay
    assert value(mls, "dc_gain") == pytest.approx(41386 / 43170, rel=0.03)
    assert value(mls, "delay_s") == pytest.approx(0.007, abs=0.001)


def test_step_delay_and_overshoot_are_the_papers(analysed):
    step = analysed("step")
    assert value(step, "delay_s") == pytest.approx(0.007, abs=0.001)  # III.A: 7 ms
    assert 8.0 <= value(step, "overshoot_percent") <= 22.0  # Eq. 3 gives 18.8 %
    assert value(step, "time_to_final_s") == pytest.approx(0.018, abs=0.005)  # "arrives at ~18 ms"
    # Fig. 3: the steady-state error varies with the step's amplitude (stick-slip), unlike a linear plant's
    errors = [s["steady_state_error_percent"] for s in step.results["steps"].value]
    assert max(errors) - min(errors) > 3.0


def test_sweep_free_space_and_wall_figures_are_the_papers(analysed):
    assert value(analysed("sweep"), "clearance_slope") == pytest.approx(0.0464, rel=0.10)  # Eq. 10
    assert value(analysed("free"), "back_driving_force_max_n") < 0.4  # Fig. 7
    assert value(analysed("wall"), "breakthrough_force_n") == pytest.approx(4.0, abs=0.5)  # Fig. 8: slips near 4 N


def test_multisine_finds_odd_distortion_and_a_bla_that_is_the_linear_part(builtin_run, builtin_rig):
    plant = builtin_rig.config.sim.plant
    for level in bla_levels(read_run(builtin_run("multisine"))):
        f = level.frf.frequency_hz
        below = f < 30.0
        # the nominal linear part: the seed's scatter of its gain and bandwidth (0.3 %, 0.5 % sd) is far inside
        ref = sampled_response(plant.num, plant.den, plant.delay_s, f[below], 1000.0)
        ratio = level.frf.bla[below] / ref
        assert np.max(np.abs(20 * np.log10(np.abs(ratio)))) < 1.0, level.amplitude_deg
        assert np.max(np.abs(np.degrees(np.angle(ratio)))) < 5.0, level.amplitude_deg
        assert level.odd.detected.any(), level.amplitude_deg  # stick-slip is an odd nonlinearity
        assert level.even.detected.any(), level.amplitude_deg  # the direction-dependent gain an even one
