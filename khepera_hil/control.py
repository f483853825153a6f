"""Going to a target: the loop of the paper's Figure 5, with camera, blind and sporadic fixes.

Each step the believed pose gives the target's bearing ``phi`` (from the heading to the line to
the target) and distance ``rho``; a steering model (the EKM run backward, or the analytic
inverse kinematics as a baseline) turns the wanted displacement (heading change, distance) into
wheel speeds, which are applied for ``dt``. A camera fix replaces the believed pose; between
fixes the steering model's forward mode predicts each step's displacement (dead reckoning).
With ``adapt`` the forward predictions are checked at every fix; when they stay wrong the robot
takes a fix every step and trains the map online on what it measures, until they agree again.
"""

from __future__ import annotations

import logging
import math
import re
from dataclasses import dataclass, field
from typing import Any, Protocol

import numpy as np

from khepera_hil.robot import (
    SPEED_UNIT_MM_S,
    CameraError,
    LinkError,
    Point,
    Pose,
    Robot,
    WheelSpeeds,
    wrap_angle,
)

log = logging.getLogger(__name__)

THETA_FIRST = (0, 1)
"""The paper's ordered competition: match the heading change (output 0) first, then the distance."""

FRONT_SENSORS = (0, 1, 2, 3, 4, 5)
"""Proximity sensors that face the way the robot drives (the back pair is ignored)."""


@dataclass(frozen=True)
class Decision:
    """What a steering model chose for a wanted displacement ``query`` = (theta_rad, delta_mm)."""

    left: float
    right: float
    query: tuple[float, float]
    winner: int | None = None
    expected: tuple[float, float] | None = None


class Steering(Protocol):
    """Inverse kinematics (choose) and forward kinematics (predict) over one step of ``dt``."""

    def choose(self, theta_rad: float, delta_mm: float) -> Decision: ...

    def predict(self, speeds: WheelSpeeds) -> tuple[float, float]: ...

    def learn(self, speeds: WheelSpeeds, theta_rad: float, delta_mm: float) -> None: ...


class EkmSteering:
    """The Extended Kohonen Map as the inverse (backward) and forward model of one step."""

    def __init__(self, ekm: Any, *, tol: float | None = None, order: tuple[int, ...] = THETA_FIRST):
        self.ekm = ekm
        self.tol = tol
        self.order = order

    def choose(self, theta_rad: float, delta_mm: float) -> Decision:
        query = (float(theta_rad), float(delta_mm))
        winner = int(self.ekm.winner_backward(np.array(query), order=self.order, tol=self.tol))
        left, right = (float(v) for v in self.ekm.fan_in[winner])
        theta, delta = (float(v) for v in self.ekm.fan_out[winner])
        return Decision(left, right, query, winner, (theta, delta))

    def predict(self, speeds: WheelSpeeds) -> tuple[float, float]:
        theta, delta = self.ekm.forward(np.array([speeds.left, speeds.right], dtype=float))
        return float(theta), float(delta)

    def learn(self, speeds: WheelSpeeds, theta_rad: float, delta_mm: float) -> None:
        x = np.array([[speeds.left, speeds.right]], dtype=float)
        self.ekm.partial_fit(x, np.array([[theta_rad, delta_mm]]))


@dataclass
class AnalyticSteering:
    """Textbook differential-drive inverse kinematics with the nominal geometry (the baseline).

    The arc with heading change theta and chord delta is solved for the wheel speeds; when it is
    out of the allowed speed range, the turn is kept first and the distance second, like the
    EKM's ordered competition.
    """

    dt_s: float = 1.0
    axle_mm: float = 53.0
    unit_mm_s: float = SPEED_UNIT_MM_S
    speed_range: tuple[int, int] = (0, 5)

    def choose(self, theta_rad: float, delta_mm: float) -> Decision:
        lo, hi = self.speed_range
        arc_mm = delta_mm * _arc_over_chord(theta_rad)
        diff = theta_rad * self.axle_mm / (self.dt_s * self.unit_mm_s)
        total = 2 * arc_mm / (self.dt_s * self.unit_mm_s)
        diff = min(max(diff, -(hi - lo)), hi - lo)
        total = min(max(total, 2 * lo + abs(diff)), 2 * hi - abs(diff))
        left, right = (total - diff) / 2, (total + diff) / 2
        return Decision(left, right, (theta_rad, delta_mm), None, self.kinematics(left, right))

    def predict(self, speeds: WheelSpeeds) -> tuple[float, float]:
        return self.kinematics(speeds.left, speeds.right)

    def learn(self, speeds: WheelSpeeds, theta_rad: float, delta_mm: float) -> None:
        """The analytic model has nothing to learn."""

    def kinematics(self, left: float, right: float) -> tuple[float, float]:
        """(theta_rad, delta_mm) of one step at these (possibly fractional) speeds."""
        vl, vr = left * self.unit_mm_s, right * self.unit_mm_s
        theta = (vr - vl) * self.dt_s / self.axle_mm
        return theta, (vl + vr) * self.dt_s / 2 / _arc_over_chord(theta)


def _arc_over_chord(theta_rad: float) -> float:
    half = theta_rad / 2
    return 1.0 if abs(half) < 1e-9 else half / math.sin(half)


def advance(pose: Pose, theta_rad: float, delta_mm: float) -> Pose:
    """The pose after a step that turned by theta and moved the mid-point by the chord delta."""
    mid = pose.theta_rad + theta_rad / 2
    return Pose(
        pose.x_mm + delta_mm * math.cos(mid),
        pose.y_mm + delta_mm * math.sin(mid),
        wrap_angle(pose.theta_rad + theta_rad),
    )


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
    dt_s: float = 1.0
    arrival_mm: float = 10.0
    max_steps: int = 150
    heading_rule: str = "phi"
    max_lost: int = 3
    wall_proximity: int = 1000
    adapt: bool = False
    adapt_error_mm: float = 5.0
    adapt_trigger: int = 2
    adapt_ok_mm: float = 4.0
    adapt_settle: int = 3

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


