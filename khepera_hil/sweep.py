"""What a sweep runs: seeds (``0-9``, ``0,3,7``) and one swept setting (``examples=50,100``).

Every value of the swept setting is run on every seed; the settings the paper fixed that a
researcher may vary are named in :data:`VARIABLES`. Parsing raises ``ValueError`` with a
message naming what was wrong; the commands turn that into a usage error.
"""

from __future__ import annotations

from collections.abc import Callable
from dataclasses import dataclass
from typing import Any

MAX_SEEDS = 1000


@dataclass(frozen=True)
class Variable:
    """A setting a sweep may vary: its value type, the rule a value obeys, what it means."""

    kind: type
    ok: Callable[[Any], bool]
    rule: str
    meaning: str


VARIABLES: dict[str, Variable] = {
    "examples": Variable(int, lambda v: v >= 10, ">= 10", "examples collected before training"),
    "map_size": Variable(int, lambda v: 2 <= v <= 30, "in 2..30", "side of the square EKM grid"),
    "camera_noise": Variable(
        float, lambda v: 0 <= v <= 60, "in 0..60", "camera luminance noise, grey levels"
    ),
    "fix_every": Variable(
        int, lambda v: v >= 1, ">= 1", "steps between the fixes of the every:K conditions"
    ),
    "wheel_factor": Variable(
        float, lambda v: 0 < v <= 2, "in (0, 2]", "the halved conditions' left wheel factor"
    ),
}


@dataclass(frozen=True)
class Vary:
    """One swept setting and its values, in the order given."""

    name: str
    values: tuple[Any, ...]

    def labels(self) -> tuple[str, ...]:
        """The values as they are written in the results (``50``, ``0.5``)."""
        return tuple(f"{v:g}" if isinstance(v, float) else str(v) for v in self.values)


def parse_seeds(text: str) -> tuple[int, ...]:
    """``0-9`` -> 0..9, ``0,3,7`` -> (0, 3, 7), ``0-2,10`` -> (0, 1, 2, 10): distinct, >= 0."""
    seeds: list[int] = []
    for part in text.split(","):
        first, dash, last = (s.strip() for s in part.partition("-"))
        if not first.isdigit() or (dash and not last.isdigit()):
            raise ValueError(
                f"seeds must be whole numbers >= 0 or ranges like 0-9, separated by commas; "
                f"got {text!r}"
            )
        lo, hi = int(first), int(last) if dash else int(first)
        if hi < lo:
            raise ValueError(f"seed range {part.strip()!r} runs backwards")
        if hi - lo + len(seeds) >= MAX_SEEDS:
            raise ValueError(f"at most {MAX_SEEDS} seeds, got more in {text!r}")
        seeds.extend(range(lo, hi + 1))
    if len(set(seeds)) != len(seeds):
        raise ValueError(f"seeds {text!r} name a seed twice")
    return tuple(seeds)


def parse_vary(text: str) -> Vary:
    """``NAME=V1,V2,...`` with NAME one of :data:`VARIABLES`: the values, typed and checked."""
    name, eq, values = text.partition("=")
    name = name.strip()
    if not eq or name not in VARIABLES:
        raise ValueError(
            f"--vary needs NAME=V1,V2,... with NAME one of {', '.join(VARIABLES)}; got {text!r}"
        )
    var = VARIABLES[name]
    parsed = []
    for item in values.split(","):
        try:
            value = var.kind(item.strip())
        except ValueError:
            kind = var.kind.__name__
            raise ValueError(f"{name} value {item.strip()!r} is not a {kind}") from None
        if not var.ok(value):
            raise ValueError(f"{name} value {value} must be {var.rule}")
        parsed.append(value)
    if len(set(parsed)) != len(parsed):
        raise ValueError(f"--vary {text!r} names a value twice")
    return Vary(name, tuple(parsed))
