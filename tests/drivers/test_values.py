"""Driver value types: the K reply as a MotorStatus, stats and traffic events as plain data."""

from __future__ import annotations

import pytest

from drivers.values import DriverStats, MotorMode, MotorStatus, TrafficEvent


def test_motor_status_from_the_k_values():
    status = MotorStatus.from_values((1, 1, -3, 0, 2, 7))
    assert status == MotorStatus(True, MotorMode.POSITION, -3, False, MotorMode.PWM, 7)
    assert status.on_target is False
    assert MotorStatus.from_values((1, 0, 0, 1, 0, 0)).on_target is True
    with pytest.raises(ValueError):
        MotorStatus.from_values((1, 3, 0, 1, 0, 0))  # no motor mode 3


def test_stats_and_events_are_frozen_values():
    assert DriverStats().transactions == 0
    event = TrafficEvent(1.5, "H", "h,1,2", None, 1)
    with pytest.raises(AttributeError):
        event.reply = "h,0,0"  # type: ignore[misc]
