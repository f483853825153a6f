"""Going to a target: the loop of the paper's Figure 5, with camera, blind and sporadic fixes.

Each step the believed pose gives the target's bearing ``phi`` (from the heading to the line to
the target) and distance ``rho``; a steering model (the EKM run backward, or the analytic
inverse kinematics as a baseline) turns the wanted displacement (heading change, distance) into
wheel speeds, which are applied for ``dt``. A camera fix replaces the believed pose; between
fixes the steering model's forward mode predicts each step's displacement (dead reckoning).
With ``adapt`` the forward predictions are checked at every fix; when they stay wrong the robot
takes a fix every step and trains the map online on what it measures, until they agree again.

On the wall clock a fix is old when it arrives: the pose its frame shows is carried forward from
the frame's exposure time to the decision time with the speeds sent since (the steering model's
forward mode, each pair for as long as it ran), and a frame no newer than the last fix is never
taken as a new one.
"""

from __future__ import annotations

import logging
import math
import re
from collections.abc import Callable
from dataclasses import dataclass, field
from enum import StrEnum

import numpy as np

from khepera_hil.dead_reckoning import CommandLog
from khepera_hil.robot import (
    AXLE_MM,
    CameraError,
    LinkError,
    Point,
    Pose,
    Robot,
    RunLog,
    WheelSpeeds,
    wrap_angle,
)
from khepera_hil.steering import (
    THETA_FIRST,
    AnalyticSteering,
    Decision,
    EkmSteering,
    Steering,
    SteeringKind,
    check_steering_map,
    load_steering_map,
)

__all__ = [  # the steering models stay importable from here, where callers have found them
    "FRONT_SENSORS",
    "THETA_FIRST",
    "AnalyticSteering",
    "Decision",
    "EkmSteering",
    "GotoConfig",
    "GotoReason",
    "GotoResult",
    "Steering",
    "SteeringKind",
    "StepRecord",
    "check_steering_map",
    "displacement",
    "goto",
    "load_steering_map",
    "parse_mode",
    "stop_safely",
]

log = logging.getLogger(__name__)

FRONT_SENSORS = (0, 1, 2, 3, 4, 5)
"""Proximity sensors that face the way the robot drives (the back pair is ignored)."""


class GotoReason(StrEnum):
    """Why a go-to-target run ended."""

    ARRIVED = "arrived"
    OUT_OF_STEPS = "out_of_steps"
    LOST = "lost"
    WALL = "wall"
    LINK_ERROR = "link_error"
    CAMERA_ERROR = "camera_error"
    NO_TARGET = "no_target"


def displacement(before: Pose, after: Pose) -> tuple[float, float]:
    """(theta_rad, delta_mm) between two poses: heading change and signed chord of the mid-point."""
    theta = wrap_angle(after.theta_rad - before.theta_rad)
    dx, dy = after.x_mm - before.x_mm, after.y_mm - before.y_mm
    mid = before.theta_rad + theta / 2
    sign = -1.0 if dx * math.cos(mid) + dy * math.sin(mid) < 0 else 1.0
    return theta, sign * math.hypot(dx, dy)


def parse_mode(spec: str) -> int | None:
    """``camera`` -> 1, ``every:K`` -> K, ``blind`` -> None: how often a camera fix is taken."""
    if spec == "camera":
        return 1
    if spec == "blind":
        return None
    m = re.fullmatch(r"every:(\d+)", spec)
    if not m or int(m.group(1)) < 1:
        raise ValueError(f"mode must be camera, blind or every:K with K >= 1; got {spec!r}")
    return int(m.group(1))


