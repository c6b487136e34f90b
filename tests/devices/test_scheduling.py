"""The wall-clock loop under SCHED_FIFO (devices/clock.realtime_scheduling): raised, restored, refused."""

from __future__ import annotations

import os
import subprocess
import sys
import threading

import pytest

from coactbench.cli import main
from coactbench.devices.clock import RT_PRIORITY, realtime_scheduling, rt_priority_problems

pytestmark = pytest.mark.skipif(not hasattr(os, "sched_setscheduler"), reason="no sched_setscheduler on this system")


def _permitted() -> bool:
    """Whether this process may use SCHED_FIFO at all (root with CAP_SYS_NICE, or an RLIMIT_RTPRIO)."""
    with realtime_scheduling(RT_PRIORITY) as scheduling:
        return scheduling.policy == "SCHED_FIFO"


def test_the_block_runs_under_sched_fifo_and_the_thread_gets_its_policy_back():
    before = os.sched_getscheduler(0), os.sched_getparam(0).sched_priority
    with realtime_scheduling(RT_PRIORITY) as scheduling:
        inside = os.sched_getscheduler(0) & ~os.SCHED_RESET_ON_FORK, os.sched_getparam(0).sched_priority
    assert (os.sched_getscheduler(0), os.sched_getparam(0).sched_priority) == before
    if scheduling.policy == "SCHED_FIFO":
        assert inside == (os.SCHED_FIFO, RT_PRIORITY)
        assert str(scheduling) == f"SCHED_FIFO {RT_PRIORITY}"
    else:  # where the system does not permit it, the block still runs, and says why
        assert inside == before and "not permitted" in scheduling.note


def test_it_is_restored_when_the_block_raises():
    before = os.sched_getscheduler(0)
    with pytest.raises(KeyboardInterrupt), realtime_scheduling(RT_PRIORITY):
        raise KeyboardInterrupt
    assert os.sched_getscheduler(0) == before


def test_a_process_started_inside_runs_at_normal_priority():
    """Only the loop is raised: a helper process (a pool, a browser) forked meanwhile is not."""
    probe = "import os; print(os.sched_getscheduler(0))"
    with realtime_scheduling(RT_PRIORITY):
        out = subprocess.run([sys.executable, "-c", probe], capture_output=True, text=True, check=True).stdout
    assert int(out) == os.SCHED_OTHER


def test_only_the_calling_thread_is_raised():
    seen: list[int] = []
    with realtime_scheduling(RT_PRIORITY):
        worker = threading.Thread(target=lambda: seen.append(os.sched_getscheduler(0)))
        worker.start()
        worker.join()
    assert seen == [os.SCHED_OTHER]


def test_zero_asks_for_nothing_and_a_refusal_is_a_note():
    with realtime_scheduling(0) as scheduling:
        assert os.sched_getscheduler(0) == os.SCHED_OTHER
    assert scheduling.policy == "normal" and "not asked" in scheduling.note
    # the kernel refuses a priority past 99 (EINVAL) as it refuses an unprivileged process (EPERM): one path
    with realtime_scheduling(150) as refused:
        assert os.sched_getscheduler(0) == os.SCHED_OTHER
    assert refused.policy == "normal" and refused.note.startswith("SCHED_FIFO 150 not permitted here: ")


@pytest.mark.parametrize("priority", [-1, 100])
def test_a_priority_outside_the_range_is_an_input_error(priority, tmp_path, capsys):
    assert rt_priority_problems(priority) == [
        f"--rt-priority: {priority} is not 0 (normal priority) or a SCHED_FIFO priority 1-99"
    ]
    assert rt_priority_problems(0) == rt_priority_problems(99) == []
    protocol = tmp_path / "none.yaml"  # never read: the option is judged first
    assert main(["run", str(protocol), "--rt-priority", str(priority), "--out", str(tmp_path)]) == 2
    assert f"--rt-priority: {priority} is not 0" in capsys.readouterr().err
    assert list(tmp_path.iterdir()) == []
    assert main(["sim", "serve", "--rt-priority", str(priority)]) == 2


def test_the_emulators_board_thread_runs_at_the_priority_asked():
    from coactbench.devices.serial.emulator import Emulator
    from coactbench.rig import load_rig

    emulator = Emulator(load_rig("paper-usm-linear").config, rt_priority=RT_PRIORITY).start()
    try:
        emulator.self_test()
        scheduling = emulator.scheduling
        assert scheduling is not None
        assert scheduling.policy == ("SCHED_FIFO" if _permitted() else "normal")
    finally:
        emulator.stop()
    assert os.sched_getscheduler(0) == os.SCHED_OTHER  # the caller's thread was never touched


def test_the_run_file_records_how_its_loop_was_scheduled(tmp_path):
    """`run --realtime` (a loop on the wall clock) raises it; the simulated rig's virtual clock does not."""
    import h5py

    from coactbench.storage import read_run

    step = tmp_path / "step.yaml"
    step.write_text(
        "kind: step\nname: s\nsample_hz: 1000\ncommand_hz: 100\nsettle_s: 0.05\namplitudes_deg: [1]\nhold_s: 0.1\n"
    )
    assert main(["run", str(step), "-o", str(tmp_path / "virtual.h5"), "-q"]) == 0
    assert main(["run", str(step), "--realtime", "-o", str(tmp_path / "paced.h5"), "-q"]) == 0
    assert read_run(tmp_path / "virtual.h5").attrs["loop_scheduling"] == "normal"
    with h5py.File(tmp_path / "paced.h5", "r") as f:
        paced = f.attrs["loop_scheduling"]
    assert paced == (f"SCHED_FIFO {RT_PRIORITY}" if _permitted() else "normal")
    assert os.sched_getscheduler(0) == os.SCHED_OTHER
