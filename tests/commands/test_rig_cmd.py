"""`coactbench rig check`: identify every device, read each sensor once, say what is missing.

Against the emulator the rig files get a host timeout of a second (the built-in rig's 50 ms is
within a busy machine's stalls); the board keeps its 50 ms watchdog, which a check never meets
since it never enables the motor.
"""

from __future__ import annotations

import yaml

from coactbench.cli import main
from coactbench.devices.serial.emulator import Emulator
from coactbench.rig import load_rig

from ..devices.serial.helpers import write_test_rig


def test_the_built_in_rig_has_no_ports(capsys):
    assert main(["rig", "check"]) == 1
    captured = capsys.readouterr()
    assert captured.out == ""
    assert captured.err.splitlines() == [
        "error: usm: <built-in paper-usm.yaml>:39: connection.usm.port: no port configured; "
        "give the USM driver board's serial port, e.g. /dev/ttyUSB0",
        "error: link_encoder: not read (it is read by the USM board)",
        "error: force_sensor: <built-in paper-usm.yaml>:40: connection.force_sensor.port: no port configured; "
        "give the SRI M8128 box's serial port, e.g. /dev/ttyUSB0",
    ]


def test_every_device_answers_the_emulator(tmp_path, capsys):
    with Emulator(load_rig("paper-usm-linear").config) as emu:
        emu.self_test()
        rig_path = write_test_rig(emu, tmp_path / "rig.yaml")  # a host timeout of 1 s: no stall near it
        assert main(["rig", "check", "--rig", str(rig_path)]) == 0
        assert not emu.saw_disable and emu.received["EN 1"] == 0  # a check never moves the motor
    out = capsys.readouterr().out.splitlines()
    assert out == [
        f"usm: coact-usm-emu serial EMU-0001 firmware {emu.FIRMWARE} on {emu.usm_port} at 921600 baud "
        "(res 0.022 deg, watchdog 50 ms)",
        "usm: encoder +0.000 deg, motor disabled",
        "link_encoder: +0.000 deg (read by the USM board)",
        f"force_sensor: SRI M8128 + SRI M3701 firmware {emu.SRI_FIRMWARE} on {emu.force_port} at 921600 baud",
        out[4],
        out[5],
        "rig check: every device answered",
    ]
    assert out[4].startswith("force_sensor: Fx ") and out[4].endswith("N (untared; the rig uses Fz)")
    # the rig file's recorded zero (never recorded: 0) subtracted
    assert (
        out[5]
        == "force_sensor: tared with the rig's recorded zero (never recorded): "
        + out[4][len("force_sensor: ") :].split(" (")[0]
    )


def test_one_line_per_missing_device(tmp_path, capsys):
    with Emulator(load_rig("paper-usm-linear").config) as emu:
        emu.self_test()
        rig_path = write_test_rig(emu, tmp_path / "rig.yaml")  # a host timeout of 1 s: no stall near it
        data = yaml.safe_load(rig_path.read_text())
        data["connection"]["force_sensor"]["port"] = None
        text = yaml.safe_dump(data, sort_keys=False)
        rig_path.write_text(text)
        assert main(["rig", "check", "--rig", str(rig_path)]) == 1
    lines = text.splitlines()
    block = lines.index("  force_sensor:", lines.index("connection:"))
    port_line = next(i for i in range(block, len(lines)) if lines[i].strip().startswith("port:")) + 1
    captured = capsys.readouterr()
    assert captured.out.splitlines()[0].startswith("usm: coact-usm-emu serial EMU-0001")
    assert captured.err.splitlines() == [
        f"error: force_sensor: {rig_path}:{port_line}: connection.force_sensor.port: "
        "no port configured; give the SRI M8128 box's serial port, e.g. /dev/ttyUSB0"
    ]


def test_a_port_with_nothing_behind_it(tmp_path, capsys):
    rig = load_rig().config.model_dump(mode="json")
    rig["connection"]["usm"]["port"] = "/dev/nonexistent-usm"
    rig["connection"]["force_sensor"]["port"] = "/dev/nonexistent-sri"
    path = tmp_path / "rig.yaml"
    path.write_text(yaml.safe_dump(rig))
    assert main(["rig", "check", "--rig", str(path)]) == 1
    assert capsys.readouterr().err.splitlines() == [
        "error: usm: cannot open /dev/nonexistent-usm at 115200 baud ([Errno 2] No such file or directory: '/dev/nonexistent-usm')",
        "error: link_encoder: not read (it is read by the USM board)",
        "error: force_sensor: cannot open /dev/nonexistent-sri at 115200 baud ([Errno 2] No such file or directory: '/dev/nonexistent-sri')",
    ]
