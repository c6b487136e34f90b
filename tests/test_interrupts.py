"""Ctrl-C and SIGTERM become polled stop requests while a run is going."""
import os
import signal

from coactbench.interrupts import StopRequests


def test_first_signal_is_recorded_not_raised_and_handlers_are_restored():
    before = {s: signal.getsignal(s) for s in (signal.SIGINT, signal.SIGTERM)}
    with StopRequests() as stops:
        assert stops.reason is None
        os.kill(os.getpid(), signal.SIGINT)
        assert stops.reason == "interrupted by the user (Ctrl-C)"
        # a later SIGTERM does not overwrite the first reason
        os.kill(os.getpid(), signal.SIGTERM)
        assert stops.reason == "interrupted by the user (Ctrl-C)"
    assert {s: signal.getsignal(s) for s in before} == before


def test_sigterm_is_named():
    with StopRequests() as stops:
        os.kill(os.getpid(), signal.SIGTERM)
    assert stops.reason == "terminated (SIGTERM)"


def test_pressing_ctrl_c_again_is_only_counted():
    with StopRequests() as stops:
        for _ in range(3):
            os.kill(os.getpid(), signal.SIGINT)
    assert stops.reason == "interrupted by the user (Ctrl-C)" and stops.count == 3
