"""The emulator's world: exact kinematics, motor commands, collisions, sensors."""

from __future__ import annotations

import math
import threading

import numpy as np
import pytest
from hypothesis import HealthCheck, given, settings
from hypothesis import strategies as st

from khepera_hil.clock import SimClock
from khepera_hil.robot import SENSOR_ANGLES_RAD, Point, Pose
from sim.world import World, floor_light
from sim.world_config import Lamp, SensorParams, WorldConfig, load_world
from sim.world_geometry import Box, Circle, Segment

AXLE = 53.0
R = 27.5
QUIET = SensorParams(ir_gain_spread=0.0, ir_noise_counts=0.0, ambient_gain_spread=0.0)


def make(config: WorldConfig | None = None, **changes) -> tuple[World, SimClock]:
    clock = SimClock()
    cfg = (config or WorldConfig()).with_changes(**changes) if changes else config or WorldConfig()
    return World(cfg, clock), clock


def expected_pose(p: Pose, vl: float, vr: float, t: float) -> Pose:
    """Pose after t seconds at ground speeds vl, vr (mm/s), from the turning circle (no chords)."""
    if vl == vr:
        return Pose(
            p.x_mm + vl * t * math.cos(p.theta_rad),
            p.y_mm + vl * t * math.sin(p.theta_rad),
            p.theta_rad,
        )
    w = (vr - vl) / AXLE
    radius = AXLE / 2 * (vr + vl) / (vr - vl)
    th = p.theta_rad + w * t
    return Pose(
        p.x_mm + radius * (math.sin(th) - math.sin(p.theta_rad)),
        p.y_mm - radius * (math.cos(th) - math.cos(p.theta_rad)),
        th,
    )


def assert_pose(actual: Pose, expected: Pose, tol: float = 1e-6) -> None:
    assert actual.x_mm == pytest.approx(expected.x_mm, abs=tol)
    assert actual.y_mm == pytest.approx(expected.y_mm, abs=tol)
    dth = math.remainder(actual.theta_rad - expected.theta_rad, math.tau)
    assert dth == pytest.approx(0, abs=1e-9)


# ---- kinematics ------------------------------------------------------------------------------


def test_straight_line_is_exact_and_encoders_count_pulses():
    world, clock = make()
    world.set_speed(20, 20)
    clock.sleep(1.5)
    assert_pose(world.pose(), Pose(500 + 20 * 8 * 1.5, 375, 0))
    assert world.counters() == (3000, 3000)
    assert world.measured_speed() == (20, 20)


def test_a_command_acts_at_the_time_it_arrived_however_late_it_is_handled():
    world, clock = make()
    clock.sleep(1.0)
    with world.at(0.25):  # received at 0.25 s, handled at 1.0 s
        world.set_speed(20, 20)
        assert world.counters() == (0, 0)  # what the robot read then
    clock.sleep(0.5)
    with world.at(1.0):
        world.set_speed(0, 0)
    assert_pose(world.pose(), Pose(500 + 20 * 8 * 0.75, 375, 0))
    assert world.counters() == (1500, 1500)
    assert world.late_commands == 0


def test_a_command_after_a_frame_showed_the_world_later_acts_when_handled():
    world, clock = make()
    clock.sleep(1.0)
    world.pose()  # a camera frame brought the world to 1.0 s: it cannot go back
    with world.at(0.75):
        world.set_speed(20, 20)
    clock.sleep(0.5)
    assert_pose(world.pose(), Pose(500 + 20 * 8 * 0.5, 375, 0))
    assert (world.late_commands, world.late_s) == (1, pytest.approx(0.25))


def test_other_threads_keep_the_time_now_during_a_timed_command():
    world, clock = make()
    clock.sleep(1.0)
    seen = []
    with world.at(0.5):
        other = threading.Thread(target=lambda: seen.append(world.pose()))
        other.start()
        other.join(0.05)
        assert other.is_alive()  # it waits for the command to be done
        world.set_speed(20, 20)
    other.join()
    assert_pose(seen[0], Pose(500 + 20 * 8 * 0.5, 375, 0))


