"""The Rig: camera and serial wired into one Robot, on the built-in emulator."""

from __future__ import annotations

import pytest

from khepera_hil.connect import emulated_rig
from khepera_hil.robot import FrameDropped, FrameSource, Pose, TrackingStatus
from sim.camera import CameraConfig

SMALL = CameraConfig(width_px=640, height_px=480)


@pytest.fixture
def rig():
    with emulated_rig(seed=1, camera_config=SMALL) as r:
        yield r


def test_observation_matches_ground_truth(rig):
    rig.world.set_pose(Pose(250.0, 450.0, 0.5))
    obs = rig.observe()
    assert obs.ok
    assert obs.robot.point.distance_to(rig.world.pose().point) < 3.0
    assert abs(obs.robot.theta_rad - 0.5) < 0.03


def test_speeds_are_clipped_and_move_the_robot(rig):
    sent = rig.set_speeds(300, -4.6)
    assert (sent.left, sent.right) == (127, -5)
    rig.set_speeds(5, 5)
    before = rig.world.pose()
    rig.clock.sleep(1.0)
    after = rig.world.pose()
    assert after.point.distance_to(before.point) == pytest.approx(40.0, rel=0.05)
    assert rig.read_speeds().left == 5


def test_sensors_and_counters_come_over_the_wire(rig):
    assert len(rig.read_proximity()) == 8
    assert all(0 <= v <= 1023 for v in rig.read_ambient())
    rig.set_speeds(10, 10)
    rig.clock.sleep(0.5)
    left, right = rig.read_counters()
    assert left == pytest.approx(500, abs=2) and right == pytest.approx(500, abs=2)


def test_close_stops_the_motors_even_if_the_block_raises():
    with pytest.raises(RuntimeError), emulated_rig(camera_config=SMALL) as r:
        r.set_speeds(20, 20)
        world = r.world
        raise RuntimeError("controller bug")
    assert world.measured_speed() == (0, 0)


class _DeadCamera(FrameSource):
    def read(self):
        raise FrameDropped("cable pulled")

    def close(self) -> None:
        self.closed = True


def test_dropped_frame_is_an_observation_not_a_crash(rig):
    rig.camera = _DeadCamera()
    obs = rig.observe()
    assert obs.status is TrackingStatus.NO_FRAME and "cable pulled" in obs.detail
    assert obs.robot is None


def test_trials_on_one_robot_carry_the_step_timeline_on_and_placements_are_no_path(tmp_path):
    from khepera_hil.inspect_rrd import read_recording, summarize
    from khepera_hil.recording import Recorder

    path = tmp_path / "trials.rrd"
    rig = emulated_rig(camera_config=SMALL, recorder=Recorder.open("trials", path=path))
    with rig:
        for start in (Pose(200.0, 450.0, 0.0), Pose(600.0, 200.0, 0.0)):
            rig.world.set_pose(start)
            for step in range(3):
                rig.mark_step(step)
                rig.set_speeds(5, 5)
                rig.clock.sleep(1.0)
            rig.mark_step(3)
            rig.stop()
    summary = summarize(read_recording(path))
    assert (summary.first_step, summary.last_step) == (0, 7)
    assert summary.path_length_mm == pytest.approx(2 * 3 * 40.0, rel=0.05)
