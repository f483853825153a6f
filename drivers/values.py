"""Values the driver returns: versions, motor status, counters and traffic events."""

from __future__ import annotations

import enum
from dataclasses import dataclass


@dataclass(frozen=True)
class Versions:
    """The ``B`` reply: BIOS and protocol versions, e.g. ``5.02`` and ``5.01``."""

    bios: str
    protocol: str


class MotorMode(enum.IntEnum):
    """How a motor is driven, as ``K`` reports it."""

    SPEED = 0
    POSITION = 1
    PWM = 2


@dataclass(frozen=True)
class MotorStatus:
    """The ``K`` reply per motor: on target (position mode), control mode, controller error."""

    left_on_target: bool
    left_mode: MotorMode
    left_error: int
    right_on_target: bool
    right_mode: MotorMode
    right_error: int

    @property
    def on_target(self) -> bool:
        return self.left_on_target and self.right_on_target

    @classmethod
    def from_values(cls, values: tuple[int, ...]) -> MotorStatus:
        tl, ml, el, tr, mr, er = values
        return cls(bool(tl), MotorMode(ml), el, bool(tr), MotorMode(mr), er)


@dataclass(frozen=True)
class DriverStats:
    """Counters since the driver was made.

    ``transactions`` commands asked for; ``retries`` re-sends; ``errors`` failed attempts of any
    kind; ``timeouts`` the failed attempts that were timeouts; ``reconnects`` successful port
    reopenings; ``banners`` robot resets seen; ``discarded_lines`` stale or unasked lines thrown
    away; ``failures`` commands that raised after all attempts.
    """

    transactions: int = 0
    retries: int = 0
    errors: int = 0
    timeouts: int = 0
    reconnects: int = 0
    banners: int = 0
    discarded_lines: int = 0
    failures: int = 0


@dataclass(frozen=True)
class TrafficEvent:
    """One attempt of one command: line sent, reply or error; attempt 0 is a resync."""

    t_s: float
    command: str
    reply: str | None
    error: str | None
    attempt: int
