"""The world's recent past, and the lab motor model it records: lag and fixed wheel gains."""

from __future__ import annotations

import math

import pytest

from khepera_hil.clock import SimClock
from khepera_hil.robot import Pose
from sim.realism import Realism
from sim.world import World
from sim.world_config import WorldConfig

LAG = Realism(motor_tau_s=0.04)


def world(realism: Realism = Realism(), **changes) -> World:  # noqa: B008 (frozen value)
    return World(WorldConfig(realism=realism, **changes), SimClock())


def drive(w: World, schedule: list[tuple[float, int, int]]) -> None:
    for dt, left, right in schedule:
        w.set_speed(left, right)
        w.clock.sleep(dt)


@pytest.mark.parametrize(("realism", "tol_mm"), [(Realism(), 1e-6), (LAG, 0.02)])
def test_a_past_pose_is_the_pose_the_world_had_then(realism, tol_mm):
    """Exact between commands; with motor lag, within the lag's 5 ms sub-steps' chords."""
    schedule = [(0.37, 3, 5), (0.21, -2, 4), (0.5, 5, 5), (0.3, 0, 0)]
    live, replay = world(realism), world(realism)
    replay.keep_history(5.0)
    seen = {}
    t = 0.0
    for dt, left, right in schedule:
        live.set_speed(left, right)
        for f in (0.25, 0.5, 0.99):
            live.clock.sleep(dt * f - (live.clock.now() - t))
            seen[live.clock.now()] = live.pose()
        live.clock.sleep(t + dt - live.clock.now())
        t += dt
    drive(replay, schedule)
    for when, pose in seen.items():
        past, _ = replay.pose_at(when)
        assert past.x_mm == pytest.approx(pose.x_mm, abs=tol_mm)
        assert past.y_mm == pytest.approx(pose.y_mm, abs=tol_mm)
        assert past.theta_rad == pytest.approx(pose.theta_rad, abs=tol_mm / 10)


def test_without_history_the_pose_now_is_all_there_is():
    w = world()
    drive(w, [(1.0, 5, 5)])
    assert w.pose_at(0.5)[0] == w.pose()


def test_motors_reach_a_new_speed_with_their_time_constant():
    w = world(LAG)
    w.set_speed(10, 10)
    w.clock.sleep(0.04)
    assert w.measured_speed()[0] == round(10 * (1 - math.exp(-1)))  # 63 % after one tau
    w.clock.sleep(0.5)
    assert w.measured_speed() == (10, 10)


def test_a_lagging_move_ends_where_the_ideal_one_does_once_at_rest():
    ideal, lagged = world(), world(LAG)
    for w in (ideal, lagged):
        drive(w, [(1.0, 3, 5), (0.6, 0, 0)])
    a, b = ideal.pose(), lagged.pose()
    assert math.hypot(a.x_mm - b.x_mm, a.y_mm - b.y_mm) < 0.05
    assert b.theta_rad == pytest.approx(a.theta_rad, abs=1e-3)
    mid_ideal, mid_lagged = world(), world(LAG)
    for w in (mid_ideal, mid_lagged):
        drive(w, [(0.1, 5, 5)])
    assert mid_lagged.pose().x_mm < mid_ideal.pose().x_mm - 1.0  # still catching up


def test_wheel_gain_errors_bend_a_straight_command_and_are_fixed_by_the_seed():
    lab = Realism(wheel_gain_spread=0.03)
    a, b, c = world(lab), world(lab), world(lab, seed=1)
    for w in (a, b, c):
        w.set_pose(Pose(300, 375, 0))
        drive(w, [(2.0, 5, 5)])
    assert a.pose() == b.pose()
    assert abs(a.pose().theta_rad) > 0.005 and a.pose() != c.pose()
