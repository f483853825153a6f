"""A lab camera: frames on a fixed grid, delivered late, stamped with their exposure time."""

from __future__ import annotations

from dataclasses import replace

import pytest

from khepera_hil.connect import emulated_rig
from khepera_hil.robot import Pose
from sim.camera import CameraConfig
from sim.realism import PRESETS
from sim.world_config import load_world

LAB = replace(PRESETS["lab"], estimated_intrinsics=False)
SMALL = CameraConfig(width_px=800, height_px=450)


@pytest.fixture
def rig():
    world = load_world().with_changes(obstacles=(), lamps=())
    with emulated_rig(world, camera_config=SMALL, realism=LAB) as r:
        r.world.set_pose(Pose(300, 375, 0))
        yield r


def test_a_frame_is_stamped_with_its_exposure_and_shows_the_robot_then(rig):
    rig.set_speeds(5, 5)  # 40 mm/s: 4 mm in 100 ms of latency
    for _ in range(4):
        rig.clock.sleep(0.5)
        now = rig.clock.now()
        obs = rig.observe()
        assert obs.ok
        assert obs.t_s == pytest.approx(obs.frame_index / 30)  # on the exposure grid
        age = now - obs.t_s
        assert LAB.latency_s - 0.012 <= age <= LAB.latency_s + 1 / 30 + 0.012
        then, _ = rig.world.pose_at(obs.t_s)
        assert obs.robot.point.distance_to(then.point) < 1.0
        assert obs.robot.point.distance_to(rig.world.pose().point) > 3.0


def test_a_reader_faster_than_the_camera_waits_for_the_next_frame(rig):
    first = rig.observe()
    t = rig.clock.now()
    second = rig.observe()
    assert second.frame_index > first.frame_index and second.t_s > first.t_s
    assert rig.clock.now() > t  # the read blocked, as a webcam's does


def test_frames_go_through_jpeg():
    world = load_world().with_changes(obstacles=(), lamps=())
    with emulated_rig(world, camera_config=SMALL, realism=LAB) as lab_rig:
        lab_rig.clock.sleep(0.2)
        lab = lab_rig.camera.read().image
    clean = replace(LAB, jpeg_quality=None)
    with emulated_rig(world, camera_config=SMALL, realism=clean) as raw_rig:
        raw_rig.clock.sleep(0.2)
        raw = raw_rig.camera.read().image
    assert lab.shape == raw.shape and (lab != raw).mean() > 0.3
