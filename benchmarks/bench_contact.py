"""World contact cost: a robot held against or sliding along walls, against 1 mm steps.

Side by side in one process, on the shipped default world: the robot pushes straight into the
right wall (held the whole time); wedged in a corner while turning slowly (held while it
turns, then sliding along the walls it meets); sliding 20 degrees into the bottom wall along
most of its length; circling the arena, meeting walls, posts and box corners. The baseline is
the same world stepping 1 mm of wheel travel per contact step everywhere (what it did before a
held body was turned in place and a body beside one straight wall took long exact steps); the
ratio is baseline time over new time (each the best of 3), and the final poses must agree
(within 0.05 mm where 1 mm steps round a corner or post, which are approximate themselves).
Targets: at least 20x on the straight push and the slide; the others are printed for
information. Exits non-zero when a target is missed.
"""

from __future__ import annotations

import math
import sys
import time

from khepera_hil.clock import SimClock
from khepera_hil.robot import Pose
from sim.world import World
from sim.world_config import load_world

TARGET = 20.0
CURVED_MM = 0.05


class OneMillimetreWorld(World):
    """The baseline: 1 mm pushed-out steps at every wall, held or sliding."""

    def _turn_in_place(self, dl: float, dr: float, dt: float, left_s: float) -> float:
        return 0.0

    def _slide(self, dl: float, dr: float, dt: float, left_s: float) -> float:
        return 0.0


SCENES = {  # start, speeds, simulated seconds, target ratio, poses agree within (mm)
    "straight into the wall at 60": (Pose(900.0, 150.0, 0.0), (60, 60), 200.0, TARGET, 1e-6),
    "wedged in a corner, turning, then sliding": (
        Pose(972.5, 722.5, math.radians(45)),
        (60, 59),
        200.0,
        1.0,
        CURVED_MM,
    ),
    "sliding along the bottom wall, 20 deg into it": (
        Pose(60.0, 27.5, math.radians(-20)),
        (20, 20),
        5.5,
        TARGET,
        1e-6,
    ),
    "circling the arena at (80, 70)": (Pose(500.0, 375.0, 0.0), (80, 70), 200.0, 1.0, CURVED_MM),
}


REPEATS = 3


def run(kind: type[World], start: Pose, speeds: tuple[int, int], s: float) -> tuple[float, Pose]:
    """The best of ``REPEATS`` timings (the machine may be shared) and the final pose."""
    best = math.inf
    for _ in range(REPEATS):
        clock = SimClock()
        world = kind(load_world(), clock)
        world.set_pose(start)
        world.set_speed(*speeds)
        t0 = time.perf_counter()
        clock.sleep(s)
        pose = world.pose()
        best = min(best, time.perf_counter() - t0)
    return best, pose


def main() -> int:
    ok = True
    for name, (start, speeds, seconds, target, within_mm) in SCENES.items():
        base_s, base_pose = run(OneMillimetreWorld, start, speeds, seconds)
        new_s, new_pose = run(World, start, speeds, seconds)
        ratio = base_s / max(new_s, 1e-9)
        apart_mm = base_pose.point.distance_to(new_pose.point)
        agree = apart_mm <= within_mm and abs(base_pose.theta_rad - new_pose.theta_rad) < 1e-3
        print(
            f"{name}: 1 mm steps {base_s * 1000:.1f} ms, now {new_s * 1000:.2f} ms "
            f"for {seconds:g} s simulated: {ratio:.0f}x, poses "
            f"{'agree' if agree else 'DIFFER'} ({apart_mm:.2g} mm apart)"
        )
        ok &= ratio >= target and agree
    return 0 if ok else 1


if __name__ == "__main__":
    sys.exit(main())