@dataclass(frozen=True)
class GotoConfig:
    """How the go-to-target loop runs and when it stops."""

    mode: str = "camera"
    """camera (a fix every step), blind (one fix at the start) or every:K."""
    dt_s: float = 1.0
    arrival_mm: float = 10.0
    """Arrived when the believed distance is below this: about the map's smallest step."""
    max_steps: int = 150
    heading_rule: str = "phi"
    """phi (the paper: turn by the bearing) or 2phi (the arc that ends at the target)."""
    max_lost: int = 3
    """Fixes in a row without the robot before the safety stop."""
    wall_proximity: int = 1000
    """Front proximity reading that stops the robot (0 = off)."""
    adapt: bool = False
    adapt_error_mm: float = 5.0
    adapt_error_rad: float = 0.1
    """Per dead-reckoned step, a fix this far from the belief counts as a wrong prediction."""
    adapt_trigger: int = 3
    """Dead-reckoned steps of wrong predictions in a row that switch adaptation on."""
    adapt_ok_mm: float = 4.0
    adapt_ok_rad: float = 0.05
    adapt_settle: int = 3
    """Steps in a row predicted within the ok bounds that switch adaptation off again."""
    pivot_mm: float = AXLE_MM / 2
    """Half the axle: radius of the sharpest turn (one wheel stopped); 0 disables the guard."""
    pivot_patience: int = 3

    def __post_init__(self) -> None:
        parse_mode(self.mode)
        if self.heading_rule not in ("phi", "2phi"):
            raise ValueError(f"heading rule must be phi or 2phi, got {self.heading_rule!r}")
        if self.dt_s <= 0 or self.arrival_mm <= 0 or self.max_steps < 0 or self.max_lost < 0:
            raise ValueError("dt and arrival radius must be positive, step and loss budgets >= 0")

    @property
    def fix_every(self) -> int | None:
        return parse_mode(self.mode)


@dataclass(frozen=True)
class StepRecord:
    """One control step, as it is logged: what the robot believed, asked for and sent."""

    step: int
    t_s: float
    believed: Pose
    fix: Pose | None
    query: tuple[float, float]
    winner: int | None
    sent: WheelSpeeds
    predicted: tuple[float, float]
    adapting: bool
    goal: Point | None = None
    """The target driven to at this step (the marker's mean sighting with --target-marker)."""


@dataclass
class GotoResult:
    """How a go-to-target run ended, and what it took."""

    reason: GotoReason
    steps: int = 0
    fixes: int = 0
    lost: int = 0
    believed: Pose | None = None
    target: Point | None = None
    adapt_switches: int = 0
    learned: int = 0
    guard_steps: int = 0
    stale: int = 0
    """Frames no newer than the last fix, not used as fixes."""
    detail: str = ""
    records: list[StepRecord] = field(default_factory=list)

    @property
    def arrived(self) -> bool:
        return self.reason is GotoReason.ARRIVED


class _Adapter:
    """Watches forward predictions at each fix and trains the map while they are wrong."""

    def __init__(self, config: GotoConfig, steering: Steering) -> None:
        self.config, self.steering = config, steering
        self.active = False
        self.bad = self.good = self.switches = self.learned = 0

    def on_fix(
        self,
        fix: Pose,
        believed: Pose,
        last_fix: Pose,
        steps: int,
        sent: WheelSpeeds,
        ran_s: float,
    ):
        """Compare a fix with the dead-reckoned belief; learn from it while adapting.

        ``ran_s`` is how long ``sent`` ran between the two fixes: the example is scaled to one
        step of ``dt`` (a step on the wall clock lasts a little longer than ``dt``)."""
        c = self.config
        per_step = max(steps, 1)
        error_mm = fix.point.distance_to(believed.point) / per_step
        error_rad = abs(wrap_angle(fix.theta_rad - believed.theta_rad)) / per_step
        if not self.active:
            wrong = error_mm > c.adapt_error_mm or error_rad > c.adapt_error_rad
            self.bad = self.bad + steps if wrong else 0
            if self.bad >= c.adapt_trigger:
                self.active, self.good, self.switches = True, 0, self.switches + 1
                return (
                    f"adapting: forward model off by {error_mm:.1f} mm and "
                    f"{error_rad:.2f} rad per step"
                )
            return None
        if steps != 1:
            return None
        theta, delta = displacement(last_fix, fix)
        scale = c.dt_s / ran_s if ran_s > 0 else 1.0
        self.steering.learn(sent, theta * scale, delta * scale)
        self.learned += 1
        right = error_mm < c.adapt_ok_mm and error_rad < c.adapt_ok_rad
        self.good = self.good + 1 if right else 0
        if self.good >= c.adapt_settle:
            self.active, self.bad = False, 0
            return f"adapted after {self.learned} online examples"
        return None


def goto(
    robot: Robot,
    steering: Steering,
    target: Point | tuple[float, float] | None = None,
    config: GotoConfig | None = None,
    on_step: Callable[[StepRecord], None] | None = None,
) -> GotoResult:
    """Drive to ``target`` (a Point or any (x, y) pair in mm; None: the target marker the camera
    sees); the robot ends stopped.

    ``on_step`` sees each step's record once its speeds have run (experiments read the
    world's ground truth there; the controller never does).
    """
    if target is not None and not isinstance(target, Point):
        target = Point(*target)
    loop = _GotoLoop(robot, steering, target, config or GotoConfig(), on_step)
    try:
        loop.run()
    except LinkError as e:
        loop.result.reason, loop.result.detail = GotoReason.LINK_ERROR, str(e)
    except CameraError as e:
        loop.result.reason, loop.result.detail = GotoReason.CAMERA_ERROR, str(e)
    finally:
        stop_safely(robot)
        loop.finish()
    return loop.result


