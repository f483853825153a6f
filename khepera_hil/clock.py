"""Injected time: the wall clock on hardware, a simulated clock in the emulator.

With :class:`SimClock`, ``sleep(dt)`` advances time by exactly ``dt`` and returns at once, so a
collection that takes minutes on a robot runs in seconds, deterministically.
"""

from __future__ import annotations

import contextlib
import os
import sys
import threading
import time
from abc import ABC, abstractmethod
from collections.abc import Iterator

REALTIME_SWITCH_S = 0.0002
"""How long another thread may keep the interpreter from one that woke on the wall clock."""


def prefer_latency() -> None:
    """Let a thread that wakes on time (a timed stop, a byte arriving on the emulator's line)
    take the interpreter within :data:`REALTIME_SWITCH_S` from this process's busy threads (a
    camera stream's reader, a renderer): by default another thread may keep it 5 ms, which
    on the real-time path is milliseconds of the robot's run time. For processes that drive
    or serve a robot in real time."""
    sys.setswitchinterval(min(sys.getswitchinterval(), REALTIME_SWITCH_S))


TIMED_LEVEL = 2
"""Real-time level of a thread whose wake-up is the measurement: a timed move, the line's
receiver."""
SHARING_LEVEL = 1
"""Real-time level of a thread that shares the interpreter with a timed one (a camera reader, the
emulator's renderer): at ordinary priority the kernel may preempt it while it holds the
interpreter, and the timed thread, awake on time, then waits milliseconds for it."""


def ask_realtime(level: int = TIMED_LEVEL) -> tuple[int, os.sched_param] | None:
    """Put this thread at real-time priority (FIFO at ``level``) where the system allows it
    (Linux, as root or with an rtprio limit): on a loaded machine an ordinary thread may wake
    milliseconds late, a real-time one at once. What it had before, None if not allowed."""
    if sys.platform != "linux":
        return None
    try:
        before = os.sched_getscheduler(0), os.sched_getparam(0)
        os.sched_setscheduler(0, os.SCHED_FIFO, os.sched_param(level))
    except OSError:
        return None
    return before


@contextlib.contextmanager
def realtime_priority(level: int = TIMED_LEVEL) -> Iterator[bool]:
    """This thread at real-time priority inside (:func:`ask_realtime`), as it was after; whether
    it got it. For a timed move: it sleeps most of the time, and must wake on time."""
    before = ask_realtime(level)
    try:
        yield before is not None
    finally:
        if before is not None:  # only ever set on Linux
            os.sched_setscheduler(0, *before)


class Clock(ABC):
    """A source of time in seconds that controllers sleep on."""

    @abstractmethod
    def now(self) -> float:
        """Seconds since the clock started."""

    @abstractmethod
    def sleep(self, dt_s: float) -> None:
        """Let ``dt_s`` seconds pass."""

    def sleep_until(self, t_s: float) -> None:
        """Return at this clock's ``t_s`` (at once if it has passed): for a timed move's end."""
        self.sleep(max(0.0, t_s - self.now()))

    @property
    def simulated(self) -> bool:
        """True when time passes only through :meth:`sleep`."""
        return False


class WallClock(Clock):
    """Real time from ``time.monotonic``, starting at zero; ``scale`` speeds it up."""

    def __init__(self, scale: float = 1.0) -> None:
        if scale <= 0:
            raise ValueError(f"clock scale must be positive, got {scale}")
        self.scale = scale
        self._t0 = time.monotonic()

    def now(self) -> float:
        return (time.monotonic() - self._t0) * self.scale

    def sleep(self, dt_s: float) -> None:
        if dt_s > 0:
            time.sleep(dt_s / self.scale)

    def sleep_until(self, t_s: float) -> None:
        """Return at ``t_s`` (an absolute deadline: no drift from the time spent before)."""
        left = self._t0 + t_s / self.scale - time.monotonic()
        if left > 0:
            time.sleep(left)

    def at_monotonic(self, t_s: float) -> float:
        """This clock's reading at the ``time.monotonic`` instant ``t_s``."""
        return (t_s - self._t0) * self.scale


class SimClock(Clock):
    """Simulated time: advances only when someone sleeps on it. Thread-safe."""

    def __init__(self, start_s: float = 0.0) -> None:
        self._t = float(start_s)
        self._lock = threading.Lock()

    def now(self) -> float:
        with self._lock:
            return self._t

    def sleep(self, dt_s: float) -> None:
        if dt_s < 0:
            raise ValueError(f"cannot sleep a negative time: {dt_s}")
        with self._lock:
            self._t += dt_s

    @property
    def simulated(self) -> bool:
        return True
