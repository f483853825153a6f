"""The contract's shared definitions: sizes, counters, the arc, and the safe defaults."""

from __future__ import annotations

import math

import pytest

from khepera_hil.robot import (
    AXLE_MM,
    DEFAULT_ARENA_MM,
    SPEED_UNIT_MM_S,
    Pose,
    RunLog,
    arc_of_chord,
    arc_step,
    chord_of_arc,
    parse_size,
    wrap_counter,
)


def test_one_size_parser_for_pixels_millimetres_and_grids():
    assert parse_size("1280x720", int) == (1280, 720)
    assert parse_size(" 7 X 5 ", int) == (7, 5)
    assert parse_size("1000.5x750", float) == (1000.5, 750.0)
    for bad in ("1280", "12x", "x7", "-3x4", "1.5x2"):
        with pytest.raises(ValueError, match="WIDTHxHEIGHT"):
            parse_size(bad, int)


def test_counters_wrap_as_two_s_complement_32_bits():
    assert wrap_counter(2**31) == -(2**31)
    assert wrap_counter(-(2**31) - 1) == 2**31 - 1
    assert wrap_counter(123) == 123


def test_chord_and_arc_are_inverse_and_the_step_lands_on_the_circle():
    for theta in (0.0, 1e-13, 0.3, -1.2):
        assert arc_of_chord(chord_of_arc(40.0, theta), theta) == pytest.approx(40.0)
    end = arc_step(Pose(0.0, 0.0, 0.0), 0.0, AXLE_MM * math.pi / 2, AXLE_MM)  # pivot on left
    assert (end.x_mm, end.y_mm, end.theta_rad) == pytest.approx(
        (AXLE_MM / 2, AXLE_MM / 2, math.pi / 2)
    )
    assert SPEED_UNIT_MM_S == 8.0


def test_a_run_log_without_a_recorder_records_nothing_and_says_so():
    log = RunLog()
    assert not log.enabled and log.path is None
    log.set_step(0, 0.0)
    log.log_pose("anything", Pose(0, 0, 0))
    log.log_event("x", "WARN")
    log.log_summary({"a": 1})
    with log as same:
        assert same is log
    assert DEFAULT_ARENA_MM == (1000.0, 750.0)
