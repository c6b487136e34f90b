"""The wall clock's wait: sleep to SPIN_S before the deadline, spin the rest, never return early.

A fake perf_counter/sleep pair makes the test about the logic alone (no real-time deadlines)."""

from __future__ import annotations

import pytest

from coactbench.devices import clock as clock_module
from coactbench.devices.clock import SPIN_S, WallClock


class FakeTime:
    """perf_counter advances by `poll_s` per reading; sleep(s) advances by s plus `oversleep_s`."""

    def __init__(self, poll_s: float = 1e-6, oversleep_s: float = 0.0):
        self.now, self.poll_s, self.oversleep_s = 100.0, poll_s, oversleep_s
        self.sleeps: list[float] = []
        self.readings = 0

    def perf_counter(self) -> float:
        self.readings += 1
        self.now += self.poll_s
        return self.now

    def sleep(self, s: float) -> None:
        self.sleeps.append(s)
        self.now += s + self.oversleep_s


@pytest.fixture
def fake(monkeypatch):
    t = FakeTime()
    monkeypatch.setattr(clock_module.time, "perf_counter", t.perf_counter)
    monkeypatch.setattr(clock_module.time, "sleep", t.sleep)
    return t


def test_it_sleeps_to_the_spin_window_then_spins_to_the_deadline(fake):
    c = WallClock()
    c.start()
    late = c.wait_until(0.010)
    assert len(fake.sleeps) == 1
    assert fake.sleeps[0] == pytest.approx(0.010 - SPIN_S, abs=1e-5)
    assert fake.readings > 100  # the last SPIN_S is spun on the counter
    assert fake.now >= c.t0 + 0.010 and 0.0 <= late <= 2e-6


def test_a_late_wake_up_is_not_slept_again_and_its_lateness_is_reported(fake):
    fake.oversleep_s = 0.002  # the kernel woke the sleeper 2 ms late
    c = WallClock()
    c.start()
    late = c.wait_until(0.010)
    assert late == pytest.approx(0.002 - SPIN_S, abs=1e-5)
    assert len(fake.sleeps) == 1


def test_a_deadline_already_past_returns_at_once(fake):
    c = WallClock()
    c.start()
    fake.now += 0.5
    assert c.wait_until(0.010) == pytest.approx(0.49, abs=1e-5)
    assert fake.sleeps == []


def test_without_a_spin_it_only_sleeps(fake):
    c = WallClock(spin_s=0.0)
    c.start()
    c.wait_until(0.010)
    assert fake.sleeps == [pytest.approx(0.010, abs=1e-5)] and fake.readings < 10


def test_on_the_real_clock_it_never_returns_before_the_deadline():
    import time

    c = WallClock()
    c.start()
    for k in range(1, 6):
        late = c.wait_until(k * 0.001)
        assert time.perf_counter() >= c.t0 + k * 0.001 and late >= 0.0
