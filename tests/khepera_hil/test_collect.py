"""Learning by doing: random speeds, camera-measured displacement, walls, resume, lost frames."""

from __future__ import annotations

import csv
import json
import subprocess
import sys

import numpy as np
import pytest

from khepera_hil.collect import CollectConfig, CollectError, collect, median_fix, parse_speeds
from khepera_hil.commands import collect as collect_command
from khepera_hil.control import AnalyticSteering
from khepera_hil.dataset import DatasetWriter, Example, read_examples
from khepera_hil.robot import LinkError, Observation, Pose, TrackingStatus, WheelSpeeds, wrap_angle
from tests.support.command_runner import run_command
from tests.support.kinematic_robot import KinematicRobot


def test_parse_speeds():
    assert parse_speeds("0:5") == (0, 5) and parse_speeds("-3:3") == (-3, 3)
    for bad in ("5:0", "0-5", "0:200", ""):
        with pytest.raises(ValueError, match="speeds"):
            parse_speeds(bad)


def collect_watching(robot: KinematicRobot, path, config: CollectConfig):
    """Collect to ``path`` and keep the robot's true pose after every wait: (stats, poses)."""
    poses = []
    sleep = robot.clock.sleep
    robot.clock.sleep = lambda dt: (sleep(dt), poses.append(robot.true_pose()))
    with DatasetWriter(path) as writer:
        return collect(robot, writer, config), poses


def test_examples_measure_what_the_speeds_do_and_the_robot_stays_in(tmp_path):
    robot = KinematicRobot(seed=1)
    stats, poses = collect_watching(robot, tmp_path / "d.csv", CollectConfig(n=300, seed=1))
    X, Y = read_examples(tmp_path / "d.csv")
    assert stats.recorded == 300 and len(X) == 300 and stats.recoveries >= 1
    assert set(np.unique(X)) <= set(range(6)) and len({tuple(x) for x in X}) > 30
    expected = np.array([AnalyticSteering().kinematics(left, right) for left, right in X])
    assert np.abs(Y[:, 0] - expected[:, 0]).max() < 0.03  # camera noise only
    assert np.abs(Y[:, 1] - expected[:, 1]).max() < 3.5  # 0.5 mm camera sigma per axis
    assert min(min(p.x_mm, p.y_mm, 1000 - p.x_mm, 750 - p.y_mm) for p in poses) > 40.0
    assert robot.commands[-1] == WheelSpeeds(0, 0)


def test_frames_without_the_robot_are_discarded_and_counted(tmp_path):
    robot = KinematicRobot(lost_steps=frozenset({3, 4, 9}), seed=2)
    with DatasetWriter(tmp_path / "d.csv") as writer:
        stats = collect(robot, writer, CollectConfig(n=20, seed=2, rest_frames=1))
    assert stats.recorded == 20 and stats.discarded == 3
    assert len(read_examples(tmp_path / "d.csv")[0]) == 20


def test_a_fix_of_several_frames_survives_one_without_the_robot(tmp_path):
    robot = KinematicRobot(lost_steps=frozenset({3, 9, 30}), seed=2)
    with DatasetWriter(tmp_path / "d.csv") as writer:
        stats = collect(robot, writer, CollectConfig(n=20, seed=2, rest_frames=3))
    assert stats.recorded == 20 and stats.discarded == 0


def test_a_fix_of_three_frames_halves_the_examples_camera_noise(tmp_path):
    """The median of three frames at rest: the heading and distance errors against the
    kinematics shrink by about sqrt(3 * 0.74), the median's efficiency on Gaussian noise."""
    errors = {}
    for frames in (1, 3):
        path = tmp_path / f"d{frames}.csv"
        config = CollectConfig(n=300, seed=1, rest_frames=frames)
        collect_watching(KinematicRobot(seed=1), path, config)
        X, Y = read_examples(path)
        expected = np.array([AnalyticSteering().kinematics(left, right) for left, right in X])
        errors[frames] = (Y - expected).std(axis=0)
    ratio = errors[3] / errors[1]
    assert (ratio < 0.8).all() and (ratio > 0.5).all()


