"""Learning by doing: random wheel speeds, the camera measures what they do.

Each example picks a wheel-speed pair uniformly from the allowed integers, applies it for
``dt``, and measures from two camera observations the heading change ``theta`` and the chord
``delta`` travelled by the axle mid-point. Near a wall the robot turns toward the arena's centre
and drives back, and in front of an obstacle (proximity) it reverses; those moves are not
examples. Each row is appended and flushed as soon as it
is measured, so an interrupted run loses nothing and ``resume`` continues it.
"""

from __future__ import annotations

import logging
import re
from collections.abc import Callable
from dataclasses import dataclass

import numpy as np

from khepera_hil.control import displacement, stop_safely
from khepera_hil.dataset import DatasetWriter, Example
from khepera_hil.robot import Observation, Point, Pose, Robot, WheelSpeeds

log = logging.getLogger(__name__)


def parse_speeds(spec: str) -> tuple[int, int]:
    """``0:5`` -> (0, 5): the inclusive integer range each wheel's speed is drawn from."""
    m = re.fullmatch(r"\s*(-?\d+)\s*:\s*(-?\d+)\s*", spec)
    if not m:
        raise ValueError(f"speeds must be LOW:HIGH integers, like 0:5; got {spec!r}")
    lo, hi = int(m.group(1)), int(m.group(2))
    if lo > hi or max(abs(lo), abs(hi)) > 127:
        raise ValueError(f"speeds {spec!r}: need LOW <= HIGH within -127..127")
    return lo, hi


@dataclass(frozen=True)
class CollectConfig:
    """What to collect and how to keep the robot in the arena."""

    n: int = 1000
    speeds: tuple[int, int] = (0, 5)
    dt_s: float = 1.0
    arena_mm: tuple[float, float] = (1000.0, 750.0)
    margin_mm: float = 100.0
    seed: int = 0
    max_lost: int = 20
    recovery_dt_s: float = 0.5
    recovery_steps: int = 80
    obstacle_proximity: int = 800

    def __post_init__(self) -> None:
        if self.n < 0 or self.dt_s <= 0 or self.margin_mm < 0:
            raise ValueError("n must be >= 0, dt positive and the wall margin >= 0")
        w, h = self.arena_mm
        if min(w, h) <= 2 * self.margin_mm:
            raise ValueError(
                f"arena {w:g}x{h:g} mm is too small for a {self.margin_mm:g} mm margin"
            )


@dataclass
class CollectStats:
    """What a collection did: examples written, discarded (robot not seen), recoveries."""

    recorded: int = 0
    discarded: int = 0
    recoveries: int = 0
    recovery_steps: int = 0


class CollectError(RuntimeError):
    """Collection cannot go on (robot lost for too long, stuck at a wall)."""


Progress = Callable[[int, int, CollectStats], None]


def collect(
    robot: Robot,
    writer: DatasetWriter,
    config: CollectConfig | None = None,
    *,
    progress: Progress | None = None,
) -> CollectStats:
    """Append examples to ``writer`` until it holds ``config.n``; the robot ends stopped.

    A resumed writer already counts its rows; the random speed sequence continues from there
    (seeded by the seed and that count) rather than repeating the first run's.
    """
    c = config or CollectConfig()
    done = writer.count
    stats = CollectStats()
    rng = np.random.default_rng([c.seed, done])
    mark_step = getattr(robot, "mark_step", None)
    lost = 0
    before: Observation | None = None
    try:
        while done + stats.recorded < c.n:
            if mark_step is not None:
                mark_step(done + stats.recorded)
            if before is None:
                before = _sighting(robot, c.max_lost, stats)
            if _near_wall(before.robot, c):
                before = _recover(robot, c, stats)
                continue
            if c.obstacle_proximity and _blocked(robot, c.obstacle_proximity):
                _back_off(robot, c, stats)
                before = None
                continue
            left, right = (int(v) for v in rng.integers(c.speeds[0], c.speeds[1] + 1, 2))
            sent = robot.set_speeds(left, right)
            robot.clock.sleep(c.dt_s)
            after = robot.observe()
            if not after.ok:
                stats.discarded += 1
                lost += 1
                if lost > c.max_lost:
                    raise CollectError(f"robot not seen in {lost} frames in a row: {after.detail}")
                before = None
                continue
            lost = 0
            writer.write(_example(sent, c.dt_s, before, after))
            stats.recorded += 1
            if progress is not None:
                progress(done + stats.recorded, c.n, stats)
            before = after
    finally:
        stop_safely(robot)
    return stats


