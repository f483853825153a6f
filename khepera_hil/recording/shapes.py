"""What the recorder draws, computed apart from rerun: outlines, sensor bars, JSON values."""

from __future__ import annotations

import dataclasses
import math
from collections.abc import Sequence
from pathlib import Path
from typing import Any

import numpy as np

from khepera_hil.robot import BODY_RADIUS_MM, SENSOR_ANGLES_RAD, Pose

BAR_MAX_MM = 60.0
"""Length of a sensor bar at full scale."""


def sensor_bars(
    pose: Pose, fractions: Sequence[float]
) -> tuple[list[list[float]], list[list[float]]]:
    """Bars out of the body rim along each sensor's direction, ``fractions`` of full length."""
    origins, vectors = [], []
    for a_rad, f in zip(SENSOR_ANGLES_RAD, fractions, strict=False):
        d = pose.theta_rad + a_rad
        c, s = math.cos(d), math.sin(d)
        origins.append([pose.x_mm + BODY_RADIUS_MM * c, pose.y_mm + BODY_RADIUS_MM * s])
        length = BAR_MAX_MM * max(0.0, min(1.0, f))
        vectors.append([length * c, length * s])
    return origins, vectors


def winner_row(weights: Any, winner: int) -> np.ndarray:
    """The winner's weight vector: its row of a whole weight matrix, or the vector itself."""
    a = np.asarray(weights, dtype=np.float64)
    return (a[int(winner)] if a.ndim == 2 else a).ravel()


def closed(points: np.ndarray) -> np.ndarray:
    """An outline as a closed (N, 2) strip: the first point again at the end."""
    pts = np.asarray(points, dtype=np.float64).reshape(-1, 2)
    if len(pts) > 2 and not _close(pts[0].tolist(), pts[-1].tolist()):
        pts = np.vstack([pts, pts[:1]])
    return pts


def _close(a: list[float], b: list[float]) -> bool:
    """``np.allclose(a, b)`` for two short vectors of floats, without numpy's ~30 us per call
    (an outline per marker per kept frame)."""
    return all(
        x == y or (math.isfinite(x) and math.isfinite(y) and abs(x - y) <= 1e-8 + 1e-5 * abs(y))
        for x, y in zip(a, b, strict=True)
    )


def jsonable(value: Any) -> Any:
    """A summary value JSON can write: numpy scalars and arrays, paths, dataclasses."""
    if isinstance(value, np.generic):
        return value.item()
    if isinstance(value, np.ndarray):
        return value.tolist()
    if isinstance(value, Path):
        return str(value)
    if dataclasses.is_dataclass(value) and not isinstance(value, type):
        return dataclasses.asdict(value)
    return str(value)


def serial_text(command: str, reply: str | None, error: str, attempt: int) -> tuple[str, str]:
    """One transaction as a log line and its level: ``command -> reply``, `` !! error`` after
    it (with whatever garbled reply came first), retries and resync probes marked."""
    text = f"{command} -> {reply}" if reply or not error else str(command)
    if error:
        text += f" !! {error}"
    if attempt == 0:
        text += " (resync probe)"
    elif attempt > 1:
        text += f" (attempt {attempt})"
    return text, "WARN" if error or attempt != 1 else "INFO"
