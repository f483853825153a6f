"""Typed configurations: what robot to open and how to record it, as plain values.

Commands turn their options into these in one place, a notebook writes them directly, and
``khepera_hil.make_robot`` builds the robot one describes. Kept free of heavy imports.
"""

from __future__ import annotations

from dataclasses import dataclass
from pathlib import Path
from typing import TYPE_CHECKING

from khepera_hil.robot import PULSE_MM

if TYPE_CHECKING:
    from sim.world_config import WorldConfig

DEFAULT_CAMERA_PX = (1280, 720)
REST_FRAMES = 3
"""Frames of the robot at rest whose median is each of collect's camera fixes (its default)."""
MAX_REST_FRAMES = 30


@dataclass(frozen=True)
class RobotConfig:
    """A real Khepera (``port`` and ``camera``) or the built-in emulator (``emulator=True``).

    Hardware: ``port`` is a serial port or pyserial URL, ``pulse_mm`` the odometry's wheel
    travel per pulse (by calibration; nominally 0.08 mm), ``camera`` a device index, video file,
    stream URL or image folder (None: a robot without a camera, whose ``observe`` raises
    :class:`~khepera_hil.robot.CameraError`), ``intrinsics`` the camera's calibration file.
    Both: ``layout`` a marker layout JSON and ``arena_mm`` the floor size (the layout's when
    None). Emulator: ``world`` a world TOML file or a ``WorldConfig`` (None: the default
    world), ``seed``, ``realism`` ("none": ideal, "lab": as imperfect as a lab; None: the
    world's ``[realism]`` table, else none), ``camera_px`` the synthetic camera's size and
    ``transport`` "pty" (a real serial line) or "inprocess".
    """

    port: str | None = None
    baud: int = 9600
    pulse_mm: float = PULSE_MM
    camera: str | None = None
    intrinsics: str | Path | None = None
    layout: str | Path | None = None
    arena_mm: tuple[float, float] | None = None
    emulator: bool = False
    world: str | Path | WorldConfig | None = None
    seed: int = 0
    realism: str | None = None
    camera_px: tuple[int, int] = DEFAULT_CAMERA_PX
    transport: str = "pty"

    def __post_init__(self) -> None:
        if self.emulator and self.port:
            raise ValueError("give either a port (a real robot) or the emulator, not both")
        if not self.emulator and not self.port:
            raise ValueError("say which robot: a port and a camera, or the emulator")
        if self.port and self.realism:
            raise ValueError("realism is for the emulator; a real robot brings its own")
        if self.transport not in ("pty", "inprocess"):
            raise ValueError(f"transport must be pty or inprocess, got {self.transport!r}")


FRAME_KEEPING = ("thin", "all")
DEFAULT_VIEWER_URL = "rerun+http://127.0.0.1:9876/proxy"
"""Where a rerun viewer started with ``rerun`` listens."""


@dataclass(frozen=True)
class RecorderConfig:
    """Where a run is recorded, and how much and how often it is pushed to the sinks.

    ``record`` False records nothing; ``path`` is the .rrd file (None: a timestamped file
    under ``runs/``); ``spawn`` also opens a live viewer, ``connect`` sends to a running one.
    """

    record: bool = True
    path: str | Path | None = None
    spawn: bool = False
    connect: str | None = None
    flush_every_steps: int = 500
    """Buffers are pushed every this many steps or ``flush_every_s``, whichever comes first:
    on the emulator (100-300 steps/s) the second does, so a push costs its ~20 entities' fixed
    overhead about once a second, not every few dozen steps."""
    flush_every_s: float = 1.0
    path_every_steps: int = 10
    frames: str = "thin"
    """Camera frames kept: "thin" keeps every ``frame_every``-th frame of a trial, its first
    and last, and every frame the tracker failed on; "all" keeps every frame."""
    frame_every: int = 10
    frame_width_px: int | None = 320
    """Frames wider than this are downscaled to it before encoding; None keeps full size."""
    jpeg_quality: int = 80
    frame_queue: int = 8
    compact: bool = True
    """Merge the file's chunks when the run closes (same rows, about 40 % smaller)."""

    def __post_init__(self) -> None:
        if self.frames not in FRAME_KEEPING:
            raise ValueError(f"frames must be one of {FRAME_KEEPING}, got {self.frames!r}")
        if self.frame_every < 1:
            raise ValueError(f"frame_every must be at least 1, got {self.frame_every}")
        if self.frame_width_px is not None and self.frame_width_px < 16:
            raise ValueError(f"frame_width_px must be at least 16, got {self.frame_width_px}")
