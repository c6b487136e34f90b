"""The five example protocols over the serial path give the analysis results of the direct sim.

Each protocol runs twice: on the simulated rig directly, and with `--device serial` against the
emulator (its hand plays the same protocol). Both runs are analysed, and the key results must
agree within 10 %. The serial runs take real time, so they are marked `realtime`, and the two
longest are shortened (SHORTER: the sweep from 40 s to 21 s, its amplitudes 9 deg apart instead of
4, so four amplitudes spanning 4-31 deg are fitted before the contact at 34 deg; free motion 15 s
instead of 30), some 55 s in all instead of 90: both runs play the same shortened protocol, which is
what is compared.
They sample at 200 Hz instead of 1000 Hz so that a busy two-core machine keeps up with the round
trips, and get the margins of test_serial_e2e.py (a generous watchdog and host timeout): a stalled
host neither loses its motor nor aborts for a loop overrun.

A stalled host still starts its ticks late, and the emulator's physics does not wait for it,
so such a run is a different experiment: measured under load, runs with ticks 100-500 ms late
gave a clearance slope 13 % off and a back-driving force 14 times the direct sim's. The run
records each tick's lateness (`tick_late`), so the comparison is made only on a run that kept
its schedule (no tick more than ON_SCHEDULE_S late, ON_SCHEDULE_TIGHT_S where one stall moves the
headline, and at most LATE_TICKS_FRACTION of them
later than a sample period: an MLS record with 2 % of its ticks that late gave a natural
frequency 12 % off); a late run is tried again, and if no try
keeps the schedule the comparison is skipped, naming the lateness: the machine was too slow
to tell, which is not a failure of the serial path. A run on schedule that differs is run once
more (AGAIN_ON_A_DIFFERENCE), and that one decides: two that differ fail, with both named.
"""

from __future__ import annotations

import re

import numpy as np
import pytest

from coactbench.analyze import analyze_run
from coactbench.storage import read_run

from .test_serial_e2e import REPO, run_serial, run_sim, serve

ON_SCHEDULE_S = 0.025  # five 200 Hz sample periods
# tighter where one stall moves the headline: free space's is a maximum (a stall that lets the link reach the
# constraint, which then stops following, is a force spike no other tick has: a 24.5 ms stall under load gave
# 0.426 N against the direct 0.376 N), the MLS delay is compared to 0.3 ms (one 9.1 ms stall gave +0.51 ms),
# and the shortened sweep fits its slope to four amplitudes (one 13.1 ms stall in CI gave 0.0380 against 0.0473,
# when they were 20-32 deg)
ON_SCHEDULE_TIGHT_S = {"free": 0.010, "mls": 0.005, "sweep": 0.010}
LATE_TICKS_FRACTION = 0.01  # of the ticks, later than one sample period
TRIES = 3
# A run on schedule whose results differ is run once more, and the second must agree. Over the ptys
# each run is its own experiment: in one full suite run of six (2026-12-17) the MLS delay came out
# 0.42 ms long, its natural frequency and damping 3-4 % off, with no tick more than 3.8 ms late, where
# 26 runs beside two CPU hogs (ticks up to 7.8 ms late, the board's readings up to 10 ms after their
# ticks) stayed within -0.14 to +0.18 ms. What sets such a run apart is not found; an error of the
# serial path shows in both runs.
AGAIN_ON_A_DIFFERENCE = 1

# per example: what is shortened (text of the protocol -> its replacement)
SHORTER = {
    # Over the ports each half-cycle's peak clearance takes the loop's own latency as well (the
    # command is sent after the board's reading), 1-3 encoder counts more than the direct sim's at
    # 20-32 deg, varying with the host's load. Four amplitudes 4 deg apart (20-32) put that into the
    # slope and R²: beside two CPU hogs, five runs gave the slope -3.5 to +5.8 % from the direct sim
    # and R² 0.907-0.999 (CI once 0.928, +14 %); over 4-31 deg, +1.6 to +3.1 % and 0.992-0.999.
    "sweep": {"amplitudes_deg: {start: 4, stop: 48, step: 4}": "amplitudes_deg: {start: 4, stop: 48, step: 9}"},
    "free": {"duration_s: 30\n": "duration_s: 15\n"},
}

# per example: the results compared, each within 10 %
COMPARED = {
    "step": ("delay_s", "overshoot_percent", "steady_state_error_percent", "peak_time_s"),
    "mls": ("dc_gain", "natural_frequency_hz", "damping_ratio"),
    "free": ("back_driving_force_max_n", "back_driving_force_rms_n", "coulomb_friction_n"),
    "sweep": ("clearance_slope", "r_squared", "collision_amplitude_deg"),
    "wall": ("zero_penetration_force_n", "stiffness_resolution_bound_n_per_mm", "contact_link_deg"),
}


