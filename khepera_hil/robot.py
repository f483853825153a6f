"""The robot contract: what controllers see, whatever is behind it.

A :class:`Robot` gives actuation (wheel speeds in Khepera units), onboard sensing (8 proximity,
8 ambient light, wheel counters), the overhead camera's :class:`Observation` in floor
millimetres, and the :class:`~khepera_hil.clock.Clock`. Controllers never touch pyserial or
OpenCV. What a backend may lack has a safe default here, as python-can's ``BusABC`` does: a
:class:`RunLog` that records nothing, a ``mark_step`` that does nothing, the default arena.
This module imports nothing from the project except the clock.
"""

from __future__ import annotations

import math
import re
from abc import ABC, abstractmethod
from collections.abc import Mapping, Sequence
from dataclasses import dataclass
from enum import StrEnum
from types import TracebackType
from typing import Any, Self, overload

from khepera_hil.clock import Clock

SENSOR_COUNT = 8
"""Proximity and ambient sensors: 0 left, 1 left 45°, 2/3 front, 4 right 45°, 5 right, 6/7 back."""

SENSOR_ANGLES_RAD: tuple[float, ...] = tuple(
    math.radians(a) for a in (90.0, 45.0, 10.0, -10.0, -45.0, -90.0, 180.0, 180.0)
)
"""Direction each sensor faces, counter-clockwise from straight ahead (robot frame)."""

MAX_SPEED = 127
"""Largest wheel speed magnitude in Khepera units (pulses per 10 ms)."""

PULSE_MM = 0.08
"""Wheel travel per encoder pulse of a nominal Khepera (odometry calibration refines it)."""

SPEED_PERIOD_S = 0.01
"""A speed unit is one pulse per 10 ms."""

SPEED_UNIT_MM_S = PULSE_MM / SPEED_PERIOD_S
"""Ground speed of one Khepera speed unit with the nominal pulse: 8 mm/s."""

AXLE_MM = 53.0
"""Distance between the wheels of a nominal Khepera (odometry calibration refines it)."""

BODY_RADIUS_MM = 27.5
"""Radius of the Khepera's round body."""

COUNTER_BITS = 32
"""The wheel position counters are two's-complement 32-bit integers: they wrap."""

SENSOR_MAX = 1023
"""Proximity and ambient readings are 10-bit."""

DEFAULT_ARENA_MM = (1000.0, 750.0)
"""The design's arena, width x height: what a camera maps unless told otherwise."""


@dataclass(frozen=True)
class Point:
    """A position on the floor, millimetres (origin lower-left, x right, y up)."""

    x_mm: float
    y_mm: float

    def distance_to(self, other: Point) -> float:
        return math.hypot(other.x_mm - self.x_mm, other.y_mm - self.y_mm)


@dataclass(frozen=True)
class Pose:
    """The robot's axle mid-point on the floor and its heading (CCW from +x)."""

    x_mm: float
    y_mm: float
    theta_rad: float

    @property
    def point(self) -> Point:
        return Point(self.x_mm, self.y_mm)

    def bearing_to(self, target: Point) -> tuple[float, float]:
        """(phi_rad, rho_mm): bearing from the heading to the target, in (-pi, pi], and distance."""
        dx, dy = target.x_mm - self.x_mm, target.y_mm - self.y_mm
        return wrap_angle(math.atan2(dy, dx) - self.theta_rad), math.hypot(dx, dy)


@dataclass(frozen=True)
class WheelSpeeds:
    """Left and right wheel speeds in Khepera units (pulses per 10 ms)."""

    left: int
    right: int

    @classmethod
    def clipped(cls, left: float, right: float, limit: int = MAX_SPEED) -> WheelSpeeds:
        """Round to integers and clip to ``±limit``: what the robot is actually told."""
        return cls(_clip(round(left), limit), _clip(round(right), limit))


class TrackingStatus(StrEnum):
    """Why an observation has (or lacks) a robot pose."""

    OK = "ok"
    NOT_SEEN = "not_seen"
    AMBIGUOUS = "ambiguous"
    OUTSIDE_ARENA = "outside_arena"
    """The robot marker maps far outside the arena: a wrong layout or a stray marker."""
    NO_CALIBRATION = "no_calibration"
    NO_FRAME = "no_frame"