class _GotoLoop:
    """The state of one go-to-target run: belief, fixes, losses, adaptation."""

    def __init__(
        self,
        robot: Robot,
        steering: Steering,
        target: Point | None,
        config: GotoConfig,
        on_step: Callable[[StepRecord], None] | None,
    ) -> None:
        self.robot, self.steering, self.target, self.c = robot, steering, target, config
        self.on_step = on_step
        self.recorder = robot.recorder
        self.adapter = _Adapter(config, steering) if config.adapt else None
        self.result = GotoResult(GotoReason.OUT_OF_STEPS, target=target)
        self.believed: Pose | None = None
        """Where the robot is believed to be at ``belief_s``."""
        self.belief_s = robot.clock.now()
        self.last_fix: Pose | None = None
        self.last_fix_s = -math.inf  # decision time the last fix was carried to
        self.exposed_s = -math.inf  # exposure time of the last fix's frame
        self.log = CommandLog(steering.predict, config.dt_s, robot.clock.now())
        self.since_fix = self.lost = self.inside = 0
        self.sent = WheelSpeeds(0, 0)
        self.sightings: list[Point] = []
        self.sighted: Point | None = None
        """Where the camera has seen the target on average (the mean of ``sightings``)."""
        self.mapped = 0
        """Online examples the map had learned when its Figure 4 view was last recorded."""

    def run(self) -> None:
        c, r = self.c, self.result
        for step in range(c.max_steps + 1):
            self.robot.mark_step(step)
            fix = self._fix() if self._fix_due(step) else None
            if self.believed is None or r.reason == GotoReason.LOST:
                return
            self._bring_belief_forward()
            goal = self.target or self.sighted
            r.target, r.believed = goal, self.believed
            if goal is None:
                r.reason, r.detail = GotoReason.NO_TARGET, "the camera does not see the target"
                return
            phi, rho = self.believed.bearing_to(goal)
            if rho < c.arrival_mm and fix is None and self._confirms_arrival():
                fix = self._fix()  # adaptive: stop only on a pose the camera has seen
                if self.believed is None or r.reason == "lost":
                    return
                phi, rho = self.believed.bearing_to(goal)
            if rho < c.arrival_mm:
                r.reason = GotoReason.ARRIVED
                return
            if step == c.max_steps:
                return
            if c.wall_proximity and _too_close(self.robot.read_proximity(), c.wall_proximity):
                r.reason, r.detail = GotoReason.WALL, "proximity sensors report a wall ahead"
                return
            theta, delta = 2 * phi if c.heading_rule == "2phi" else phi, rho
            inside = bool(c.pivot_mm) and _inside_pivot_circle(phi, rho, c.pivot_mm)
            self.inside = self.inside + 1 if inside else 0
            if self.inside > c.pivot_patience:
                theta, delta = 0.0, 3 * c.pivot_mm  # orbiting: drive clear, then turn back
                r.guard_steps += 1
            self._drive(step, theta, delta, fix, goal)

    def finish(self) -> None:
        r = self.result
        r.believed = self.believed
        if self.adapter is not None:
            r.adapt_switches, r.learned = self.adapter.switches, self.adapter.learned
            self._record_adapted_map()
        _event(self.recorder, f"goto stopped: {r.reason} after {r.steps} steps")

    def _record_adapted_map(self) -> None:
        """Record the map again once online learning has changed it."""
        if self.adapter is not None and self.adapter.learned != self.mapped:
            self.steering.record_map(self.recorder)
            self.mapped = self.adapter.learned

    def _confirms_arrival(self) -> bool:
        """Whether a dead-reckoned arrival is checked with a fix first (adaptive runs do)."""
        return self.adapter is not None and self.since_fix > 0

    def _fix_due(self, step: int) -> bool:
        if step == 0 or (self.adapter is not None and self.adapter.active):
            return True
        every = self.c.fix_every
        return every is not None and step % every == 0

    def _fix(self) -> Pose | None:
        """Take a camera fix; before the first pose, look again up to ``max_lost`` times."""
        r = self.result
        for attempt in range(self.c.max_lost + 1):
            obs = self.robot.observe()
            r.fixes += 1
            if obs.ok and obs.t_s <= self.exposed_s:
                r.stale += 1  # not newer than the last fix: never a new one
                if self.believed is not None:
                    return None
                continue
            if obs.target is not None and self.target is None:
                self.sightings.append(obs.target)
                self.sighted = _mean_point(self.sightings)
            if obs.ok and obs.robot is not None:
                self._use_fix(obs.robot, obs.t_s)
                if self.target is None and not self.sightings and attempt < self.c.max_lost:
                    continue  # the robot but not yet the target marker: look again
                return obs.robot
            self.lost += 1
            r.lost += 1
            if self.lost > self.c.max_lost:
                r.reason, r.detail = GotoReason.LOST, obs.detail or str(obs.status)
                return None
            if self.believed is not None:
                return None  # dead-reckon through this one
        return None

    def _use_fix(self, seen: Pose, exposed_s: float) -> None:
        now = self.robot.clock.now()
        fix = self.log.carry(seen, exposed_s, now)
        self._bring_belief_forward()
        if self.adapter is not None and self.last_fix is not None and self.believed is not None:
            message = self.adapter.on_fix(
                fix, self.believed, self.last_fix, self.since_fix, self.sent, now - self.last_fix_s
            )
            _event(self.recorder, message)
            if not self.adapter.active:
                self._record_adapted_map()
        self.believed, self.last_fix, self.since_fix, self.lost = fix, fix, 0, 0
        self.belief_s = self.last_fix_s = now
        self.exposed_s = exposed_s

    def _bring_belief_forward(self) -> None:
        """Dead-reckon the belief to now with the speeds that ran since it was formed."""
        now = self.robot.clock.now()
        if self.believed is not None:
            self.believed = self.log.carry(self.believed, self.belief_s, now)
        self.belief_s = now

    def _drive(self, step: int, theta: float, rho: float, fix: Pose | None, goal: Point) -> None:
        believed = self.believed
        assert believed is not None  # the loop drives only once it believes a pose
        decision = self.steering.choose(theta, rho)
        clock = self.robot.clock
        before = clock.now()
        self.sent = self.robot.set_speeds(decision.left, decision.right)
        self.log.sent((before + clock.now()) / 2, self.sent)  # the robot took it mid-exchange
        clock.sleep(self.c.dt_s)
        predicted = self.steering.predict(self.sent)
        _log_step(self.recorder, self.steering, decision, believed, goal)
        adapting = self.adapter is not None and self.adapter.active
        record = StepRecord(
            step,
            self.robot.clock.now(),
            believed,
            fix,
            decision.query,
            decision.winner,
            self.sent,
            predicted,
            adapting,
            goal,
        )
        self.result.records.append(record)
        if self.on_step is not None:
            self.on_step(record)
        self._bring_belief_forward()
        self.since_fix += 1
        self.result.steps += 1