def test_arc_matches_the_exact_formula_however_time_is_sliced():
    world, clock = make()
    start = Pose(500, 375, 0.3)
    world.set_pose(start)
    world.set_speed(10, 30)
    for dt in (0.013, 0.5, 0.2, 0.0, 0.987, 0.3):
        clock.sleep(dt)
        world.pose()
    assert_pose(world.pose(), expected_pose(start, 80.0, 240.0, 2.0))


def test_spin_in_place_keeps_the_centre():
    world, clock = make()
    world.set_speed(-15, 15)
    clock.sleep(3.0)
    assert_pose(world.pose(), expected_pose(Pose(500, 375, 0), -120.0, 120.0, 3.0))
    assert world.velocity() == pytest.approx((0.0, 240.0 / AXLE))


def test_halved_wheel_halves_its_ground_speed_but_not_its_counts():
    world, clock = make(WorldConfig().with_robot(wheel_factor=(0.5, 1.0)))
    world.set_speed(20, 20)
    clock.sleep(1.0)
    assert_pose(world.pose(), expected_pose(Pose(500, 375, 0), 80.0, 160.0, 1.0))
    assert world.counters() == (2000, 2000)
    assert world.measured_speed() == (20, 20)


def test_speeds_are_clipped_to_127():
    world, _ = make()
    world.set_speed(500, -300)
    assert world.measured_speed() == (127, -127)


def _ground_noise_samples(seed: int, n: int) -> np.ndarray:
    world, clock = make(WorldConfig(seed=seed).with_robot(speed_noise=0.03))
    out = []
    for _ in range(n):
        world.set_pose(Pose(500, 375, 0))
        world.set_speed(50, 50)
        clock.sleep(0.05)
        p = world.pose()
        half = p.theta_rad / 2
        arc = math.hypot(p.x_mm - 500, p.y_mm - 375) * (half / math.sin(half) if half else 1.0)
        dl, dr = arc - p.theta_rad * AXLE / 2, arc + p.theta_rad * AXLE / 2
        out.append((dl / 20.0 - 1.0, dr / 20.0 - 1.0))
        world.set_speed(0, 0)
    return np.array(out)


def test_speed_noise_is_seeded_with_the_configured_sigma():
    a, b, c = (
        _ground_noise_samples(7, 400),
        _ground_noise_samples(7, 400),
        _ground_noise_samples(8, 400),
    )
    np.testing.assert_array_equal(a, b)
    assert not np.allclose(a, c)
    assert a.std() == pytest.approx(0.03, rel=0.15)
    assert abs(a.mean()) < 0.005
    assert abs(np.corrcoef(a[:, 0], a[:, 1])[0, 1]) < 0.2  # each wheel its own draw


def test_noise_does_not_reach_the_encoders():
    world, clock = make(WorldConfig().with_robot(speed_noise=0.05))
    world.set_speed(30, -30)
    clock.sleep(1.0)
    assert world.counters() == (3000, -3000)


# ---- motor modes -----------------------------------------------------------------------------


def test_position_mode_follows_the_trapezoid_and_reports_on_target():
    world, clock = make()
    world.set_position_target(2000, -2000)  # reset profile: 20 units max, 64 x 3.125 mm/s²
    assert world.motor_status()[:2] == (0, 1)
    speeds = []
    # 2000 pulses at 2000 pulse/s max and 2500 pulse/s²: 0.8 s up, 0.2 s cruise, 0.8 s down
    for _ in range(170):
        clock.sleep(0.01)
        speeds.append(world.measured_speed())
    assert max(s[0] for s in speeds) == 20 and min(s[1] for s in speeds) == -20
    assert world.motor_status()[0] == 0
    clock.sleep(0.11)
    assert world.counters() == (2000, -2000)
    assert world.motor_status() == (1, 1, 0, 1, 1, 0)
    assert world.measured_speed() == (0, 0)
    turned = 2 * 2000 * 0.08 / AXLE
    assert_pose(world.pose(), Pose(500, 375, -turned), tol=1e-6)


def test_position_profile_and_a_target_behind_a_running_wheel():
    world, clock = make()
    world.set_profile(10, 32, 40, 128)
    world.set_speed(20, 0)
    clock.sleep(0.5)
    world.set_position_target(0, 4000)  # left must turn back; right runs faster
    clock.sleep(0.9)  # right: 0.8 s up to 40 units, then cruises
    assert world.measured_speed()[1] == 40
    clock.sleep(5.0)
    assert world.counters() == (0, 4000)
    assert world.motor_status()[0::3] == (1, 1)


