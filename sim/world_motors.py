"""The emulated Khepera's motors: speed, PWM and position modes, the ``J`` trapezoidal profile.

A :class:`Wheel` turns for a given time and reports the pulses its encoder counted; the world
turns those into ground motion. Units are the firmware's: pulses, pulses per second, ``J`` units.
"""

from __future__ import annotations

import math
from dataclasses import dataclass, field

__all__ = [
    "ACC_UNIT_PULSES_S2",
    "POSITION_MODE",
    "PWM_FULL_SPEED",
    "PWM_MAX",
    "PWM_MODE",
    "RESET_PROFILE",
    "SPEED_MODE",
    "TICKS_PER_S",
    "Phase",
    "Wheel",
    "plan_profile",
]

SPEED_MODE, POSITION_MODE, PWM_MODE = 0, 1, 2
"""Motor modes as the ``K`` status reports them."""

TICKS_PER_S = 100.0
"""Speed units are pulses per 10 ms."""

ACC_UNIT_PULSES_S2 = 39.0625
"""One ``J`` acceleration unit: 1/256 pulse per (10 ms)², i.e. 3.125 mm/s² at 0.08 mm a pulse."""

PWM_FULL_SPEED = 127.0
"""Speed (Khepera units) an unloaded wheel reaches at PWM 255; PWM mode is proportional."""

PWM_MAX = 255
RESET_PROFILE = (20, 64)
"""``J`` profile after reset: max speed 20 units, acceleration 64 units."""

_POSITION_SUBSTEP_S = 0.005  # pose sub-step while a wheel accelerates in position mode
_LAG_SUBSTEP_S = 0.005  # pose sub-step while a lagging motor approaches its commanded speed
_LAG_SETTLED_PPS = 0.5  # a lagging wheel this close to its commanded speed has reached it


Phase = tuple[float, float, float]
"""A stretch of a position-mode profile: (duration_s, start pulses/s, acceleration pulses/s²)."""


def plan_profile(distance: float, speed: float, max_speed: float, accel: float) -> list[Phase]:
    """Trapezoidal phases that cover ``distance`` pulses from ``speed`` and end at rest there."""
    phases: list[Phase] = []
    for _ in range(4):
        if distance == 0 and speed == 0:
            break
        sign = math.copysign(1.0, distance if distance != 0 else speed)
        u, d = sign * speed, sign * distance  # speed and distance toward the goal
        if u > 0 and u * u / (2 * accel) > d:
            goal = 0.0  # cannot stop in time: stop, then come back
        elif u < 0:
            goal = 0.0  # moving away: stop first
        elif u > max_speed:
            goal = max_speed
        else:
            phases += _final_approach(d, u, sign, max_speed, accel)
            break
        t = abs(u - goal) / accel
        a = sign * accel if u < goal else -sign * accel
        phases.append((t, speed, a))
        distance -= speed * t + a * t * t / 2
        speed = sign * goal
    return [p for p in phases if p[0] > 0]


def _final_approach(d: float, u: float, sign: float, vmax: float, accel: float) -> list[Phase]:
    """Accelerate, maybe cruise, decelerate: ``d`` pulses from ``u`` (0 <= u <= vmax) to rest."""
    peak = math.sqrt(accel * d + u * u / 2)
    if peak <= vmax:
        return [
            ((peak - u) / accel, sign * u, sign * accel),
            (peak / accel, sign * peak, -sign * accel),
        ]
    cruise_mm = d - (vmax**2 - u * u) / (2 * accel) - vmax**2 / (2 * accel)
    return [
        ((vmax - u) / accel, sign * u, sign * accel),
        (cruise_mm / vmax, sign * vmax, 0.0),
        (vmax / accel, sign * vmax, -sign * accel),
    ]


@dataclass
class Wheel:
    """One motor: its mode, angular speed (pulses/s), encoder count and position-mode plan."""

    mode: int = SPEED_MODE
    speed_pps: float = 0.0
    counter: float = 0.0
    target: float = 0.0
    phases: list[Phase] = field(default_factory=list)
    max_speed: int = RESET_PROFILE[0]
    accel: int = RESET_PROFILE[1]
    noise: float = 0.0
    tau_s: float = 0.0
    """Motor lag: in speed and PWM mode the speed approaches ``commanded_pps`` with this
    time constant (first order), as a real motor and its speed loop do."""
    commanded_pps: float = 0.0

    def run_speed(self, units: float, mode: int) -> None:
        self.mode, self.commanded_pps, self.phases = mode, units * TICKS_PER_S, []
        if self.tau_s <= 0:
            self.speed_pps = self.commanded_pps

    @property
    def lagging(self) -> bool:
        """Still approaching the commanded speed."""
        return (
            not self.phases
            and self.tau_s > 0
            and abs(self.commanded_pps - self.speed_pps) > _LAG_SETTLED_PPS
        )

    def run_to(self, target: float) -> None:
        self.mode, self.target, self.commanded_pps = POSITION_MODE, target, 0.0
        self.phases = plan_profile(
            target - self.counter,
            self.speed_pps,
            max(self.max_speed, 1) * TICKS_PER_S,
            max(self.accel, 1) * ACC_UNIT_PULSES_S2,
        )
        self._settle()

    def next_change_s(self) -> float:
        """World time until this wheel's speed changes (inf when it runs steadily)."""
        if self.phases:
            return min(self.phases[0][0], _POSITION_SUBSTEP_S)
        return _LAG_SUBSTEP_S if self.lagging else math.inf

    def advance(self, dt: float) -> float:
        """Turn for ``dt`` seconds (no longer than :meth:`next_change_s`); the pulses counted."""
        if not self.phases and self.lagging:
            gap = self.speed_pps - self.commanded_pps
            decay = math.exp(-dt / self.tau_s)
            dp = self.commanded_pps * dt + gap * self.tau_s * (1.0 - decay)
            self.speed_pps = self.commanded_pps + gap * decay
            self.counter += dp
            return dp
        if not self.phases:
            self.speed_pps = self.commanded_pps
            dp = self.speed_pps * dt
            self.counter += dp
            return dp
        dur, v0, a = self.phases[0]
        dp = v0 * dt + a * dt * dt / 2
        self.counter += dp
        self.speed_pps = v0 + a * dt
        if dur - dt <= 1e-12:
            self.phases.pop(0)
        else:
            self.phases[0] = (dur - dt, self.speed_pps, a)
        self._settle()
        return dp

    def _settle(self) -> None:
        if self.mode == POSITION_MODE and not self.phases:
            self.counter, self.speed_pps = self.target, 0.0

    @property
    def on_target(self) -> bool:
        return self.mode != POSITION_MODE or not self.phases
