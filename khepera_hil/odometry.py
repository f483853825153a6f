"""Odometry calibration: the pulse size and the axle length of one robot, fitted under the camera.

The robot drives a few straight runs (forward and back, so it stays where it was put) and a few
turns on the spot (left and right). Before and after each the camera fixes its pose (a few
frames averaged, with the wheels at rest). A straight run's distance over its mean wheel
pulses gives the pulse size; a turn's heading change over its pulse difference gives pulse size
over axle length. Both are least-squares ratios through the origin, with their standard errors
from the residuals; the motors are stopped whatever happens.
"""

from __future__ import annotations

import math
from dataclasses import dataclass, field

import numpy as np

from khepera_hil.robot import Observation, Pose, Robot, TrackingError, wrap_angle


class OdometryError(RuntimeError):
    """The calibration could not measure what it needs (lost robot, turns too small)."""


@dataclass(frozen=True)
class OdometryConfig:
    """How the calibration drives: speeds in Khepera units, durations in seconds."""

    runs: int = 4
    turns: int = 4
    run_speed: int = 8
    run_s: float = 2.5
    turn_speed: int = 4
    turn_s: float = 1.5
    settle_s: float = 0.3
    fixes: int = 3
    max_lost: int = 10

    def __post_init__(self) -> None:
        if self.runs < 2 or self.turns < 2:
            raise ValueError("need at least 2 straight runs and 2 turns (for an uncertainty)")
        if not (0 < self.run_speed <= 127 and 0 < self.turn_speed <= 127):
            raise ValueError("speeds must be 1..127 Khepera units")
        if min(self.run_s, self.turn_s) <= 0 or self.settle_s < 0 or self.fixes < 1:
            raise ValueError("durations must be positive and fixes at least 1")


@dataclass(frozen=True)
class Leg:
    """One measured motion: the wheel pulses counted and what the camera saw."""

    kind: str  # "run" or "turn"
    left_pulses: int
    right_pulses: int
    distance_mm: float
    heading_change_rad: float


@dataclass(frozen=True)
class OdometryCalibration:
    """The fitted pulse size and axle length, their standard errors, and the legs they fit."""

    pulse_mm: float
    pulse_sd_mm: float
    axle_mm: float
    axle_sd_mm: float
    legs: tuple[Leg, ...] = field(default=())

    def as_dict(self) -> dict:
        return {
            "pulse_mm": round(self.pulse_mm, 6),
            "pulse_sd_mm": round(self.pulse_sd_mm, 6),
            "axle_mm": round(self.axle_mm, 3),
            "axle_sd_mm": round(self.axle_sd_mm, 3),
            "runs": sum(leg.kind == "run" for leg in self.legs),
            "turns": sum(leg.kind == "turn" for leg in self.legs),
        }


def calibrate_odometry(robot: Robot, config: OdometryConfig | None = None) -> OdometryCalibration:
    """Drive ``config``'s runs and turns, measure them with the camera, fit pulse and axle."""
    config = config or OdometryConfig()
    legs: list[Leg] = []
    try:
        for i in range(config.runs):
            v = config.run_speed if i % 2 == 0 else -config.run_speed
            legs.append(_leg(robot, "run", v, v, config.run_s, config))
        for i in range(config.turns):
            v = config.turn_speed if i % 2 == 0 else -config.turn_speed
            legs.append(_leg(robot, "turn", -v, v, config.turn_s, config))
    finally:
        robot.stop()
    return fit(legs)


def fit(legs: list[Leg]) -> OdometryCalibration:
    """Least-squares pulse size (runs) and pulse/axle ratio (turns), with standard errors."""
    runs = [leg for leg in legs if leg.kind == "run"]
    turns = [leg for leg in legs if leg.kind == "turn"]
    if len(runs) < 2 or len(turns) < 2:
        raise OdometryError("need at least 2 straight runs and 2 turns")
    pulse, pulse_se = _ratio(
        [abs(leg.left_pulses + leg.right_pulses) / 2 for leg in runs],
        [leg.distance_mm for leg in runs],
    )
    k, k_se = _ratio(
        [leg.right_pulses - leg.left_pulses for leg in turns],
        [leg.heading_change_rad for leg in turns],
    )
    if k <= 0:
        raise OdometryError("the turns went the wrong way: are the wheels swapped?")
    axle = pulse / k
    rel = math.hypot(pulse_se / pulse, k_se / k)
    return OdometryCalibration(pulse, pulse_se, axle, axle * rel, tuple(legs))


def _ratio(x: list[float], y: list[float]) -> tuple[float, float]:
    """The slope of y = b x through the origin, and its standard error."""
    xs, ys = np.asarray(x, float), np.asarray(y, float)
    sxx = float(xs @ xs)
    if sxx == 0:
        raise OdometryError("the wheels did not move: are the motors powered?")
    b = float(xs @ ys) / sxx
    resid = ys - b * xs
    se = math.sqrt(float(resid @ resid) / (len(xs) - 1) / sxx)
    return b, se


def _leg(robot: Robot, kind: str, left: int, right: int, dt_s: float, cfg: OdometryConfig) -> Leg:
    before, counts0 = _pose_at_rest(robot, cfg), robot.read_counters()
    robot.set_speeds(left, right)
    robot.clock.sleep(dt_s)
    robot.stop()
    after, counts1 = _pose_at_rest(robot, cfg), robot.read_counters()
    dl, dr = counts1[0] - counts0[0], counts1[1] - counts0[1]
    distance = math.hypot(after.x_mm - before.x_mm, after.y_mm - before.y_mm)
    return Leg(kind, dl, dr, distance, wrap_angle(after.theta_rad - before.theta_rad))


def _pose_at_rest(robot: Robot, cfg: OdometryConfig) -> Pose:
    """The camera's pose once the wheels are still: the mean of ``cfg.fixes`` fixes."""
    robot.clock.sleep(cfg.settle_s)
    fixes: list[Pose] = []
    last: Observation | None = None
    lost = 0
    while len(fixes) < cfg.fixes:
        last = robot.observe()
        if last.ok and last.robot is not None:
            fixes.append(last.robot)
            continue
        lost += 1
        if lost > cfg.max_lost:
            why = f"{last.status}: {last.detail}" if last.detail else str(last.status)
            raise TrackingError(f"the camera lost the robot during the calibration ({why})")
    theta = math.atan2(
        sum(math.sin(p.theta_rad) for p in fixes), sum(math.cos(p.theta_rad) for p in fixes)
    )
    n = len(fixes)
    return Pose(sum(p.x_mm for p in fixes) / n, sum(p.y_mm for p in fixes) / n, theta)
