"""Argument types shared by the commands: each parses a string or raises an argparse error.

Every number must be finite (``nan`` and ``inf`` are refused) and within the type's range, so
a bad value is a usage error (exit 2, one line) before anything starts.
"""

from __future__ import annotations

import argparse
import math
from collections.abc import Callable
from typing import Any

from khepera_hil.robot import parse_size


def ranged(kind: type, ok: Callable[[Any], bool], rule: str) -> Callable[[str], Any]:
    """An argparse type: ``kind(text)`` that must satisfy ``ok``, else an error naming ``rule``."""

    def parse(text: str) -> Any:
        try:
            value = kind(text)
        except ValueError:
            raise argparse.ArgumentTypeError(f"{text!r} is not {_noun(kind)}") from None
        if isinstance(value, float) and not math.isfinite(value):
            raise argparse.ArgumentTypeError(f"{text!r} is not a finite number")
        if not ok(value):
            raise argparse.ArgumentTypeError(f"{value} must be {rule}")
        return value

    return parse


positive_int = ranged(int, lambda v: v >= 1, ">= 1")
nonnegative_int = ranged(int, lambda v: v >= 0, ">= 0")
seed_value = ranged(int, lambda v: v >= 0, "a seed >= 0")
positive_float = ranged(float, lambda v: v > 0, "positive")
nonnegative_float = ranged(float, lambda v: v >= 0, ">= 0")

MAX_STEP_S = 60.0
"""Longest control step or example (--dt): a minute of driving crosses the arena many times."""
step_seconds = ranged(float, lambda v: 0 < v <= MAX_STEP_S, f"in (0, {MAX_STEP_S:g}] s")
fraction = ranged(float, lambda v: 0.0 <= v < 1.0, "in [0, 1)")
frame_width = ranged(int, lambda v: v >= 16, "at least 16 pixels")


def pixel_size(text: str) -> tuple[int, int]:
    """'1280x720' -> (1280, 720): an image size in pixels, at least 16 x 16."""
    try:
        w, h = parse_size(text, int)
    except ValueError:
        w = h = 0
    if w < 16 or h < 16:
        raise argparse.ArgumentTypeError(
            f"size must be WIDTHxHEIGHT in pixels (at least 16x16), like 1280x720; got {text!r}"
        )
    return w, h


def seed_list(text: str) -> tuple[int, ...]:
    """'0-9' or '0,3,7' (or both, '0-2,10'): the seeds of a sweep."""
    from khepera_hil.sweep import parse_seeds

    try:
        return parse_seeds(text)
    except ValueError as e:
        raise argparse.ArgumentTypeError(str(e)) from None


def vary_spec(text: str) -> Any:
    """'NAME=V1,V2,...': one setting of a sweep and its values (a ``khepera_hil.sweep.Vary``)."""
    from khepera_hil.sweep import parse_vary

    try:
        return parse_vary(text)
    except ValueError as e:
        raise argparse.ArgumentTypeError(str(e)) from None


def _noun(kind: type) -> str:
    return {int: "a whole number", float: "a number"}.get(kind, kind.__name__)
