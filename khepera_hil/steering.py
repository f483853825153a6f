"""Steering models: a wanted displacement (heading change, distance) in, wheel speeds out.

The Extended Kohonen Map run backward (and forward, for dead reckoning and online learning),
or the textbook inverse kinematics of a differential drive with the nominal geometry, the
baseline. Both answer for one control step of ``dt``.
"""

from __future__ import annotations

from dataclasses import dataclass
from enum import StrEnum
from pathlib import Path
from typing import TYPE_CHECKING, Protocol

import numpy as np

from khepera_hil.robot import (
    AXLE_MM,
    MAX_SPEED,
    SPEED_UNIT_MM_S,
    RunLog,
    WheelSpeeds,
    arc_of_chord,
    chord_of_arc,
)

if TYPE_CHECKING:
    from khepera_hil.ekm import ExtendedKohonenMap

__all__ = [
    "THETA_FIRST",
    "AnalyticSteering",
    "Decision",
    "EkmSteering",
    "Steering",
    "SteeringKind",
    "check_steering_map",
    "load_steering_map",
]

STILL_MM = 1.0
STILL_RAD = 0.01
"""A step shorter and a turn smaller than these is standing still (the map's steps are ~10 mm)."""
THETA_FIRST = (0, 1)
"""The paper's ordered competition: match the heading change (output 0) first, then the distance."""


class SteeringKind(StrEnum):
    """What turns a wanted displacement into wheel speeds."""

    EKM = "ekm"
    ANALYTIC = "analytic"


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

    def record_map(self, log: RunLog) -> None:
        """Record the model's Figure 4 view, if it has one."""

    def record_decision(self, log: RunLog, decision: Decision) -> None:
        """Record what the model chose for one step, if it has more to say than the speeds."""


def check_steering_map(ekm: ExtendedKohonenMap) -> None:
    """Refuse a map that cannot steer a Khepera: it must map (wl, wr) to (theta_rad, delta_mm)
    with every fan-in weight a wheel speed the robot takes (within ±MAX_SPEED)."""
    if (ekm.in_dim, ekm.out_dim) != (2, 2):
        raise ValueError(
            f"a steering map maps 2 wheel speeds to (theta_rad, delta_mm), "
            f"this one {ekm.in_dim} inputs to {ekm.out_dim} outputs"
        )
    worst = float(np.max(np.abs(ekm.fan_in)))
    if worst > MAX_SPEED:
        raise ValueError(
            f"fan_in holds wheel speeds up to {worst:.6g}; the robot's speed range is "
            f"-{MAX_SPEED}..{MAX_SPEED} Khepera units"
        )


def load_steering_map(path: str | Path) -> ExtendedKohonenMap:
    """The trained map in ``path``, checked to steer a Khepera; ModelFileError naming the file."""
    from khepera_hil.ekm import ExtendedKohonenMap, ModelFileError

    ekm = ExtendedKohonenMap.load(path)
    try:
        check_steering_map(ekm)
    except ValueError as e:
        raise ModelFileError(f"{path}: {e}") from None
    return ekm


class EkmSteering:
    """The Extended Kohonen Map as the inverse (backward) and forward model of one step."""

    def __init__(
        self,
        ekm: ExtendedKohonenMap,
        *,
        tol: float | None = None,
        order: tuple[int, ...] = THETA_FIRST,
        learn_eps: float = 0.3,
        learn_sigma: float = 0.35,
    ) -> None:
        check_steering_map(ekm)
        self.ekm = ekm
        self.tol = tol
        self.order = order
        self.learn_eps = learn_eps
        self.learn_sigma = learn_sigma

    def choose(self, theta_rad: float, delta_mm: float) -> Decision:
        """The neuron whose step best matches the query, among those that move at all.

        A neuron that stands still (the map's stop corner) predicts its own step right, so
        no forward check ever flags it; once online learning bends the other neurons' headings
        (a halved wheel), it can win the heading-first competition for a straight-ahead query
        and the robot would stand there until its steps run out. A go-to query never asks to
        stand still (arriving ends the run), so such neurons do not compete."""
        query = (float(theta_rad), float(delta_mm))
        fan_out = self.ekm.fan_out  # a copy in output units: made once
        moves = (fan_out[:, 1] >= STILL_MM) | (np.abs(fan_out[:, 0]) >= STILL_RAD)
        among = moves if moves.any() else None
        winner = int(
            self.ekm.winner_backward(np.array(query), order=self.order, tol=self.tol, among=among)
        )
        left, right = (float(v) for v in self.ekm.neuron(winner)[0])
        theta, delta = (float(v) for v in fan_out[winner])
        return Decision(left, right, query, winner, (theta, delta))

    def predict(self, speeds: WheelSpeeds) -> tuple[float, float]:
        theta, delta = self.ekm.forward(np.array([speeds.left, speeds.right], dtype=float))
        return float(theta), float(delta)

    def learn(self, speeds: WheelSpeeds, theta_rad: float, delta_mm: float) -> None:
        x = np.array([[speeds.left, speeds.right]], dtype=float)
        y = np.array([[theta_rad, delta_mm]])
        self.ekm.partial_fit(x, y, eps=self.learn_eps, sigma=self.learn_sigma)

    def record_map(self, log: RunLog) -> None:
        log.log_ekm_map(self.ekm)

    def record_decision(self, log: RunLog, decision: Decision) -> None:
        """The winner neuron, its weights and the query."""
        if decision.winner is not None:
            w_in, w_out = self.ekm.neuron(decision.winner)
            log.log_ekm_decision(decision.winner, w_in, w_out, decision.query)


@dataclass
class AnalyticSteering:
    """Textbook differential-drive inverse kinematics with the nominal geometry (the baseline).

    The arc with heading change theta and chord delta is solved for the wheel speeds; when it is
    out of the allowed speed range, the turn is kept first and the distance second, like the
    EKM's ordered competition.
    """

    dt_s: float = 1.0
    axle_mm: float = AXLE_MM
    unit_mm_s: float = SPEED_UNIT_MM_S
    speed_range: tuple[int, int] = (0, 5)

    def choose(self, theta_rad: float, delta_mm: float) -> Decision:
        lo, hi = self.speed_range
        arc_mm = arc_of_chord(delta_mm, theta_rad)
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

    @property
    def ekm(self) -> None:
        """No map behind the analytic model."""
        return None

    def record_map(self, log: RunLog) -> None:
        """The analytic model has no map to draw."""

    def record_decision(self, log: RunLog, decision: Decision) -> None:
        """The analytic model has no neurons; the speeds are logged by the robot."""

    def kinematics(self, left: float, right: float) -> tuple[float, float]:
        """(theta_rad, delta_mm) of one step at these (possibly fractional) speeds."""
        vl, vr = left * self.unit_mm_s, right * self.unit_mm_s
        theta = (vr - vl) * self.dt_s / self.axle_mm
        return theta, chord_of_arc((vl + vr) * self.dt_s / 2, theta)
