"""Light following as on the paper's real Khepera: ambient sensors give a bearing, the EKM steers.

The bearing of the light is the activation-weighted circular mean of the angles of the two most
activated ambient sensors (activation = dark level - reading, since lower readings mean more
light). The distance asked of the map each step is a fixed ``delta_mm``: high is fast, low is
slow, and the robot never stops. The map in backward mode (heading first) picks the speeds.
An optional proximity term turns the robot away from what it is about to touch.
"""

from __future__ import annotations

import logging
import math
from collections.abc import Callable, Sequence
from dataclasses import dataclass, field
from enum import StrEnum

from khepera_hil.control import FRONT_SENSORS, Steering, stop_safely
from khepera_hil.robot import SENSOR_ANGLES_RAD, LinkError, Robot, TrackingError, WheelSpeeds

log = logging.getLogger(__name__)

DARK_LEVEL = 450
"""Ambient reading of a Khepera I in the dark (500 on a Khepera II)."""

AVOID_PROXIMITY = 300
"""Front proximity reading (about 40 mm from a wall) above which the robot turns away."""


def light_bearing(
    ambient: Sequence[int], dark_level: float = DARK_LEVEL, min_activation: float = 10.0
) -> float | None:
    """Bearing of the light in the robot frame (rad, CCW from ahead), None when nothing is lit."""
    activation = [max(0.0, dark_level - a) for a in ambient]
    top = sorted(range(len(activation)), key=activation.__getitem__, reverse=True)[:2]
    if sum(activation[i] for i in top) < min_activation:
        return None
    s = sum(activation[i] * math.sin(SENSOR_ANGLES_RAD[i]) for i in top)
    c = sum(activation[i] * math.cos(SENSOR_ANGLES_RAD[i]) for i in top)
    return math.atan2(s, c)


def avoid_bearing(proximity: Sequence[int], threshold: int) -> float | None:
    """A bearing away from the nearest thing ahead when a front sensor reads above threshold."""
    front = [(proximity[i], SENSOR_ANGLES_RAD[i]) for i in FRONT_SENSORS]
    if max(p for p, _ in front) < threshold:
        return None
    s = sum(p * math.sin(a) for p, a in front)
    c = sum(p * math.cos(a) for p, a in front)
    away = math.atan2(-s, -c)
    return math.copysign(math.pi / 2, away) if abs(away) > math.pi / 2 else away


@dataclass(frozen=True)
class FollowConfig:
    """How light following runs: distance asked per step, step length, when to stop."""

    delta_mm: float = 20.0
    dt_s: float = 1.0
    duration_s: float | None = None
    max_steps: int | None = None
    dark_level: float = DARK_LEVEL
    avoid_proximity: int = AVOID_PROXIMITY
    observe: bool = False
    """Take a camera frame each step, for the recording only (control never uses it)."""

    def __post_init__(self) -> None:
        if self.delta_mm <= 0 or self.dt_s <= 0:
            raise ValueError(f"delta and dt must be positive, got {self.delta_mm}, {self.dt_s}")
        if self.duration_s is not None and self.duration_s <= 0:
            raise ValueError(f"duration must be positive, got {self.duration_s}")


@dataclass(frozen=True)
class FollowStep:
    """One step: the light's bearing (None = dark), whether avoidance steered, what was sent."""

    step: int
    t_s: float
    bearing_rad: float | None
    avoiding: bool
    sent: WheelSpeeds
    winner: int | None
    brightest: int = DARK_LEVEL
    """The step's lowest ambient reading (lower = brighter)."""


class FollowReason(StrEnum):
    """Why light following ended."""

    DURATION = "duration"
    STEPS = "steps"
    STOPPED_BY_CALLER = "stopped_by_caller"
    LINK_ERROR = "link_error"


@dataclass
class FollowResult:
    """How light following ended, and what it took."""

    reason: FollowReason
    steps: int = 0
    dark_steps: int = 0
    avoid_steps: int = 0
    detail: str = ""
    records: list[FollowStep] = field(default_factory=list)

    @property
    def brightest(self) -> FollowStep | None:
        """The step with the brightest reading (the lowest ambient value), None before any."""
        return min(self.records, key=lambda r: r.brightest, default=None)


def follow_light(
    robot: Robot,
    steering: Steering,
    config: FollowConfig | None = None,
    on_step: Callable[[int], bool] | None = None,
    on_record: Callable[[FollowStep], None] | None = None,
) -> FollowResult:
    """Follow the brightest light until the duration or step budget ends, or ``on_step`` says so.

    ``on_step(step)`` is called before each step; returning True stops (experiments use it to
    score with the world's ground truth). ``on_record`` sees each step's record once it has run
    (progress). The robot ends stopped.
    """
    c = config or FollowConfig()
    result = FollowResult(FollowReason.DURATION)
    t_end = None if c.duration_s is None else robot.clock.now() + c.duration_s
    step = 0
    try:
        while True:
            if c.max_steps is not None and step >= c.max_steps:
                result.reason = FollowReason.STEPS
                break
            if t_end is not None and robot.clock.now() >= t_end - 1e-9:
                break
            if on_step is not None and on_step(step):
                result.reason = FollowReason.STOPPED_BY_CALLER
                break
            robot.mark_step(step)
            if c.observe:
                _look(robot)
            result.records.append(_one_step(robot, steering, c, step, result))
            if on_record is not None:
                on_record(result.records[-1])
            step += 1
    except LinkError as e:
        result.reason, result.detail = FollowReason.LINK_ERROR, str(e)
    finally:
        stop_safely(robot)
        result.steps = step
    return result


def _look(robot: Robot) -> None:
    """A camera frame for the recording; a camera failure does not stop light following."""
    try:
        robot.observe()
    except TrackingError as e:
        log.warning("camera frame for the recording failed: %s", e)


def _one_step(
    robot: Robot, steering: Steering, c: FollowConfig, step: int, result: FollowResult
) -> FollowStep:
    ambient = robot.read_ambient()
    bearing = light_bearing(ambient, c.dark_level)
    heading = bearing if bearing is not None else 0.0
    away = None
    if c.avoid_proximity:
        away = avoid_bearing(robot.read_proximity(), c.avoid_proximity)
        if away is not None:
            heading = away
    result.dark_steps += bearing is None
    result.avoid_steps += away is not None
    decision = steering.choose(heading, c.delta_mm)
    sent = robot.set_speeds(decision.left, decision.right)
    steering.record_decision(robot.recorder, decision)
    robot.clock.sleep(c.dt_s)
    return FollowStep(
        step, robot.clock.now(), bearing, away is not None, sent, decision.winner, min(ambient)
    )
