"""The five example protocols over the serial path give the analysis results of the direct sim.

Each protocol runs twice: on the simulated rig directly, and with `--device serial` against the
emulator (its hand plays the same protocol). Both runs are analysed, and the key results must
agree within 10 %. The serial runs take real time (about 90 s in all). They sample at 200 Hz
instead of 1000 Hz so that a busy two-core machine keeps up with the round trips (see test_serial_e2e.py).
"""

from __future__ import annotations

import re

import pytest

from coactbench.analyze import analyze_run
from coactbench.storage import read_run

from .test_serial_e2e import REPO, run_serial, run_sim, serve

# per example: the results compared, each within 10 %
COMPARED = {
    "step": ("delay_s", "overshoot_percent", "steady_state_error_percent", "peak_time_s"),
    "mls": ("dc_gain", "natural_frequency_hz", "damping_ratio"),
    "free": ("back_driving_force_max_n", "back_driving_force_rms_n", "coulomb_friction_n"),
    "sweep": ("clearance_slope", "r_squared", "collision_amplitude_deg"),
    "wall": ("zero_penetration_force_n", "stiffness_resolution_bound_n_per_mm", "contact_link_deg"),
}


@pytest.mark.parametrize("name", list(COMPARED))
def test_example_over_serial_matches_the_direct_sim(name, make_emulator, tmp_path):
    text = (REPO / "protocols" / f"{name}.yaml").read_text()
    protocol_path = tmp_path / f"{name}.yaml"
    protocol_path.write_text(re.sub(r"(?m)^sample_hz: 1000\b", "sample_hz: 200", text))
    emu, rig_path = serve(make_emulator, tmp_path, protocol_path)
    proc, out = run_serial(tmp_path, protocol_path, rig_path, timeout=120)
    assert proc.returncode == 0, proc.stderr
    serial = read_run(out)
    assert serial.attrs["device"] == "serial" and serial.status == "complete"
    direct = run_sim(tmp_path, protocol_path)
    got, want = analyze_run(serial).results, analyze_run(direct).results
    for key in COMPARED[name]:
        print(f"{name} {key}: serial {got[key].value:.5g}, direct {want[key].value:.5g}")
        assert got[key].value == pytest.approx(want[key].value, rel=0.10), key
    if name == "mls":
        # Over the ports each sample is read a fraction of a millisecond after its tick, when the
        # emulator serves it (its physics moves in 1 ms steps), so the response looks earlier:
        # 6.2-6.9 ms measured against 7.0 ms direct. 10 % of 7 ms is below that resolution.
        print(f"mls delay_s: serial {got['delay_s'].value:.5g}, direct {want['delay_s'].value:.5g}")
        assert got["delay_s"].value == pytest.approx(want["delay_s"].value, abs=0.001)
        # the same timing jitter is what the model cannot explain: the fit drops from 99.7 % to
        # 90-95 %, still above the protocol's limit of 80 %
        print(f"mls fit_percent: serial {got['fit_percent'].value:.4g}, direct {want['fit_percent'].value:.4g}")
        assert got["fit_percent"].value >= 80.0
    assert emu.saw_disable
