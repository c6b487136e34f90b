"""The runner's supervisor and its way out: every trip ends in a safe stop and a marked file."""

from __future__ import annotations

import pytest

from coactbench.backends import open_devices
from coactbench.devices.base import UsmFeedback
from coactbench.errors import DeviceError
from coactbench.protocol import load_protocol
from coactbench.runner import EffectiveSafety, SafetyTrip, Supervisor, run_protocol
from coactbench.storage import read_run
from tests.conftest import PROTOCOLS

OK = UsmFeedback(0.0, 0.0, 0.0, True)


def _supervisor(paper_rig, late_s=0.05):
    protocol = load_protocol(PROTOCOLS / "wall.yaml", paper_rig.config).model
    return Supervisor(EffectiveSafety.of(paper_rig, protocol), 100.0, late_s)


@pytest.mark.parametrize(
    "args, what",
    [
        ((60.0, 0.0, 0.0, (0, 0, 0), 0.0, OK, False), "link at 60.00 deg"),
        ((0.0, -56.0, 0.0, (0, 0, 0), 0.0, OK, False), "constraint at -56.00 deg"),
        ((0.0, 0.0, 0.0, (20, 0, 25), 0.0, OK, False), "force 32.02 N exceeds 30 N"),
        ((0.0, 0.0, 16.0, (0, 0, 0), 0.0, OK, False), "following error 16.00 deg"),
        ((0.0, 0.0, 0.0, (0, 0, 0), 0.06, OK, False), "loop overrun: a tick started 60 ms late"),
    ],
)
def test_each_limit_trips(paper_rig, args, what):
    with pytest.raises(SafetyTrip, match=what):
        _supervisor(paper_rig).check(*args)


def test_speed_is_judged_over_a_command_period(paper_rig):
    s = _supervisor(paper_rig)
    s.check(0.0, 0.0, 0.0, (0, 0, 0), 0.0, OK, True)
    with pytest.raises(SafetyTrip, match="link speed 800 deg/s exceeds 720"):
        s.check(8.0, 8.0, 8.0, (0, 0, 0), 0.0, OK, True)


@pytest.mark.parametrize(
    "feedback, what",
    [
        (UsmFeedback(0.0, 0.0, 0.0, False, watchdog_tripped=True), "watchdog"),
        (UsmFeedback(0.0, 0.0, 0.0, True, encoder_fault=True), "encoder fault"),
        (UsmFeedback(0.0, 0.0, 0.0, False), "disabled the motor"),
    ],
)
def test_device_flags_are_faults(paper_rig, feedback, what):
    with pytest.raises(DeviceError, match=what):
        _supervisor(paper_rig).check(0.0, 0.0, 0.0, (0, 0, 0), 0.0, feedback, False)


def test_lateness_without_a_limit_is_recorded_not_judged(paper_rig):
    _supervisor(paper_rig, late_s=None).check(0.0, 0.0, 0.0, (0, 0, 0), 5.0, OK, False)


def test_an_overrun_on_a_device_that_has_a_limit_stops_the_run_safely(tmp_path, paper_rig):
    loaded = load_protocol(PROTOCOLS / "step.yaml", paper_rig.config)
    devices = open_devices("sim", paper_rig, loaded.model, 0)
    devices.max_tick_late_s = 0.05
    clock_wait = devices.clock.wait_until
    devices.clock.wait_until = lambda t: clock_wait(t) + (0.2 if t >= 1.0 else 0.0)
    path = tmp_path / "late.h5"
    result = run_protocol(loaded, paper_rig, devices, path, seed=0)
    assert result.status == "aborted" and result.reason.startswith("loop overrun: a tick started 200 ms late")
    run = read_run(path)
    assert run.attrs["status"] == "aborted"
    assert run.samples["t"][-1] == pytest.approx(1.0)
    assert [e.level for e in run.events if e.code == "safe_stop"] == ["info"]
    assert not devices.clock.world.enabled  # the motor is off


