"""Seeded fault injection on the emulator's replies, to prove the driver copes with a bad link.

Each reply is hit, independently and with its own probability, by:

- ``reset``: the robot resets instead of answering (the command is lost; the banner comes out,
  motors stop, counters clear);
- ``drop``: the reply never comes;
- ``corrupt``: one byte of the reply (not its CR LF) becomes another byte (not CR or LF) — as on
  a real link this can be undetectable, e.g. a digit turned into another digit;
- ``garbage``: 1..``garbage_max`` random bytes (any value, CR and LF included) come first;
- ``merge``: the reply is held back and comes in one piece with the next reply (runs longer
  than ``MAX_HELD`` bytes go out);
- ``late``: the reply comes ``late_s`` seconds late;
- ``split``: the reply comes in two pieces ``split_gap_s`` apart.

A spec string such as ``drop=0.05,garbage=0.02,late=0.02,seed=7`` sets any field by name.
"""

from __future__ import annotations

import dataclasses
import random
import threading
from collections import Counter
from dataclasses import dataclass
from typing import Any

FAULT_KINDS = ("reset", "drop", "corrupt", "garbage", "merge", "late", "split")
_TERMINATORS = (0x0A, 0x0D)
MAX_HELD = 512
"""A merged run of replies longer than this goes out rather than waiting for more."""
MAX_DELAY_S = 10.0
"""Longest late or split delay: any longer is a robot that does not answer at all."""


class FaultSpecError(ValueError):
    """A ``--fault`` spec or a FaultConfig field that makes no sense."""


@dataclass(frozen=True)
class FaultConfig:
    """Probability per reply of each fault kind, their parameters and the random seed."""

    drop: float = 0.0
    garbage: float = 0.0
    late: float = 0.0
    split: float = 0.0
    merge: float = 0.0
    reset: float = 0.0
    corrupt: float = 0.0
    seed: int = 0
    late_s: float = 0.5
    split_gap_s: float = 0.02
    garbage_max: int = 8

    def __post_init__(self) -> None:
        for kind in FAULT_KINDS:
            p = getattr(self, kind)
            if not 0.0 <= p <= 1.0:
                raise FaultSpecError(f"fault probability {kind}={p} must be within 0..1")
        for name in ("late_s", "split_gap_s"):
            value = getattr(self, name)
            if not 0 <= value <= MAX_DELAY_S:
                limit = f"0..{MAX_DELAY_S:g} s"
                raise FaultSpecError(f"fault parameter {name}={value} must be within {limit}")
        if not 1 <= self.garbage_max <= MAX_HELD:
            raise FaultSpecError(
                f"fault parameter garbage_max={self.garbage_max} must be within 1..{MAX_HELD}"
            )

    @property
    def active(self) -> bool:
        """True when any fault can happen."""
        return any(getattr(self, kind) > 0 for kind in FAULT_KINDS)

    @classmethod
    def parse(cls, spec: str) -> FaultConfig:
        """Build from ``name=value,name=value`` (fault kinds, ``seed``, ``late_s``, ...)."""
        fields = {f.name: f.type for f in dataclasses.fields(cls)}
        values: dict[str, Any] = {}
        for item in filter(None, (part.strip() for part in spec.split(","))):
            name, sep, text = item.partition("=")
            name = name.strip()
            if not sep or name not in fields:
                known = ", ".join(fields)
                raise FaultSpecError(f"bad fault {item!r} in {spec!r}: use NAME=VALUE with {known}")
            kind = int if fields[name] in (int, "int") else float
            try:
                values[name] = kind(text)
            except ValueError:
                raise FaultSpecError(f"bad value for fault {name!r}: {text!r}") from None
        return cls(**values)


@dataclass(frozen=True)
class Chunk:
    """Bytes to send ``delay_s`` seconds after the reply was ready."""

    data: bytes
    delay_s: float = 0.0


class FaultInjector:
    """Applies a :class:`FaultConfig` to replies; ``counts`` says what it did. Thread-safe."""

    def __init__(self, config: FaultConfig | None = None) -> None:
        self.config = config or FaultConfig()
        self.counts: Counter[str] = Counter()
        self._rng = random.Random(self.config.seed)
        self._held = b""
        self._lock = threading.Lock()

    @property
    def config(self) -> FaultConfig:
        """The faults applied (may be replaced between commands)."""
        return self._config

    @config.setter
    def config(self, config: FaultConfig) -> None:
        # whether any fault can happen, kept: asked for every line, per fault kind
        self._config, self._active = config, config.active

    def reset_now(self) -> bool:
        """Decide, before a command is handled, whether the robot resets instead."""
        if not self._active:
            return False
        with self._lock:
            return self._hit("reset")

    def shape(self, reply: bytes) -> list[Chunk]:
        """The chunks a reply goes out as (none when dropped or held back)."""
        if not reply:
            return []
        if not self._active and not self._held:
            return [Chunk(reply)]
        with self._lock:
            if self._hit("drop"):
                return []
            if self._hit("corrupt"):
                reply = self._corrupt(reply)
            if self._hit("garbage"):
                reply = self._garbage() + reply
            reply, self._held = self._held + reply, b""
            if len(reply) <= MAX_HELD and self._hit("merge"):
                self._held = reply
                return []
            delay = self.config.late_s if self._hit("late") else 0.0
            if self._hit("split") and len(reply) > 1:
                cut = self._rng.randrange(1, len(reply))
                gap = self.config.split_gap_s
                return [Chunk(reply[:cut], delay), Chunk(reply[cut:], delay + gap)]
            return [Chunk(reply, delay)]

    def _hit(self, kind: str) -> bool:
        p = getattr(self.config, kind)
        if p > 0 and self._rng.random() < p:
            self.counts[kind] += 1
            return True
        return False

    def _corrupt(self, reply: bytes) -> bytes:
        body = [i for i, b in enumerate(reply) if b not in _TERMINATORS]
        if not body:
            return reply
        i = self._rng.choice(body)
        choices = [b for b in range(256) if b not in _TERMINATORS and b != reply[i]]
        return reply[:i] + bytes([self._rng.choice(choices)]) + reply[i + 1 :]

    def _garbage(self) -> bytes:
        n = self._rng.randint(1, self.config.garbage_max)
        return bytes(self._rng.randrange(256) for _ in range(n))