def test_a_fix_is_the_median_of_its_frames_across_the_heading_wrap():
    def seen(t_s, x_mm, theta_rad):
        return Observation(t_s, Pose(x_mm, 100.0, theta_rad), None, TrackingStatus.OK)

    frames = [seen(1.0, 10.0, 3.13), seen(1.1, 11.0, -3.14), seen(1.2, 50.0, 2.0)]
    fix = median_fix(frames)
    assert fix.ok and fix.t_s == 1.1 and fix.robot is not None
    assert fix.robot.x_mm == 11.0 and fix.robot.y_mm == 100.0
    assert abs(wrap_angle(fix.robot.theta_rad - 3.13)) < 1e-9  # 2.0 and -3.14 bracket it
    lost = Observation(1.3, None, None, TrackingStatus.NOT_SEEN, "hidden")
    assert median_fix([lost, frames[0]]) == frames[0]
    assert median_fix([frames[0], lost]).robot == frames[0].robot
    assert median_fix([lost, lost]) is lost


def test_rest_frames_are_bounded():
    for bad in (0, CollectConfig.MAX_REST_FRAMES + 1):
        with pytest.raises(ValueError, match="rest frames"):
            CollectConfig(rest_frames=bad)


def test_robot_lost_for_good_stops_collection(tmp_path):
    robot = KinematicRobot(lost_steps=frozenset(range(5, 1000)), seed=2)
    with DatasetWriter(tmp_path / "d.csv") as writer, pytest.raises(CollectError, match="not seen"):
        collect(robot, writer, CollectConfig(n=20, max_lost=5))
    assert robot.commands[-1] == WheelSpeeds(0, 0)


def test_resume_continues_without_losing_or_repeating_rows(tmp_path):
    path = tmp_path / "d.csv"
    robot = KinematicRobot(fail_after_commands=40, seed=3)
    with DatasetWriter(path) as writer, pytest.raises(LinkError):
        collect(robot, writer, CollectConfig(n=100, seed=3))
    first = path.read_text().splitlines()
    assert robot.commands[-1] == WheelSpeeds(0, 0)
    with open(path, "a") as f:
        f.write("3.0,2.0,0.1")  # a row cut off mid-write by the interruption
    done = len(first) - 1
    robot = KinematicRobot(pose=Pose(400.0, 300.0, 1.0), seed=4)
    with DatasetWriter(path, resume=True) as writer:
        assert writer.count == done
        stats = collect(robot, writer, CollectConfig(n=100, seed=3))
    lines = path.read_text().splitlines()
    assert stats.recorded == 100 - done and len(lines) == 101
    assert lines[: len(first)] == first
    assert len(set(lines)) == len(lines)


def test_proximity_backs_the_robot_off_walls_the_margin_lets_it_reach(tmp_path):
    config = CollectConfig(n=150, margin_mm=0.0, seed=8)
    stats, poses = collect_watching(KinematicRobot(seed=8), tmp_path / "d.csv", config)
    assert stats.recorded == 150 and stats.recoveries >= 1
    touching = [p for p in poses if min(p.x_mm, p.y_mm, 1000 - p.x_mm, 750 - p.y_mm) <= 27.5]
    assert len(touching) < 0.1 * len(poses)  # it reverses off the wall instead of pushing on


def test_each_example_reads_the_proximity_sensors_once(tmp_path):
    """An ``N`` costs ~40 ms at 9600 baud: the obstacle check reads all eight in one go."""
    robot = KinematicRobot(seed=2)
    reads = []
    read_proximity = robot.read_proximity
    robot.read_proximity = lambda: (reads.append(1), read_proximity())[1]
    stats, _ = collect_watching(robot, tmp_path / "d.csv", CollectConfig(n=40, seed=2))
    # one check before each move: a move gives an example or a lost frame, a block a back-off
    assert stats.recorded <= len(reads) <= stats.recorded + stats.discarded + stats.recoveries


