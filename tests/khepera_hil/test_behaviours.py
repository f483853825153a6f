"""Light following: the bearing from two ambient sensors, steering by the EKM, avoidance."""

from __future__ import annotations

import math

import pytest

from khepera_hil.behaviours import FollowConfig, avoid_bearing, follow_light, light_bearing
from khepera_hil.control import EkmSteering
from khepera_hil.robot import Point, Pose, WheelSpeeds
from tests.support.kinematic_robot import KinematicRobot
from tests.support.trained import trained_map


def test_bearing_is_the_weighted_mean_of_the_two_brightest():
    dark = 450
    readings = [dark] * 8
    readings[2], readings[3] = dark - 100, dark - 100  # front pair equally lit
    assert light_bearing(readings) == pytest.approx(0.0, abs=1e-9)
    readings[1] = dark - 300  # left 45 degrees brightest, front left next
    expected = math.atan2(
        300 * math.sin(math.radians(45)) + 100 * math.sin(math.radians(10)),
        300 * math.cos(math.radians(45)) + 100 * math.cos(math.radians(10)),
    )
    assert light_bearing(readings) == pytest.approx(expected)
    behind = [dark] * 6 + [200, 210]
    assert abs(light_bearing(behind)) == pytest.approx(math.pi)
    assert light_bearing([dark] * 8) is None
    assert light_bearing([dark - 3] * 8) is None  # noise is not light


def test_avoid_bearing_turns_away_from_what_is_close():
    assert avoid_bearing((0,) * 8, 500) is None
    left_close = (900, 700, 100, 0, 0, 0, 0, 0)
    assert avoid_bearing(left_close, 500) < -0.5
    ahead = (0, 0, 1000, 900, 0, 0, 0, 0)
    assert abs(avoid_bearing(ahead, 500)) == pytest.approx(math.pi / 2)


@pytest.fixture(scope="module")
def steering() -> EkmSteering:
    return EkmSteering(trained_map())


def test_robot_turns_round_and_reaches_the_lamp(steering):
    lamp = Point(800.0, 500.0)
    robot = KinematicRobot(pose=Pose(300.0, 300.0, math.pi), lamp=lamp, speed_noise=0.03, seed=5)
    reached = []

    def close(step: int) -> bool:
        if robot.true_pose().point.distance_to(lamp) < 60.0:
            reached.append(step)
            return True
        return False

    result = follow_light(robot, steering, FollowConfig(delta_mm=30.0, max_steps=60), close)
    assert result.reason == "stopped_by_caller" and reached[0] < 30
    assert all(r.sent != WheelSpeeds(0, 0) for r in result.records)  # it never stops
    assert robot.commands[-1] == WheelSpeeds(0, 0)


def test_delta_sets_the_pace(steering):
    lamp = Point(900.0, 375.0)
    travelled = {}
    for delta in (10.0, 35.0):
        robot = KinematicRobot(pose=Pose(200.0, 375.0, 0.0), lamp=lamp, seed=6)
        follow_light(robot, steering, FollowConfig(delta_mm=delta, max_steps=8))
        travelled[delta] = robot.true_pose().x_mm - 200.0
    assert travelled[10.0] == pytest.approx(80.0, abs=20.0)
    assert travelled[35.0] > 2.5 * travelled[10.0]


def test_dark_room_drives_straight_and_duration_ends_the_run(steering):
    robot = KinematicRobot(pose=Pose(200.0, 375.0, 0.0), seed=7)
    result = follow_light(robot, steering, FollowConfig(delta_mm=20.0, duration_s=5.0))
    assert result.reason == "duration" and result.steps == 5 and result.dark_steps == 5
    assert abs(robot.true_pose().theta_rad) < 0.1


def test_bad_follow_config_is_refused():
    with pytest.raises(ValueError, match="delta"):
        FollowConfig(delta_mm=0)
    with pytest.raises(ValueError, match="duration"):
        FollowConfig(duration_s=-1)


def test_sensor_values_reach_the_recording_once_per_step(steering, tmp_path):
    from khepera_hil.connect import emulated_rig
    from khepera_hil.inspect_rrd import read_recording
    from khepera_hil.recording import Recorder
    from sim.camera import CameraConfig

    path = tmp_path / "follow.rrd"
    recorder = Recorder.open("follow-light", path=path)
    rig = emulated_rig(recorder=recorder, camera_config=CameraConfig(width_px=320, height_px=240))
    read = {"ambient": [], "proximity": []}
    for kind in read:
        reader = getattr(rig, f"read_{kind}")
        setattr(rig, f"read_{kind}", lambda r=reader, k=kind: read[k].append(r()) or read[k][-1])
    with rig:
        result = follow_light(rig, steering, FollowConfig(max_steps=6, avoid_proximity=300))
    data = read_recording(path)
    for kind, values in read.items():
        steps, logged = data.scalars(f"sensors/{kind}")
        assert len(values) == result.steps == 6
        assert list(steps) == list(range(6))  # one row per step: nothing logged twice
        assert logged.tolist() == [list(map(float, v)) for v in values]
