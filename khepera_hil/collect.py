"""Learning by doing: random wheel speeds, the camera measures what they do.

Each example picks a wheel-speed pair uniformly from the allowed integers, applies it for
``dt``, stops, and measures from two camera observations of the robot at rest the heading
change ``theta`` and the chord ``delta`` travelled by the axle mid-point. "At rest" means a frame
exposed after the wheels report standing still (``E`` reads 0) and a short settle: a camera's
latency and the motors' lag then cannot leak one speed pair into the next example. Each fix is
the median of a few such frames, since a real camera's noise (sensor, JPEG) differs frame to
frame. ``dt_s`` is the time from the speed command to the stop command, as the clock measured
it. Near a wall the robot turns toward the arena's centre and drives back, and in front of an
obstacle (proximity) it reverses; those moves are not examples. Each row is appended and
flushed as soon as it is measured, so an interrupted run loses nothing and ``resume`` continues
it.
"""

from __future__ import annotations

import contextlib
import logging
import re
from collections.abc import Callable
from dataclasses import dataclass, replace
from typing import ClassVar

import numpy as np

from khepera_hil.clock import realtime_priority
from khepera_hil.config import MAX_REST_FRAMES, REST_FRAMES
from khepera_hil.control import displacement, stop_safely
from khepera_hil.dataset import DatasetWriter, Example
from khepera_hil.robot import Observation, Point, Pose, Robot, WheelSpeeds, wrap_angle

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
    settle_s: float = 0.05
    """After the wheels report standing still, frames exposed this much later show it at rest."""
    rest_timeout_s: float = 2.0
    """Longest wait for the wheels to report standing still after a stop."""
    MAX_REST_FRAMES: ClassVar[int] = MAX_REST_FRAMES
    rest_frames: int = REST_FRAMES
    """Frames of the robot at rest whose median is each fix (about 0.1 s at 30 fps): a lab
    camera's heading noise differs frame to frame, and the median of three drops a misread
    frame and halves the rest."""

    def __post_init__(self) -> None:
        if self.n < 0 or self.dt_s <= 0 or self.margin_mm < 0:
            raise ValueError("n must be >= 0, dt positive and the wall margin >= 0")
        if not 1 <= self.rest_frames <= self.MAX_REST_FRAMES:
            raise ValueError(
                f"rest frames must be 1..{self.MAX_REST_FRAMES}; got {self.rest_frames}"
            )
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
    nudges: int = 0
    """Short moves (not examples) off a spot where the camera could not see the robot."""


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
    lost = 0
    before: Observation | None = None
    eye = _Eye(robot, c, stats)
    try:
        while done + stats.recorded < c.n:
            robot.mark_step(done + stats.recorded)
            if before is None:
                before = eye.at_rest()
                if not before.ok:
                    lost = _lost(robot, c, stats, lost, before)
                    before = None
                    continue
            assert before.robot is not None  # an ok sighting has the robot
            if _near_wall(before.robot, c):
                _recover(robot, c, stats, eye)
                before = None
                continue
            if c.obstacle_proximity and _blocked(robot, c.obstacle_proximity):
                _back_off(robot, c, stats)
                before = None
                continue
            left, right = (int(v) for v in rng.integers(c.speeds[0], c.speeds[1] + 1, 2))
            sent, ran_s = _run_for(robot, left, right, c.dt_s)
            after = eye.at_rest()
            if not after.ok:
                lost = _lost(robot, c, stats, lost, after)
                before = None
                continue
            lost = 0
            writer.write(_example(sent, ran_s, before, after))
            stats.recorded += 1
            if progress is not None:
                progress(done + stats.recorded, c.n, stats)
            before = after
    finally:
        stop_safely(robot)
    return stats


def _example(sent: WheelSpeeds, dt_s: float, before: Observation, after: Observation) -> Example:
    b, a = before.robot, after.robot
    assert b is not None and a is not None  # examples are made of sightings only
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


NUDGE_EVERY = 2
"""Frames in a row without the robot at rest before it is moved a little: a marker at rest
where the camera cannot read it stays unreadable however often one looks."""


def _lost(robot: Robot, c: CollectConfig, stats: CollectStats, lost: int, obs: Observation) -> int:
    """Count a frame without the robot; nudge it now and then; give up after ``max_lost``."""
    stats.discarded += 1
    lost += 1
    if lost > c.max_lost:
        raise CollectError(f"robot not seen in {lost} frames in a row: {obs.detail}")
    if lost % NUDGE_EVERY == 0:
        stats.nudges += 1
        robot.set_speeds(2, 3)
        robot.clock.sleep(0.3)
        robot.stop()
    return lost


def _run_for(robot: Robot, left: int, right: int, dt_s: float) -> tuple[WheelSpeeds, float]:
    """Run the wheels at (left, right) for ``dt_s`` and stop; what was sent and the duration
    measured from the speed command to the stop command (each takes its wire time). On the wall
    clock the move runs at real-time priority where the system allows it, so a loaded machine
    does not wake the stop late."""
    clock = robot.clock
    with realtime_priority() if not clock.simulated else contextlib.nullcontext():
        t0 = clock.now()
        sent = robot.set_speeds(left, right)
        clock.sleep_until(t0 + dt_s)
        t1 = clock.now()
        robot.stop()
    return sent, t1 - t0