def test_set_counters_moves_the_position_goal():
    world, clock = make()
    world.set_counters(1000, -500)
    assert world.counters() == (1000, -500)
    world.set_position_target(1000, -500)
    clock.sleep(0.1)
    assert world.motor_status() == (1, 1, 0, 1, 1, 0)
    assert_pose(world.pose(), Pose(500, 375, 0))


def test_pwm_mode_is_proportional():
    world, clock = make()
    world.set_pwm(255, -128)
    assert world.measured_speed() == (127, -64)
    assert world.motor_status()[1::3] == (2, 2)
    clock.sleep(0.1)
    assert world.counters() == (1270, round(-128 * 127 / 255 * 10))


def test_reset_motors_stops_and_restores_the_profile():
    world, clock = make()
    world.set_profile(5, 5, 5, 5)
    world.set_speed(40, 40)
    clock.sleep(0.5)
    world.reset_motors()
    assert world.counters() == (0, 0) and world.measured_speed() == (0, 0)
    world.set_position_target(2000, 2000)
    clock.sleep(1.79)
    assert world.motor_status()[0] == 0
    clock.sleep(0.02)
    assert world.motor_status() == (1, 1, 0, 1, 1, 0)  # the 1.8 s of the reset profile


# ---- collisions ------------------------------------------------------------------------------


def test_a_wall_blocks_the_body_but_the_wheels_keep_counting():
    world, clock = make()
    world.set_speed(60, 60)
    clock.sleep(5.0)
    assert world.pose().x_mm == pytest.approx(1000 - R, abs=1e-6)
    assert world.counters() == (30000, 30000)
    assert world.collisions == 1 and world.in_contact
    assert world.velocity() == pytest.approx((0.0, 0.0), abs=1e-9)  # pushing, not moving
    world.set_speed(-60, -60)
    clock.sleep(0.5)
    assert not world.in_contact
    world.set_speed(60, 60)
    clock.sleep(1.0)
    assert world.collisions == 2


def test_the_body_slides_along_a_wall_it_meets_at_an_angle():
    world, clock = make()
    world.set_pose(Pose(900, 300, math.radians(30)))
    world.set_speed(50, 50)
    clock.sleep(2.0)
    p = world.pose()
    assert p.x_mm == pytest.approx(1000 - R, abs=1e-6)
    assert p.y_mm > 300 + 400 * 2.0 * 0.5 * 0.9
    # sliding at 200 mm/s along the wall, 60° off the heading: 100 mm/s of it forward
    assert world.velocity()[0] == pytest.approx(400 * math.sin(math.radians(30)) ** 2, rel=0.02)


def test_teleporting_into_an_obstacle_is_refused():
    world, _ = make(obstacles=(Box(100, 100, 200, 200),))
    with pytest.raises(ValueError, match="obstacle"):
        world.set_pose(Pose(210, 150, 0))
    with pytest.raises(ValueError, match="wall"):
        world.set_pose(Pose(10, 400, 0))
    world.set_pose(Pose(200 + R, 150, 0))
    assert world.clearance_mm(world.pose().point) == pytest.approx(0)


@pytest.mark.parametrize(
    "obstacle",
    [Circle(650, 375, 20), Box(620, 300, 700, 450), Segment(620, 250, 620, 500)],
    ids=["circle", "box", "segment"],
)
def test_obstacles_stop_the_robot(obstacle):
    world, clock = make(obstacles=(obstacle,))
    world.set_speed(127, 127)
    clock.sleep(2.0)
    assert world.clearance_mm(world.pose().point) == pytest.approx(0, abs=1e-6)
    assert world.pose().x_mm < 620
    assert world.collisions == 1


commands = st.lists(
    st.tuples(st.integers(-140, 140), st.integers(-140, 140), st.integers(1, 60)),
    min_size=1,
    max_size=6,
)


