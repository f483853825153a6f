"""Carrying a pose forward with the speeds sent since: on arcs, each pair as long as it ran."""

from __future__ import annotations

import math

import pytest

from khepera_hil.control import AnalyticSteering
from khepera_hil.dead_reckoning import CommandLog, advance, along_arc
from khepera_hil.robot import Pose, WheelSpeeds

MODEL = AnalyticSteering()


def test_a_fraction_of_a_step_lies_on_the_steps_arc():
    start = Pose(100, 200, 0.4)
    theta, chord = MODEL.kinematics(2, 5)
    whole = advance(start, theta, chord)
    halves = along_arc(along_arc(start, theta, chord, 0.5), theta, chord, 0.5)
    assert halves.x_mm == pytest.approx(whole.x_mm) and halves.y_mm == pytest.approx(whole.y_mm)
    assert halves.theta_rad == pytest.approx(whole.theta_rad)
    straight = along_arc(start, 0.0, 40.0, 0.25)
    assert straight.x_mm == pytest.approx(100 + 10 * math.cos(0.4))


def test_carry_uses_each_pair_for_as_long_as_it_ran():
    log = CommandLog(MODEL.predict, dt_s=1.0)
    log.sent(1.0, WheelSpeeds(5, 5))  # 40 mm/s
    log.sent(2.5, WheelSpeeds(0, 0))
    start = Pose(0, 0, 0)
    assert log.carry(start, 0.0, 1.0) == start  # standing still before the first command
    assert log.carry(start, 0.5, 3.0).x_mm == pytest.approx(60.0)  # 1.5 s at 40 mm/s
    assert log.carry(start, 2.4, 2.6).x_mm == pytest.approx(4.0)
    assert log.segments(1.2, 1.9) == [(WheelSpeeds(5, 5), pytest.approx(0.7))]
    assert log.carry(start, 3.0, 2.0) == start


def test_a_fix_exposed_a_tenth_of_a_second_ago_is_carried_to_now():
    log = CommandLog(MODEL.predict, dt_s=1.0)
    log.sent(0.0, WheelSpeeds(3, 4))
    seen = Pose(500, 300, 1.0)  # exposed at 0.9 s
    now = log.carry(seen, 0.9, 1.0)
    theta, chord = MODEL.kinematics(3, 4)
    assert now.theta_rad - seen.theta_rad == pytest.approx(theta / 10)
    assert math.hypot(now.x_mm - 500, now.y_mm - 300) == pytest.approx(chord / 10, rel=1e-3)