def _inside_pivot_circle(phi_rad: float, rho_mm: float, pivot_mm: float) -> bool:
    """Whether the target lies inside the circle the robot turns on with one wheel stopped.

    With forward-only speeds the sharpest turn pivots on the inner wheel; a target inside that
    circle is never faced, so the robot would orbit it for ever. Passing close by a target puts
    it there for a step or two, which the next turn resolves, hence the patience.
    """
    x, y = rho_mm * math.cos(phi_rad), rho_mm * math.sin(phi_rad)
    return math.hypot(x, abs(y) - pivot_mm) < pivot_mm


def _too_close(proximity: tuple[int, ...], threshold: int) -> bool:
    return max(proximity[i] for i in FRONT_SENSORS) >= threshold


def _mean_point(points: list[Point]) -> Point | None:
    if not points:
        return None
    return Point(float(np.mean([p.x_mm for p in points])), float(np.mean([p.y_mm for p in points])))


def stop_safely(robot: Robot) -> None:
    try:
        robot.stop()
    except Exception as e:  # the link may be gone; Robot.close stops again on the way out
        log.warning("could not stop the robot: %s", e)


def _event(recorder: RunLog, message: str | None) -> None:
    if message:
        log.info(message)
        recorder.log_event(message)


def _log_step(
    recorder: RunLog, steering: Steering, d: Decision, believed: Pose, goal: Point
) -> None:
    recorder.log_pose("believed", believed)
    recorder.log_target(goal)
    steering.record_decision(recorder, d)
