"""A small kinematic Robot for the control helper's unit tests: exact arcs, noisy camera."""

from __future__ import annotations

import math
from dataclasses import dataclass, field

import numpy as np

from khepera_hil.clock import SimClock
from khepera_hil.robot import (
    NULL_LOG,
    SENSOR_ANGLES_RAD,
    SPEED_UNIT_MM_S,
    LinkError,
    Observation,
    Point,
    Pose,
    Robot,
    RunLog,
    TrackingStatus,
    WheelSpeeds,
    wrap_angle,
)


@dataclass
class KinematicRobot(Robot):
    """Differential drive integrated exactly (the protocol doc's arc), observed with noise."""

    pose: Pose = field(default_factory=lambda: Pose(500.0, 375.0, 0.0))
    axle_mm: float = 53.0
    wheel_factor: tuple[float, float] = (1.0, 1.0)
    speed_noise: float = 0.0
    camera_sigma_mm: float = 0.5
    camera_sigma_rad: float = 0.005
    arena_mm: tuple[float, float] = (1000.0, 750.0)
    target: Point | None = None
    lamp: Point | None = None
    lamp_power_w: float = 60.0
    lost_steps: frozenset[int] = frozenset()
    fail_after_commands: int | None = None
    seed: int = 0
    commands: list[WheelSpeeds] = field(default_factory=list)
    observations: int = 0
    recorder: RunLog = NULL_LOG

    def __post_init__(self) -> None:
        self._clock = SimClock()
        self._rng = np.random.default_rng(self.seed)
        self._ground = (0.0, 0.0)
        self._t_last = 0.0
        self.closed = False

    @property
    def clock(self) -> SimClock:
        return self._clock

    def true_pose(self) -> Pose:
        self._integrate()
        return self.pose

    def set_speeds(self, left: float, right: float) -> WheelSpeeds:
        if self.fail_after_commands is not None and len(self.commands) >= self.fail_after_commands:
            raise LinkError("cable pulled")
        self._integrate()
        sent = WheelSpeeds.clipped(left, right)
        self.commands.append(sent)
        noise = 1.0 + self.speed_noise * self._rng.standard_normal(2)
        self._ground = tuple(
            s * SPEED_UNIT_MM_S * f * n
            for s, f, n in zip((sent.left, sent.right), self.wheel_factor, noise, strict=True)
        )
        return sent

    def read_speeds(self) -> WheelSpeeds:
        return self.commands[-1] if self.commands else WheelSpeeds(0, 0)

    def read_proximity(self) -> tuple[int, ...]:
        p = self.true_pose()
        w, h = self.arena_mm
        out = []
        for a in SENSOR_ANGLES_RAD:
            c, s = math.cos(p.theta_rad + a), math.sin(p.theta_rad + a)
            ranges = [d for d in _wall_ranges(p, c, s, w, h) if d > 0]
            d = min(ranges) - 27.5
            out.append(int(max(0.0, min(1023.0, 1023.0 * (55.0 - d) / 30.0))))
        return tuple(out)

    def read_ambient(self) -> tuple[int, ...]:
        if self.lamp is None:
            return (450,) * 8
        p = self.true_pose()
        phi, rho = p.bearing_to(self.lamp)
        out = []
        for a in SENSOR_ANGLES_RAD:
            lobe = max(0.0, math.cos(wrap_angle(phi - a))) ** 3
            x = (self.lamp_power_w * (94.0 / rho) ** 2) ** 1.85 * lobe
            out.append(int(450 - 395 * x / (1 + x)))
        return tuple(out)

    def read_counters(self) -> tuple[int, int]:
        return (0, 0)

    def observe(self) -> Observation:
        t = self._clock.now()
        index = self.observations
        self.observations += 1
        if index in self.lost_steps:
            return Observation(t, None, self.target, TrackingStatus.NOT_SEEN, "hidden", index)
        p = self.true_pose()
        xy = self._rng.normal(0.0, self.camera_sigma_mm, 2)
        th = self._rng.normal(0.0, self.camera_sigma_rad)
        seen = Pose(p.x_mm + xy[0], p.y_mm + xy[1], wrap_angle(p.theta_rad + th))
        return Observation(t, seen, self.target, TrackingStatus.OK, "", index)

    def close(self) -> None:
        self._ground = (0.0, 0.0)
        self.commands.append(WheelSpeeds(0, 0))
        self.closed = True

    def stop(self) -> None:
        self._integrate()
        self._ground = (0.0, 0.0)
        self.commands.append(WheelSpeeds(0, 0))

    def _integrate(self) -> None:
        dt = self._clock.now() - self._t_last
        self._t_last = self._clock.now()
        if dt <= 0:
            return
        vl, vr = self._ground
        dth = (vr - vl) * dt / self.axle_mm
        s = (vl + vr) * dt / 2
        chord = s if dth == 0 else s * math.sin(dth / 2) / (dth / 2)
        p = self.pose
        mid = p.theta_rad + dth / 2
        x = p.x_mm + chord * math.cos(mid)
        y = p.y_mm + chord * math.sin(mid)
        w, h = self.arena_mm
        self.pose = Pose(
            min(max(x, 27.5), w - 27.5), min(max(y, 27.5), h - 27.5), wrap_angle(p.theta_rad + dth)
        )


def _wall_ranges(p: Pose, c: float, s: float, w: float, h: float) -> list[float]:
    out = []
    if c > 1e-9:
        out.append((w - p.x_mm) / c)
    if c < -1e-9:
        out.append(-p.x_mm / c)
    if s > 1e-9:
        out.append((h - p.y_mm) / s)
    if s < -1e-9:
        out.append(-p.y_mm / s)
    return out