@settings(max_examples=60, deadline=None, suppress_health_check=[HealthCheck.too_slow])
@given(commands)
def test_the_robot_never_passes_through_anything(cmds):
    world, clock = make(load_world())
    for left, right, steps in cmds:
        world.set_speed(left, right)
        for _ in range(steps):
            clock.sleep(0.05)  # under 51 mm of travel, less than the body's diameter
            assert world.clearance_mm(world.pose().point) >= -1e-6


# ---- proximity -------------------------------------------------------------------------------


def _facing_wall(world: World, sensor: int, gap_mm: float) -> None:
    """Turn the robot so ``sensor`` faces the right wall square on, ``gap_mm`` from it."""
    a = SENSOR_ANGLES_RAD[sensor]
    world.set_pose(Pose(1000 - gap_mm - R, 375, -a))


def test_proximity_saturates_near_a_wall_and_fades_beyond_55_mm():
    world, clock = make(sensors=QUIET)
    readings = {}
    for gap in (5, 15, 20, 25, 30, 35, 40, 45, 50, 55, 70):
        _facing_wall(world, 2, gap)
        clock.sleep(0.02)
        readings[gap] = world.proximity()[2]
    assert readings[5] == readings[15] == readings[20] == 1023
    assert readings[25] > 900
    assert readings[55] < 10 and readings[70] == 0
    values = list(readings.values())
    assert values == sorted(values, reverse=True)


def test_proximity_skips_the_rays_only_where_no_reflection_reaches_a_millionth_of_a_count():
    world = World(load_world(), SimClock())  # boxes, posts, walls
    rng = np.random.default_rng(5)
    skipped = 0
    for x, y, th in zip(
        rng.uniform(30, 970, 400), rng.uniform(30, 720, 400), rng.uniform(-3, 3, 400), strict=True
    ):
        pose = Pose(float(x), float(y), float(th))
        if world.clearance_mm(pose.point) <= 0:
            continue  # inside an obstacle
        world.set_pose(pose)
        seen = world._ir_seen()  # every ray cast
        if world._ir_reach() < 1e-6:  # the bound the readings skip the cast by
            skipped += 1
            assert seen.max() < 1e-6
        else:
            assert world._ir_reach() >= seen.max() - 1e-9
    assert 50 < skipped < 400  # both cases exercised


def test_proximity_angular_response_is_half_at_42_degrees_and_zero_beyond_70():
    world, clock = make(sensors=QUIET)
    sensor = 3
    a = SENSOR_ANGLES_RAD[sensor]
    rim = Point(500 + R * math.cos(a), 375 + R * math.sin(a))

    def reading_with_post_at(off_deg: float) -> int:
        b = a + math.radians(off_deg)
        post = Circle(rim.x_mm + 38 * math.cos(b), rim.y_mm + 38 * math.sin(b), 3.0)
        w = World(world.config.with_changes(obstacles=(post,)), clock)
        clock.sleep(0.02)
        return w.proximity()[sensor]

    on_axis = reading_with_post_at(0)
    assert 300 < on_axis < 1023
    for off in (-42, 42):
        assert 0.35 < reading_with_post_at(off) / on_axis < 0.65
    assert reading_with_post_at(75) == 0


def test_proximity_sensors_differ_but_stay_near_the_curve():
    world, clock = make()
    values = []
    for sensor in (1, 2, 3, 4):
        _facing_wall(world, sensor, 36.0)
        clock.sleep(0.02)
        values.append(world.proximity()[sensor])
    assert len(set(values)) == 4
    assert all(250 < v < 850 for v in values)


def test_back_sensors_see_behind():
    world, clock = make(sensors=QUIET)
    world.set_pose(Pose(R + 10, 375, 0.0))
    clock.sleep(0.02)
    p = world.proximity()
    assert p[6] == p[7] == 1023 and p[2] == p[3] == 0 and max(p[:6]) < 40  # sides graze the wall


# ---- ambient light ---------------------------------------------------------------------------


def _lamp_world(*obstacles, power_w: float = 1.0, **sensors) -> tuple[World, SimClock]:
    s = SensorParams(ambient_gain_spread=0.0, ambient_background=0.0, **sensors)
    return make(lamps=(Lamp(800, 375, power_w),), obstacles=obstacles, sensors=s)