@dataclass(frozen=True)
class Observation:
    """What the overhead camera tells about one frame.

    ``robot`` is None unless ``status`` is OK; ``target`` is None when the target marker is not
    seen. ``detail`` says in words what went wrong, for logs and messages.
    """

    t_s: float
    robot: Pose | None
    target: Point | None
    status: TrackingStatus
    detail: str = ""
    frame_index: int = -1

    @property
    def ok(self) -> bool:
        return self.status is TrackingStatus.OK and self.robot is not None


@dataclass(frozen=True)
class Frame:
    """One camera image (BGR ``numpy`` array, H x W x 3, uint8), when it was taken, its number."""

    image: Any
    t_s: float
    index: int


class FrameSource(ABC):
    """Anything that yields camera frames: a USB/IP camera, a folder, the synthetic camera."""

    @property
    def fps(self) -> float | None:
        """Frames a second the source delivers at most, where it has a known rate (else None)."""
        return None

    @abstractmethod
    def read(self) -> Frame:
        """The next frame; raises :class:`FrameDropped` or :class:`CameraError`, never a repeat."""

    @abstractmethod
    def close(self) -> None:
        """Release the camera."""

    def __enter__(self) -> Self:
        return self

    def __exit__(self, *exc: object) -> None:
        self.close()


class RunLog:
    """Where a run's story goes: this base records nothing; a recorder overrides every method.

    Controllers log through ``robot.recorder`` unconditionally; a robot without a recorder hands
    them this null object, so a new backend loses nothing but the recording.
    """

    path: Any = None
    """The file being written, None when nothing is."""

    @property
    def enabled(self) -> bool:
        return False

    def set_step(self, step: int, sim_time_s: float) -> None:
        """Start a step: later calls are stamped with it."""

    def new_trial(self, index: int) -> None:
        """A new trial on the same robot starts at this step."""

    def log_arena(
        self, w_mm: float, h_mm: float, obstacles: Sequence[Any], lamps: Sequence[Point]
    ) -> None:
        """The arena outline, obstacle outlines (N x 2 mm arrays) and lamp positions."""

    def log_pose(self, kind: str, pose: Pose) -> None:
        """A pose estimate: "truth", "camera" or "believed"."""

    def log_target(self, target: Point) -> None:
        """The target the robot is driving to."""

    def log_speeds(
        self, commanded: WheelSpeeds | None, measured: WheelSpeeds | None = None
    ) -> None:
        """Commanded and/or measured wheel speeds (None: not this step)."""

    def log_sensors(self, proximity: Sequence[int], ambient: Sequence[int]) -> None:
        """Proximity and ambient readings (an empty sequence: not read this step)."""

    def log_frame(
        self,
        frame: Frame,
        observation: Observation,
        markers: Sequence[tuple[int, Any]] | None = None,
    ) -> None:
        """A camera frame, its detected markers ((id, 4 x 2 px corners) pairs), the status."""

    def log_ekm_decision(self, winner: int, fan_in: Any, fan_out: Any, query: Any) -> None:
        """Which neuron won a decision, its weights and the query."""

    def log_ekm_map(self, ekm: Any) -> None:
        """The map as the paper's Figure 4."""

    def log_serial(self, event: Any) -> None:
        """A driver traffic event (command, reply, error, attempt)."""

    def log_event(self, text: str, level: str = "INFO") -> None:
        """A free-text event."""

    def log_summary(self, summary: Mapping[str, Any]) -> None:
        """What ran and its final numbers."""

    def flush(self) -> None:
        """Wait until everything logged so far is written."""

    def close(self) -> None:
        """Finish the recording. Idempotent."""

    def __enter__(self) -> Self:
        return self

    def __exit__(self, *exc: object) -> None:
        self.close()


class RobotError(Exception):
    """Base for everything that goes wrong between a controller and its robot."""


class LinkError(RobotError):
    """The link to the robot failed (serial error, no reply, port gone)."""


class TrackingError(RobotError):
    """The camera could not give an observation (dead camera, lost robot for too long)."""


class CameraError(TrackingError):
    """The camera is gone or cannot be opened."""


class FrameDropped(TrackingError):
    """One frame could not be read; the next one may be fine."""


