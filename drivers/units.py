"""Khepera units to millimetres and back: a speed unit is one encoder pulse per 10 ms."""

from __future__ import annotations

from khepera_hil.robot import PULSE_MM
from khepera_hil.robot import SPEED_PERIOD_S as SPEED_PERIOD_S

DEFAULT_PULSE_MM = PULSE_MM
"""The nominal pulse (the contract defines the robot's geometry once)."""


def speed_to_mm_s(units: float, pulse_mm: float = DEFAULT_PULSE_MM) -> float:
    """Khepera speed units (pulses / 10 ms) to mm/s."""
    return units * pulse_mm / SPEED_PERIOD_S


def mm_s_to_speed(v_mm_s: float, pulse_mm: float = DEFAULT_PULSE_MM) -> float:
    """mm/s to Khepera speed units (not rounded: see ``WheelSpeeds.clipped``)."""
    return v_mm_s * SPEED_PERIOD_S / pulse_mm


def pulses_to_mm(pulses: float, pulse_mm: float = DEFAULT_PULSE_MM) -> float:
    """Encoder pulses to millimetres of wheel travel."""
    return pulses * pulse_mm


def mm_to_pulses(mm: float, pulse_mm: float = DEFAULT_PULSE_MM) -> float:
    """Millimetres of wheel travel to encoder pulses (not rounded)."""
    return mm / pulse_mm