@dataclass
class GotoResult:
    """How a go-to-target run ended: ``reason`` is arrived, out_of_steps, lost, wall,
    link_error, camera_error or no_target."""

    reason: str
    steps: int = 0
    fixes: int = 0
    lost: int = 0
    believed: Pose | None = None
    target: Point | None = None
    adapt_switches: int = 0
    learned: int = 0
    detail: str = ""
    records: list[StepRecord] = field(default_factory=list)

    @property
    def arrived(self) -> bool:
        return self.reason == "arrived"


class _Adapter:
    """Watches forward predictions at each fix and trains the map while they are wrong."""

    def __init__(self, config: GotoConfig, steering: Steering) -> None:
        self.config, self.steering = config, steering
        self.active = False
        self.bad = self.good = self.switches = self.learned = 0

    def on_fix(self, fix: Pose, believed: Pose, last_fix: Pose, steps: int, sent: WheelSpeeds):
        c = self.config
        error_mm = fix.point.distance_to(believed.point) / max(steps, 1)
        if not self.active:
            self.bad = self.bad + 1 if error_mm > c.adapt_error_mm else 0
            if self.bad >= c.adapt_trigger:
                self.active, self.good, self.switches = True, 0, self.switches + 1
                return f"adapting: forward model off by {error_mm:.1f} mm per step"
            return None
        if steps != 1:
            return None
        self.steering.learn(sent, *displacement(last_fix, fix))
        self.learned += 1
        self.good = self.good + 1 if error_mm < c.adapt_ok_mm else 0
        if self.good >= c.adapt_settle:
            self.active, self.bad = False, 0
            return f"adapted after {self.learned} online examples"
        return None


def goto(
    robot: Robot,
    steering: Steering,
    target: Point | None = None,
    config: GotoConfig | None = None,
) -> GotoResult:
    """Drive to ``target`` (None: the target marker the camera sees); the robot ends stopped."""
    c = config or GotoConfig()
    recorder = getattr(robot, "recorder", None)
    mark_step = getattr(robot, "mark_step", None)
    adapter = _Adapter(c, steering) if c.adapt else None
    result = GotoResult("out_of_steps", target=target)
    believed: Pose | None = None
    last_fix: Pose | None = None
    since_fix, lost, sent = 0, 0, WheelSpeeds(0, 0)
    sightings: list[Point] = []
    try:
        for step in range(c.max_steps + 1):
            if mark_step is not None:
                mark_step(step)
            fix = None
            if _fix_due(step, c.fix_every, adapter):
                obs = robot.observe()
                result.fixes += 1
                if obs.target is not None and target is None:
                    sightings.append(obs.target)
                if obs.ok:
                    fix, lost = obs.robot, 0
                    if adapter is not None and last_fix is not None and believed is not None:
                        message = adapter.on_fix(fix, believed, last_fix, since_fix, sent)
                        _event(recorder, message)
                    believed, last_fix, since_fix = fix, fix, 0
                else:
                    lost += 1
                    result.lost += 1
                    if believed is None or lost > c.max_lost:
                        result.reason, result.detail = "lost", obs.detail or str(obs.status)
                        break
            goal = target or _mean_point(sightings)
            result.target, result.believed = goal, believed
            if goal is None:
                result.reason, result.detail = "no_target", "the camera does not see the target"
                break
            phi, rho = believed.bearing_to(goal)
            if rho < c.arrival_mm:
                result.reason = "arrived"
                break
            if step == c.max_steps:
                break
            if c.wall_proximity and _too_close(robot.read_proximity(), c.wall_proximity):
                result.reason, result.detail = "wall", "proximity sensors report a wall ahead"
                break
            theta_query = 2 * phi if c.heading_rule == "2phi" else phi
            decision = steering.choose(theta_query, rho)
            sent = robot.set_speeds(decision.left, decision.right)
            robot.clock.sleep(c.dt_s)
            predicted = steering.predict(sent)
            _log_step(recorder, steering, decision, believed, goal)
            adapting = adapter is not None and adapter.active
            result.records.append(
                StepRecord(
                    step,
                    robot.clock.now(),
                    believed,
                    fix,
                    decision.query,
                    decision.winner,
                    sent,
                    predicted,
                    adapting,
                )
            )
            believed = advance(believed, *predicted)
            since_fix += 1
            result.steps += 1
        result.believed = believed
    except LinkError as e:
        result.reason, result.detail = "link_error", str(e)
    except CameraError as e:
        result.reason, result.detail = "camera_error", str(e)
    finally:
        stop_safely(robot)
        if adapter is not None:
            result.adapt_switches, result.learned = adapter.switches, adapter.learned
        _event(recorder, f"goto stopped: {result.reason} after {result.steps} steps")
    return result


def _fix_due(step: int, every: int | None, adapter: _Adapter | None) -> bool:
    if step == 0 or (adapter is not None and adapter.active):
        return True
    return every is not None and step % every == 0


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


def _event(recorder: Any, message: str | None) -> None:
    if message:
        log.info(message)
        if recorder is not None:
            recorder.log_event(message)


def _log_step(recorder: Any, steering: Steering, d: Decision, believed: Pose, goal: Point) -> None:
    if recorder is None:
        return
    recorder.log_pose("believed", believed)
    recorder.log_target(goal)
    ekm = getattr(steering, "ekm", None)
    if ekm is not None and d.winner is not None:
        recorder.log_ekm_decision(d.winner, ekm.fan_in, ekm.fan_out, d.query)