class _Eye:
    """Camera fixes of the robot at rest: after a stop, a frame exposed once it stands still.

    It learns how old frames are when they arrive (the camera's latency) and waits that long
    before looking, rather than reading frame after frame that still shows the robot moving."""

    MAX_STALE = 30  # frames exposed before the rest, read while waiting for a fresh one
    POLL_S = 0.01

    def __init__(self, robot: Robot, config: CollectConfig, stats: CollectStats) -> None:
        self.robot, self.c, self.stats = robot, config, stats
        self.age_s = 0.0

    def at_rest(self) -> Observation:
        """The robot stopped, and the next ``rest_frames`` frames exposed after it
        stood still, as their median (not OK if the robot is missing from all of them)."""
        clock = self.robot.clock
        rest = self._wait_for_rest() + self.c.settle_s
        clock.sleep(max(0.0, rest + self.age_s - clock.now()))
        frames = [self._exposed_after(rest)]
        while len(frames) < self.c.rest_frames:
            frames.append(self._exposed_after(frames[-1].t_s, strictly=True))
        return median_fix(frames)

    def _exposed_after(self, t_s: float, *, strictly: bool = False) -> Observation:
        """The next frame exposed at or after ``t_s`` (after it, if ``strictly``)."""
        clock = self.robot.clock
        for _ in range(self.MAX_STALE):
            obs = self.robot.observe()
            self.age_s = max(0.0, clock.now() - obs.t_s)
            if obs.t_s > t_s or (obs.t_s == t_s and not strictly):
                return obs
            if obs.t_s == t_s:  # a camera that exposes on demand: let its next frame be later
                clock.sleep(self.POLL_S)
        raise CollectError(f"no frame exposed after the robot stopped in {self.MAX_STALE}")

    def moving(self) -> Observation:
        """A fix while the robot may be moving (recovery moves, which are not examples)."""
        for _ in range(self.c.max_lost + 1):
            obs = self.robot.observe()
            if obs.ok:
                return obs
            self.stats.discarded += 1
            self.robot.clock.sleep(0.05)
        raise CollectError(f"robot not seen in {self.c.max_lost + 1} frames in a row: {obs.detail}")

    def _wait_for_rest(self) -> float:
        """Stop, then poll the wheel speeds until both read 0; the time they did."""
        robot, clock = self.robot, self.robot.clock
        robot.stop()
        deadline = clock.now() + self.c.rest_timeout_s
        while robot.read_speeds() != WheelSpeeds(0, 0):
            if clock.now() > deadline:
                raise CollectError(
                    f"the wheels still turn {self.c.rest_timeout_s:g} s after the stop command"
                )
            clock.sleep(0.01)
        return clock.now()


def median_fix(frames: list[Observation]) -> Observation:
    """One fix from frames of a robot at rest: the median position and heading of those that
    saw it (one frame misread through a JPEG block does not move it), at their median exposure
    time; the last frame if none did."""
    seen = [o for o in frames if o.ok]
    if len(seen) <= 1:
        return seen[0] if seen else frames[-1]
    poses = np.array([(o.robot.x_mm, o.robot.y_mm, o.robot.theta_rad) for o in seen])  # type: ignore[union-attr]
    first = poses[0, 2]
    turn = np.median(np.angle(np.exp(1j * (poses[:, 2] - first))))  # headings about the first
    x, y = np.median(poses[:, :2], axis=0)
    pose = Pose(float(x), float(y), wrap_angle(float(first + turn)))
    return replace(seen[-1], t_s=float(np.median([o.t_s for o in seen])), robot=pose)


def _wall_distance_mm(pose: Pose, arena_mm: tuple[float, float]) -> float:
    """Distance from the pose to the nearest arena wall."""
    w, h = arena_mm
    return min(pose.x_mm, pose.y_mm, w - pose.x_mm, h - pose.y_mm)


def _near_wall(pose: Pose, c: CollectConfig) -> bool:
    return _wall_distance_mm(pose, c.arena_mm) < c.margin_mm


AHEAD_SENSORS = (1, 2, 3, 4)
"""Proximity sensors at +-45 and +-10 degrees: what the robot would drive into."""


def _blocked(robot: Robot, threshold: int) -> bool:
    """Whether a sensor ahead reads ``threshold`` or more: one ``N`` on the line, not one each."""
    proximity = robot.read_proximity()
    return max(proximity[i] for i in AHEAD_SENSORS) >= threshold


def _back_off(robot: Robot, c: CollectConfig, stats: CollectStats) -> None:
    """Something is right in front (an obstacle, a wall the camera misjudged): reverse a bit."""
    stats.recoveries += 1
    robot.set_speeds(-3, -3)
    robot.clock.sleep(c.recovery_dt_s)
    robot.set_speeds(0, 0)
    stats.recovery_steps += 1


def _recover(robot: Robot, c: CollectConfig, stats: CollectStats, eye: _Eye) -> None:
    """Turn toward the centre and drive until well clear of the walls; not examples."""
    stats.recoveries += 1
    w, h = c.arena_mm
    centre = Point(w / 2, h / 2)
    clear = c.margin_mm + 0.25 * (min(w, h) / 2 - c.margin_mm)
    obs = eye.moving()
    for _ in range(c.recovery_steps):
        pose = obs.robot
        assert pose is not None  # the eye returns sightings only
        phi, rho = pose.bearing_to(centre)
        if _wall_distance_mm(pose, c.arena_mm) >= clear or rho < 30.0:
            robot.set_speeds(0, 0)
            return
        if abs(phi) > 0.3:
            spin = 3 if phi > 0 else -3
            robot.set_speeds(-spin, spin)
        else:
            robot.set_speeds(max(c.speeds[1], 3), max(c.speeds[1], 3))
        robot.clock.sleep(c.recovery_dt_s)
        stats.recovery_steps += 1
        obs = eye.moving()
    robot.set_speeds(0, 0)
    raise CollectError(f"could not bring the robot back from the wall in {c.recovery_steps} moves")
