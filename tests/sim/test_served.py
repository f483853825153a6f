"""The lab on the real-time path: a paced pty and an MJPEG camera whose frames carry their
exposure time, on the wall clock."""

from __future__ import annotations

import time
from dataclasses import replace

import pytest

from drivers.khepera import Khepera
from khepera_hil.robot import Pose
from sim.camera import CameraConfig
from sim.realism import PRESETS
from sim.served import serve_lab
from sim.world_config import load_world
from vision.http_camera import HttpCamera
from vision.tracker import Tracker

LAB = replace(PRESETS["lab"], estimated_intrinsics=False)
SMALL = CameraConfig(width_px=800, height_px=450)


@pytest.fixture
def lab():
    world = load_world().with_changes(obstacles=(), lamps=(), realism=LAB)
    with serve_lab(world, camera_port=0, camera_config=SMALL) as served:
        served.world.set_pose(Pose(300, 375, 0))
        yield served


def test_a_streamed_frame_is_stamped_with_its_exposure_end_to_end(lab):
    clock = lab.world.clock
    tracker = Tracker(lab.camera.layout, lab.intrinsics)
    with Khepera(lab.port, clock=clock) as robot, HttpCamera(lab.server.url, clock=clock) as cam:
        robot.connect()
        robot.set_speed(5, 5)  # 40 mm/s
        time.sleep(0.5)
        for _ in range(3):
            frame = cam.read()
            arrived = clock.now()
            obs = tracker.track(frame)
            assert obs.ok and obs.t_s == frame.t_s
            assert arrived - frame.t_s >= LAB.latency_s - 0.04  # never fresher than the model
            then, _ = lab.world.pose_at(frame.t_s)
            on_arrival, _ = lab.world.pose_at(arrived)
            assert obs.robot.point.distance_to(then.point) < 2.0
            assert obs.robot.point.distance_to(on_arrival.point) > 3.0
        robot.stop()


def test_after_a_pause_the_stream_serves_a_new_frame_not_the_one_left_waiting(lab):
    """The first frame a client gets after nobody watched is exposed now, not before the pause
    (it was 100 degrees off when the server handed over the frame it had kept)."""
    clock = lab.world.clock
    with HttpCamera(lab.server.url, clock=clock) as cam:
        first = cam.read()
    time.sleep(1.0)  # nobody watches
    with HttpCamera(lab.server.url, clock=clock) as cam:
        again = cam.read()
    assert again.t_s - first.t_s > 0.9
    assert clock.now() - again.t_s < 0.5


def test_the_line_is_paced_at_9600_baud():
    world = load_world().with_changes(realism=LAB)
    with serve_lab(world) as served, Khepera(served.port) as robot:
        robot.connect()
        t0 = time.monotonic()
        for _ in range(5):
            robot.read_proximity()  # "N\n" out, "n,v1,...,v8\r\n" (at least 19 characters) back
        assert (time.monotonic() - t0) / 5 >= 19 * 11 / 9600  # the reply alone