def _sensor_facing_lamp(world: World, sensor: int, d_mm: float, off_deg: float = 0.0) -> None:
    """Put ``sensor`` ``d_mm`` from the lamp at (800, 375), the lamp ``off_deg`` off its axis."""
    a = SENSOR_ANGLES_RAD[sensor]
    heading = -a - math.radians(off_deg)  # sensor axis: +x rotated by -off
    rim = (R * math.cos(heading + a), R * math.sin(heading + a))
    world.set_pose(Pose(800 - d_mm - rim[0], 375 - rim[1], heading))


@pytest.mark.parametrize("d_mm", [30, 60, 94, 150, 250, 400])
def test_ambient_on_axis_matches_the_reference_curve(d_mm):
    world, clock = _lamp_world()
    _sensor_facing_lamp(world, 2, d_mm)
    clock.sleep(0.02)
    reference = 450 - 395 / (1 + (d_mm / 94) ** 3.7)
    assert world.ambient()[2] == pytest.approx(reference, abs=5)


def test_ambient_dark_and_default_background():
    world, clock = make(lamps=())
    clock.sleep(0.02)
    assert all(440 <= v <= 456 for v in world.ambient())


def test_ambient_lobe_is_cos_cubed_and_zero_behind():
    world, clock = _lamp_world(ambient_noise_counts=0.0)
    e_on = 1.0 * (94 / 80) ** 2
    for off, lobe in ((0, 1.0), (60, 0.125)):
        _sensor_facing_lamp(world, 2, 80, off)
        clock.sleep(0.02)
        e = (e_on * lobe) ** 1.85
        assert world.ambient()[2] == pytest.approx(450 - 395 * e / (1 + e), abs=1)
    _sensor_facing_lamp(world, 2, 80, 100)
    clock.sleep(0.02)
    assert world.ambient()[2] == 450


def test_an_obstacle_between_lamp_and_sensor_casts_a_shadow():
    lit_world, clock = _lamp_world(power_w=20.0)
    shaded_world = World(lit_world.config.with_changes(obstacles=(Circle(700, 375, 15),)), clock)
    for w in (lit_world, shaded_world):
        _sensor_facing_lamp(w, 2, 250)
    clock.sleep(0.02)
    lit, shaded = lit_world.ambient()[2], shaded_world.ambient()[2]
    assert lit < 200
    assert shaded > 440


def test_the_floor_light_is_the_lamps_inverse_square_and_dark_in_an_obstacles_shadow():
    """What Figure 7 draws under the paths: behind the post from the lamp, no lamp light."""
    world, _ = _lamp_world(Circle(700, 375, 15), power_w=4.0)
    behind, beside, near = (550.0, 375.0), (800.0, 225.0), (800.0, 335.0)
    light = floor_light(world.config, np.array([behind, beside, near]))
    assert light[0] == 0.0
    np.testing.assert_allclose(light[1:], [4.0 * (94 / 150) ** 2, 4.0 * (94 / 40) ** 2])


def test_the_robot_shades_its_own_back_sensors():
    world, clock = _lamp_world(power_w=20.0)
    world.set_pose(Pose(600, 375, 0.0))  # lamp ahead: front lit, back in the body's shadow
    clock.sleep(0.02)
    a = world.ambient()
    assert a[2] < 150 and a[3] < 150
    assert a[6] > 440 and a[7] > 440


def test_lamps_move_along_their_loop():
    lamp = Lamp(100, 100, path=(Point(300, 100), Point(300, 300)), speed_mm_s=100)
    world, clock = make(lamps=(lamp,))
    assert world.lamp_positions() == [Point(100, 100)]
    clock.sleep(3.0)
    assert world.lamp_positions()[0].distance_to(Point(300, 200)) == pytest.approx(0, abs=1e-9)
    clock.sleep(2.0)
    back = 300 - 100 / math.sqrt(2)
    assert world.lamp_positions()[0].distance_to(Point(back, back)) == pytest.approx(0, abs=1e-9)
    loop_s = (400 + math.hypot(200, 200)) / 100
    clock.sleep(loop_s - 5.0 + 1.0)
    assert world.lamp_positions()[0].distance_to(Point(200, 100)) == pytest.approx(0, abs=1e-6)


# ---- sensor timing and determinism -----------------------------------------------------------


