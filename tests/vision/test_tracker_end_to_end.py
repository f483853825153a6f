"""Emulator world -> synthetic camera -> (MJPEG stream) -> tracker -> the world's ground truth."""

from __future__ import annotations

import math

from khepera_hil.clock import SimClock
from khepera_hil.robot import Point, Pose, wrap_angle
from sim.camera import SyntheticCamera
from sim.mjpeg import MjpegServer
from sim.world import World
from sim.world_config import load_world
from tests.support.tracker_scenes import LAYOUT, intrinsics_of
from vision.http_camera import HttpCamera
from vision.sources import open_source
from vision.tracker import Tracker


def world_and_camera() -> tuple[World, SyntheticCamera]:
    world = World(load_world(), SimClock())
    world.set_pose(Pose(300.0, 250.0, 0.5))
    world.target = Point(700.0, 500.0)
    return world, SyntheticCamera(world, layout=LAYOUT)


def test_tracked_pose_follows_the_emulated_robot():
    world, cam = world_and_camera()
    tracker = Tracker(LAYOUT, intrinsics_of(cam))
    world.set_speed(20, 30)
    worst_mm = worst_deg = 0.0
    for _ in range(30):
        world.clock.sleep(1 / 30)
        obs = tracker.observe(cam)
        truth, got = world.pose(), obs.robot
        assert obs.ok, obs.detail
        assert obs.t_s == world.clock.now()
        worst_mm = max(worst_mm, math.hypot(got.x_mm - truth.x_mm, got.y_mm - truth.y_mm))
        heading_deg = math.degrees(wrap_angle(got.theta_rad - truth.theta_rad))
        worst_deg = max(worst_deg, abs(heading_deg))
        assert obs.target.distance_to(world.target) < 1.0
    assert worst_mm < 2.0 and worst_deg < 1.0
    world.set_speed(0, 0)


def test_tracking_through_an_mjpeg_stream_like_an_ip_camera():
    world, cam = world_and_camera()
    with MjpegServer(cam, fps=30.0) as server:
        source = open_source(server.url)
        assert isinstance(source, HttpCamera)  # an MJPEG URL: frames stamped with their age
        tracker = Tracker(LAYOUT, intrinsics_of(cam))
        with source:
            observations = [tracker.observe(source) for _ in range(4)]
    truth = world.pose()
    assert all(o.ok for o in observations)
    last = observations[-1].robot
    assert math.hypot(last.x_mm - truth.x_mm, last.y_mm - truth.y_mm) < 2.0
    indices = [o.frame_index for o in observations]
    assert indices == sorted(set(indices))  # the newest frame each time, never one twice
