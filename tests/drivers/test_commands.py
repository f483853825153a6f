"""The commands as typed methods: which protocol command each sends, and the values' types."""

from __future__ import annotations

from typing import ClassVar

import pytest

from drivers.commands import KheperaCommands
from drivers.values import MotorMode, MotorStatus, Versions
from khepera_hil.robot import WheelSpeeds


class Recorded(KheperaCommands):
    """Answers every command with a canned reply and remembers what was asked."""

    REPLIES: ClassVar[dict[str, tuple]] = {
        "B": ("5.02", "5.01"),
        "E": (3, -4),
        "H": (100, -200),
        "I": (512,),
        "K": (1, 0, 0, 0, 2, 7),
        "N": tuple(range(8)),
        "O": tuple(range(10, 18)),
        "R": (9,),
        "T": ("pong",),
    }

    def __init__(self) -> None:
        self.sent: list[tuple] = []

    def transact(self, letter: str, *args: int, payload: str = ""):
        self.sent.append((letter, *args, payload) if payload else (letter, *args))
        return self.REPLIES.get(letter, ())


def test_each_method_sends_its_command_and_returns_typed_values():
    k = Recorded()
    assert k.versions() == Versions("5.02", "5.01")
    assert k.read_speed() == WheelSpeeds(3, -4)
    assert k.read_position() == (100, -200)
    assert k.read_adc(2) == 512
    assert k.motor_status() == MotorStatus(True, MotorMode.SPEED, 0, False, MotorMode.PWM, 7)
    assert k.read_proximity() == tuple(range(8)) and k.read_ambient() == tuple(range(10, 18))
    assert k.read_bus(5) == 9 and k.turret(1, "ping") == "pong"
    k.set_speed(1, 2)
    k.stop()
    k.set_counters(7, 8)
    k.set_position(3, 4)
    k.set_profile(1, 2, 3, 4)
    k.set_led(0, 1)
    k.set_pwm(-5, 5)
    k.write_bus(6, 7)
    k.set_speed_pid(1, 2, 3)
    k.set_position_pid(4, 5, 6)
    assert k.sent[:9] == [("B",), ("E",), ("H",), ("I", 2), ("K",), ("N",), ("O",), ("R", 5),
                          ("T", 1, "ping")]  # fmt: skip
    assert k.sent[9:] == [
        ("D", 1, 2), ("D", 0, 0), ("G", 7, 8), ("C", 3, 4), ("J", 1, 2, 3, 4), ("L", 0, 1),
        ("P", -5, 5), ("W", 6, 7), ("A", 1, 2, 3), ("F", 4, 5, 6),
    ]  # fmt: skip


def test_mm_per_second_is_rounded_and_clipped_to_what_was_sent():
    k = Recorded()
    assert k.set_speed_mm_s(80.0, 2000.0) == WheelSpeeds(10, 127)
    assert k.sent == [("D", 10, 127)]
    assert k.speed_to_mm_s(10) == pytest.approx(80.0)
