"""make_robot: one config-driven factory for the emulator and a real Khepera."""

from __future__ import annotations

import pytest

from khepera_hil import RobotConfig, make_robot
from khepera_hil.control import AnalyticSteering, GotoReason, goto
from khepera_hil.rig import EmulatedRig
from khepera_hil.robot import DEFAULT_ARENA_MM, LinkError, Pose


def test_the_emulator_from_a_config_drives_to_a_plain_xy_pair():
    config = RobotConfig(
        emulator=True, world="open", camera_px=(640, 480), transport="inprocess", seed=2
    )
    with make_robot(config) as robot:
        assert isinstance(robot, EmulatedRig)  # ground truth only through the emulated type
        assert robot.arena_mm == DEFAULT_ARENA_MM
        assert not robot.recorder.enabled
        robot.world.set_pose(Pose(300.0, 300.0, 0.0))
        result = goto(robot, AnalyticSteering(), (400.0, 300.0))
        assert result.reason is GotoReason.ARRIVED and result.target is not None
        assert robot.world.pose().point.distance_to(result.target) < 15.0


def test_a_config_names_its_arena_and_refuses_contradictions():
    config = RobotConfig(emulator=True, arena_mm=(800.0, 600.0), transport="inprocess")
    assert config.arena_mm == (800.0, 600.0)
    with pytest.raises(ValueError, match="not both"):
        RobotConfig(port="/dev/ttyUSB0", camera="0", emulator=True)
    with pytest.raises(ValueError, match="say which robot"):
        RobotConfig()
    assert RobotConfig(port="/dev/ttyUSB0").camera is None  # a robot without a camera
    with pytest.raises(ValueError, match="realism is for the emulator"):
        RobotConfig(port="/dev/ttyUSB0", camera="0", realism="lab")


def test_a_real_robot_on_a_missing_port_is_a_link_error():
    with pytest.raises(LinkError, match="does-not-exist"):
        make_robot(RobotConfig(port="/dev/does-not-exist", camera="0"))
