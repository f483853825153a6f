"""Synthetic scenes with known ground truth for the tracker tests and benchmarks."""

from __future__ import annotations

import math
from dataclasses import dataclass
from functools import cache

import numpy as np

from khepera_hil.robot import Frame, Observation, Pose, wrap_angle
from sim.camera import CameraConfig, SyntheticCamera
from vision.calibration import Intrinsics
from vision.markers import MarkerLayout

LAYOUT = MarkerLayout()
MARGIN_MM = 30.0


@cache
def camera(**config: object) -> SyntheticCamera:
    """A synthetic camera (no world) with CameraConfig overrides; shared, it is costly to build."""
    return SyntheticCamera(None, CameraConfig(**config), LAYOUT)


def fresh_camera(**config: object) -> SyntheticCamera:
    """A camera of one's own (for tests that bump it)."""
    return SyntheticCamera(None, CameraConfig(**config), LAYOUT)


def intrinsics_of(cam: SyntheticCamera) -> Intrinsics:
    """The synthetic camera's true intrinsics."""
    return Intrinsics(cam.camera_matrix, cam.dist_coeffs, *cam.image_size)


def random_poses(n: int, seed: int = 0, layout: MarkerLayout = LAYOUT) -> list[Pose]:
    """Uniform poses over the arena (keeping the body inside it)."""
    rng = np.random.default_rng(seed)
    return [
        Pose(
            float(rng.uniform(MARGIN_MM, layout.arena_w_mm - MARGIN_MM)),
            float(rng.uniform(MARGIN_MM, layout.arena_h_mm - MARGIN_MM)),
            float(rng.uniform(-math.pi, math.pi)),
        )
        for _ in range(n)
    ]


def frame(image: np.ndarray, index: int, fps: float = 30.0) -> Frame:
    return Frame(image=image, t_s=index / fps, index=index)


@dataclass(frozen=True)
class Errors:
    """Position (mm) and heading (degrees) errors over the frames where the robot was found."""

    found: int
    total: int
    position_mm: np.ndarray
    heading_deg: np.ndarray

    @property
    def found_rate(self) -> float:
        return self.found / self.total

    def pct(self, which: str, q: float) -> float:
        return float(np.percentile(getattr(self, which), q))


def errors(observations: list[Observation], truths: list[Pose]) -> Errors:
    pos, head = [], []
    for obs, true in zip(observations, truths, strict=True):
        if obs.ok:
            pos.append(math.hypot(obs.robot.x_mm - true.x_mm, obs.robot.y_mm - true.y_mm))
            head.append(abs(math.degrees(wrap_angle(obs.robot.theta_rad - true.theta_rad))))
    return Errors(len(pos), len(truths), np.array(pos), np.array(head))
