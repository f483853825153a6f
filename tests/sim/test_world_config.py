"""World configs and world files: defaults, validated copies, TOML round trip, clear errors."""

from __future__ import annotations

import math
from pathlib import Path

import numpy as np
import pytest

from khepera_hil.robot import Point, Pose
from sim.world_config import DEFAULT_WORLD, Lamp, RobotParams, load_world
from sim.world_geometry import Segment


def test_default_world_loads_and_its_obstacles_shade_the_starts():
    cfg = load_world()
    assert cfg == load_world(DEFAULT_WORLD)
    assert (cfg.arena_w_mm, cfg.arena_h_mm) == (1000, 750)
    assert len(cfg.lamps) == 1 and len(cfg.obstacles) >= 3
    scene = cfg.scene()
    lamp = cfg.lamps[0]
    starts = [(500, 375), (150, 150), (150, 600), (850, 150)]
    shaded = scene.blocked(np.array(starts, float), np.array([[lamp.x_mm, lamp.y_mm]] * 4))
    assert shaded.all()


def test_world_config_variants_are_validated_copies():
    cfg = load_world()
    halved = cfg.with_robot(wheel_factor=(0.5, 1.0))
    assert halved.robot.wheel_factor == (0.5, 1.0) and cfg.robot.wheel_factor == (1.0, 1.0)
    assert halved.obstacles == cfg.obstacles
    with pytest.raises(ValueError, match="start"):
        cfg.with_changes(start=Pose(680, 490, 0))
    with pytest.raises(ValueError, match="axle_mm"):
        RobotParams(axle_mm=0)


def test_a_full_world_file_round_trips(tmp_path: Path):
    f = tmp_path / "w.toml"
    f.write_text(
        """
seed = 4
[arena]
width_mm = 800
height_mm = 600
[robot]
wheel_factor = [0.5, 1.0]
speed_noise = 0.02
[start]
x_mm = 100
y_mm = 120
theta_deg = 90
[target]
x_mm = 700
y_mm = 500
[[obstacles]]
type = "segment"
x0_mm = 400
y0_mm = 0
x1_mm = 400
y1_mm = 300
[[lamps]]
x_mm = 700
y_mm = 100
power_w = 40
speed_mm_s = 50
path = [[700, 500]]
[sensors]
ambient_background = 0.0
"""
    )
    cfg = load_world(f)
    assert cfg.seed == 4 and cfg.arena_w_mm == 800
    assert cfg.robot == RobotParams(wheel_factor=(0.5, 1.0), speed_noise=0.02)
    assert cfg.start == Pose(100, 120, math.pi / 2)
    assert cfg.target == Point(700, 500)
    assert cfg.obstacles == (Segment(400, 0, 400, 300),)
    assert cfg.lamps == (Lamp(700, 100, 40, (Point(700, 500),), 50),)
    assert cfg.sensors.ambient_background == 0.0


def test_a_lamp_outside_the_arena_within_one_arena_size_is_allowed(tmp_path: Path):
    f = tmp_path / "window.toml"
    f.write_text("[[lamps]]\nx_mm = -900\ny_mm = 1400\n")  # a lamp by a window, off the floor
    assert load_world(f).lamps == (Lamp(-900, 1400),)


@pytest.mark.parametrize(
    ("text", "words"),
    [
        ("[arena]\nwidht_mm = 3", ["widht_mm"]),
        ("[robot]\naxle_mm = 'wide'", ["axle_mm", "'wide'"]),
        ("[robot]\nwheel_factor = [1.0]", ["wheel_factor"]),
        ("[[obstacles]]\ntype = 'star'\n", ["#1", "star"]),
        ("[[obstacles]]\ntype = 'circle'\nx_mm = 1\ny_mm = 2\n", ["#1", "r_mm"]),
        (
            "[[obstacles]]\ntype = 'box'\nx0_mm = 5\ny0_mm = 0\nx1_mm = 1\ny1_mm = 1",
            ["x0_mm < x1_mm"],
        ),
        ("[[lamps]]\nx_mm = 1\ny_mm = 1\npath = [[1]]", ["path"]),
        ("[[lamps]]\nx_mm = 1\ny_mm = 1\npower_w = -2", ["power_w", "-2"]),
        ("[start]\nx_mm = 5\ny_mm = 100", ["start"]),
        ("[target]\nx_mm = 5000\ny_mm = 100", ["target", "outside"]),
        ("seed = -1", ["seed"]),
        ("colour = 'red'", ["colour"]),
        ("[sensors]\nrefresh_s = 0", ["refresh_s"]),
        ("arena = 3", ["arena", "table"]),
        ("[arena\n", ["TOML"]),
        ("[robot]\nspeed_noise = 1e9", ["speed_noise", "at most 1"]),
        ("[robot]\nwheel_factor = [1.0, 100.0]", ["wheel_factor", "at most 2"]),
        ("[robot]\npulse_mm = 50", ["pulse_mm", "at most 1"]),
        ("[arena]\nwidth_mm = 1e9", ["arena_w_mm", "at most 10000"]),
        (
            "[[obstacles]]\ntype = 'circle'\nx_mm = 990\ny_mm = 100\nr_mm = 20",
            ["obstacle #1", "outside the arena 0..1000 x 0..750 mm"],
        ),
        (
            "[[obstacles]]\ntype = 'segment'\nx0_mm = 100\ny0_mm = -50\nx1_mm = 100\ny1_mm = 50",
            ["obstacle #1", "outside the arena"],
        ),
        (
            "[[lamps]]\nx_mm = 500\ny_mm = 300\n[[lamps]]\nx_mm = 2500\ny_mm = 300",
            ["lamp #2 x_mm = 2500", "more than one arena size", "allowed -1000..2000 mm"],
        ),
        (
            "[[lamps]]\nx_mm = 500\ny_mm = -800",
            ["lamp #1 y_mm = -800", "allowed -750..1500 mm"],
        ),
        (
            "[[lamps]]\nx_mm = 500\ny_mm = 300\nspeed_mm_s = 10\npath = [[500, 400], [1e6, 0]]",
            ["lamp #1 path[1] x = 1e+06", "allowed -1000..2000 mm"],
        ),
    ],
)
def test_bad_world_files_say_what_is_wrong(tmp_path: Path, text: str, words: list[str]):
    f = tmp_path / "bad.toml"
    f.write_text(text)
    with pytest.raises(ValueError) as info:
        load_world(f)
    message = str(info.value)
    assert str(f) in message
    for w in words:
        assert w in message


def test_a_missing_world_file_is_a_value_error(tmp_path: Path):
    with pytest.raises(ValueError, match="cannot read world file"):
        load_world(tmp_path / "nope.toml")


def test_the_open_world_is_the_default_without_obstacles():
    from sim.world_config import SHIPPED_WORLDS, world_path

    default, open_world = load_world(), load_world("open")
    assert "open" in SHIPPED_WORLDS and world_path("open").name == "open.toml"
    assert open_world.obstacles == () and default.obstacles
    assert (open_world.arena_w_mm, open_world.arena_h_mm) == (
        default.arena_w_mm,
        default.arena_h_mm,
    )
    assert open_world.lamps == default.lamps and open_world.start == default.start
    assert open_world.robot == default.robot and open_world.sensors == default.sensors
    assert load_world("default") == load_world()
