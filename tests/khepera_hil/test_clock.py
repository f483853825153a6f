"""Clocks: the wall clock's exact wake-up for timed moves, the simulated clock's sleeps."""

from __future__ import annotations

import os
import sys
import time

import pytest

from khepera_hil.clock import SHARING_LEVEL, TIMED_LEVEL, SimClock, WallClock, realtime_priority


def test_sleep_until_returns_at_the_time_and_not_before():
    clock = WallClock(scale=100.0)  # a second of this clock is 10 ms
    t = clock.now() + 0.5
    clock.sleep_until(t)
    assert clock.now() >= t


def test_sleep_until_a_time_past_returns_at_once():
    clock = WallClock()
    start = time.monotonic()
    clock.sleep_until(clock.now() - 1.0)
    assert time.monotonic() - start < 0.05


def test_at_monotonic_reads_the_clock_at_that_instant():
    clock = WallClock(scale=4.0)
    now = time.monotonic()
    assert clock.at_monotonic(now + 1.0) - clock.at_monotonic(now) == pytest.approx(4.0)


def test_the_simulated_clock_sleeps_until_exactly_and_never_back():
    clock = SimClock()
    clock.sleep_until(2.5)
    assert clock.now() == 2.5
    clock.sleep_until(1.0)
    assert clock.now() == 2.5


@pytest.mark.skipif(sys.platform != "linux", reason="scheduling policies per thread: Linux")
def test_realtime_priority_is_given_back_with_the_nice_value():
    policy, nice = os.sched_getscheduler(0), os.getpriority(os.PRIO_PROCESS, 0)
    with realtime_priority() as got:
        assert os.sched_getscheduler(0) == (os.SCHED_FIFO if got else policy)
    assert (os.sched_getscheduler(0), os.getpriority(os.PRIO_PROCESS, 0)) == (policy, nice)


def test_a_thread_sharing_the_interpreter_with_a_timed_one_ranks_below_it():
    """Both above every ordinary thread (so the kernel does not preempt the sharer while it
    holds the interpreter), and the timed thread first when both are ready."""
    assert 1 <= SHARING_LEVEL < TIMED_LEVEL
    for level in (SHARING_LEVEL, TIMED_LEVEL):
        with realtime_priority(level) as got:
            if got:
                assert os.sched_getparam(0).sched_priority == level