def test_sensors_refresh_every_20_ms_and_hold_between():
    world, clock = _lamp_world(power_w=5.0)
    world.set_speed(-20, 20)
    clock.sleep(0.001)
    seen = []
    for _ in range(40):
        seen.append((math.floor(clock.now() / 0.02 + 1e-9), world.ambient(), world.proximity()))
        clock.sleep(0.0025)
    for tick in {s[0] for s in seen}:
        assert len({(a, p) for t, a, p in seen if t == tick}) == 1
    assert len({a for _, a, _ in seen}) == len({t for t, _, _ in seen})


def test_same_seed_same_world_different_seed_different_noise():
    def run(seed: int) -> list:
        world, clock = make(load_world().with_changes(seed=seed))
        world.set_speed(30, 25)
        out = []
        for _ in range(20):
            clock.sleep(0.05)
            out.append((world.proximity(), world.ambient(), world.analog(0)))
        return out

    assert run(1) == run(1)
    assert run(1) != run(2)


def test_analog_battery_and_bad_channel():
    world, _ = make()
    assert 895 <= world.analog(0) <= 907  # 3.6 V of 4.09 V full scale
    assert all(0 <= world.analog(ch) <= 1023 for ch in range(6))
    with pytest.raises(ValueError, match="channel"):
        world.analog(6)


def test_concurrent_callers_see_one_consistent_world():
    world, clock = make()
    world.set_speed(10, 10)
    errors = []

    def poke() -> None:
        try:
            for _ in range(200):
                world.pose()
                world.proximity()
                world.counters()
        except Exception as e:  # pragma: no cover - reported below
            errors.append(e)

    threads = [threading.Thread(target=poke) for _ in range(4)]
    for t in threads:
        t.start()
    for _ in range(200):
        clock.sleep(0.005)
    for t in threads:
        t.join()
    assert not errors
    assert world.counters() == (1000, 1000)
    assert_pose(world.pose(), Pose(500 + 80, 375, 0))


# ---- drawing helpers -------------------------------------------------------------------------


def test_outlines_for_drawing():
    world, _ = make(load_world())
    shapes = world.obstacle_outlines()
    assert [s.shape[1] for s in shapes] == [2] * len(world.config.obstacles)
    assert shapes[2].shape == (2, 2)
    body = world.body_outline()
    centre = world.pose()
    radii = np.hypot(body[:, 0] - centre.x_mm, body[:, 1] - centre.y_mm)
    np.testing.assert_allclose(radii, R)


def test_sensors_read_the_new_place_right_after_a_teleport():
    world = World(WorldConfig(), SimClock())
    assert max(world.proximity()) < 100  # the middle of an empty arena
    world.set_pose(Pose(30.0, 375.0, math.pi))  # facing the left wall, 2.5 mm from it
    assert max(world.proximity()) > 900


def _counting_contact_steps(world: World, monkeypatch) -> list[int]:
    calls = [0]
    step = world._contact_step

    def counted(dl: float, dr: float) -> bool:
        calls[0] += 1
        return step(dl, dr)

    monkeypatch.setattr(world, "_contact_step", counted)
    return calls


def test_pushing_into_a_wall_for_a_day_costs_a_few_steps_not_one_per_mm(monkeypatch):
    world, clock = make()
    steps = _counting_contact_steps(world, monkeypatch)
    world.set_speed(127, 127)
    clock.sleep(86400.0)  # 88 km of wheel travel against the right wall
    assert world.pose().x_mm == pytest.approx(1000 - R, abs=1e-6)
    assert world.pose().theta_rad == 0.0 and world.in_contact and world.collisions == 1
    assert world.counters() == (127 * 100 * 86400,) * 2
    assert steps[0] < 100


def test_held_in_a_corner_the_body_turns_in_place_in_few_steps(monkeypatch):
    world, clock = make()
    world.set_pose(Pose(1000 - R, 750 - R, math.radians(45)))  # wedged into the upper right
    steps = _counting_contact_steps(world, monkeypatch)
    world.set_speed(60, 59)  # pushing on, turning slowly to the right
    clock.sleep(2.0)
    p = world.pose()
    assert world.clearance_mm(p.point) >= -1e-6  # never into the walls
    assert p.theta_rad < math.radians(45) and world.in_contact
    assert steps[0] < 200  # against 960 one-millimetre pushes
