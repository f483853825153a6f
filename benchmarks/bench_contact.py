"""World contact cost: a robot held against a wall, with and without turning it in place.

Side by side in one process, on the shipped default world, for ``SECONDS`` of simulated time:
the robot pushes straight into the right wall (held the whole time), and wedged in a corner
while turning slowly (held while it turns, then sliding along the walls it meets, which still
costs one step per millimetre slid). The baseline is the same world stepping 1 mm of wheel
travel per contact step (what it did before a held body was turned in place); the ratio is
baseline time over new time, and the final poses must agree. Target: at least 20x on the
straight push; the corner scene is printed for information. Exits non-zero when missed.
"""

from __future__ import annotations

import math
import sys
import time

from khepera_hil.clock import SimClock
from khepera_hil.robot import Pose
from sim.world import World
from sim.world_config import load_world

SECONDS = 200.0
TARGET = 20.0


class OneMillimetreWorld(World):
    """The baseline: a held body keeps pushing 1 mm at a time."""

    def _turn_in_place(self, dl: float, dr: float, dt: float, left_s: float) -> float:
        return 0.0


SCENES = {
    "straight into the wall at 60": (Pose(900.0, 150.0, 0.0), (60, 60), TARGET),
    "wedged in a corner, turning, then sliding": (
        Pose(972.5, 722.5, math.radians(45)),
        (60, 59),
        1.0,
    ),
}


def run(kind: type[World], start: Pose, speeds: tuple[int, int]) -> tuple[float, Pose]:
    clock = SimClock()
    world = kind(load_world(), clock)
    world.set_pose(start)
    world.set_speed(*speeds)
    t0 = time.perf_counter()
    clock.sleep(SECONDS)
    pose = world.pose()
    return time.perf_counter() - t0, pose


def main() -> int:
    ok = True
    for name, (start, speeds, target) in SCENES.items():
        base_s, base_pose = run(OneMillimetreWorld, start, speeds)
        new_s, new_pose = run(World, start, speeds)
        ratio = base_s / max(new_s, 1e-9)
        agree = base_pose.point.distance_to(new_pose.point) < 0.01
        agree &= abs(base_pose.theta_rad - new_pose.theta_rad) < 1e-3
        print(
            f"{name}: 1 mm steps {base_s:.3f} s, turned in place {new_s * 1000:.2f} ms "
            f"for {SECONDS:g} s simulated: {ratio:.0f}x, poses {'agree' if agree else 'DIFFER'}"
        )
        ok &= ratio >= target and agree
    return 0 if ok else 1


if __name__ == "__main__":
    sys.exit(main())
