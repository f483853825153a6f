"""Long exact steps along a straight wall: as exact as 1 mm pushed-out steps, far fewer, and
never through anything."""

from __future__ import annotations

import math

import pytest

from khepera_hil.clock import SimClock
from khepera_hil.robot import Pose
from sim.world import World
from sim.world_config import WorldConfig, load_world
from sim.world_geometry import Box, Circle, Obstacle, Segment

R = 27.5
LONG = WorldConfig(arena_w_mm=10000.0, arena_h_mm=750.0, start=Pose(100.0, 375.0, 0.0))


class OneMillimetreWorld(World):
    """The stepping this replaced: 1 mm pushed-out steps along every wall."""

    def _slide(self, dl: float, dr: float, dt: float, left_s: float) -> float:
        return 0.0


def counted(world: World, monkeypatch: pytest.MonkeyPatch) -> list[int]:
    """Counts every step taken near a wall: long ones and 1 mm ones."""
    calls = [0]
    for name in ("_slide", "_contact_step"):
        method = getattr(world, name)

        def wrapper(*args: float, _m=method) -> float:
            calls[0] += 1
            return _m(*args)

        monkeypatch.setattr(world, name, wrapper)
    return calls


def run(kind: type[World], config: WorldConfig, start: Pose, speeds: tuple[int, int], s: float):
    world = kind(config, SimClock())
    world.set_pose(start)
    world.set_speed(*speeds)
    world.clock.sleep(s)
    return world


def test_sliding_along_a_long_wall_costs_a_few_steps_not_one_per_mm(monkeypatch):
    world = World(LONG, SimClock())
    world.set_pose(Pose(100.0, R, math.radians(-20)))  # touching the bottom wall, 20° into it
    steps = counted(world, monkeypatch)
    world.set_speed(20, 20)  # 160 mm/s, 150 mm/s of it along the wall
    world.clock.sleep(40.0)
    p = world.pose()
    assert p.x_mm == pytest.approx(100.0 + 160.0 * math.cos(math.radians(20)) * 40.0, abs=1e-6)
    assert p.y_mm == pytest.approx(R, abs=1e-9) and p.theta_rad == pytest.approx(-0.349066, 1e-5)
    assert world.in_contact and world.collisions == 1
    assert world.velocity()[0] == pytest.approx(160.0 * math.cos(math.radians(20)) ** 2)
    assert steps[0] < 20  # against 6014 one-millimetre steps (the far wall bounds each step)


CURVED_MM = 0.05
"""1 mm steps round a corner or post are themselves approximate; they agree this well."""

SCENES = {
    "bottom wall": (LONG, Pose(100.0, R, math.radians(-20)), (20, 20), 40.0, 1e-6),
    "box face, then round its corner": (
        LONG.with_changes(obstacles=(Box(200.0, 300.0, 2900.0, 400.0),)),
        Pose(300.0, 300.0 - R, math.radians(10)),
        (20, 20),
        20.0,
        CURVED_MM,
    ),
    "segment, then round its end": (
        LONG.with_changes(obstacles=(Segment(200.0, 400.0, 1500.0, 400.0),)),
        Pose(300.0, 400.0 + R, math.radians(-5)),
        (-15, -15),  # backwards: the travel points into the wall, the heading away
        12.0,
        CURVED_MM,
    ),
    "round a post standing on the wall": (
        LONG.with_changes(obstacles=(Circle(600.0, 5.0, 5.0),)),
        Pose(100.0, R, math.radians(-30)),
        (20, 20),
        10.0,
        CURVED_MM,
    ),
    "circling the default arena for a minute": (
        load_world(),
        Pose(500.0, 375.0, 0.0),
        (80, 70),
        60.0,
        CURVED_MM,
    ),
}


@pytest.mark.parametrize("scene", SCENES.values(), ids=SCENES.keys())
def test_long_steps_end_where_one_millimetre_steps_do(scene):
    config, start, speeds, seconds, within_mm = scene
    old = run(OneMillimetreWorld, config, start, speeds, seconds).pose()
    new_world = run(World, config, start, speeds, seconds)
    new = new_world.pose()
    assert new.point.distance_to(old.point) <= within_mm
    assert new.theta_rad == pytest.approx(old.theta_rad, abs=1e-6)
    assert new_world.clearance_mm(new.point) >= -1e-6


BLOCKS: dict[str, Obstacle] = {
    "thin wall across the arena": Segment(600.0, 0.0, 600.0, 750.0),
    "box across the arena": Box(600.0, 0.0, 610.0, 750.0),
    "post on the wall (the body goes round it)": Circle(600.0, 5.0, 5.0),
}


def lowest_clearance(world: World, monkeypatch: pytest.MonkeyPatch) -> list[float]:
    """The least clearance the body had after any step near a wall, long or 1 mm."""
    low = [math.inf]
    for name in ("_slide", "_contact_step"):
        method = getattr(world, name)

        def wrapper(*args: float, _m=method) -> float:
            out = _m(*args)
            low[0] = min(low[0], world.clearance_mm(world._pose.point))
            return out

        monkeypatch.setattr(world, name, wrapper)
    return low


@pytest.mark.parametrize("block", BLOCKS.values(), ids=BLOCKS.keys())
@pytest.mark.parametrize("seconds", [0.5, 100.0])
def test_a_long_slide_never_passes_through_an_obstacle(block, seconds, monkeypatch):
    """Whatever the length of one integration interval, the body never overlaps what stands
    on the wall it slides along at 1 m/s, and cannot get past a wall across the arena."""
    world = World(LONG.with_changes(obstacles=(block,)), SimClock())
    world.set_pose(Pose(100.0, R, math.radians(-30)))
    low = lowest_clearance(world, monkeypatch)
    world.set_speed(127, 127)  # 1 m/s
    for _ in range(int(20 / seconds) or 1):
        world.clock.sleep(seconds)
        world.pose()
    assert low[0] >= -1e-6
    p = world.pose()
    if isinstance(block, Circle):
        assert p.x_mm > 700.0  # round it and on along the wall
    else:
        assert 600.0 - R - 1e-6 <= p.x_mm < 600.0  # stopped at it