def test_a_flickering_slip_flag_is_one_slip_event_with_its_start_end_and_peak(tmp_path, paper_rig):
    """The board raises its slip flag on every other tick for 0.3 s (stick-slip), then once more at
    2 s: two slip events, the first spanning the 0.3 s with its flag count, not 150 events."""
    loaded = load_protocol(PROTOCOLS / "step.yaml", paper_rig.config)
    devices = open_devices("sim", paper_rig, loaded.model, 0)
    usm = devices.usm
    ticks = {"k": 0}

    def flagged(feedback: UsmFeedback) -> UsmFeedback:
        k = ticks["k"]
        ticks["k"] += 1
        t = k / loaded.model.sample_hz
        slip = (1.0 <= t < 1.3 and k % 2 == 0) or k == 2000
        return feedback._replace(slip=slip)

    poll, set_point = usm.poll, usm.set_point
    usm.poll = lambda: flagged(poll())
    usm.set_point = lambda deg: flagged(set_point(deg))
    path = tmp_path / "slips.h5"
    # the flags are put on the per-tick reads: the per-tick loop (the block loop judges the same way, see test_runner_block)
    assert run_protocol(loaded, paper_rig, devices, path, seed=0, block_stepping=False).status == "complete"
    slips = [e for e in read_run(path).events if e.code == "slip"]
    assert len(slips) == 2
    first, second = slips
    # the first flagged tick is the first at or after 1.0 s; the ticks run from the first poll
    assert first.t == pytest.approx(1.0, abs=0.002) and first.values["end_t_s"] == pytest.approx(1.298, abs=0.002)
    assert first.values["flags"] == 150 and first.values["duration_s"] == pytest.approx(0.298, abs=0.003)
    assert first.values["peak_force_n"] >= abs(first.values["force_n"])
    assert "until 1.29" in first.message and "flagged 150 times" in first.message
    assert second.t == pytest.approx(2.0, abs=0.002) and second.values["flags"] == 1


@pytest.mark.realtime
def test_a_flush_slice_that_fails_on_a_paced_loop_stops_the_run_as_a_recorder_fault(paper_rig, tmp_path, monkeypatch):
    """On the wall clock the flush is written in the loop's slack (decision 0021); a disk that fills
    there is the same recorder fault as before: the motor held and disabled, the file `failed` with
    the reason, every committed row the rows of the same seed's run in virtual time."""
    import errno
    import os

    import numpy as np

    from coactbench.errors import RecorderFault
    from coactbench.protocol import protocol_from_text
    from coactbench.storage import writer as writer_module

    text = (
        "kind: step\nname: full\ncommand_hz: 100\nsample_hz: 1000\nsettle_s: 0.1\n"
        "amplitudes_deg: [2]\nhold_s: 0.6\nreturn_to_zero: true\n"
    )
    loaded = protocol_from_text(text, paper_rig.config, "<full>")
    reference = tmp_path / "reference.h5"
    run_protocol(loaded, paper_rig, open_devices("sim", paper_rig, loaded.model, 3), reference, seed=3)
    calls = {"n": 0}
    real = os.posix_fallocate

    def fallocate(fd, offset, length):
        calls["n"] += 1
        if calls["n"] == 2:  # the second flush, half a second in
            raise OSError(errno.ENOSPC, os.strerror(errno.ENOSPC))
        return real(fd, offset, length)

    monkeypatch.setattr(writer_module.os, "posix_fallocate", fallocate)
    out = tmp_path / "paced.h5"
    devices = open_devices("sim", paper_rig, loaded.model, 3, realtime=True)
    sliced = []
    monkeypatch.setattr(
        writer_module.RunWriter, "_start_slices", _recording(writer_module.RunWriter._start_slices, sliced)
    )
    with pytest.raises(RecorderFault, match="No space left on device"):
        run_protocol(loaded, paper_rig, devices, out, seed=3)
    assert sliced  # the paced loop's writer flushed in slices
    run, want = read_run(out), read_run(reference)
    assert run.status == "failed"
    assert run.attrs["status_reason"] == "recorder fault: cannot write the run file (No space left on device)"
    assert 0 < run.n < want.n
    for name in ("t", "command", "constraint", "link", "force", "mode"):
        assert np.array_equal(run.samples[name], want.samples[name][: run.n]), name
    assert any(e.code == "safe_stop" and "held and disabled" in e.message for e in run.events)


def _recording(method, calls: list):
    def wrapped(self, *args):
        calls.append(args)
        return method(self, *args)

    return wrapped
