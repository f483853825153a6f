"""Go-to-target control: modes, the 2phi rule, adaptation, safety stops, the analytic baseline."""

from __future__ import annotations

import math

import numpy as np
import pytest

from khepera_hil.control import (
    AnalyticSteering,
    EkmSteering,
    GotoConfig,
    displacement,
    goto,
    load_steering_map,
    parse_mode,
)
from khepera_hil.dead_reckoning import advance
from khepera_hil.ekm import ExtendedKohonenMap, ModelFileError
from khepera_hil.robot import CameraError, Point, Pose, RunLog, WheelSpeeds
from tests.support.kinematic_robot import KinematicRobot
from tests.support.trained import trained_map

START = Pose(300.0, 300.0, 0.5)
TARGET = Point(650.0, 450.0)


@pytest.fixture(scope="module")
def ekm() -> ExtendedKohonenMap:
    return trained_map()


def run(steering, config: GotoConfig, **robot_kw):
    robot = KinematicRobot(pose=START, speed_noise=0.03, seed=3, **robot_kw)
    result = goto(robot, steering, TARGET, config)
    return robot, result


def final_error(robot: KinematicRobot) -> float:
    return robot.true_pose().point.distance_to(TARGET)


def test_displacement_and_advance_are_inverse():
    before = Pose(100.0, 200.0, 2.9)
    after = advance(before, 0.7, 31.0)
    theta, delta = displacement(before, after)
    assert theta == pytest.approx(0.7) and delta == pytest.approx(31.0)
    assert displacement(before, advance(before, 0.2, -12.0))[1] == pytest.approx(-12.0)


def test_parse_mode():
    assert (parse_mode("camera"), parse_mode("blind"), parse_mode("every:5")) == (1, None, 5)
    for bad in ("every:0", "every", "sometimes"):
        with pytest.raises(ValueError, match="mode must be"):
            parse_mode(bad)


def test_bad_config_is_refused():
    with pytest.raises(ValueError, match="heading rule"):
        GotoConfig(heading_rule="3phi")
    with pytest.raises(ValueError):
        GotoConfig(arrival_mm=0)


def test_analytic_steering_solves_the_arc_and_keeps_the_turn_first():
    kin = AnalyticSteering()
    d = kin.choose(0.3, 20.0)
    assert kin.kinematics(d.left, d.right) == pytest.approx((0.3, 20.0))
    d = kin.choose(math.pi, 40.0)  # far out of range: full turn, distance as the turn allows
    assert (d.left, d.right) == pytest.approx((0.0, 5.0))


@pytest.mark.parametrize("mode", ["camera", "every:3"])
def test_ekm_reaches_the_target_with_fixes(ekm, mode):
    robot, result = run(EkmSteering(ekm), GotoConfig(mode=mode))
    assert result.arrived
    assert final_error(robot) < 15.0
    every = parse_mode(mode)
    assert result.fixes == pytest.approx(result.steps / every + 1, abs=1.01)
    assert robot.commands[-1] == WheelSpeeds(0, 0)


def test_blind_uses_one_fix_and_dead_reckons(ekm):
    robot, result = run(EkmSteering(ekm), GotoConfig(mode="blind"))
    assert result.reason == "arrived" and result.fixes == 1
    assert robot.observations == 1
    assert final_error(robot) < 40.0  # 3 % wheel noise over ~400 mm without a fix
    believed = result.believed.point.distance_to(TARGET)
    assert believed < 10.0


def test_camera_path_is_nearly_straight_for_both_steerings(ekm):
    for steering in (EkmSteering(ekm), AnalyticSteering()):
        robot, result = run(steering, GotoConfig())
        path = sum(
            a.believed.point.distance_to(b.believed.point)
            for a, b in zip(result.records, result.records[1:], strict=False)
        )
        assert path / START.point.distance_to(TARGET) < 1.25
        assert final_error(robot) < 15.0


def test_two_phi_rule_also_arrives(ekm):
    robot, result = run(EkmSteering(ekm), GotoConfig(heading_rule="2phi"))
    assert result.arrived and final_error(robot) < 15.0
    assert result.records[0].query[0] == pytest.approx(2 * START.bearing_to(TARGET)[0], abs=0.02)


def test_halved_wheel_sporadic_fixes_go_wrong_and_adaptation_repairs_the_map():
    ekm = trained_map(seed=1)
    config = GotoConfig(mode="every:5")
    _, plain = run(EkmSteering(ekm), config, wheel_factor=(0.5, 1.0))
    steering = EkmSteering(ekm)
    before = steering.predict(WheelSpeeds(5, 5))
    robot, adapted = run(steering, GotoConfig(mode="every:5", adapt=True), wheel_factor=(0.5, 1.0))
    assert adapted.adapt_switches >= 1 and adapted.learned >= 3
    after = steering.predict(WheelSpeeds(5, 5))
    true_theta = (5 * 8.0 - 2.5 * 8.0) / 53.0  # the halved left wheel turns (5, 5) left
    assert abs(after[0] - true_theta) < abs(before[0] - true_theta)
    assert adapted.arrived and final_error(robot) < 15.0
    assert plain.steps > adapted.steps or not plain.arrived


