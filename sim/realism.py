"""How imperfect the emulated lab is: camera timing and image, motors, wheels, line, calibration.

A :class:`Realism` is one value for both paths: in simulated time the emulated rig applies it
with the simulated clock; on the pty/MJPEG path ``emulate`` applies it on the wall clock, so a
rehearsal in simulated time shows what the real-time run will do. ``none`` is the ideal emulator
(a frame is exposed the instant it is asked for, motors respond at once, nothing is paced);
``lab`` is what a typical lab has. A world file may carry a ``[realism]`` table: ``preset =
"lab"`` and/or any field below to override.
"""

from __future__ import annotations

import math
from dataclasses import dataclass, fields, replace
from typing import Any

import numpy as np

from drivers.protocol import BAUD_RATES

__all__ = ["PRESETS", "Realism", "realism_from_table", "realism_named"]


def _number(v: Any) -> bool:
    return not isinstance(v, bool) and isinstance(v, int | float) and math.isfinite(v)


def _integer(v: Any) -> bool:
    return not isinstance(v, bool) and isinstance(v, int)


def _within(lo: float, hi: float, *, below_hi: bool = False) -> Any:
    def ok(v: Any) -> bool:
        return _number(v) and lo <= v and (v < hi if below_hi else v <= hi)

    return ok


def _optional(ok: Any) -> Any:
    return lambda v: v is None or ok(v)


def _positive_up_to(hi: float) -> Any:
    return lambda v: _number(v) and 0 < v <= hi


_CHECKS: dict[str, tuple[Any, str]] = {
    "camera_fps": (_optional(_positive_up_to(1000.0)), "in (0, 1000] frames a second or unset"),
    "latency_s": (_within(0.0, 10.0), "0..10 s"),
    "latency_jitter_s": (_within(0.0, 1.0), "0..1 s"),
    "drop_rate": (_within(0.0, 1.0, below_hi=True), "in [0, 1)"),
    "jpeg_quality": (
        _optional(lambda v: _integer(v) and 1 <= v <= 100),
        "an integer 1..100 or unset",
    ),
    "exposure_s": (_optional(_within(0.0, 1.0)), "0..1 s or unset"),
    "motor_tau_s": (_within(0.0, 10.0), "0..10 s"),
    "wheel_gain_spread": (_within(0.0, 0.3, below_hi=True), "in [0, 0.3)"),
    "baud": (
        _optional(lambda v: _integer(v) and v in BAUD_RATES),
        f"one of {', '.join(map(str, BAUD_RATES))} or unset",
    ),
    "firmware_delay_s": (_within(0.0, 10.0), "0..10 s"),
    "estimated_intrinsics": (lambda v: isinstance(v, bool), "true or false"),
}
"""Each field's check and its allowed range, as the error message says it."""


