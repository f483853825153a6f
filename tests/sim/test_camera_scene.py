"""A cached frame is the full render, pixel for pixel, however the scene changes between frames."""

from __future__ import annotations

import math
from dataclasses import replace

import numpy as np
import pytest

from khepera_hil.clock import SimClock
from khepera_hil.robot import Point, Pose
from sim.camera import CameraConfig, SyntheticCamera
from sim.world import World
from sim.world_config import load_world


def scene_steps(n: int, seed: int):
    """(robot, target, lamps, velocity) per frame: a robot that drives, jumps, leaves the view
    and vanishes; a target that moves and goes; lamps that move, come and go."""
    rng = np.random.default_rng(seed)
    robot, target, lamps = Pose(300, 300, 0.0), Point(700, 500), [Point(800, 600)]
    for _ in range(n):
        r = rng.random()
        if r < 0.1:
            robot = None
        elif r < 0.25:  # anywhere, partly out of the image too
            robot = Pose(*rng.uniform([-60, -60], [1060, 810]), rng.uniform(-3, 3))
        elif robot is None:
            robot = Pose(500, 375, 1.0)
        else:
            step = 8 * np.array([math.cos(robot.theta_rad), math.sin(robot.theta_rad)])
            robot = Pose(robot.x_mm + step[0], robot.y_mm + step[1], robot.theta_rad + 0.1)
        if rng.random() < 0.15:
            target = None if rng.random() < 0.3 else Point(*rng.uniform([0, 0], [1000, 750]))
        if rng.random() < 0.2:
            lamps = [Point(*rng.uniform([0, 0], [1000, 750])) for _ in range(rng.integers(3))]
        yield robot, target, lamps, (rng.uniform(-200, 200), rng.uniform(-2, 2))


@pytest.mark.parametrize(
    "config",
    [
        {"width_px": 640, "height_px": 360},
        {"width_px": 640, "height_px": 480, "blur_px": 3.0, "tilt_deg": 15.0, "k1": -0.25},
        {"width_px": 1280, "height_px": 720},
    ],
)
def test_cached_frames_equal_full_renders(config):
    world = World(load_world(), SimClock())  # obstacles and a lamp in the fixed background
    n = 12 if config["width_px"] > 640 else 40
    clean = {"noise_sigma": 0.0, **config}
    cached = SyntheticCamera(world, CameraConfig(cached=True, **clean))
    full = SyntheticCamera(world, CameraConfig(cached=False, **clean))
    for i, (robot, target, lamps, velocity) in enumerate(scene_steps(n, seed=len(config))):
        a = cached.render(robot, target, velocity=velocity, lamps=lamps)
        b = full.render(robot, target, velocity=velocity, lamps=lamps)
        assert np.array_equal(a, b), (i, robot, target, lamps)


def test_cached_frames_follow_a_bumped_camera_and_the_world():
    world = World(load_world(), SimClock())
    clean = CameraConfig(noise_sigma=0.0, width_px=640, height_px=360)
    cached = SyntheticCamera(world, clean)
    full = SyntheticCamera(world, replace(clean, cached=False))
    pose = Pose(400, 300, 0.5)
    assert np.array_equal(cached.render(pose, None), full.render(pose, None))
    for cam in (cached, full):
        cam.bump(dx_mm=10.0, dyaw_deg=1.0)
    assert np.array_equal(cached.render(pose, None), full.render(pose, None))
    world.set_pose(Pose(600, 200, -1.0))
    assert np.array_equal(cached.read().image, full.read().image)


def test_frames_are_fresh_arrays_not_the_cache():
    cam = SyntheticCamera(None, CameraConfig(noise_sigma=0.0, width_px=640, height_px=360))
    first = cam.render(Pose(400, 300, 0.5), None)
    kept = first.copy()
    first[:] = 0  # a consumer scribbling on its frame (drawing detections, say)
    second = cam.render(Pose(400, 300, 0.5), None)
    assert np.array_equal(second, kept)