@pytest.mark.parametrize("wheel_factor", [(0.5, 1.0), (0.85, 1.0)])
def test_adaptive_runs_stop_only_on_a_pose_the_camera_has_seen(wheel_factor):
    # Dead-reckoned, a biased wheel ends some of these runs 11-75 mm off while the belief
    # says "arrived"; the adaptive controller checks a dead-reckoned arrival with a fix first.
    ekm = trained_map(seed=1)
    for seed in range(8):
        robot = KinematicRobot(pose=START, speed_noise=0.03, seed=seed, wheel_factor=wheel_factor)
        result = goto(robot, EkmSteering(ekm), TARGET, GotoConfig(mode="every:5", adapt=True))
        assert result.arrived
        assert final_error(robot) < GotoConfig().arrival_mm + 1.0  # + the camera's noise


def test_a_map_whose_only_straight_ahead_neuron_stands_still_still_drives(ekm):
    # Online learning on a halved wheel bends the moving neurons' headings; the map's stop
    # corner (speeds ~0, step ~0) then wins the heading-first competition for a target dead
    # ahead. Its prediction is right, so no check flags it: the robot used to stand there for
    # all its steps (fig6 seed 8). A go-to never asks to stand still: such neurons do not compete.
    fan_out = ekm.fan_out.copy()
    still = int(np.argmin(fan_out[:, 1]))
    assert fan_out[still, 1] < 1.0 and abs(fan_out[still, 0]) < 0.01
    moving = np.arange(ekm.size) != still
    fan_out[moving, 0] = np.where(
        fan_out[moving, 0] < 0, fan_out[moving, 0] - 0.2, fan_out[moving, 0] + 0.2
    )
    bent = ExtendedKohonenMap.from_weights(ekm.rows, ekm.cols, ekm.fan_in, fan_out, **ekm.scales)
    start = Pose(300.0, 300.0, 0.0)
    robot = KinematicRobot(pose=start, seed=3)
    result = goto(robot, EkmSteering(bent), Point(650.0, 300.0), GotoConfig(max_steps=60))
    assert robot.true_pose().point.distance_to(start.point) > 200.0
    assert all(r.winner != still for r in result.records)


def test_target_from_the_marker_when_none_is_given(ekm):
    robot = KinematicRobot(pose=START, target=TARGET, seed=2)
    result = goto(robot, EkmSteering(ekm), None, GotoConfig())
    assert result.arrived and result.target.distance_to(TARGET) < 1e-9
    robot = KinematicRobot(pose=START, seed=2)
    assert goto(robot, EkmSteering(ekm), None, GotoConfig()).reason == "no_target"


def test_safety_stops(ekm):
    steering = EkmSteering(ekm)
    robot = KinematicRobot(pose=START, lost_steps=frozenset(range(2, 100)), seed=4)
    result = goto(robot, steering, TARGET, GotoConfig(max_lost=3))
    assert result.reason == "lost" and result.steps == 5
    assert robot.commands[-1] == WheelSpeeds(0, 0)

    robot = KinematicRobot(pose=Pose(960.0, 375.0, 0.0), seed=4)
    result = goto(robot, steering, Point(1200.0, 375.0), GotoConfig())
    assert result.reason == "wall" and robot.true_pose().x_mm < 1000 - 27.5

    robot = KinematicRobot(pose=START, fail_after_commands=4, seed=4)
    result = goto(robot, steering, TARGET, GotoConfig())
    assert result.reason == "link_error" and "cable" in result.detail

    robot = KinematicRobot(pose=START, seed=4)
    result = goto(robot, steering, TARGET, GotoConfig(max_steps=3))
    assert result.reason == "out_of_steps" and result.steps == 3
    assert robot.commands[-1] == WheelSpeeds(0, 0)

    robot = UnpluggedCamera(pose=START, seed=4)
    result = goto(robot, steering, TARGET, GotoConfig())
    assert result.reason == "camera_error" and "unplugged" in result.detail
    assert result.steps == 2 and robot.commands[-1] == WheelSpeeds(0, 0)


class UnpluggedCamera(KinematicRobot):
    """The camera works for two frames, then its cable is pulled."""

    def observe(self):
        if self.observations >= 2:
            raise CameraError("camera unplugged")
        return super().observe()


def test_each_step_reports_query_winner_speeds_and_belief(ekm):
    _, result = run(EkmSteering(ekm), GotoConfig())
    first = result.records[0]
    phi, rho = START.bearing_to(TARGET)
    assert first.query == pytest.approx((phi, rho), abs=1.0)
    assert first.winner is not None and 0 <= first.winner < 36
    assert first.sent == WheelSpeeds.clipped(*ekm.fan_in[first.winner])
    assert first.fix is not None