@dataclass(frozen=True)
class Realism:
    """The emulator's imperfections. Times are world seconds (they scale with ``--time-scale``)."""

    camera_fps: float | None = None
    """Frames exposed on a fixed grid at this rate; None: a frame exposed whenever asked for."""
    latency_s: float = 0.0
    """Exposure to delivery: how old the newest frame a consumer can have is."""
    latency_jitter_s: float = 0.0
    """Sigma of the latency, per frame (clipped so frames still arrive in order)."""
    drop_rate: float = 0.0
    """Share of frames that never arrive."""
    jpeg_quality: int | None = None
    """Frames pass through JPEG at this quality (1..100); None: raw."""
    exposure_s: float | None = None
    """Shutter time, for motion blur; None: the camera config's."""
    motor_tau_s: float = 0.0
    """Time constant of each wheel reaching a new commanded speed (first-order lag)."""
    wheel_gain_spread: float = 0.0
    """Sigma of each wheel's fixed ground-speed gain error, drawn once from the world seed."""
    baud: int | None = None
    """Serial pacing (8N2, 11 bits a character); None: instant."""
    firmware_delay_s: float = 0.0
    """Time the robot takes before it answers a command."""
    estimated_intrinsics: bool = False
    """The tracker uses intrinsics estimated from rendered board views, not the true ones."""

    def __post_init__(self) -> None:
        for name, (ok, allowed) in _CHECKS.items():
            value = getattr(self, name)
            if not ok(value):
                raise ValueError(f"{name} must be {allowed}, got {value!r}")
        if self.camera_fps is None and (self.latency_s or self.drop_rate):
            raise ValueError("realism: latency and dropped frames need camera_fps")

    @property
    def ideal(self) -> bool:
        """Nothing imperfect at all (the ``none`` preset)."""
        return self == Realism()

    @property
    def frame_period_s(self) -> float | None:
        return None if self.camera_fps is None else 1.0 / self.camera_fps

    def wheel_gains(self, seed: int) -> tuple[float, float]:
        """The fixed per-wheel gain errors for a world seed (1.0, 1.0 without spread)."""
        if self.wheel_gain_spread <= 0:
            return 1.0, 1.0
        g = np.random.default_rng([seed, 7]).normal(0.0, self.wheel_gain_spread, 2)
        return tuple(float(1.0 + v) for v in np.clip(g, -0.2, 0.2))  # type: ignore[return-value]

    def latency_of(self, seed: int, frame: int) -> float:
        """Exposure-to-delivery time of frame number ``frame``: base plus seeded jitter.

        Clipped to a third of a frame period either side, so frames never overtake each other."""
        if self.latency_jitter_s <= 0:
            return self.latency_s
        rng = np.random.default_rng([seed, 8, frame])
        jitter = rng.normal(0.0, self.latency_jitter_s)
        bound = (self.frame_period_s or math.inf) / 3
        return max(0.0, self.latency_s + float(np.clip(jitter, -bound, bound)))

    def dropped(self, seed: int, frame: int) -> bool:
        """Whether frame number ``frame`` never arrives (seeded, so runs repeat)."""
        if self.drop_rate <= 0:
            return False
        return bool(np.random.default_rng([seed, 9, frame]).random() < self.drop_rate)

    def describe(self) -> str:
        """One line for messages and the README."""
        if self.ideal:
            return "none (ideal)"
        parts = []
        if self.camera_fps:
            parts.append(
                f"camera {self.camera_fps:g} fps, latency {self.latency_s * 1e3:g}"
                f"±{self.latency_jitter_s * 1e3:g} ms, {self.drop_rate:.0%} dropped"
            )
        if self.jpeg_quality:
            parts.append(f"JPEG q{self.jpeg_quality}")
        if self.exposure_s is not None:
            parts.append(f"exposure {self.exposure_s * 1e3:g} ms")
        if self.motor_tau_s:
            parts.append(f"motor lag {self.motor_tau_s * 1e3:g} ms")
        if self.wheel_gain_spread:
            parts.append(f"wheel gains ±{self.wheel_gain_spread:.0%}")
        if self.baud:
            parts.append(f"{self.baud} baud + {self.firmware_delay_s * 1e3:g} ms firmware")
        if self.estimated_intrinsics:
            parts.append("estimated intrinsics")
        return ", ".join(parts)


LAB = Realism(
    camera_fps=30.0,
    latency_s=0.1,
    latency_jitter_s=0.01,
    drop_rate=0.01,
    jpeg_quality=80,
    exposure_s=0.02,
    motor_tau_s=0.04,
    wheel_gain_spread=0.03,
    baud=9600,
    firmware_delay_s=0.003,
    estimated_intrinsics=True,
)

PRESETS: dict[str, Realism] = {"none": Realism(), "lab": LAB}
"""The named presets ``--realism`` and a world file's ``preset`` accept."""


def realism_named(name: str) -> Realism:
    """The preset called ``name``; ValueError naming the choices otherwise."""
    try:
        return PRESETS[name]
    except KeyError:
        raise ValueError(
            f"unknown realism {name!r} (choose one of: {', '.join(PRESETS)})"
        ) from None


def realism_from_table(table: dict[str, Any], where: str = "[realism]") -> Realism:
    """A world file's ``[realism]`` table: an optional ``preset`` and fields that override it."""
    table = dict(table)
    preset = table.pop("preset", "none")
    if not isinstance(preset, str):
        raise ValueError(f"{where}: preset must be a name ({', '.join(PRESETS)}), got {preset!r}")
    try:
        base = realism_named(preset)
    except ValueError as e:
        raise ValueError(f"{where}: {e}") from None
    names = [f.name for f in fields(Realism)]
    unknown = sorted(set(table) - set(names))
    if unknown:
        allowed = ", ".join(["preset", *names])
        raise ValueError(f"{where}: unknown key {unknown[0]!r} (allowed: {allowed})")
    try:
        return replace(base, **table)
    except (TypeError, ValueError) as e:
        raise ValueError(f"{where}: {e}") from None
