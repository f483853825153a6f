"""Khepera units: pulses and pulses per 10 ms to millimetres and mm/s."""

from __future__ import annotations

import pytest

from drivers.units import mm_s_to_speed, mm_to_pulses, pulses_to_mm, speed_to_mm_s


def test_unit_helpers_use_the_default_pulse_size():
    assert speed_to_mm_s(10) == pytest.approx(80.0)
    assert mm_s_to_speed(80.0) == pytest.approx(10.0)
    assert pulses_to_mm(1000) == pytest.approx(80.0)
    assert mm_to_pulses(80.0) == pytest.approx(1000.0)


def test_unit_helpers_take_another_pulse_size():
    assert pulses_to_mm(12, pulse_mm=1 / 12) == pytest.approx(1.0)
    assert speed_to_mm_s(1, pulse_mm=1 / 12) == pytest.approx(100 / 12)
    assert mm_s_to_speed(speed_to_mm_s(37, 0.1), 0.1) == pytest.approx(37)
    assert mm_to_pulses(pulses_to_mm(-5, 0.1), 0.1) == pytest.approx(-5)