def test_under_lab_realism_each_example_is_the_true_displacement(tmp_path):
    """A late, lossy, JPEG camera, lagging motors and a paced line: each example is what the
    move did (from the pose at its speed command to the pose at rest afterwards) within what
    the camera measures of two frames, because both frames show the robot at rest."""
    from khepera_hil.connect import emulated_rig
    from khepera_hil.control import displacement
    from sim.camera import CameraConfig
    from sim.realism import PRESETS
    from sim.world_config import load_world

    world = load_world().with_changes(obstacles=(), lamps=())
    camera = CameraConfig(width_px=800, height_px=450)
    with emulated_rig(world, camera_config=camera, realism=PRESETS["lab"]) as rig:
        rig.world.set_pose(Pose(500, 375, 0.3))
        at_command: list[Pose] = []  # where each move (not a stop) began
        set_speeds, stop, stopping = rig.set_speeds, rig.stop, []

        def remember_and_set(left, right):
            if not stopping:
                at_command.append(rig.world.pose())
            return set_speeds(left, right)

        def stop_quietly():
            stopping.append(True)
            try:
                stop()
            finally:
                stopping.clear()

        rig.set_speeds, rig.stop = remember_and_set, stop_quietly
        with DatasetWriter(tmp_path / "d.csv") as writer:
            stats = collect(rig, writer, CollectConfig(n=12, seed=5, obstacle_proximity=0))
        at_command.append(rig.world.pose())
    assert stats.recoveries == stats.nudges == 0
    rows = list(csv.DictReader((tmp_path / "d.csv").open()))
    assert len(rows) == 12
    errors = []
    assert len(at_command) == 13
    for row, start, end in zip(rows, at_command, at_command[1:], strict=False):
        theta, delta = displacement(start, end)
        errors.append((float(row["theta_rad"]) - theta, float(row["delta_mm"]) - delta))
        assert float(row["dt_s"]) == pytest.approx(1.0, abs=0.02)
        assert float(row["t_end_s"]) - float(row["t_start_s"]) > 1.1  # stopped and settled
    theta_err, delta_err = np.abs(np.array(errors)).T
    # two frames' tracking error at 800x450 through JPEG (heading sigma ~6 mrad a frame)
    assert np.median(theta_err) < 0.012 and theta_err.max() < 0.04
    assert np.median(delta_err) < 0.2 and delta_err.max() < 0.5


def test_resume_of_a_complete_file_cuts_its_half_written_last_line(tmp_path, capsys):
    path = tmp_path / "data.csv"
    with DatasetWriter(path) as writer:
        for i in range(3):
            writer.write(Example(1.0, 2.0, 0.1, 12.0, 1.0, i, i + 1, 0, 0, 0, 0, 0, 0.1))
    with open(path, "a") as f:
        f.write("1.0,2.0,0.")  # killed in the middle of a row
    argv = ["collect", "--emulator", "--n", "3", "--out", str(path), "--resume", "--no-record"]
    assert run_command(collect_command, argv) == 0
    assert "already holds 3 examples" in capsys.readouterr().err
    assert path.read_text().endswith("\n")
    assert len(read_examples(path)[0]) == 3  # train reads it


def test_the_collect_command_json_is_alone_on_stdout_and_progress_is_plain_lines(tmp_path):
    out = tmp_path / "d.csv"
    argv = ["collect", "--emulator", "--camera-size", "640x480", "--no-record", "--n", "5"]
    run = subprocess.run(
        [sys.executable, "-m", "khepera_hil", *argv, "--out", str(out), "--json"],
        capture_output=True,
        text=True,
        timeout=120,
    )
    assert run.returncode == 0, run.stderr
    report = json.loads(run.stdout)  # the whole of stdout
    assert (report["dataset"], report["examples"], report["new"]) == (str(out), 5, 5)
    assert len(out.read_text().splitlines()) == 6
    assert "\r" not in run.stderr and "collected: 5/5 example (100%)" in run.stderr


@pytest.mark.parametrize("bad", ["0", "31", "two"])
def test_a_wrong_rest_frames_option_is_a_usage_error_naming_it(bad, capsys):
    argv = ["collect", "--emulator", "--out", "unused.csv", "--rest-frames", bad]
    with pytest.raises(SystemExit) as stop:
        run_command(collect_command, argv)
    assert stop.value.code == 2 and "--rest-frames" in capsys.readouterr().err


def test_the_rest_frames_option_reaches_the_collection_and_its_provenance(tmp_path, monkeypatch):
    import khepera_hil.collect as collect_module
    from khepera_hil.dataset import read_metadata

    seen = []
    real = collect_module.collect
    monkeypatch.setattr(
        collect_module, "collect", lambda *a, **k: (seen.append(a[2].rest_frames), real(*a, **k))[1]
    )
    out = tmp_path / "d.csv"
    argv = ["collect", "--emulator", "--camera-size", "640x480", "--no-record", "--n", "2"]
    assert run_command(collect_command, [*argv, "--out", str(out), "--rest-frames", "5"]) == 0
    assert seen == [5] and read_metadata(out)["collect"]["rest_frames"] == 5
