"""Injected time: the wall clock on hardware, a simulated clock in the emulator.

With :class:`SimClock`, ``sleep(dt)`` advances time by exactly ``dt`` and returns at once, so a
collection that takes minutes on a robot runs in seconds, deterministically.
"""

from __future__ import annotations

import threading
import time
from abc import ABC, abstractmethod


class Clock(ABC):
    """A source of time in seconds that controllers sleep on."""

    @abstractmethod
    def now(self) -> float:
        """Seconds since the clock started."""

    @abstractmethod
    def sleep(self, dt_s: float) -> None:
        """Let ``dt_s`` seconds pass."""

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
