"""The motors: position-mode trapezoids cover the distance and end at rest; wheels count pulses."""

from __future__ import annotations

import pytest
from hypothesis import given
from hypothesis import strategies as st

from sim.world_motors import (
    POSITION_MODE,
    SPEED_MODE,
    TICKS_PER_S,
    Wheel,
    plan_profile,
)


def _end_of(phases: list[tuple[float, float, float]]) -> tuple[float, float]:
    """Distance covered and the speed at the end of a profile."""
    distance = speed = 0.0
    for dur, v0, a in phases:
        distance += v0 * dur + a * dur * dur / 2
        speed = v0 + a * dur
    return distance, speed


@given(
    distance=st.floats(-20000, 20000),
    speed=st.floats(-5000, 5000),
    max_speed=st.floats(100, 5000),
    accel=st.floats(100, 10000),
)
def test_a_profile_covers_the_distance_and_ends_at_rest(distance, speed, max_speed, accel):
    phases = plan_profile(distance, speed, max_speed, accel)
    covered, end_speed = _end_of(phases)
    assert covered == pytest.approx(distance, abs=1e-6 * (1 + abs(distance) + speed**2 / accel))
    assert end_speed == pytest.approx(0.0, abs=1e-6 * (1 + abs(speed) + max_speed))
    assert all(dur > 0 for dur, *_ in phases)
    assert all(abs(a) in (0.0, pytest.approx(accel)) for *_, a in phases)


def test_a_long_move_cruises_at_the_profile_speed():
    phases = plan_profile(2000.0, 0.0, 2000.0, 2500.0)  # 0.8 s up, 0.2 s cruise, 0.8 s down
    assert [round(dur, 9) for dur, *_ in phases] == [0.8, 0.2, 0.8]
    assert phases[1][1:] == (2000.0, 0.0)


def test_a_wheel_in_speed_mode_counts_its_pulses():
    wheel = Wheel()
    wheel.run_speed(10, SPEED_MODE)
    assert wheel.next_change_s() == float("inf")
    assert wheel.advance(0.5) == pytest.approx(10 * TICKS_PER_S * 0.5)
    assert wheel.counter == pytest.approx(500.0) and wheel.on_target


def test_a_wheel_in_position_mode_lands_exactly_on_its_target():
    wheel = Wheel()
    wheel.run_to(300.0)
    assert wheel.mode == POSITION_MODE and not wheel.on_target
    while not wheel.on_target:
        wheel.advance(wheel.next_change_s())
    assert (wheel.counter, wheel.speed_pps) == (300.0, 0.0)