class Robot(ABC):
    """A Khepera with an overhead camera, as controllers see it.

    Use it as a context manager: the motors are stopped when the block ends, whatever happens.
    """

    @property
    @abstractmethod
    def clock(self) -> Clock:
        """The time base; ``clock.sleep(dt)`` is how a controller waits."""

    @abstractmethod
    def set_speeds(self, left: float, right: float) -> WheelSpeeds:
        """Command wheel speeds (Khepera units); returns what was sent after rounding/clipping."""

    @abstractmethod
    def read_speeds(self) -> WheelSpeeds:
        """The wheels' measured speeds."""

    @abstractmethod
    def read_proximity(self) -> tuple[int, ...]:
        """The 8 IR proximity readings, 0..1023, higher = closer."""

    @abstractmethod
    def read_ambient(self) -> tuple[int, ...]:
        """The 8 ambient-light readings, 0..1023, lower = more light."""

    @abstractmethod
    def read_counters(self) -> tuple[int, int]:
        """The wheels' position counters in pulses."""

    @abstractmethod
    def observe(self) -> Observation:
        """Grab a camera frame and track it."""

    @abstractmethod
    def close(self) -> None:
        """Stop the motors and release the port and the camera."""

    def stop(self) -> None:
        """Stop both wheels."""
        self.set_speeds(0, 0)

    @property
    def recorder(self) -> RunLog:
        """Where controllers log the run; records nothing unless a recorder is attached."""
        return NULL_LOG

    def mark_step(self, step: int) -> None:  # noqa: B027 (a no-op by default, not abstract)
        """Control step ``step`` starts (for the recording's timelines); nothing by default."""

    @property
    def arena_mm(self) -> tuple[float, float]:
        """(width, height) mm of the floor the camera maps."""
        return DEFAULT_ARENA_MM

    def __enter__(self) -> Self:
        return self

    def __exit__(
        self,
        exc_type: type[BaseException] | None,
        exc: BaseException | None,
        tb: TracebackType | None,
    ) -> None:
        self.close()


NULL_LOG = RunLog()
"""The run log of a robot that records nothing."""


_SIZE = {
    int: re.compile(r"\s*(\d+)\s*[xX]\s*(\d+)\s*"),
    float: re.compile(r"\s*(\d+(?:\.\d+)?)\s*[xX]\s*(\d+(?:\.\d+)?)\s*"),
}


@overload
def parse_size(spec: str, kind: type[int]) -> tuple[int, int]: ...
@overload
def parse_size(spec: str, kind: type[float]) -> tuple[float, float]: ...
def parse_size(spec: str, kind: type[int] | type[float]) -> tuple[int, int] | tuple[float, float]:
    """``WxH`` (an image in px, an arena in mm, a grid): two non-negative numbers of ``kind``.

    The one parser of sizes; ValueError when ``spec`` is not that shape (callers say what the
    size is and check its range)."""
    m = _SIZE[kind].fullmatch(spec)
    if not m:
        raise ValueError(f"{spec!r} is not WIDTHxHEIGHT")
    if kind is int:
        return int(m.group(1)), int(m.group(2))
    return float(m.group(1)), float(m.group(2))


def wrap_counter(pulses: int) -> int:
    """A wheel counter value as the robot holds it: wrapped to two's-complement 32 bits."""
    half = 1 << (COUNTER_BITS - 1)
    return (int(pulses) + half) % (2 * half) - half


def chord_of_arc(arc_mm: float, theta_rad: float) -> float:
    """The chord of a circular arc of length ``arc_mm`` that turns by ``theta_rad``."""
    return arc_mm if abs(theta_rad) < 1e-12 else arc_mm * math.sin(theta_rad / 2) / (theta_rad / 2)


def arc_of_chord(chord_mm: float, theta_rad: float) -> float:
    """The length of the circular arc with chord ``chord_mm`` that turns by ``theta_rad``."""
    half = theta_rad / 2
    return chord_mm if abs(half) < 1e-9 else chord_mm * half / math.sin(half)


def arc_step(pose: Pose, dl_mm: float, dr_mm: float, axle_mm: float) -> Pose:
    """Exact pose after the wheels roll ``dl_mm``, ``dr_mm`` at constant speeds (heading not
    wrapped): the differential drive's arc, which world, controllers and baselines share."""
    dth = (dr_mm - dl_mm) / axle_mm
    chord = chord_of_arc((dl_mm + dr_mm) / 2.0, dth)
    mid = pose.theta_rad + dth / 2
    return Pose(
        pose.x_mm + chord * math.cos(mid), pose.y_mm + chord * math.sin(mid), pose.theta_rad + dth
    )


def wrap_angle(a_rad: float) -> float:
    """Wrap an angle to (-pi, pi]."""
    w = math.remainder(a_rad, math.tau)
    return math.pi if w == -math.pi else w


def _clip(v: int, limit: int) -> int:
    return max(-limit, min(limit, int(v)))