class MapSpy(RunLog):
    """A recorder that keeps a copy of each map it is given and ignores everything else."""

    def __init__(self) -> None:
        self.maps: list[np.ndarray] = []

    def log_ekm_map(self, ekm) -> None:
        self.maps.append(np.array(ekm.fan_out))


def test_the_adapted_map_is_recorded_again_and_an_unchanged_one_is_not():
    ekm = trained_map(seed=1)
    original = np.array(ekm.fan_out)
    robot = KinematicRobot(pose=START, wheel_factor=(0.5, 1.0), seed=3)
    robot.recorder = spy = MapSpy()
    result = goto(robot, EkmSteering(ekm), TARGET, GotoConfig(mode="every:5", adapt=True))
    assert result.learned >= 3 and spy.maps
    assert not np.allclose(spy.maps[-1], original)
    assert np.array_equal(spy.maps[-1], ekm.fan_out)  # the last one recorded is the final map

    robot = KinematicRobot(pose=START, seed=3)
    robot.recorder = spy = MapSpy()
    result = goto(robot, EkmSteering(trained_map()), TARGET, GotoConfig(adapt=True))
    assert result.arrived and result.learned == 0 and spy.maps == []


def test_ctrl_c_stops_the_motors_and_exits_without_a_traceback(tmp_path):
    import re
    import signal
    import subprocess
    import sys

    argv = [sys.executable, "-m", "khepera_hil", "-vv", "goto", "--emulator", "--analytic"]
    argv += ["--target", "900,650", "--camera-size", "640x480", "--no-record"]
    proc = subprocess.Popen(argv, cwd=tmp_path, stderr=subprocess.PIPE, text=True)
    host = re.compile(r"sim\.traffic INFO: host b'(D,[-\d]+,[-\d]+)' -> robot b'd")
    before = []
    try:
        for line in proc.stderr:  # wait until the robot is really driving
            m = host.search(line)
            if m and m.group(1) != "D,0,0":
                before.append(m.group(1))
                if len(before) == 3:
                    break
        proc.send_signal(signal.SIGINT)
        rest = proc.stderr.read()
        code = proc.wait(timeout=30)
    finally:
        proc.kill()
    assert len(before) == 3, "the robot never drove"
    assert code == 130 and "interrupted" in rest
    assert "Traceback" not in rest
    after = host.findall(rest)
    assert after and after[-1] == "D,0,0"  # the emulated robot acknowledged the stop last


class RepeatingRobot(KinematicRobot):
    """A camera path that hands the previous frame over again every other time."""

    _last = None

    def observe(self):
        if self.observations % 2 == 1 and self._last is not None:
            self.observations += 1
            return self._last
        self._last = super().observe()
        return self._last


def test_a_repeated_frame_is_never_taken_as_a_new_fix(ekm):
    robot = RepeatingRobot(pose=START, seed=3)
    result = goto(robot, EkmSteering(ekm), TARGET, GotoConfig(mode="camera"))
    assert result.arrived and final_error(robot) < 15.0
    assert result.stale >= result.steps // 3  # every other frame was a repeat
    fixes = [r.fix for r in result.records]
    assert sum(f is None for f in fixes) == result.stale  # those steps dead-reckoned
    assert len({(f.x_mm, f.y_mm) for f in fixes if f is not None}) == len(fixes) - result.stale


def test_goto_reaches_the_target_under_lab_realism_in_simulated_time():
    """Late frames (carried forward to the decision), lagging motors, wheel gain errors the
    steering is not told about, a paced line, estimated intrinsics."""
    from khepera_hil.connect import emulated_rig
    from sim.camera import CameraConfig
    from sim.realism import PRESETS
    from sim.world_config import load_world

    world = load_world().with_changes(obstacles=(), lamps=())
    camera = CameraConfig(width_px=800, height_px=450)
    with emulated_rig(world, camera_config=camera, realism=PRESETS["lab"]) as rig:
        rig.world.set_pose(START)
        result = goto(rig, AnalyticSteering(), TARGET, GotoConfig(mode="camera"))
        error = rig.world.pose().point.distance_to(TARGET)
    assert result.arrived and error < 15.0 and result.stale == 0


def test_a_map_whose_fan_in_leaves_the_speed_range_cannot_steer(ekm, tmp_path):
    absurd = ExtendedKohonenMap.from_weights(6, 6, ekm.fan_in * 1e300, ekm.fan_out)
    with pytest.raises(ValueError, match=r"fan_in holds wheel speeds up to .*-127\.\.127"):
        EkmSteering(absurd)
    path = absurd.save(tmp_path / "absurd.npz")
    with pytest.raises(ModelFileError, match=f"{path}: fan_in holds wheel speeds"):
        load_steering_map(path)
    assert np.array_equal(load_steering_map(ekm.save(tmp_path / "ok.npz")).fan_in, ekm.fan_in)


def test_a_map_of_other_dimensions_cannot_steer():
    other = ExtendedKohonenMap.from_weights(2, 2, np.zeros((4, 3)), np.zeros((4, 2)))
    with pytest.raises(ValueError, match="3 inputs to 2 outputs"):
        EkmSteering(other)