def arena_of(robot: Robot) -> tuple[float, float]:
    """(width, height) mm of the floor the robot's camera maps: its marker layout's arena."""
    layout = getattr(getattr(robot, "tracker", None), "layout", None)
    if layout is not None:
        return layout.arena_w_mm, layout.arena_h_mm
    return CollectConfig().arena_mm


def _example(sent: WheelSpeeds, dt_s: float, before: Observation, after: Observation) -> Example:
    b, a = before.robot, after.robot
    theta, delta = displacement(b, a)
    return Example(
        wl=sent.left,
        wr=sent.right,
        theta_rad=theta,
        delta_mm=delta,
        dt_s=dt_s,
        t_start_s=before.t_s,
        t_end_s=after.t_s,
        x_start_mm=b.x_mm,
        y_start_mm=b.y_mm,
        theta_start_rad=b.theta_rad,
        x_end_mm=a.x_mm,
        y_end_mm=a.y_mm,
        theta_end_rad=a.theta_rad,
    )


def _sighting(robot: Robot, max_lost: int, stats: CollectStats) -> Observation:
    """Observe until the robot is seen (the robot is standing still or known to move)."""
    for _ in range(max_lost + 1):
        obs = robot.observe()
        if obs.ok:
            return obs
        stats.discarded += 1
        robot.clock.sleep(0.05)
    raise CollectError(f"robot not seen in {max_lost + 1} frames in a row: {obs.detail}")


def _wall_distance_mm(pose: Pose, arena_mm: tuple[float, float]) -> float:
    """Distance from the pose to the nearest arena wall."""
    w, h = arena_mm
    return min(pose.x_mm, pose.y_mm, w - pose.x_mm, h - pose.y_mm)


def _near_wall(pose: Pose, c: CollectConfig) -> bool:
    return _wall_distance_mm(pose, c.arena_mm) < c.margin_mm


AHEAD_SENSORS = (1, 2, 3, 4)
"""Proximity sensors at +-45 and +-10 degrees: what the robot would drive into."""


def _blocked(robot: Robot, threshold: int) -> bool:
    return max(robot.read_proximity()[i] for i in AHEAD_SENSORS) >= threshold


def _back_off(robot: Robot, c: CollectConfig, stats: CollectStats) -> None:
    """Something is right in front (an obstacle, a wall the camera misjudged): reverse a bit."""
    stats.recoveries += 1
    robot.set_speeds(-3, -3)
    robot.clock.sleep(c.recovery_dt_s)
    robot.set_speeds(0, 0)
    stats.recovery_steps += 1


def _recover(robot: Robot, c: CollectConfig, stats: CollectStats) -> Observation:
    """Turn toward the centre and drive until well clear of the walls; not examples."""
    stats.recoveries += 1
    w, h = c.arena_mm
    centre = Point(w / 2, h / 2)
    clear = c.margin_mm + 0.25 * (min(w, h) / 2 - c.margin_mm)
    obs = _sighting(robot, c.max_lost, stats)
    for _ in range(c.recovery_steps):
        phi, rho = obs.robot.bearing_to(centre)
        if _wall_distance_mm(obs.robot, c.arena_mm) >= clear or rho < 30.0:
            robot.set_speeds(0, 0)
            return obs
        if abs(phi) > 0.3:
            spin = 3 if phi > 0 else -3
            robot.set_speeds(-spin, spin)
        else:
            robot.set_speeds(max(c.speeds[1], 3), max(c.speeds[1], 3))
        robot.clock.sleep(c.recovery_dt_s)
        stats.recovery_steps += 1
        obs = _sighting(robot, c.max_lost, stats)
    robot.set_speeds(0, 0)
    raise CollectError(f"could not bring the robot back from the wall in {c.recovery_steps} moves")