def _differences(name: str, analysed, direct) -> list[str]:
    """What of the serial run's analysis is not the direct sim's, one line each (none: it agrees)."""
    got, want = analysed.results, direct.results
    out = []
    for key in COMPARED[name]:
        print(f"{name} {key}: serial {got[key].value:.5g}, direct {want[key].value:.5g}")
        if got[key].value != pytest.approx(want[key].value, rel=0.10):
            out.append(f"{key}: serial {got[key].value:.5g}, direct {want[key].value:.5g} (10 %)")
    if name == "mls":
        # Over the ports each sample is read a fraction of a millisecond after its tick, when the
        # emulator serves it (its world moves in 1 ms steps), and a late tick's setpoint takes effect
        # late: at the nominal tick times the response looked earlier (6.2-6.9 ms against 7.0 ms
        # direct). The analysis places readings and setpoints at the board's time (usm_board_t,
        # decision 0021): measured within 0.005 ms of the direct sim at 200 Hz (idle, and with a core
        # kept busy), 0.041 ms at 1 kHz on a busy machine, -0.14 to +0.18 ms in 26 runs beside two CPU
        # hogs; 0.3 ms leaves a shared machine its margin.
        delay_ms, direct_ms = got["delay_s"].value * 1e3, want["delay_s"].value * 1e3
        print(f"mls delay_s: serial {delay_ms:.4f} ms, direct {direct_ms:.4f} ms")
        if abs(delay_ms - direct_ms) > 0.3:
            out.append(f"delay_s: serial {delay_ms:.4f} ms, direct {direct_ms:.4f} ms (0.3 ms)")
        assert any("timed by the USM board's clock" in note for note in analysed.notes)
        # what the board's clock cannot mend (readings missing where ticks were late, interpolated)
        # keeps the fit below the direct sim's 99.7 %: 98.5-99.3 % measured (90-95 % before it)
        print(f"mls fit_percent: serial {got['fit_percent'].value:.4g}, direct {want['fit_percent'].value:.4g}")
        if got["fit_percent"].value < 90.0:
            out.append(f"fit_percent: serial {got['fit_percent'].value:.4g} (at least 90)")
    return out


@pytest.mark.realtime
@pytest.mark.parametrize("name", list(COMPARED))
def test_example_over_serial_matches_the_direct_sim(name, make_emulator, tmp_path):
    text = (REPO / "protocols" / f"{name}.yaml").read_text()
    for old, new in SHORTER.get(name, {}).items():
        assert old in text, (name, old)
        text = text.replace(old, new)
    protocol_path = tmp_path / f"{name}.yaml"
    protocol_path.write_text(re.sub(r"(?m)^sample_hz: 1000\b", "sample_hz: 200", text))
    direct = analyze_run(run_sim(tmp_path, protocol_path))
    late: list[str] = []
    differed: list[list[str]] = []  # the differences of each run that kept its schedule
    for attempt in range(TRIES + AGAIN_ON_A_DIFFERENCE):
        if len(late) == TRIES and not differed:
            break
        emu, rig_path = serve(make_emulator, tmp_path, protocol_path)
        proc, out = run_serial(tmp_path, protocol_path, rig_path, name=f"serial-{attempt}.h5", timeout=300)
        assert proc.returncode == 0, proc.stderr
        serial = read_run(out)
        assert serial.attrs["device"] == "serial" and serial.status == "complete"
        assert emu.saw_disable and emu.watchdog_trips == 0
        emu.stop()
        ms = serial.samples["tick_late"] * 1000
        period_ms = 1000 / serial.attrs["sample_hz"]
        print(
            f"{name} try {attempt + 1}: tick lateness p50 {np.percentile(ms, 50):.2f} / p99 {np.percentile(ms, 99):.2f} / "
            f"max {ms.max():.1f} ms, {np.mean(ms > 1) * 100:.2f} % over 1 ms, {np.mean(ms > 5) * 100:.2f} % over 5 ms"
        )
        on_schedule_s = ON_SCHEDULE_TIGHT_S.get(name, ON_SCHEDULE_S)
        if ms.max() > on_schedule_s * 1000 or np.mean(ms > period_ms) > LATE_TICKS_FRACTION:
            late.append(f"max {ms.max():.0f} ms, {np.mean(ms > period_ms) * 100:.1f} % of ticks over {period_ms:g} ms")
            continue
        differences = _differences(name, analyze_run(serial), direct)
        if not differences:
            return
        differed.append(differences)
        assert len(differed) <= AGAIN_ON_A_DIFFERENCE, "; ".join(
            f"run {i + 1}: " + ", ".join(d) for i, d in enumerate(differed)
        )
    if differed:
        pytest.fail(f"{name}: the one run on schedule differs from the direct sim: " + ", ".join(differed[0]))
    pytest.skip(
        f"{name}: this machine was too slow to keep a real-time run on schedule, so its results are "
        f"not comparable with the direct sim's: tick lateness {'; '.join(late)} ({len(late)} tries)"
    )
