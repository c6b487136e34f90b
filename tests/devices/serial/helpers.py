"""What the tests against the emulator share: margins that keep a busy machine's stalls harmless.

The emulator's board has a 50 ms watchdog, as the real board, and the built-in rig's host
timeout is 50 ms. On two cores shared by several test suites a process stalls for 150 ms
and more, so a test that is not about those deadlines gets generous ones: a board with a
TEST_WATCHDOG_MS watchdog (the serial rig's loop-overrun limit is the board's watchdog, so
the host's limit grows with it) and rig files whose timeout_s is TEST_TIMEOUT_S. The tests
about the deadlines ask for short ones themselves, and are marked `realtime`.
"""

from __future__ import annotations

from pathlib import Path

import yaml

from coactbench.devices.serial.emulator import Emulator

TEST_WATCHDOG_MS = 2000.0  # no stall of a busy machine comes near it
TEST_TIMEOUT_S = 1.0  # the host's timeout_s in the rig files the tests write

# a two-point Z-width grid (one K, one B, both grips: p000_K0p5_B3_light then p001_K0p5_B3_firm), sampled at
# 200 Hz as the serial examples are, for a loaded machine
TWO_GRIPS = (
    (Path(__file__).resolve().parents[3] / "protocols" / "z_width.yaml")
    .read_text()
    .replace("stiffness_n_per_mm: [0.4, 0.5,", "stiffness_n_per_mm: [0.5]  #")
    .replace("damping_n_s_per_m: [0, 3]", "damping_n_s_per_m: [3]")
    .replace("sample_hz: 1000\n", "sample_hz: 200\n")
)


def write_test_rig(emu: Emulator, path: Path, timeout_s: float = TEST_TIMEOUT_S, **kwargs) -> Path:
    """emu.write_rig(path, **kwargs), with timeout_s for both devices' links."""
    emu.write_rig(path, **kwargs)
    data = yaml.safe_load(path.read_text())
    for device in ("usm", "force_sensor"):
        data["connection"][device]["timeout_s"] = timeout_s
    path.write_text(yaml.safe_dump(data, sort_keys=False))
    return path


def write_practice_campaign(folder: Path) -> Path:
    """A three-run calibration campaign to practise over the emulator: a short step twice (the link off the hand),
    then a short wall at +4 deg pressed by it (with operator instructions); its file."""
    (folder / "step.yaml").write_text(
        "kind: step\nname: step-short\ncommand_hz: 100\nsample_hz: 200\nsettle_s: 0.1\namplitudes_deg: [1]\n"
        "hold_s: 0.2\nreturn_to_zero: true\noperator:\n  instructions: Take the link off.\n"
    )
    (folder / "wall.yaml").write_text(
        "kind: virtual_wall\nname: wall-short\ncommand_hz: 100\nsample_hz: 200\nsettle_s: 0.1\nwall_deg: 4\n"
        "operator:\n  instructions: Push the link into the wall.\n  approach_speed_deg_s: 4\n"
        "  force_ramp_n_per_s: 5\n  max_force_n: 3\n  hold_s: 0.2\n"
    )
    path = folder / "practice.yaml"
    path.write_text(
        "name: practice\ndecision_rule: simple\nprotocols:\n  - {protocol: step.yaml, repeats: 2}\n"
        "  - {protocol: wall.yaml, repeats: 1}\n"
    )
    return path
